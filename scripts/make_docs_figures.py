"""Regenerates the README's sweep figures in docs/ (small PNGs).

    python scripts/make_docs_figures.py [--restarts 12]

Runs the sweep the README shows (knight, frictionless 7 fingers and μ = 0.2 with 4 fingers,
strategy best, seeds 0 and 1) in a temporary folder, plots it, and keeps two pictures:
docs/initial_vs_final.png and docs/grasp.png (the frictional restart with the median final
quality). Then a sweep with contact regions (knight and box, 7 frictionless fingers and 4 at
μ = 0.5, strategy first, ratios 0.1 to 0.9): docs/regions.png.
"""

import argparse
import os
import shutil
import subprocess
import sys
import tempfile

import numpy as np
import pyarrow.parquet as pq

DOCS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "docs")


def jaxgrasp(*args):
    subprocess.run([sys.executable, "-m", "jaxgrasp", *args], check=True)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--restarts", type=int, default=12)
    args = parser.parse_args()
    work = tempfile.mkdtemp()
    sweep = os.path.join(work, "sweep")
    jaxgrasp(
        "sweep",
        "--objects",
        "knight",
        "--model",
        "7:0",
        "--model",
        "4:0.2:8",
        "--strategy",
        "best",
        "--seeds",
        "0:2",
        "--restarts",
        str(args.restarts),
        "--out",
        sweep,
        "--no-progress",
    )
    jaxgrasp("plot", sweep, "--out", os.path.join(work, "figures"))
    rows = pq.read_table(os.path.join(sweep, "restarts.parquet")).to_pylist()
    frictional = [r for r in rows if r["mu"] > 0 and r["found"]]
    median = sorted(frictional, key=lambda r: r["q_final"])[len(frictional) // 2]
    result = os.path.join(sweep, "cells", median["cell"] + ".json")
    jaxgrasp(
        "show",
        result,
        "--restart",
        str(median["restart"]),
        "--out",
        os.path.join(work, "grasp.png"),
    )
    os.makedirs(DOCS, exist_ok=True)
    shutil.copy(
        os.path.join(work, "figures", "initial_vs_final.png"),
        os.path.join(DOCS, "initial_vs_final.png"),
    )
    shutil.copy(os.path.join(work, "grasp.png"), os.path.join(DOCS, "grasp.png"))
    regions = os.path.join(work, "regions")
    jaxgrasp(
        "sweep",
        "--objects",
        "knight,box",
        "--model",
        "7:0",
        "--model",
        "4:0.5:8",
        "--strategy",
        "first",
        "--restarts",
        str(args.restarts),
        "--regions",
        "0.1,0.25,0.5,0.75,0.9",
        "--out",
        regions,
        "--no-progress",
    )
    jaxgrasp("plot", regions, "--out", os.path.join(work, "regions_figures"))
    shutil.copy(
        os.path.join(work, "regions_figures", "regions.png"), os.path.join(DOCS, "regions.png")
    )
    q0 = np.array([r["q_initial"] for r in frictional])
    print(
        f"wrote docs/initial_vs_final.png, docs/grasp.png and docs/regions.png "
        f"(frictional mean quality {q0.mean():.3g} -> "
        f"{np.mean([r['q_final'] for r in frictional]):.3g})"
    )
    shutil.rmtree(work)


if __name__ == "__main__":
    main()
