"""Benchmark of jaxgrasp against plain NumPy/SciPy references (scripts/bench_reference.py).

    python scripts/bench.py [--quick] [--only W1,W2,W3,W3-cold,W4,W4-FC,W5,W6,W7,W8,W9]
                            [--repeats 3]
                            [--ref-budget 60] [--w2-restarts 100] [--w2-repeats 1]
                            [--w5-restarts 100] [--json PATH]

Workloads (full sizes; --quick shrinks the restarts and subsamples the objects, and only checks
that everything runs: CI uses it and asserts nothing about time):
  W1  built-in "knight" (4750 points), frictionless, 7 fingers, 1000 restarts, strategy "best".
  W2  "knight", mu 0.2, 8 cone edges, 4 fingers, --w2-restarts (100) restarts, strategies
      "first" and "best" (about 0.2 s a restart: a first call of the same size compiles, then
      --w2-repeats timed runs). One reference restart of "best" takes minutes (a Qhull hull for
      every candidate swap), so W2 runs for several minutes.
  W3  the original 62,500-face Staunton knight (not watertight: torques about the surface
      centroid), frictionless, 7 fingers, 200 restarts; and a scaling table of seconds per
      restart over N = 1.6k (box), 4.75k (knight), 16k (YCB cracker box), 62.5k (original
      knight) and 330k points (the original knight subdivided by trimesh: see subdivided_knight).
      W3 also runs 1000 restarts once, for its peak memory.
  W3-cold  what a user waits for: `jaxgrasp synth` on the original knight, 200 restarts, run as
      a process (start to exit, import and loading included) after one warm-up run that fills
      the persistent compilation cache (jaxgrasp's bytecode compiled too, as a second run finds
      it); the median of --repeats runs. Beside it, W3's in-process
      figure (after compilation) is the warm one.
  W4  jg.quality throughput: 100,000 random 7-finger frictionless grasps and 10,000 random
      4-finger frictional (mu 0.2, m 8) grasps on the knight, against a ConvexHull loop.
  W4-FC  jg.quality on 2,000 force-closure grasps of the knight (Algorithm 1's bases plus their
      completions), 4 fingers mu 0.2 m 8 and 3 fingers mu 0.5 m 8: every one needs its hull.
  W5  "knight", mu 0.5, 8 cone edges, 3 fingers, --w5-restarts (100) restarts, "first".
  W6  the YCB power drill (16,384 faces, not watertight), mu 0.5, 8 cone edges, 4 fingers,
      --w5-restarts (100) restarts, "first".
  W7  jg.contact_regions at ratio 0.5 on the knight: 1000 final grasps of 7 frictionless
      fingers, and 100 of 4 fingers mu 0.2 m 8 (hulls included), against the point-by-point
      breadth-first-search reference of tests/reference_regions.py; agreement: the same regions.
  W8  jg.simulate on the knight: 32 final grasps of 4 fingers mu 0.5 (12 disturbances each),
      with mujoco.rollout on every core, against a plain loop of mujoco.mj_step, one grasp and
      one disturbance at a time, on the same model; agreement: the same verdict (shift under 10 %
      of the diagonal or not) for all twelve disturbances (a grasp that loses the object drifts
      apart in the last digits between the two loops, which round differently).
  W9  frictional Algorithm 1's memory: jg.find_fc_grasps on the knight subdivided to 330,001
      points (subdivided_knight), 4 fingers mu 0.5 m 8, 16 restarts: the peak RSS of the first
      call (the feasibility LP included) over the RSS with the object loaded (settled: freed
      memory given back and the high-water mark reset first), then the timed calls; in a
      process with the compiled kernels in a fresh persistent cache (filled by a process before
      it, whose peak, the compiler's included, is reported beside it). The same on the
      4,750-point knight gives the part that does not grow with the object (XLA's runtime,
      numba's compiler; how much of it is pages of library files, RssFile): the difference is
      what the 330k points add. Last, a process that runs Algorithm 1 on the small knight
      before the object: the peak over the object is then Algorithm 1's own, and what its
      calls leave resident (settled) says whether memory stays put from call to call.
Each workload runs in a fresh worker process, so that its peak memory is its own: "peak RSS" is
the worker's resident-set high-water (resource.getrusage ru_maxrss) when the jaxgrasp timings
end, before any reference runs (frictional Algorithms 1 and 2 from 32 restarts on run on helper
processes, batching.spread, whose memory is their own and not counted here); "ref peak" is the
tracemalloc peak (Python and NumPy allocations, not Qhull's own) of the reference's first
restart. "compile s" is res.timing["compile_s"] of the
first call (for jg.quality, which reports none: the first call's excess over the median);
"first-call s" is that call's whole wall time; "run s" is the median over --repeats later calls.

The ratio is reference seconds per restart / jaxgrasp seconds per restart, for the phase the row
names: the references implement Algorithm 2 only (and W4 the quality), so they are compared with
res.timing["alg2_s"]; the references start from the library's own initial grasps (res.initial),
run one restart at a time until --ref-budget seconds are spent (at least one restart), and are
averaged per restart. jaxgrasp runs restarts on one thread per core, the references on one.
Agreement ("best" only): the reference reaches the library's final quality within 1e-9 relative.
Exact ties between swaps are common and the library breaks them by rounding, so the reference
is handed the library's path (from jg.optimize with max_iter=1, step by step, untimed) and, when
the library's swap is among its own tied best swaps, takes that one; any other library swap is
never taken. "first" orders candidates differently on each side (the library by quality bound
for frictional grasps), so its timings carry no agreement claim.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import subprocess
import sys
import tempfile
import time
import tracemalloc

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
MESHES = os.path.join(HERE, "..", "data", "meshes")  # the repository's meshes (data/README.md)
ORIGINAL_KNIGHT = os.path.join(MESHES, "knight", "staunton_knight_original.stl")
CRACKER_BOX = os.path.join(MESHES, "ycb", "003_cracker_box", "textured.obj")
POWER_DRILL = os.path.join(MESHES, "ycb", "035_power_drill", "textured.obj")
WORKLOADS = ("W1", "W2", "W3", "W3-cold", "W4", "W4-FC", "W5", "W6", "W7", "W8", "W9")
QUALITY_RTOL = 1e-9


def log(*parts):
    print(*parts, file=sys.stderr, flush=True)


def peak_rss_mib():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB on Linux


def median(xs):
    return float(np.median(xs)) if len(xs) else float("nan")


# ---------------------------------------------------------------------------------- objects
def load(source, n_quick=None, quick=False):
    """A GraspObject; under --quick a seeded random subsample of n_quick of its points."""
    import jaxgrasp as jg

    obj = jg.load_object(source)  # a CenterWarning, where it is due, goes to stderr
    label = short(obj.source)
    if quick and n_quick and n_quick < obj.n_points:
        idx = np.sort(np.random.default_rng(0).choice(obj.n_points, n_quick, replace=False))
        obj = jg.GraspObject.from_points(
            obj.points[idx],
            obj.normals[idx],
            obj.center,
            source=f"{label}[{n_quick} of {obj.n_points}]",
        )
    return obj


def short(source):
    return os.path.basename(source) if os.path.sep in source else source


def subdivided_knight():
    """The original knight subdivided once (250,000 faces), then its first 26,667 faces once
    more: 330,001 faces. The T-junctions this leaves do not matter to a cloud of centroids."""
    import trimesh

    mesh = trimesh.load(ORIGINAL_KNIGHT, force="mesh").subdivide()
    return mesh.subdivide(face_index=np.arange(26_667))


# ---------------------------------------------------------------------------- jaxgrasp side
def synth(obj, model, restarts, strategy):
    """jg.synthesize over `restarts` from seed 0, as the arrays the rows need."""
    import jaxgrasp as jg

    res = jg.synthesize(obj, model, restarts=restarts, seed=0, strategy=strategy)
    return dict(
        timing=res.timing,
        initial=res.initial,
        found=res.fc.found,
        grasps=res.opt.grasps,
        quality=res.opt.quality,
        iterations=res.opt.iterations,
    )


def time_synth(obj, model, restarts, strategy, repeats, label=""):
    """A first call of the same size (it compiles), then `repeats` timed calls. Returns (last
    result, timing dict)."""
    first = synth(obj, model, restarts, strategy)
    runs = []
    for i in range(max(1, repeats)):
        runs.append(synth(obj, model, restarts, strategy))
        log(f"  [{label}] timed call {i + 1}: {runs[-1]['timing']['total_s']:.2f} s")
    t = dict(
        compile_s=first["timing"]["compile_s"],
        first_s=first["timing"]["total_s"],
        run_s=median([r["timing"]["total_s"] for r in runs]),
        alg1_s=median([r["timing"]["alg1_s"] for r in runs]),
        alg2_s=median([r["timing"]["alg2_s"] for r in runs]),
        calls_s=[round(r["timing"]["total_s"], 4) for r in runs],
    )
    return runs[-1], t


def library_paths(obj, model, grasps, strategy):
    """The library's grasp after each swap, per restart, from jg.optimize(max_iter=1) chained."""
    import jaxgrasp as jg

    g = np.array(grasps)
    paths = [[row.copy()] for row in g]
    while True:
        step = jg.optimize(obj, model, g, strategy=strategy, max_iter=1)
        moved = np.flatnonzero(step.iterations > 0)
        if len(moved) == 0:
            return paths, step.grasps
        for r in moved:
            paths[r].append(step.grasps[r].copy())
        g = step.grasps


