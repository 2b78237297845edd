"""Where frictional Algorithm 2's time goes: a per-iteration profile on one thread.

    python scripts/profile_alg2.py [--workload W2|W5|W6] [--strategy first|best]
                                   [--restarts 20] [--core K] [--perf-control FIFO]

Runs the hull path of Algorithm 2 (`jaxgrasp._src.alg2_hull.hull_optimize`, what
`jg.optimize` runs for frictional models) from Algorithm 1's grasps of a workload (paired.py's:
bench.py's W2, W5 and W6, seed 0), one restart after another on one thread (BLAS limited to one
thread; with --core, the process pinned to that core), after one restart as a warm-up that
loads the compiled loops. Its parts are timed by wrapping the functions that do them (a few
microseconds a call of wrapping included), in wall time: pin the process (--core) so that it
is the CPU time of one core.

Printed: the seconds, the iterations (each restart's last one finds no improving swap) and
the milliseconds an iteration; then per part its seconds, its share of the whole, its calls an
iteration and its milliseconds a call. "The rest" is the NumPy and Python between the parts:
Ω_C's classification, the cut bounds, the search's heap, three fingers' prefilter. The last
line counts the walks that proved a loss, and the hulls: each restart's first, the swaps', and
those of the other candidates no walk proved to lose. Every figure moves with the machine's
speed, which varies two to three times between sittings here: compare shares, calls and
counts, and time only against a run of the other code in the same minutes (paired.py).

What kind of code the time is spent in (the Python interpreter, NumPy's dispatch, XLA's
runtime, or the arithmetic of the kernels, Qhull and BLAS), with Linux `perf`, sampling only
the timed restarts:

    mkfifo ctl
    perf record -g -D -1 --control fifo:ctl -o perf.data -- \
        python scripts/profile_alg2.py --core 1 --perf-control ctl
    perf report -i perf.data --no-children --sort dso,sym -g none
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import errno
import functools
import os
import stat
import time

import jax
import numpy as np
import threadpoolctl
from paired import WORKLOADS, load_workload  # (scripts/ is on the path of a script run here)

import jaxgrasp as jg
from jaxgrasp._src import alg2_hull
from jaxgrasp._src.contact import object_wrenches

# (label, the alg2_hull attribute timed); the polygon loop runs inside the bound directions,
# and the float32 passes are the first over every candidate and the closer ceilings of blocks
FIRST_PASS, EXACT_BLOCKS = "bounds: float32 passes", "bounds: exact blocks"
PARTS = [
    (FIRST_PASS, "_first_pass"),
    (EXACT_BLOCKS, "_exact_bounds"),
    ("deciding directions", "_deciding_directions"),
    ("grasp hulls (Qhull)", "quality_hull"),
    ("polar walks", "short_direction"),
    ("bound directions", "_directions"),
    ("  of which the polygon loop", "three_contact_facets"),
    ("rests' supports", "_rest_support"),
    ("closest facet", "closest_facet"),
]


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workload", choices=sorted(WORKLOADS), default="W2")
    parser.add_argument("--strategy", choices=["first", "best"], default="first")
    parser.add_argument("--restarts", type=int, default=20)
    parser.add_argument("--core", type=int, help="pin the process to this core")
    parser.add_argument(
        "--perf-control",
        metavar="FIFO",
        help="a FIFO that `perf record -D -1 --control fifo:FIFO` reads: 'enable' is written to "
        "it just before the timed restarts and 'disable' just after",
    )
    args = parser.parse_args()
    if args.restarts < 1:
        parser.error("--restarts must be at least 1")
    if args.core is not None:
        if args.core not in os.sched_getaffinity(0):
            parser.error(
                f"--core {args.core}: this process may run on {sorted(os.sched_getaffinity(0))}"
            )
        os.sched_setaffinity(0, {args.core})
    control = None
    if args.perf_control is not None:
        try:  # non-blocking: a FIFO that no perf reads fails here instead of hanging
            if not stat.S_ISFIFO(os.stat(args.perf_control).st_mode):
                parser.error(f"--perf-control {args.perf_control}: not a FIFO (mkfifo makes one)")
            control = os.open(args.perf_control, os.O_WRONLY | os.O_NONBLOCK)
        except OSError as error:
            why = "no perf record reads it" if error.errno == errno.ENXIO else error.strerror
            parser.error(f"--perf-control {args.perf_control}: {why}")

    obj, model = load_workload(args.workload)
    fc = jg.find_fc_grasps(obj, model, restarts=args.restarts, seed=0)
    grasps = np.asarray(fc.grasps)[np.asarray(fc.found)]
    if len(grasps) == 0:
        raise SystemExit("Algorithm 1 found no force-closure grasp to start from")

    seconds, calls, outcomes = collections.Counter(), collections.Counter(), collections.Counter()
    for label, name in PARTS:
        _time(name, label, seconds, calls)
    walk = alg2_hull.short_direction

    def counted_walk(*a, **k):
        u = walk(*a, **k)
        outcomes["walks that proved a loss"] += u is not None
        return u

    alg2_hull.short_direction = counted_walk
    first = args.strategy == "first"
    with jax.enable_x64(True), threadpoolctl.threadpool_limits(1):
        table = np.asarray(object_wrenches(obj, model))
        tables = alg2_hull.bound_tables(table)
        alg2_hull.hull_optimize(table, grasps[0], first, 200, tables)  # loads the loops
        for counter in (seconds, calls, outcomes):
            counter.clear()
        with _perf_sampling(control):
            start = time.perf_counter()
            swaps = 0
            for grasp in grasps:
                swaps += len(alg2_hull.hull_optimize(table, grasp, first, 200, tables)[1]) - 1
            total = time.perf_counter() - start
    iterations = calls["closest facet"]
    print(
        f"{args.workload} {args.strategy!r}, {len(grasps)} restart(s): {total:.2f} s, "
        f"{iterations} iterations ({swaps} swaps), {1e3 * total / iterations:.1f} ms an iteration"
    )
    print(f"{'part':40s} {'s':>7s} {'share':>7s} {'calls/it':>9s} {'ms/call':>8s}")
    timed = 0.0
    for label, _ in PARTS:
        s, n = seconds[label], calls[label]
        if not label.startswith("  "):
            timed += s
        print(
            f"{label:40s} {s:7.2f} {100 * s / total:6.1f}% {n / iterations:9.2f} "
            f"{1e3 * s / max(n, 1):8.3f}"
        )
    print(
        f"{'the rest (NumPy and Python between them)':40s} {total - timed:7.2f} "
        f"{100 * (total - timed) / total:6.1f}%"
    )
    proved = outcomes["walks that proved a loss"]
    hulls = calls["grasp hulls (Qhull)"]
    print(
        f"walks: {calls['polar walks']}, {proved} proved a loss; hulls: {hulls}: each restart's "
        f"first ({len(grasps)}), the {swaps} swaps taken, and {hulls - len(grasps) - swaps} other "
        "candidates' (no walk proved them losers)"
    )


@contextlib.contextmanager
def _perf_sampling(control):
    """Tells `perf record` (started with -D -1 --control fifo:FIFO; control: the FIFO's open
    descriptor, or None) to sample only inside."""
    if control is None:
        yield
        return
    os.write(control, b"enable\n")
    try:
        yield
    finally:
        os.write(control, b"disable\n")
        os.close(control)


def _time(name, label, seconds, calls):
    """Replaces alg2_hull.<name> by a wrapper that adds its wall time and calls under label."""
    function = getattr(alg2_hull, name)

    @functools.wraps(function)
    def timed(*args, **kwargs):
        start = time.perf_counter()
        try:
            return function(*args, **kwargs)
        finally:
            seconds[label] += time.perf_counter() - start
            calls[label] += 1

    setattr(alg2_hull, name, timed)


if __name__ == "__main__":
    main()
