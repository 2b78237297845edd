"""Reruns the paper's examples (Roa & Suárez 2007, Section V) and prints a table beside theirs.

    python scripts/paper_examples.py [--restarts 50] [--seed 0] [--out DIR]

Per example: mean initial and final quality, mean improvement factor (mean of Q_F / Q_I per
restart, as the paper), mean iterations of both algorithms, mean Algorithm 1 completions, and
the wall time per restart after compilation. The paper's meshes and torque scale are not
published, so qualities compare in magnitude only.
"""

import argparse
import os
import time

import jaxgrasp as jg

# (object, fingers, mu, cone_edges) -> the paper's figures, None where it gives none.
PAPER = {
    ("box", 7, 0.0, 8): dict(
        q0=0.025,
        q1=0.227,
        factor=9.0,
        it1="2 (one run)",
        it2="21 (one run)",
        fc="22 more (one run)",
        time="0.13 s + 16.8 s",
    ),
    ("knight", 7, 0.0, 8): dict(
        q0=0.0052,
        q1=0.067,
        factor=12.9,
        it1="0 (one run)",
        it2="35 (one run)",
        fc="49 more (one run)",
        time="0.2 s + 31.6 s",
    ),
    ("knight", 4, 0.2, 8): dict(
        q0=0.015,
        q1=0.04,
        factor=2.8,
        it1="1 (one run)",
        it2="16 (one run)",
        fc="16 (one run)",
        time="11 s + 13 min",
    ),
    ("box", 4, 0.2, 8): None,
}


def run(name, fingers, mu, cone_edges, restarts, seed, out):
    obj = jg.load_object(name)
    model = jg.ContactModel(fingers, mu=mu, cone_edges=cone_edges)
    res = jg.synthesize(obj, model, restarts=restarts, seed=seed)
    if out:
        res.save(os.path.join(out, f"{name}_{fingers}f_mu{mu:g}.json"))
    return res.statistics()


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--restarts", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=None, help="also write each example's result file here")
    args = parser.parse_args()
    rows = [
        "| example | source | FC found | mean Q initial → final | mean improvement factor "
        "| Alg. 1 iterations | Alg. 1 FC grasps | Alg. 2 iterations | time per restart |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for key, paper in PAPER.items():
        name, fingers, mu, m = key
        label = f"{name}, {fingers} fingers, " + (f"μ = {mu:g}, m = {m}" if mu else "frictionless")
        start = time.perf_counter()
        r = run(name, fingers, mu, m, args.restarts, args.seed, args.out)
        print(f"{label}: done in {time.perf_counter() - start:.1f} s", flush=True)
        if paper:
            rows.append(
                f"| {label} | paper (Matlab, 50 runs) | — | {paper['q0']:.3g} → {paper['q1']:.3g} "
                f"| {paper['factor']:.3g} | {paper['it1']} | {paper['fc']} | {paper['it2']} "
                f"| {paper['time']} |"
            )
        rows.append(
            f"| {label} | jaxgrasp ({args.restarts} restarts) | {r.found}/{r.restarts} "
            f"| {r.q_initial_mean:.3g} → {r.q_final_mean:.3g} | {r.factor_mean:.3g} "
            f"| {r.alg1_iterations:.2f} | {r.fc_grasps:.1f} | {r.alg2_iterations:.1f} "
            f"| {1e3 * r.seconds_per_restart:.1f} ms (compile {r.compile_s:.1f} s) |"
        )
    print("\n".join(rows))


if __name__ == "__main__":
    main()