# --------------------------------------------------------------------------- reference side
def reference_alg2(obj, model, res, strategy, budget, label):
    """Runs the reference Algorithm 2 from res["initial"] within `budget` seconds."""
    import bench_reference as ref

    import jaxgrasp as jg

    if budget <= 0:
        return {}
    table = ref.wrench_table(
        obj.points, jg.force_directions(obj, model), obj.center, obj.torque_scale
    )
    alive = np.flatnonzero(res["found"])
    compare = strategy == "best"
    times, agree, same_sets, ties, chain_bad, peak = [], 0, 0, 0, 0, None
    spent, paths, said = 0.0, {}, 0.0
    for i, r in enumerate(alive):
        if spent >= budget:
            break
        follow = None
        if compare:
            if r not in paths:  # the library's paths, a few restarts at a time, untimed
                rows = alive[i : i + (16 if model.simplex else 1)]
                found, finals = library_paths(obj, model, res["initial"][rows], strategy)
                paths.update((row, (path, final)) for row, path, final in zip(rows, found, finals))
            follow, final = paths.pop(r)
            chain_bad += int(not np.array_equal(final, res["grasps"][r]))
        if peak is None:
            tracemalloc.start()
        start = time.perf_counter()
        if model.simplex:
            run = ref.simplex_alg2(table[:, 0], res["initial"][r], strategy, follow=follow)
        else:
            run = ref.hull_alg2(table, res["initial"][r], strategy, follow=follow)
        times.append(time.perf_counter() - start)
        spent += times[-1]
        if peak is None:
            peak = tracemalloc.get_traced_memory()[1] / 2**20
            tracemalloc.stop()
        q = res["quality"][r]
        agree += int(abs(run.quality - q) <= QUALITY_RTOL * abs(q))
        same_sets += int(set(run.grasp.tolist()) == set(res["grasps"][r].tolist()))
        ties += int(run.first_tie is not None)
        if spent - said >= 15 or len(times) == 1:
            said = spent
            log(f"  [{label} reference] {len(times)} restarts, {spent:.1f} s")
    k = len(times)
    out = dict(
        ref_restarts=k, ref_s_per_restart=sum(times) / k if k else float("nan"), ref_peak_mib=peak
    )
    if compare and k:
        out["agreement"] = (
            f"{agree}/{k} same Q, {same_sets}/{k} same contacts, "
            f"{ties} tied (broken toward the library)"
            + (f", {chain_bad} max_iter=1 chains off the real run" if chain_bad else "")
        )
        out["agree"] = agree
    elif k:
        out["agreement"] = "not compared (candidate orders differ)"
    return out


