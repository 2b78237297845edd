"""How large contact regions are, and what their margins mean: the README's regions tables.

    python scripts/regions_report.py [--restarts 16] [--moves 200] [--quick]

For each object (the knight, the box and three YCB scans) and contact model (7 frictionless
fingers; 4 fingers, mu 0.5, m 8), Algorithms 1 and 2 ("first", seed 0), then the regions of
every final grasp at ratios 0.25, 0.5 and 0.75. Printed: mean points per region, the share of
regions holding more than their contact, the share of grasps with at least one such region, and
the median margin (object units, and in neighbour spacings: the median distance from a point to
its nearest other point).

Then the positioning-error experiment at ratio 0.5: every finger of a grasp moves at once to a
random surface point within its margin (a point closer than the margin is in the region), or
between 1 and 2 times it; `jg.quality` of the moved grasp against q_min. Within the margin no
grasp may fall below q_min (the script fails if one does); beyond it nothing is promised.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import warnings

import numpy as np
from scipy.spatial import cKDTree

import jaxgrasp as jg

HERE = os.path.dirname(os.path.abspath(__file__))
YCB = os.path.join(HERE, "..", "data", "meshes", "ycb")
OBJECTS = {
    "knight": "knight",
    "box": "box",
    "banana": os.path.join(YCB, "011_banana", "textured.obj"),
    "mug": os.path.join(YCB, "025_mug", "textured.obj"),
    "cracker box": os.path.join(YCB, "003_cracker_box", "textured.obj"),
}
MODELS = (jg.ContactModel(7), jg.ContactModel(4, mu=0.5, cone_edges=8))
RATIOS = (0.25, 0.5, 0.75)


def markdown(header, rows):
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for row in rows:
        print("| " + " | ".join(map(str, row)) + " |")


def spacing(obj):
    """Median distance from a point to its nearest other point."""
    distance, _ = cKDTree(obj.points).query(obj.points, k=2)
    return float(np.median(distance[:, 1]))


def moved_grasps(obj, grasp, margin, low, high, count, rng):
    """`count` grasps with each contact moved to a random point at distance in
    [low, high) x its margin (low = 0: closer than the margin), repeats dropped."""
    distance = np.linalg.norm(obj.points[None] - obj.points[grasp][:, None], axis=2)
    choices = [
        np.flatnonzero((d >= low * m) & (d < high * m)) if low else np.flatnonzero(d < m)
        for d, m in zip(distance, margin)
    ]
    if any(len(c) == 0 for c in choices):
        return np.zeros((0, len(grasp)), np.int64)
    moved = np.array([[rng.choice(c) for c in choices] for _ in range(count)])
    distinct = np.array([len(set(g)) == len(g) for g in moved])
    return moved[distinct]


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--restarts", type=int, default=16)
    parser.add_argument("--moves", type=int, default=200, help="moved grasps per grasp and band")
    parser.add_argument("--quick", action="store_true", help="two objects, few restarts (CI)")
    args = parser.parse_args()
    if args.quick:
        args.restarts, args.moves = 2, 20
    names = ["knight", "box"] if args.quick else list(OBJECTS)
    sizes, moves, failures = [], [], 0
    rng = np.random.default_rng(0)
    for name in names:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", jg.CenterWarning)
            obj = jg.load_object(OBJECTS[name])
        step = spacing(obj)
        for model in MODELS:
            start = time.perf_counter()
            res = jg.synthesize(
                obj, model, restarts=args.restarts, seed=0, strategy="first", regions=RATIOS
            )
            found = res.fc.found
            regs = res.regions
            print(f"{name}, {model}: {time.perf_counter() - start:.1f} s", file=sys.stderr)
            half = regs[RATIOS.index(0.5)]
            ok = half.status == "ok"
            margin = half.margin[ok]
            friction = f"{model.fingers} fingers, μ {model.mu:g}" if model.mu else "7 frictionless"
            sizes.append(
                [
                    name,
                    friction,
                    int(found.sum()),
                    *(f"{reg.sizes[reg.status == 'ok'].mean():.3g}" for reg in regs),
                    f"{np.mean(half.sizes[ok] > 1):.0%}",
                    f"{np.mean((half.sizes[ok] > 1).any(axis=1)):.0%}",
                    f"{np.median(margin[np.isfinite(margin)]):.3g} ({step:.3g})",
                    f"{np.median(margin[np.isfinite(margin)]) / step:.2f}",
                    int(half.unconstrained[ok].sum()),
                ]
            )
            if name not in ("knight", "banana", "box"):
                continue
            worst, beyond, not_fc, total = np.inf, 0, 0, 0
            for r in np.flatnonzero(ok):
                g, m, q_min = res.opt.grasps[r], half.margin[r], half.q_min[r]
                inside = moved_grasps(obj, g, m, 0, 1, args.moves, rng)
                if len(inside):
                    worst = min(worst, float(np.min(jg.quality(obj, model, inside))) / q_min)
                out = moved_grasps(obj, g, m, 1, 2, args.moves, rng)
                if len(out):
                    q = jg.quality(obj, model, out)
                    beyond += int(np.sum(q < q_min))
                    not_fc += int(np.sum(q == 0))
                    total += len(q)
            failures += worst < 1 - 1e-9
            moves.append(
                [
                    name,
                    friction,
                    int(ok.sum()),
                    f"{worst:.4g}",
                    f"{beyond / max(total, 1):.0%}",
                    f"{not_fc / max(total, 1):.0%}",
                    total,
                ]
            )
    print(
        f"\nContact regions of Algorithm 2's final grasps ({args.restarts} restarts, strategy "
        f"first, seed 0); mesh graph: triangles that share a vertex\n"
    )
    markdown(
        [
            "object",
            "model",
            "grasps",
            *(f"mean points per region at {r:g}" for r in RATIOS),
            "regions > 1 point (0.5)",
            "grasps with a region > 1 point (0.5)",
            "median margin at 0.5 (spacing)",
            "margin / spacing",
            "contacts without a hull vertex",
        ],
        sizes,
    )
    print("\nPositioning errors at ratio 0.5: every finger moved at once, Q of the moved grasp\n")
    markdown(
        [
            "object",
            "model",
            "grasps",
            "within the margin: smallest Q / q_min",
            "1-2x the margin: below q_min",
            "1-2x the margin: not FC",
            "moved grasps (1-2x)",
        ],
        moves,
    )
    if failures:
        print("a grasp moved within its margin fell below q_min", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
