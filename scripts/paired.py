"""This tree's speed against another revision's, measured in one sitting.

    python scripts/paired.py REV [--workload W2|W5|W6] [--strategy first|best]
                                 [--restarts 100] [--rounds 2]

The machine's speed varies two to three times from one sitting to the next (the same W1 took
0.75 s in one and 2.05 s in another), so a target in seconds can only be judged in a quiet
sitting. A ratio to other code run in the same minutes can be judged in any, over several
rounds (one round's ratio of W2 moved from 2.8 to 4.7 in one sitting): each round runs the
workload once with each tree, each in a new process, alternating which goes first, and the
ratio is taken per round.

REV is a git revision (checked out into a temporary worktree, removed at the end) or the folder
of another checkout. A run is `jg.synthesize`'s second call in its process (the first compiles
and starts the helper processes), as bench.py's W2, W5 and W6 rows time it, on the workloads
bench.py defines (W2 the knight with 4 fingers mu 0.2, W5 with 3 fingers mu 0.5, W6 the YCB
power drill with 4 fingers mu 0.5; 8 cone edges each). The mesh comes from this tree, so a
revision without it can still run. Printed: each run's seconds (Algorithm 1 and 2 apart) and
the median and range of the paired ratios (REV's seconds over this tree's), and whether the two
gave the same initial grasps (Algorithm 1) and the same final grasps and qualities.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import tempfile

import numpy as np
from bench import POWER_DRILL, QUALITY_RTOL  # (scripts/ is on the path of a script run here)

HERE = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
WORKLOADS = {  # bench.py's W2, W5, W6: (object, fingers, mu); 8 cone edges each
    "W2": ("knight", 4, 0.2),
    "W5": ("knight", 3, 0.5),
    "W6": (POWER_DRILL, 4, 0.5),
}


def load_workload(workload):
    """(object, contact model) of a workload, with whichever jaxgrasp PYTHONPATH gives."""
    import warnings

    import jaxgrasp as jg

    source, fingers, mu = WORKLOADS[workload]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the drill's CenterWarning
        obj = jg.load_object(source)
    return obj, jg.ContactModel(fingers, mu=mu, cone_edges=8)


def worker(workload, strategy, restarts):
    """One run in this process, with whichever jaxgrasp PYTHONPATH gives; prints JSON."""
    import jaxgrasp as jg

    obj, model = load_workload(workload)
    jg.synthesize(obj, model, restarts=restarts, seed=0, strategy=strategy)
    res = jg.synthesize(obj, model, restarts=restarts, seed=0, strategy=strategy)

    def digest(*arrays):
        return hashlib.sha1(b"".join(np.ascontiguousarray(a).tobytes() for a in arrays)).hexdigest()

    out = {
        "package": os.path.dirname(jg.__file__),
        "total_s": res.timing["total_s"],
        "alg1_s": res.timing["alg1_s"],
        "alg2_s": res.timing["alg2_s"],
        "initial": digest(np.asarray(res.fc.grasps)),
        "final": digest(np.asarray(res.opt.grasps)),
        "quality": np.asarray(res.opt.quality, dtype=float).tolist(),
    }
    print(json.dumps(out))


def run(tree, args):
    """One run with `tree`'s jaxgrasp, in a new process."""
    env = dict(os.environ, PYTHONPATH=tree)
    command = [sys.executable, os.path.abspath(__file__), "--worker"]
    command += [args.workload, args.strategy, str(args.restarts)]
    done = subprocess.run(command, env=env, cwd=HERE, capture_output=True, text=True)
    if done.returncode != 0:
        sys.exit(f"the run with {tree} failed:\n{done.stderr.strip()[-2000:]}")
    out = json.loads(done.stdout.strip().splitlines()[-1])
    if os.path.realpath(out["package"]) != os.path.realpath(os.path.join(tree, "jaxgrasp")):
        sys.exit(f"the run meant for {tree} imported jaxgrasp from {out['package']}")
    return out


def compare(other, args):
    times = {"this": [], "other": []}
    last = {}
    for round_ in range(args.rounds):
        order = ("other", "this") if round_ % 2 == 0 else ("this", "other")
        for name in order:
            last[name] = run(HERE if name == "this" else other, args)
            times[name].append(last[name])
            t = last[name]
            print(
                f"round {round_ + 1} {name:5s}: {t['total_s']:7.2f} s "
                f"(Algorithm 1 {t['alg1_s']:.2f} s, Algorithm 2 {t['alg2_s']:.2f} s)",
                flush=True,
            )
    this, then = last["this"], last["other"]
    for phase in ("total_s", "alg2_s"):
        ratios = [o[phase] / t[phase] for o, t in zip(times["other"], times["this"])]
        print(
            f"{args.workload} {args.strategy}, {args.restarts} restarts, {phase[:-2]}: "
            f"{args.rev} / this tree = {np.median(ratios):.2f}x "
            f"(rounds: {', '.join(f'{r:.2f}' for r in ratios)})"
        )
    q_this, q_then = np.array(this["quality"]), np.array(then["quality"])
    same_q = len(q_this) == len(q_then) and bool(
        np.all(np.abs(q_this - q_then) <= QUALITY_RTOL * np.abs(q_then))
    )
    print(
        f"same initial grasps: {this['initial'] == then['initial']}; "
        f"same final grasps: {this['final'] == then['final']}; "
        f"same qualities (1e-9): {same_q}; mean quality {q_this.mean():.5f} "
        f"(this) against {q_then.mean():.5f}"
    )


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("rev", nargs="?", help="a git revision or another checkout's folder")
    parser.add_argument("--workload", choices=sorted(WORKLOADS), default="W2")
    parser.add_argument("--strategy", choices=("first", "best"), default="first")
    parser.add_argument("--restarts", type=int, default=100)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--worker", nargs=3, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        workload, strategy, restarts = args.worker
        return worker(workload, strategy, int(restarts))
    if args.rev is None:
        parser.error("give a git revision or another checkout's folder")
    if os.path.isdir(args.rev):
        return compare(os.path.abspath(args.rev), args)
    with tempfile.TemporaryDirectory() as scratch:
        tree = os.path.join(scratch, "tree")
        git = ["git", "-C", HERE]
        added = subprocess.run(git + ["worktree", "add", "--detach", tree, args.rev], text=True)
        if added.returncode != 0:
            sys.exit(f"{args.rev!r} is neither a folder nor a revision git can check out")
        try:
            compare(tree, args)
        finally:
            subprocess.run(git + ["worktree", "remove", "--force", tree], capture_output=True)


if __name__ == "__main__":
    main()