# -------------------------------------------------------------------------------- workloads
def synth_rows(name, obj, model, restarts, strategy, args, ref_budget, **kw):
    res, t = time_synth(obj, model, restarts, strategy, kw.pop("repeats", args.repeats), **kw)
    rss = peak_rss_mib()
    found = res["found"]
    base = dict(
        workload=name,
        object=short(obj.source),
        n_points=obj.n_points,
        fingers=model.fingers,
        mu=model.mu,
        cone_edges=model.cone_edges,
        strategy=strategy,
        restarts=restarts,
        compile_s=t["compile_s"],
        first_call_s=t["first_s"],
        calls_s=t["calls_s"],
        peak_rss_mib=rss,
        mean_final_q=float(res["quality"][found].mean()) if found.any() else 0.0,
        found=int(found.sum()),
        mean_alg2_iterations=float(res["iterations"][found].mean()),
    )
    both = dict(base, phase="Alg.1+2", run_s=t["run_s"])
    alg2 = dict(base, phase="Alg.2", run_s=t["alg2_s"])
    alg2.update(reference_alg2(obj, model, res, strategy, ref_budget, f"{name} {strategy}"))
    return [both, alg2]


def w1(args):
    import jaxgrasp as jg

    obj = load("knight", 1000, args.quick)
    return synth_rows(
        "W1", obj, jg.ContactModel(7), 32 if args.quick else 1000, "best", args, args.ref_budget
    )


def w2(args):
    import jaxgrasp as jg

    obj = load("knight", 80, args.quick)
    model = jg.ContactModel(4, mu=0.2, cone_edges=8)
    restarts = 2 if args.quick else args.w2_restarts
    rows = []
    for strategy in ("first", "best"):
        rows += synth_rows(
            "W2",
            obj,
            model,
            restarts,
            strategy,
            args,
            args.ref_budget,
            repeats=args.w2_repeats,
            label=f"W2 {strategy}",
        )
    return rows


SCALING = [
    ("box", "box", 200),
    ("knight", "knight", 200),
    ("YCB cracker box", CRACKER_BOX, 100),
    ("original knight", ORIGINAL_KNIGHT, 50),
    ("original knight subdivided", None, 20),
]


def w3(args):
    import jaxgrasp as jg

    model = jg.ContactModel(7)
    obj = load(ORIGINAL_KNIGHT, 2000, args.quick)
    rows = synth_rows("W3", obj, model, 16 if args.quick else 200, "best", args, args.ref_budget)
    restarts = 64 if args.quick else 1000  # for the memory high-water: restarts are chunked
    res = synth(obj, model, restarts, "best")
    rows.append(
        dict(
            rows[0],
            phase="Alg.1+2 (memory)",
            restarts=restarts,
            run_s=res["timing"]["total_s"],
            calls_s=[],
            compile_s=None,
            first_call_s=None,
            peak_rss_mib=peak_rss_mib(),
            mean_final_q=float(res["quality"][res["found"]].mean()),
        )
    )
    return rows


def w3_scaling(args):
    """The scaling table, in its own worker, smallest N first (so the RSS high-water is the
    current size's)."""
    import jaxgrasp as jg

    model, scaling = jg.ContactModel(7), []
    sizes = SCALING[::2] if args.quick else SCALING  # --quick: three sizes, three compilations
    for i, (label, source, restarts) in enumerate(sizes):
        source = subdivided_knight() if source is None else source
        obj = load(source, 400 * 3**i, args.quick)
        restarts = 8 if args.quick else restarts
        res, t = time_synth(obj, model, restarts, "best", args.repeats, label=label)
        row = dict(
            object=label,
            n_points=obj.n_points,
            restarts=restarts,
            compile_s=t["compile_s"],
            s_per_restart=t["run_s"] / restarts,
            alg1_s_per_restart=t["alg1_s"] / restarts,
            alg2_s_per_restart=t["alg2_s"] / restarts,
            peak_rss_mib=peak_rss_mib(),
            mean_alg2_iterations=float(res["iterations"][res["found"]].mean()),
            alg2_us_per_iteration=1e6 * t["alg2_s"] / max(1, int(res["iterations"].sum())),
        )
        row.update(reference_alg2(obj, model, res, "best", args.ref_budget / len(sizes), label))
        scaling.append(row)
        log(
            f"  [W3 scaling] {label}: N={obj.n_points}, {1e3 * row['s_per_restart']:.1f} ms/restart"
        )
    return [], scaling


