"""The `jaxgrasp` command: a thin layer over the library.

  jaxgrasp synth FILE|NAME [--fingers 7 --mu 0 --cone-edges 8 --restarts 64 ...] --out result.json
  jaxgrasp regions RESULT --ratio 0.5[,0.75,...] --out regions.json
  jaxgrasp simulate RESULT [--which final|initial] [--mu-sim MU] [--units m|mm] --out sim.json
  jaxgrasp quality FILE|NAME --contacts i1,i2,... [--fingers ... --mu ... --cone-edges ...]
  jaxgrasp sweep [CONFIG.toml] [--objects ... --model F:MU[:M] ... --seeds 0:4] --out DIR
  jaxgrasp plot DIR_OR_RESULT --out FIGDIR
  jaxgrasp show RESULT --restart K --out grasp.png

Bad input prints one line, `jaxgrasp: error: ...`, and exits with status 2.
"""

from __future__ import annotations

import argparse
import os
import sys
import warnings

from jaxgrasp._src.errors import InputError


def _floats(text, count, name):
    try:
        values = [float(x) for x in text.split(",")]
    except ValueError:
        raise InputError(f"{name} must be {count} comma-separated numbers, got {text!r}") from None
    if len(values) != count:
        raise InputError(f"{name} must be {count} comma-separated numbers, got {text!r}")
    return values


def _ints(text, name):
    try:
        return [int(x) for x in text.split(",")]
    except ValueError:
        raise InputError(f"{name} must be comma-separated integers, got {text!r}") from None


def _ratios(text, name):
    from jaxgrasp._src.regions import check_ratio

    return [check_ratio(x) for x in _floats(text, len(text.split(",")), name)]


