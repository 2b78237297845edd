"""Digests of what fixed seeds give, to show that a refactor changes no result.

    python scripts/fingerprint.py --out before.json     # on the old code
    python scripts/fingerprint.py --compare before.json # on the new code: exit 1 if any differs

Each case runs `jg.synthesize` (Algorithm 1, then Algorithm 2) with seed 3 and hashes the result
file's runs (every contact, quality, iteration count and history, to the last digit), beside the
mean final quality. About 25 s on two cores.
"""

import argparse
import hashlib
import json
import sys
import warnings

import numpy as np

import jaxgrasp as jg

# (object, fingers, mu, cone_edges, strategy, restarts)
CASES = [
    ("knight", 7, 0.0, 8, "best", 24),
    ("knight", 7, 0.0, 8, "first", 24),
    ("box", 7, 0.0, 8, "best", 16),
    ("knight", 8, 0.0, 8, "best", 6),
    ("knight", 4, 0.2, 8, "best", 6),
    ("knight", 4, 0.2, 8, "first", 6),
    ("box", 3, 0.5, 6, "best", 4),
]


def fingerprints() -> dict:
    out = {}
    for name, fingers, mu, edges, strategy, restarts in CASES:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            obj = jg.load_object(name)
        model = jg.ContactModel(fingers, mu=mu, cone_edges=edges)
        res = jg.synthesize(obj, model, restarts=restarts, seed=3, strategy=strategy)
        runs = json.dumps(res.to_dict()["runs"]).encode()
        key = f"{name}-{fingers}-{mu}-{strategy}"
        out[key] = hashlib.sha256(runs).hexdigest()[:16] + f" meanQ={np.mean(res.opt.quality):.17g}"
        print(key, out[key], flush=True)
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", help="write the digests here")
    parser.add_argument("--compare", help="compare with digests written earlier")
    args = parser.parse_args()
    got = fingerprints()
    if args.out:
        with open(args.out, "w") as f:
            json.dump(got, f, indent=1)
    if args.compare:
        with open(args.compare) as f:
            want = json.load(f)
        differ = [k for k in want if got.get(k) != want[k]]
        print("same results" if not differ else f"DIFFERENT: {', '.join(differ)}")
        sys.exit(1 if differ else 0)


if __name__ == "__main__":
    main()