def w3_cold(args):
    """The command as a user runs it, in a child process: start to exit, with a warm cache."""
    source = "knight" if args.quick else ORIGINAL_KNIGHT
    restarts = 16 if args.quick else 200
    command = [
        sys.executable,
        "-m",
        "jaxgrasp",
        "synth",
        source,
        "--restarts",
        str(restarts),
        "--quiet",
    ]
    # A second run finds jaxgrasp's bytecode cached, unless PYTHONDONTWRITEBYTECODE is set (as
    # on this project's machine, where an editable install then compiles its sources in every
    # process): compiled here, as the warm-up run would have written it.
    import compileall

    import jaxgrasp

    compileall.compile_dir(os.path.dirname(jaxgrasp.__file__), quiet=1)
    walls, out = [], ""
    for i in range(1 + max(1, args.repeats)):  # the first fills the persistent cache
        start = time.perf_counter()
        done = subprocess.run(command, capture_output=True, text=True, check=True)
        walls.append(time.perf_counter() - start)
        out = done.stdout
        log(f"  [W3-cold] run {i + 1}: {walls[-1]:.2f} s{' (warm-up)' if i == 0 else ''}")
    n_points = int(out.split(" points,")[0].rsplit(" ", 1)[-1])
    final = float(out.split("quality  final:   mean ")[1].split()[0])
    children = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0
    return [
        dict(
            workload="W3-cold",
            object=short(source),
            n_points=n_points,
            fingers=7,
            mu=0.0,
            cone_edges=8,
            strategy="best",
            restarts=restarts,
            phase="command (process)",
            compile_s=None,
            first_call_s=walls[0],
            calls_s=[round(w, 3) for w in walls[1:]],
            run_s=median(walls[1:]),
            peak_rss_mib=children,
            mean_final_q=final,
        )
    ]


def frictional_first(name, source, n_quick, fingers, args):
    """W5 and W6: "first" over --w5-restarts restarts, mu 0.5 and 8 cone edges."""
    import jaxgrasp as jg

    obj = load(source, n_quick, args.quick)
    model = jg.ContactModel(fingers, mu=0.5, cone_edges=8)
    restarts = 2 if args.quick else args.w5_restarts
    return synth_rows(
        name,
        obj,
        model,
        restarts,
        "first",
        args,
        args.ref_budget,
        repeats=args.w2_repeats,
        label=f"{name} first",
    )


def w5(args):
    return frictional_first("W5", "knight", 80, 3, args)


def w6(args):
    return frictional_first("W6", POWER_DRILL, 200, 4, args)


def current_rss_mib():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def settled_rss_mib():
    """The RSS now, with the memory already freed given back first (gc, glibc's malloc_trim)
    and the high-water mark reset to it (Linux: /proc/self/clear_refs), so that peak_since_mib
    measures what comes after. Loading the 330k-point object (trimesh's subdivision) leaves
    freed memory resident, which the next allocations reuse unseen: over that baseline the
    points' own arrays had measured +7 MiB where they hold 40."""
    import ctypes
    import gc

    gc.collect()
    try:
        ctypes.CDLL("libc.so.6").malloc_trim(0)
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
    except OSError:  # not glibc, or not Linux: peak_since_mib falls back on getrusage's
        pass
    return current_rss_mib()


def status_mib(field):
    """A field of /proc/self/status (VmHWM, RssFile, ...) in MiB, or None (not Linux)."""
    try:
        with open("/proc/self/status") as f:
            return int(next(x for x in f if x.startswith(field + ":")).split()[1]) / 1024.0
    except (OSError, StopIteration):
        return None


def peak_since_mib():
    """The RSS high-water since settled_rss_mib (VmHWM), or the process's (getrusage)."""
    peak = status_mib("VmHWM")
    return peak_rss_mib() if peak is None else peak


def rss_file_mib():
    """The resident pages mapped from files (RssFile: shared libraries' code and data, which the
    kernel shares between processes and can read back from disk rather than swap), or 0."""
    return status_mib("RssFile") or 0.0


def w9_once(args, small=False, started=False):
    """One W9 process: the peak RSS of Algorithm 1's first call over the RSS with the object
    loaded, with the persistent compilation cache on (as the command has it), then the timed
    calls. small: on the 4,750-point knight instead, whose peak is the part that does not grow
    with the object (the libraries' start: XLA's runtime, numba's compiler and its loops).
    started: Algorithm 1 runs on the 4,750-point knight first, so that the peak on the object
    is Algorithm 1's own, as in a notebook's or a sweep's process that has run it before."""
    import jaxgrasp as jg

    jg.enable_persistent_cache()
    model = jg.ContactModel(4, mu=0.5, cone_edges=8)
    restarts = 2 if args.quick else 16
    if started:
        jg.find_fc_grasps(jg.load_object("knight"), model, restarts=restarts, seed=0)
    obj = jg.load_object("knight" if args.quick or small else subdivided_knight())
    loaded, files = settled_rss_mib(), rss_file_mib()
    walls = []
    for i in range(1 + args.repeats):
        start = time.perf_counter()
        jg.find_fc_grasps(obj, model, restarts=restarts, seed=i)
        walls.append(time.perf_counter() - start)
        if i == 0:
            over, from_files = peak_since_mib() - loaded, rss_file_mib() - files
    kept = settled_rss_mib() - loaded  # what the calls leave resident, settled
    row = grasps_row("W9", "Alg. 1", obj, model, restarts, walls)
    extra = dict(over_object_mib=over, from_files_mib=from_files, kept_mib=kept)
    return [dict(row, unit=None, mean_final_q=None, **extra)]


