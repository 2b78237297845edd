"""`python -m jaxgrasp`: the same as the `jaxgrasp` command."""

from jaxgrasp._src.cli import entry

entry()
