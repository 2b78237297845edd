"""Prints the shell commands of the README's "Set up" section, one per line, as written there.

.ci/run runs exactly these, so that the README and CI cannot drift apart.
"""

import re
import sys

text = open(sys.argv[1], encoding="utf-8").read()
section = re.search(r"^## Set up\n(.*?)(?=^## )", text, re.S | re.M)
if section is None:
    sys.exit("README has no '## Set up' section")
for block in re.findall(r"```sh\n(.*?)```", section.group(1), re.S):
    print(" ".join(line.strip() for line in block.strip().splitlines()))