def w9(args):
    """W9: processes of w9_once, two on each object on one fresh cache folder: the first
    compiles (its peak holds the compiler's memory), the second loads the compiled kernels, as a
    second run of the command does. Then the same on the 4,750-point knight: what the libraries'
    start costs whatever the object, so that the difference is what the object's 330k points
    add. Last, one process that has run Algorithm 1 on the small knight before the object:
    Algorithm 1's own peak, the libraries started. The row is the second large process, its
    phase naming the peaks."""
    overs, rows = {}, {}
    with tempfile.TemporaryDirectory() as cache:
        for name in ("W9-once", "W9-once", "W9-small", "W9-small", "W9-started"):
            got = run_worker(name, env=dict(os.environ, JAXGRASP_CACHE=cache))
            if got is None:
                raise RuntimeError("a W9 process failed")
            overs.setdefault(name, []).append(got["rows"][0]["over_object_mib"])
            rows[name] = got["rows"][0]
    row = rows["W9-once"]
    (compiling, cached), small = overs["W9-once"], overs["W9-small"][1]
    started, files = overs["W9-started"][0], rows["W9-small"]["from_files_mib"]
    kept = rows["W9-started"]["kept_mib"]
    log(
        f"  [W9] N={row['n_points']}: peak over the loaded object {compiling:.0f} MiB compiling, "
        f"{cached:.0f} MiB with the compiled kernels cached; {small:.0f} MiB on the 4,750-point "
        f"knight (cached), {files:.0f} MiB of it pages of library files: the object's points "
        f"add {cached - small:.0f} MiB; {started:.0f} MiB in a process that had run Algorithm 1 "
        f"on the small knight first (its own peak), {kept:.0f} MiB left resident after its "
        f"{1 + args.repeats} calls (settled)"
    )
    phase = (
        f"Alg. 1: peak +{started:.0f} MiB over the object, libraries started ({kept:.0f} kept "
        f"after {1 + args.repeats} calls); a new process "
        f"+{cached:.0f} (+{compiling:.0f} compiling; +{small:.0f} at 4,750 points, "
        f"{files:.0f} of them library files: {cached - small:+.0f} MiB from the points)"
    )
    return [
        dict(
            row,
            phase=phase,
            over_object_compiling_mib=compiling,
            over_small_object_mib=small,
            over_object_started_mib=started,
            kept_after_calls_mib=kept,
            small_from_files_mib=files,
        )
    ]


def random_grasps(rng, n_points, count, fingers):
    """(count, fingers) uniform random grasps with distinct contacts in each row."""
    g = rng.integers(0, n_points, (count, fingers))
    while True:
        s = np.sort(g, axis=1)
        bad = np.flatnonzero(np.any(s[:, 1:] == s[:, :-1], axis=1))
        if len(bad) == 0:
            return g
        g[bad] = rng.integers(0, n_points, (len(bad), fingers))


def grasps_row(workload, phase, obj, model, count, walls, **extra):
    """A table row for a per-grasp workload (W4, W7, W8): walls are the first call, then the
    timed ones."""
    return dict(
        workload=workload,
        phase=phase,
        object=obj.source,
        n_points=obj.n_points,
        fingers=model.fingers,
        mu=model.mu,
        cone_edges=model.cone_edges,
        strategy="-",
        restarts=count,
        unit="grasps",
        compile_s=max(0.0, walls[0] - median(walls[1:])),
        first_call_s=walls[0],
        run_s=median(walls[1:]),
        calls_s=walls[1:],
        peak_rss_mib=peak_rss_mib(),
        **extra,
    )


def w4(args):
    import jaxgrasp as jg

    obj, rng = load("knight"), np.random.default_rng(0)
    cases = [
        (jg.ContactModel(7), 2000 if args.quick else 100_000),
        (jg.ContactModel(4, mu=0.2, cone_edges=8), 200 if args.quick else 10_000),
    ]
    cases = [(m, random_grasps(rng, obj.n_points, k, m.fingers)) for m, k in cases]
    return quality_rows("W4", "quality", obj, cases, args)