class _OneLineParser(argparse.ArgumentParser):
    """Usage errors in one line, as every other bad input (argparse prints the usage first)."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _parser():
    parser = _OneLineParser(
        prog="jaxgrasp",
        description="Force-closure grasps on discretised 3-D objects "
        "(Roa & Suárez 2007, Algorithms 1 and 2).",
    )
    sub = parser.add_subparsers(dest="command", required=True)

    def object_and_model(p, fingers_help):
        p.add_argument(
            "object",
            metavar="FILE|NAME",
            help="a mesh (STL, OBJ, PLY, ...), a point cloud (PLY without faces, "
            ".xyz, .txt, .csv, .npz) or a built-in object: knight, box",
        )
        p.add_argument("--fingers", type=int, default=None, help=fingers_help)
        p.add_argument(
            "--mu", type=float, default=0.0, help="friction coefficient (0: frictionless)"
        )
        p.add_argument(
            "--cone-edges", type=int, default=8, help="sides of the linearised friction cone"
        )
        p.add_argument(
            "--center",
            default=None,
            metavar="X,Y,Z",
            help="torque centre (default: the centre of mass; the surface centroid "
            "when not watertight; the centroid of a point cloud)",
        )
        p.add_argument(
            "--torque-scale",
            type=float,
            default=None,
            metavar="R",
            help="divide torques by R (default: the largest |p - c|)",
        )
        p.add_argument(
            "--normals-k",
            type=int,
            default=None,
            metavar="K",
            help="neighbours per estimated normal, for a point cloud without normals (default 16)",
        )

    synth = sub.add_parser(
        "synth", help="find FC grasps (Algorithm 1) and improve them (Algorithm 2)"
    )
    object_and_model(synth, "contacts per grasp (default 7 frictionless, 4 with friction)")
    synth.add_argument("--restarts", type=int, default=64)
    synth.add_argument("--seed", type=int, default=0)
    synth.add_argument("--strategy", choices=("best", "first"), default="best")
    synth.add_argument(
        "--mode",
        choices=("any", "all"),
        default="any",
        help="frictional Algorithm 1: a point completes S when any / all of its cone edges do",
    )
    synth.add_argument(
        "--initial",
        choices=("random", "best"),
        default="random",
        help="which Algorithm 1 grasp Algorithm 2 starts from",
    )
    synth.add_argument(
        "--out",
        default=None,
        metavar="result.json",
        help="write the jaxgrasp.result/1 JSON file here",
    )
    synth.add_argument(
        "--regions",
        default=None,
        metavar="RATIO[,RATIO...]",
        help="also the contact regions of each final grasp, at q_min = RATIO x Q (0 < RATIO < 1)",
    )
    synth.add_argument(
        "--quiet",
        action="store_true",
        help="no progress bar (none either when stderr is no terminal)",
    )

    regions = sub.add_parser(
        "regions",
        help="independent contact regions of a result's grasps: any one point per region "
        "keeps quality >= RATIO x Q",
    )
    regions.add_argument("result", metavar="RESULT", help="a jaxgrasp.result/1 JSON file")
    regions.add_argument(
        "--ratio", default="0.5", metavar="RATIO[,RATIO...]", help="q_min / Q (default 0.5)"
    )
    regions.add_argument("--which", choices=("final", "initial"), default="final")
    regions.add_argument(
        "--object",
        default=None,
        metavar="FILE",
        help="the mesh the result came from, when its own path is gone (its triangles make the "
        "neighbour graph)",
    )
    regions.add_argument(
        "--all-qualifying",
        action="store_true",
        help="every qualifying point, not just the connected region around each contact",
    )
    regions.add_argument(
        "--out", required=True, metavar="regions.json", help="the result file with its regions"
    )
    regions.add_argument("--quiet", action="store_true", help="no progress bar")

    simulate = sub.add_parser(
        "simulate", help="MuJoCo: fingertips on each grasp's contacts, a squeeze, twelve pushes"
    )
    simulate.add_argument("result", metavar="RESULT", help="a jaxgrasp.result/1 JSON file")
    simulate.add_argument("--which", choices=("final", "initial"), default="final")
    simulate.add_argument(
        "--mu-sim", type=float, default=None, help="the simulator's friction (default: the model's)"
    )
    simulate.add_argument(
        "--units", choices=("m", "mm"), default=None, help="the object's units (default: guessed)"
    )
    simulate.add_argument(
        "--object", default=None, metavar="MESH", help="the mesh, when its own path is gone"
    )
    simulate.add_argument(
        "--out", required=True, metavar="sim.json", help="the result file with its simulation"
    )
    simulate.add_argument("--quiet", action="store_true", help="no progress bar")

    sweep = sub.add_parser(
        "sweep",
        help="a grid of objects x models x strategies x seeds, "
        "one Parquet row per restart (resumable)",
    )
    sweep.add_argument(
        "config",
        nargs="?",
        metavar="CONFIG.toml",
        help="a TOML file with the keys below (objects, model, strategy, seeds, restarts)",
    )
    sweep.add_argument("--objects", default=None, help="comma-separated meshes or built-in names")
    sweep.add_argument(
        "--model",
        action="append",
        default=None,
        metavar="FINGERS:MU[:CONE_EDGES]",
        help="a contact model, repeatable (default 7:0)",
    )
    sweep.add_argument("--strategy", default="best", help="comma-separated: best,first")
    sweep.add_argument("--seeds", default="0:1", help="START:STOP or a comma-separated list")
    sweep.add_argument("--restarts", type=int, default=32, help="restarts per cell")
    sweep.add_argument(
        "--regions",
        default=None,
        metavar="RATIO[,RATIO...]",
        help="also contact regions of each final grasp at these ratios q_min / Q",
    )
    sweep.add_argument(
        "--simulate",
        action="store_true",
        help="also MuJoCo's verdict on each final grasp (the sim extra; columns sim_success, "
        "sim_held)",
    )
    sweep.add_argument("--executor", choices=("local", "dask"), default="local")
    sweep.add_argument(
        "--scheduler",
        default=None,
        metavar="tcp://HOST:PORT",
        help="a dask scheduler (default: a LocalCluster on this machine)",
    )
    sweep.add_argument("--workers", type=int, default=2, help="LocalCluster workers")
    sweep.add_argument("--out", required=True, metavar="DIR")
    sweep.add_argument("--no-progress", action="store_true", help="no progress bar")

    plot = sub.add_parser("plot", help="figures of a sweep or a result file (PNG and SVG)")
    plot.add_argument("source", metavar="DIR_OR_RESULT", help="a sweep directory or a result JSON")
    plot.add_argument("--out", required=True, metavar="FIGDIR")

    show = sub.add_parser("show", help="a picture of one restart's initial and final grasp")
    show.add_argument("result", metavar="RESULT", help="a jaxgrasp.result/1 JSON file")
    show.add_argument("--restart", type=int, default=0, metavar="K")
    show.add_argument(
        "--mesh", default=None, help="draw this mesh's triangles instead of the points"
    )
    show.add_argument(
        "--ratio", type=float, default=None, help="tint the contact regions of this ratio"
    )
    show.add_argument("--out", required=True, metavar="grasp.png")

    quality = sub.add_parser("quality", help="the largest-ball quality of one grasp")
    object_and_model(quality, "contacts per grasp (default: the number given to --contacts)")
    quality.add_argument(
        "--contacts",
        required=True,
        metavar="I1,I2,...",
        help="indices of the contact points (triangles)",
    )
    return parser


def _setup(args, fingers):
    import jaxgrasp as jg

    center = None if args.center is None else _floats(args.center, 3, "--center")
    model = jg.ContactModel(fingers=fingers, mu=args.mu, cone_edges=args.cone_edges)
    # Warnings wait until the input is known to be good: bad input gets exactly one line.
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", jg.CenterWarning)
        options = {} if args.normals_k is None else {"normals_k": args.normals_k}
        obj = jg.load_object(args.object, center=center, torque_scale=args.torque_scale, **options)
    for w in caught:
        if issubclass(w.category, jg.CenterWarning):
            print(f"jaxgrasp: warning: {w.message}", file=sys.stderr)
    return jg, obj, model


def _synth(args):
    fingers = args.fingers if args.fingers is not None else (4 if args.mu > 0 else 7)
    ratios = _ratios(args.regions, "--regions") if args.regions else []
    jg, obj, model = _setup(args, fingers)
    result = jg.synthesize(
        obj,
        model,
        restarts=args.restarts,
        seed=args.seed,
        initial=args.initial,
        strategy=args.strategy,
        mode=args.mode,
        regions=ratios,
        progress=not args.quiet and sys.stderr.isatty(),
    )
    print(result.summary())
    if args.out:
        result.save(args.out)
        print(f"wrote {args.out}")


def _regions(args):
    import numpy as np

    import jaxgrasp as jg
    from jaxgrasp._src.results import read_result, result_model, result_object, write_json

    ratios = _ratios(args.ratio, "--ratio")
    doc = read_result(args.result)
    runs = [r for r in doc["runs"] if r.get("found")]
    if not runs:
        raise InputError(f"{args.result} has no run with an FC grasp: there are no regions")
    obj, note = result_object(doc, args.object)
    if note:
        print(f"jaxgrasp: warning: {note}", file=sys.stderr)
    model = result_model(doc)
    grasps = np.array([r[args.which]["contacts"] for r in runs])
    found = [
        jg.contact_regions(
            obj,
            model,
            grasps,
            ratio=ratio,
            connected=not args.all_qualifying,
            progress=not args.quiet and sys.stderr.isatty(),
        )
        for ratio in ratios
    ]
    for k, run in enumerate(runs):
        blocks = [reg.block(k) for reg in found]
        run["regions"] = [dict(b, grasp=args.which) for b in blocks if b is not None]
    doc.setdefault("settings", {})["regions"] = ratios
    for reg in found:
        print(reg.summary())
    write_json(args.out, doc)
    print(f"wrote {args.out}")


def _simulate(args):
    import numpy as np

    import jaxgrasp as jg
    from jaxgrasp._src.results import (
        add_simulation,
        read_result,
        result_model,
        result_object,
        write_json,
    )

    if args.mu_sim is not None and not (np.isfinite(args.mu_sim) and args.mu_sim >= 0):
        raise InputError(f"mu_sim must be a finite number >= 0, got {args.mu_sim}")
    doc = read_result(args.result)
    runs = [r for r in doc["runs"] if r.get("found")]
    if not runs:
        raise InputError(f"{args.result} has no run with a grasp: there is nothing to simulate")
    obj, note = result_object(doc, args.object)
    if obj.mesh is None:
        raise InputError(
            f"{doc['object']['source']}: simulation needs the object's mesh to collide"
            + (" (pass --object MESH)" if note else "")
        )
    grasps = np.array([r[args.which]["contacts"] for r in runs])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", jg.UnitsWarning)
        sim = jg.simulate(
            obj,
            result_model(doc),
            grasps,
            mu_sim=args.mu_sim,
            units=args.units,
            progress=not args.quiet and sys.stderr.isatty(),
        )
    for w in caught:
        print(f"jaxgrasp: warning: {w.message}", file=sys.stderr)
    add_simulation(doc, sim, args.which)
    print(sim.summary())
    write_json(args.out, doc)
    print(f"wrote {args.out}")


def _quality(args):
    contacts = _ints(args.contacts, "--contacts")
    fingers = args.fingers if args.fingers is not None else len(contacts)
    jg, obj, model = _setup(args, fingers)
    q = float(jg.quality(obj, model, contacts))
    print(f"quality {q:.10g} ({'force closure' if q > 0 else 'not force closure'})")


def _sweep(args):
    from jaxgrasp._src import sweep as sw

    if args.config:
        if args.objects or args.model:
            raise InputError("give either CONFIG.toml or --objects/--model, not both")
        cells = sw.read_sweep_config(args.config)
        if args.regions or args.simulate:
            raise InputError(
                "with CONFIG.toml, give regions and simulate there (regions = [0.5], "
                "simulate = true)"
            )
    else:
        if not args.objects:
            raise InputError("give CONFIG.toml or --objects (e.g. --objects knight,box)")
        cells = sw.sweep_grid(
            args.objects.split(","),
            args.model,
            args.strategy.split(","),
            args.seeds,
            args.restarts,
            regions=_ratios(args.regions, "--regions") if args.regions else (),
            simulate=args.simulate,
        )
    table = sw.sweep(
        cells,
        args.out,
        executor=args.executor,
        scheduler=args.scheduler,
        workers=args.workers,
        progress=not args.no_progress,
    )
    found = sum(table.column("found").to_pylist())
    print(
        f"{len(cells)} cells, {table.num_rows} restarts ({found} with an FC grasp): "
        f"{os.path.join(args.out, 'restarts.parquet')}"
    )


def _plot(args):
    from jaxgrasp._src.plots import plot_results

    for path in plot_results(args.source, args.out):
        print(f"wrote {path}")


def _show(args):
    from jaxgrasp._src.render import show_grasp

    mesh = args.mesh if args.mesh is not None else _source_mesh(args.result)
    path = show_grasp(args.result, args.restart, args.out, object_mesh=mesh, ratio=args.ratio)
    print(f"wrote {path}")


def _source_mesh(result_path):
    """The mesh a result came from, when it can still be found and is the result's object:
    triangles read better than the result's points. None otherwise."""
    from jaxgrasp._src.results import read_result, result_object

    try:
        return result_object(read_result(result_path))[0].mesh
    except (InputError, KeyError, TypeError, ValueError):
        return None  # show_grasp reports a bad result file itself


def main(argv=None):
    """Entry point; returns the exit status."""
    args = _parser().parse_args(argv)
    from jaxgrasp._src.compilation import enable_persistent_cache

    enable_persistent_cache()
    try:
        commands = {
            "synth": _synth,
            "regions": _regions,
            "simulate": _simulate,
            "quality": _quality,
            "sweep": _sweep,
            "plot": _plot,
            "show": _show,
        }
        commands[args.command](args)
    except InputError as err:
        print(f"jaxgrasp: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        # Result files are written under a temporary name and renamed, so none is partial.
        print("jaxgrasp: interrupted: no result file written", file=sys.stderr)
        return INTERRUPTED
    return 0


INTERRUPTED = 130  # the shell's status for a command ended by Ctrl-C (128 + SIGINT)


def entry():
    """Console-script entry point."""
    status = main()
    # Leave at once: after Ctrl-C a normal exit would wait for the worker threads to finish
    # their restarts, and after a run the interpreter's teardown (JAX's backend, thread pools,
    # every module) took 0.25-0.45 s of a 4.7 s `jaxgrasp synth`. Result files are written and
    # renamed by now, helper processes killed; only the output streams need flushing.
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe (`| head`): nothing more to say
            pass
    os._exit(status)
