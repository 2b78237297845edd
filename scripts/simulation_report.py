"""Does MuJoCo agree? Success rates of random non-FC, Algorithm 1 and Algorithm 2 grasps.

    python scripts/simulation_report.py [--restarts 16] [--quick] [--figure PATH]

For the knight, the box and the YCB mug, with 4 fingers at mu 0.5 (m 8) and 7 frictionless
fingers: Algorithms 1 and 2 (seed 0, strategy first), and as many random grasps that are not
force closure (`jg.is_force_closure` false). Each set goes through `jg.simulate` (the protocol of
jaxgrasp/_src/simulate.py); printed: success rate (held under all twelve disturbances), the
share of disturbances held, and the count. `--figure` draws the success rate against quality.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import warnings

import numpy as np

import jaxgrasp as jg

HERE = os.path.dirname(os.path.abspath(__file__))
OBJECTS = {
    "knight": ("knight", "mm"),
    "box": ("box", "mm"),
    "mug": (os.path.join(HERE, "..", "data", "meshes", "ycb", "025_mug", "textured.obj"), "m"),
}
MODELS = (jg.ContactModel(4, mu=0.5, cone_edges=8), jg.ContactModel(7))


def random_non_fc(obj, model, count, rng):
    out = []
    while len(out) < count:
        g = np.array([rng.choice(obj.n_points, model.fingers, replace=False) for _ in range(64)])
        out += list(g[~jg.is_force_closure(obj, model, g)])
    return np.array(out[:count])


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--restarts", type=int, default=16)
    parser.add_argument("--quick", action="store_true", help="the box only, 2 restarts (CI)")
    parser.add_argument("--figure", default=None, help="write the success-against-quality plot")
    args = parser.parse_args()
    names = ["box"] if args.quick else list(OBJECTS)
    restarts = 2 if args.quick else args.restarts
    rows, points = [], []
    rng = np.random.default_rng(0)
    for name in names:
        source, units = OBJECTS[name]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", jg.CenterWarning)
            obj = jg.load_object(source)
        for model in MODELS:
            res = jg.synthesize(obj, model, restarts=restarts, seed=0, strategy="first")
            found = res.fc.found
            sets = {
                "random, not FC": random_non_fc(obj, model, restarts, rng),
                "Algorithm 1 (initial)": res.initial[found],
                "Algorithm 2 (final)": res.opt.grasps[found],
            }
            for label, grasps in sets.items():
                start = time.perf_counter()
                sim = jg.simulate(obj, model, grasps, units=units)
                seconds = time.perf_counter() - start
                q = jg.quality(obj, model, grasps)
                friction = f"4 fingers, μ {model.mu:g}" if model.mu else "7 frictionless"
                rows.append(
                    [
                        name,
                        friction,
                        label,
                        f"{sim.success.mean():.0%}",
                        f"{sim.held.mean():.0%}",
                        f"{np.mean(sim.held[:, :6]):.0%}",
                        len(grasps),
                        f"{np.nanmedian(sim.contact_error):.3g}",
                        f"{len(grasps) / seconds:.1f}",
                    ]
                )
                points.append((name, friction, label, q, sim.held.mean(axis=1)))
                print(f"{name}, {friction}, {label}: {seconds:.1f} s", file=sys.stderr)
    header = [
        "object",
        "model",
        "grasps",
        "success (all 12)",
        "disturbances held",
        "forces held",
        "count",
        "median contact error (object units)",
        "grasps/s",
    ]
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for row in rows:
        print("| " + " | ".join(map(str, row)) + " |")
    if args.figure:
        _figure(points, args.figure)
    return 0


def _figure(points, path):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = FigureCanvasAgg(Figure((11, 4.4), layout="constrained")).figure
    axes = fig.subplots(1, 2)
    for ax, model in zip(axes, ("4 fingers, μ 0.5", "7 frictionless")):
        for name, _, label, q, held in [p for p in points if p[1] == model]:
            colour = {"random, not FC": "0.6", "Algorithm 1 (initial)": "C1"}.get(label, "C0")
            marker = {"knight": "o", "box": "s"}.get(name, "^")
            ax.scatter(
                q, held, s=18, alpha=0.7, color=colour, marker=marker, label=f"{name}: {label}"
            )
        ax.set(
            xlabel="largest-ball quality",
            ylabel="share of the 12 disturbances held",
            title=model,
            ylim=(-0.05, 1.05),
        )
        ax.grid(True, color="0.92")
        ax.legend(fontsize=7)
    fig.suptitle("MuJoCo against the quality (each point a grasp)")
    fig.savefig(path, dpi=150)


if __name__ == "__main__":
    sys.exit(main())