def fc_grasps(obj, model, count):
    """(count, fingers) force-closure grasps: Algorithm 1's bases plus up to 20 of their
    completions each (spread over the completion set), restart after restart (seed 0): the
    grasps an optimiser or a user's filter actually asks the quality of."""
    import jaxgrasp as jg
    from jaxgrasp._src.results import completion_grasps

    grasps, restarts = [], 0
    while sum(map(len, grasps)) < count:
        fc = jg.find_fc_grasps(obj, model, restarts=16, seed=0, first_restart=restarts)
        restarts += 16
        for base, completions, found in zip(fc.bases, fc.completions, fc.found):
            if found:
                spread = completions[:: max(1, len(completions) // 20)][:20]
                grasps.append(completion_grasps(base, spread))
    return np.concatenate(grasps)[:count]


def w4_fc(args):
    """W4-FC: jg.quality on force-closure frictional grasps, where every grasp needs its hull
    (random grasps are mostly not FC and certified cheaply)."""
    import jaxgrasp as jg

    obj, count = load("knight"), 200 if args.quick else 2000
    cases = [
        (model, fc_grasps(obj, model, count))
        for model in (jg.ContactModel(4, mu=0.2, cone_edges=8), jg.ContactModel(3, mu=0.5))
    ]
    return quality_rows("W4-FC", "quality (FC grasps)", obj, cases, args)


def quality_rows(workload, phase, obj, cases, args):
    """Rows timing jg.quality on each (model, grasps) case, then the ConvexHull loop reference
    on the same grasps for --ref-budget seconds."""
    import bench_reference as ref

    import jaxgrasp as jg

    rows = []
    for model, grasps in cases:
        walls = []
        for _ in range(1 + max(1, args.repeats)):  # the first call compiles
            start = time.perf_counter()
            q = jg.quality(obj, model, grasps)
            walls.append(time.perf_counter() - start)
        row = grasps_row(
            workload,
            phase,
            obj,
            model,
            len(grasps),
            walls,
            mean_final_q=float(q.mean()),
            fc_fraction=float(np.mean(q > 0)),
        )
        rows.append((row, model, grasps, q))
    for row, model, grasps, q in rows:  # the references, after every jaxgrasp timing (RSS)
        if args.ref_budget <= 0:
            continue
        table = ref.wrench_table(
            obj.points, jg.force_directions(obj, model), obj.center, obj.torque_scale
        )
        done, spent, peak, qs = 0, 0.0, None, []
        while done < len(grasps) and spent < args.ref_budget / 2:
            if peak is None:
                tracemalloc.start()
            start = time.perf_counter()
            qs.append(ref.quality_loop(table, grasps[done : done + 500]))
            spent += time.perf_counter() - start
            if peak is None:
                peak = tracemalloc.get_traced_memory()[1] / 2**20
                tracemalloc.stop()
            done += len(qs[-1])
        agree = int(
            np.sum(np.abs(np.concatenate(qs) - q[:done]) <= QUALITY_RTOL * q[:done] + 1e-15)
        )
        row.update(
            ref_restarts=done,
            ref_s_per_restart=spent / done,
            ref_peak_mib=peak,
            agreement=f"{agree}/{done} same Q",
            agree=agree,
        )
    return [row for row, *_ in rows]


def w7(args):
    sys.path.insert(0, os.path.join(HERE, "..", "tests"))  # the tests' independent reference
    from reference_regions import ref_contact_regions, ref_mesh_neighbours

    import jaxgrasp as jg

    obj, rows = load("knight"), []
    for model, count in [
        (jg.ContactModel(7), 50 if args.quick else 1000),
        (jg.ContactModel(4, mu=0.2, cone_edges=8), 8 if args.quick else 100),
    ]:
        res = jg.synthesize(obj, model, restarts=count, seed=0, strategy="first")
        grasps = res.opt.grasps[res.fc.found]
        walls = []
        for _ in range(1 + max(1, args.repeats)):  # the first call compiles
            start = time.perf_counter()
            reg = jg.contact_regions(obj, model, grasps, ratio=0.5)
            walls.append(time.perf_counter() - start)
        row = grasps_row(
            "W7",
            "regions",
            obj,
            model,
            len(grasps),
            walls,
            mean_final_q=float(reg.quality.mean()),
            mean_region_size=float(reg.sizes.mean()),
        )
        rows.append((row, model, grasps, reg))
    neighbours = ref_mesh_neighbours(obj.mesh.faces)
    for row, model, grasps, reg in rows:  # the references, after every jaxgrasp timing (RSS)
        if args.ref_budget <= 0:
            continue
        edges = jg.force_directions(obj, model)
        done, spent, same, peak = 0, 0.0, 0, None
        while done < len(grasps) and spent < args.ref_budget / 2:
            if peak is None:
                tracemalloc.start()
            start = time.perf_counter()
            ref = ref_contact_regions(
                *(obj.points, obj.normals, obj.center, obj.torque_scale, grasps[done]),
                neighbours,
                mu=model.mu,
                m=model.cone_edges,
                ratio=0.5,
                edges=edges,
            )
            spent += time.perf_counter() - start
            if peak is None:
                peak = tracemalloc.get_traced_memory()[1] / 2**20
                tracemalloc.stop()
            same += all(
                np.array_equal(np.sort(a), b) for a, b in zip(reg.regions[done], ref["regions"])
            )
            done += 1
        row.update(
            ref_restarts=done,
            ref_s_per_restart=spent / done,
            ref_peak_mib=peak,
            agreement=f"{same}/{done} same regions",
            agree=same,
        )
    return [row for row, *_ in rows]


def w8(args):
    import mujoco

    import jaxgrasp as jg
    from jaxgrasp._src import simulate as sim_module
    from jaxgrasp._src.decompose import convex_pieces

    obj = load("knight")
    model = jg.ContactModel(4, mu=0.5, cone_edges=8)
    count = 4 if args.quick else 32
    res = jg.synthesize(obj, model, restarts=count, seed=0, strategy="first")
    grasps = res.opt.grasps[res.fc.found]
    walls = []
    for _ in range(1 + max(1, args.repeats)):  # the first call decomposes (or reads the cache)
        start = time.perf_counter()
        sim = jg.simulate(obj, model, grasps, units="mm")
        walls.append(time.perf_counter() - start)
    row = grasps_row(
        "W8",
        "simulate",
        obj,
        model,
        len(grasps),
        walls,
        mean_final_q=float(np.mean(res.opt.quality[res.fc.found])),
        success=float(sim.success.mean()),
    )
    row["compile_s"] = None  # MuJoCo compiles nothing; the first call decomposes or reads
    if args.ref_budget > 0:  # the plain loop: one grasp, one disturbance at a time
        scale = 1e-3
        diagonal = float(np.linalg.norm(np.ptp(obj.mesh.vertices, axis=0)))
        radius = 0.02 * diagonal * scale
        pieces = [p * scale for p in convex_pieces(obj.mesh)]
        xml, com = sim_module._model_xml(obj, pieces, 4, model.mu, scale, radius, 0.1)
        mj = mujoco.MjModel.from_xml_string(xml)
        full = mujoco.mjtState.mjSTATE_FULLPHYSICS
        disturbances = sim_module._disturbances(0.1, diagonal * scale)
        steps = [int(round(t / sim_module.TIMESTEP_S)) for t in sim_module.STAGE_S]
        n_push = int(round(sim_module.DISTURBANCE_S / sim_module.TIMESTEP_S))
        done, spent, same = 0, 0.0, 0
        while done < len(grasps) and spent < args.ref_budget / 2:
            start = time.perf_counter()
            p, n = obj.points[grasps[done]] * scale, obj.normals[grasps[done]]
            surface = p - radius * n
            pre = (
                surface
                - sim_module._clearance(pieces, surface[None], n[None], radius)[0][:, None] * n
            )
            squeezed = surface + sim_module.SQUEEZE_FORCE_N / sim_module.TIP_STIFFNESS * n
            data = mujoco.MjData(mj)
            data.qpos[7:] = pre.ravel()
            for stage, (a, b) in enumerate([(pre, surface), (surface, squeezed), (squeezed,) * 2]):
                for t in range(steps[stage]):
                    data.ctrl[:] = (a + (t + 1) / steps[stage] * (b - a)).ravel()
                    mujoco.mj_step(mj, data)
            state = np.empty(mujoco.mj_stateSize(mj, full))
            mujoco.mj_getState(mj, data, state, full)
            com0 = sim_module._world_com(state[1:8], com)
            shifts = []
            for push in disturbances:
                data = mujoco.MjData(mj)
                mujoco.mj_setState(mj, data, state, full)
                data.ctrl[:] = squeezed.ravel()
                data.xfrc_applied[1] = push
                most = 0.0
                for _ in range(n_push):
                    mujoco.mj_step(mj, data)
                    moved = sim_module._world_com(data.qpos[:7], com) - com0
                    most = max(most, float(np.linalg.norm(moved)))
                shifts.append(most / scale)
            spent += time.perf_counter() - start
            limit = sim_module.RELATIVE_SHIFT * diagonal
            same += bool(np.array_equal(np.array(shifts) < limit, sim.shift[done] < limit))
            done += 1
        row.update(
            ref_restarts=done,
            ref_s_per_restart=spent / done,
            ref_peak_mib=None,
            agreement=f"{same}/{done} same verdicts",
            agree=same,
        )
    return [row]


# ------------------------------------------------------------------------------- the report
def fmt(x, spec):
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, spec)


def markdown(header, rows):
    print(
        "\n".join(
            ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
            + ["| " + " | ".join(map(str, r)) + " |" for r in rows]
        )
    )


def ref_cells(r, per):
    ref = r.get("ref_s_per_restart")
    return [
        f"{fmt(ref, '.3g')} ({r.get('ref_restarts', 0)})",
        fmt(ref / per if ref else None, ".3g"),
        r.get("agreement", "-"),
    ]


def print_tables(rows, scaling):
    cells = []
    for r in rows:
        per = r["run_s"] / r["restarts"]
        friction = f"mu {r['mu']:g} m {r['cone_edges']}" if r["mu"] else "frictionless"
        cells.append(
            [
                r["workload"],
                f"{r['object']} ({r['n_points']})",
                f"{r['fingers']}f {friction}",
                r["strategy"],
                r["phase"],
                f"{r['restarts']}{' grasps' if r.get('unit') else ''}",
                fmt(r["compile_s"], ".2f"),
                fmt(r["first_call_s"], ".2f"),
                f"{r['run_s']:.3f}",
                f"{per:.3g}",
                f"{1 / per:.4g}",
                f"{r['peak_rss_mib']:.0f}",
                fmt(r["mean_final_q"], ".4g"),
                fmt(r.get("ref_peak_mib"), ".1f"),
                *ref_cells(r, per),
            ]
        )
    markdown(
        [
            "workload",
            "object (N)",
            "model",
            "strategy",
            "phase",
            "restarts",
            "compile s",
            "first-call s",
            "run s",
            "s/restart",
            "restarts/s",
            "peak RSS MiB",
            "mean final Q",
            "ref peak MiB",
            "ref s/restart (restarts)",
            "ratio ref/jaxgrasp",
            "agreement",
        ],
        cells,
    )
    print(
        "\nratio = reference s/restart / jaxgrasp s/restart of the row's phase (the references "
        "implement Algorithm 2, the quality and the contact regions); peak RSS: the worker "
        "process's high-water (getrusage) before its references ran; ref peak: tracemalloc "
        "over the first reference restart; agreement: final quality within 1e-9 relative "
        "(ties between equally good swaps are broken toward the library's choice, see the "
        "module docstring), or the same regions point for point (W7), or the same verdicts (W8)."
    )
    if not scaling:
        return
    print(
        "\nScaling (W3): frictionless, 7 fingers, strategy best; seconds per restart after "
        "compilation (median of the repeats); growth relative to the smallest N\n"
    )
    cells, first, prev = [], scaling[0], None
    for s in scaling:
        per = s["s_per_restart"]
        slope = (
            math.log(per / prev["s_per_restart"]) / math.log(s["n_points"] / prev["n_points"])
            if prev
            else None
        )
        cells.append(
            [
                s["object"],
                s["n_points"],
                s["restarts"],
                f"{s['compile_s']:.2f}",
                f"{per:.4g}",
                f"{s['alg1_s_per_restart']:.3g}",
                f"{s['alg2_s_per_restart']:.3g}",
                f"{s['n_points'] / first['n_points']:.3g}",
                f"{per / first['s_per_restart']:.3g}",
                fmt(slope, ".2f"),
                f"{s['peak_rss_mib']:.0f}",
                f"{s['mean_alg2_iterations']:.1f}",
                f"{s['alg2_us_per_iteration']:.4g}",
                *ref_cells(s, s["alg2_s_per_restart"]),
            ]
        )
        prev = s
    markdown(
        [
            "object",
            "N",
            "restarts",
            "compile s",
            "s/restart",
            "Alg.1 s/restart",
            "Alg.2 s/restart",
            "N / N0",
            "time / time0",
            "exponent vs previous",
            "peak RSS MiB",
            "Alg.2 iterations",
            "Alg.2 µs/iteration",
            "ref Alg.2 s/restart (restarts)",
            "ratio (Alg.2)",
            "agreement",
        ],
        cells,
    )


def worker(args):
    workers = {
        "W1": w1,
        "W2": w2,
        "W3": w3,
        "W3-scaling": w3_scaling,
        "W3-cold": w3_cold,
        "W4": w4,
        "W4-FC": w4_fc,
        "W5": w5,
        "W6": w6,
        "W7": w7,
        "W8": w8,
        "W9": w9,
        "W9-once": w9_once,
        "W9-small": lambda args: w9_once(args, small=True),
        "W9-started": lambda args: w9_once(args, started=True),
    }
    out = workers[args.worker](args)
    rows, scaling = out if isinstance(out, tuple) else (out, [])
    with open(args.worker_out, "w") as f:
        json.dump({"rows": rows, "scaling": scaling}, f)


def run_worker(name, env=None):
    """Runs workload `name` in a fresh process of this script (this run's arguments, `env` its
    environment): its {"rows", "scaling"}, or None when it failed."""
    with tempfile.NamedTemporaryFile(suffix=".json", delete=False) as tmp:
        path = tmp.name
    try:
        command = [sys.executable, os.path.abspath(__file__), *sys.argv[1:]]
        done = subprocess.run(command + ["--worker", name, "--worker-out", path], env=env)
        if done.returncode != 0:
            return None
        with open(path) as f:
            return json.load(f)
    finally:
        os.unlink(path)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="tiny sizes (CI: it only has to run)")
    parser.add_argument("--only", default=",".join(WORKLOADS), help="e.g. W1,W4")
    parser.add_argument(
        "--repeats",
        type=int,
        default=None,
        help="timed calls after the first (default 3, --quick 1)",
    )
    parser.add_argument(
        "--ref-budget",
        type=float,
        default=None,
        help="seconds for each reference (default 60, --quick 3; 0: none)",
    )
    parser.add_argument("--w2-restarts", type=int, default=100)
    parser.add_argument("--w2-repeats", type=int, default=1, help="timed W2, W5, W6 runs (slow)")
    parser.add_argument("--w5-restarts", type=int, default=100, help="restarts of W5 and W6")
    parser.add_argument("--json", default=None, help="also write the rows here")
    parser.add_argument("--worker", default=None, help=argparse.SUPPRESS)
    parser.add_argument("--worker-out", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.ref_budget is None:
        args.ref_budget = 3.0 if args.quick else 60.0
    if args.repeats is None:
        args.repeats = 1 if args.quick else 3
    if args.worker:
        return worker(args)
    canonical = {w.upper(): w for w in WORKLOADS}
    chosen = [
        canonical.get(w.strip().upper(), w.strip()) for w in args.only.split(",") if w.strip()
    ]
    unknown = [w for w in chosen if w not in WORKLOADS]
    if unknown:
        parser.error(f"unknown workloads {unknown}: choose from {', '.join(WORKLOADS)}")
    rows, scaling, failed = [], [], []
    for name in [part for w in chosen for part in ([w, "W3-scaling"] if w == "W3" else [w])]:
        log(f"{name}: running in a worker process")
        start = time.perf_counter()
        got = run_worker(name)
        if got is None:
            failed.append(name)
            continue
        rows += got["rows"]
        scaling += got["scaling"]
        log(f"{name}: done in {time.perf_counter() - start:.1f} s")
    print_tables(rows, scaling)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(
                {"rows": rows, "scaling": scaling, "argv": sys.argv[1:], "quick": args.quick},
                f,
                indent=1,
            )
    if failed:
        log(f"failed workloads: {', '.join(failed)}")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
