"""The result of a synthesis and its file, `jaxgrasp.result/1`: the one owner of the format.

Everything that writes, reads or tabulates a result comes here: the document (`SynthesisResult.
to_dict`), the atomic writer (used by `save` and by sweeps), the reader (figures, the command),
the per-restart table's columns and Arrow types (sweeps and figures), and the run statistics
(the summary, the paper's examples, the notebooks).
"""

from __future__ import annotations

import dataclasses
import json
import os
import typing

import numpy as np

from jaxgrasp._src.alg1 import FCResult
from jaxgrasp._src.alg2 import OptResult
from jaxgrasp._src.contact import ContactModel, edge_directions
from jaxgrasp._src.errors import InputError
from jaxgrasp._src.stored import write_atomic

SCHEMA = "jaxgrasp.result/1"

# The per-restart table (a sweep's restarts.parquet, or a result file read as one cell): each
# column and its Arrow type, in order.
TABLE_COLUMNS = (
    ("cell", "string"),
    ("object", "string"),
    ("fingers", "int64"),
    ("mu", "float64"),
    ("cone_edges", "int64"),
    ("strategy", "string"),
    ("seed", "int64"),
    ("restart", "int64"),
    ("found", "bool"),
    ("status", "string"),
    ("q_initial", "float64"),
    ("q_final", "float64"),
    ("alg1_iterations", "int64"),
    ("alg2_iterations", "int64"),
    ("alg1_completions", "int64"),
    ("seconds", "float64"),
    ("contacts_initial", "list<int64>"),
    ("contacts_final", "list<int64>"),
    # Contact regions of the final grasp, one entry per ratio q_min / Q asked for (else empty):
    # the mean points per region over the fingers, the median margin over the fingers, and the
    # smallest (the grasp's tolerance). A margin is inf where a region is the whole surface.
    ("region_ratios", "list<float64>"),
    ("region_size_mean", "list<float64>"),
    ("region_margin_median", "list<float64>"),
    ("region_margin_min", "list<float64>"),
    # MuJoCo's verdict on the final grasp (jg.simulate), when asked: held under all twelve
    # disturbances, and the share of them held; null when not simulated.
    ("sim_success", "bool"),
    ("sim_held", "float64"),
)
COLUMNS = tuple(name for name, _ in TABLE_COLUMNS)


class RunStatistics(typing.NamedTuple):
    """What a batch of restarts did, over the restarts that found an FC grasp (NaN if none).

    Attributes:
      restarts: R; found: restarts with an FC grasp; n_points: the object's N.
      q_initial_mean, q_initial_median, q_final_mean, q_final_median, q_final_best: qualities.
      factor_mean, factor_median: the improvement factor Q_final / Q_initial per restart.
      alg1_iterations, fc_grasps, alg2_iterations: means per restart.
      seconds_per_restart: Algorithms 1 and 2 after compilation, divided by R.
      compile_s: compilation, apart.
    """

    restarts: int
    found: int
    n_points: int
    q_initial_mean: float
    q_initial_median: float
    q_final_mean: float
    q_final_median: float
    q_final_best: float
    factor_mean: float
    factor_median: float
    alg1_iterations: float
    fc_grasps: float
    alg2_iterations: float
    seconds_per_restart: float
    compile_s: float


def completion_grasps(base: np.ndarray, completions: np.ndarray) -> np.ndarray:
    """(K, n) int: the grasps of Algorithm 1, its base S (n-1,) plus each completion (K,)."""
    base, completions = np.asarray(base), np.asarray(completions)
    return np.column_stack([np.repeat(base[None], len(completions), 0), completions])


@dataclasses.dataclass
class SynthesisResult:
    """Both algorithms over R restarts.

    Attributes:
      object: the GraspObject; model: the ContactModel.
      fc: FCResult of Algorithm 1; opt: OptResult of Algorithm 2 from `initial`.
      initial: (R, n) int, the completion each restart's Algorithm 2 started from (-1: none).
      timing: compile_s, alg1_s, alg2_s (wall time after compilation), total_s.
      first_restart: index of the first restart (chunks of a larger run).
      settings: the arguments that made it (seed, strategy, mode, initial, iteration limits).
      regions: ContactRegions of the final grasps, one per ratio asked for (synthesize's
        regions=), written to each run as "regions".
    """

    object: object
    model: ContactModel
    fc: FCResult
    opt: OptResult
    initial: np.ndarray
    timing: dict
    first_restart: int = 0
    settings: dict = dataclasses.field(default_factory=dict)
    regions: tuple = ()

    def to_dict(self) -> dict:
        """The `jaxgrasp.result/1` document (plain JSON types)."""
        obj, model = self.object, self.model
        return {
            "schema": SCHEMA,
            "object": {
                "source": obj.source,
                "n_points": obj.n_points,
                "center": obj.center.tolist(),
                "center_kind": obj.center_kind,
                "normals_kind": obj.normals_kind,
                "torque_scale": obj.torque_scale,
                "points": obj.points.tolist(),
                "normals": obj.normals.tolist(),
            },
            "model": {"fingers": model.fingers, "mu": model.mu, "cone_edges": model.cone_edges},
            "settings": dict(self.settings),
            "runs": [self._run(r) for r in range(len(self.initial))],
            "timing": dict(self.timing),
        }

    def _run(self, r):
        found = bool(self.fc.found[r])
        run = {
            "restart": self.first_restart + r,
            "found": found,
            "status": str(self.fc.status[r]),
            "alg1": {
                "iterations": int(self.fc.iterations[r]),
                "fc_grasps": int(len(self.fc.completions[r])),
            },
        }
        if found:
            history = self.opt.history[r]
            run["initial"] = self._grasp(self.initial[r], self.opt.initial_quality[r])
            run["final"] = self._grasp(self.opt.grasps[r], self.opt.quality[r])
            run["alg2"] = {
                "iterations": int(self.opt.iterations[r]),
                "history": history[~np.isnan(history)].tolist(),
            }
            blocks = [reg.block(r) for reg in self.regions]
            if blocks:
                run["regions"] = [dict(b, grasp="final") for b in blocks if b is not None]
        return run

    def _grasp(self, contacts, quality):
        obj = self.object
        grasp = {
            "contacts": [int(i) for i in contacts],
            "points": obj.points[contacts].tolist(),
            "normals": obj.normals[contacts].tolist(),
        }
        if self.model.frictional:
            grasp["edges"] = edge_directions(obj.normals[contacts], self.model).tolist()
        grasp["quality"] = float(quality)
        return grasp

    def save(self, path: str | os.PathLike) -> None:
        """Writes the result file atomically (a partial file is never left under `path`)."""
        write_json(path, self.to_dict())

    def statistics(self) -> RunStatistics:
        """The batch's statistics (means over the restarts that found an FC grasp)."""
        found = self.fc.found
        q0, q1 = self.opt.initial_quality[found], self.opt.quality[found]
        factor = q1 / q0 if found.any() else np.full(1, np.nan)

        def mean(x):
            return float(np.mean(x)) if len(x) else float("nan")

        def median(x):
            return float(np.median(x)) if len(x) else float("nan")

        t = self.timing
        return RunStatistics(
            restarts=len(found),
            found=int(found.sum()),
            n_points=self.object.n_points,
            q_initial_mean=mean(q0),
            q_initial_median=median(q0),
            q_final_mean=mean(q1),
            q_final_median=median(q1),
            q_final_best=float(np.max(q1)) if len(q1) else float("nan"),
            factor_mean=mean(factor),
            factor_median=median(factor),
            alg1_iterations=mean(self.fc.iterations[found]),
            fc_grasps=mean([len(c) for c, f in zip(self.fc.completions, found) if f]),
            alg2_iterations=mean(self.opt.iterations[found]),
            seconds_per_restart=(t["alg1_s"] + t["alg2_s"]) / len(found),
            compile_s=t["compile_s"],
        )

    def summary(self) -> str:
        """A few lines a person can read."""
        obj, model, s = self.object, self.model, self.statistics()
        friction = f"mu={model.mu:g}, m={model.cone_edges}" if model.frictional else "frictionless"
        lines = [
            f"{obj.source}: {obj.n_points} points, centre {np.round(obj.center, 4).tolist()} "
            f"({obj.center_kind}), torque scale {obj.torque_scale:.6g}"
        ]
        if obj.normals_kind.startswith("estimated"):
            lines.append(f"normals: {obj.normals_kind}")
        lines += [
            f"model: {model.fingers} fingers, {friction}",
            f"restarts with an FC grasp: {s.found}/{s.restarts}",
        ]
        if s.found:
            lines += [
                f"quality  initial: mean {s.q_initial_mean:.4g}  median {s.q_initial_median:.4g}",
                f"quality  final:   mean {s.q_final_mean:.4g}  median {s.q_final_median:.4g}",
                f"mean improvement factor: {s.factor_mean:.3g} (median {s.factor_median:.3g})",
                f"Algorithm 1: mean {s.alg1_iterations:.3g} iterations, "
                f"mean {s.fc_grasps:.3g} FC grasps",
                f"Algorithm 2: mean {s.alg2_iterations:.3g} iterations",
            ]
        else:
            statuses, counts = np.unique(self.fc.status, return_counts=True)
            lines.append(
                "no FC grasp: "
                + ", ".join(f"{status} x{count}" for status, count in zip(statuses, counts))
            )
        lines += [reg.summary() for reg in self.regions]
        t = self.timing
        regions = f", regions {t['regions_s']:.3f} s" if "regions_s" in t else ""
        lines.append(
            f"time: compile {t['compile_s']:.2f} s, Algorithm 1 {t['alg1_s']:.3f} s, "
            f"Algorithm 2 {t['alg2_s']:.3f} s{regions}, {1e3 * s.seconds_per_restart:.2f} ms "
            f"per restart after compilation"
        )
        return "\n".join(lines)


# -------------------------------------------------------------------------- writing and reading


def write_json(path: str | os.PathLike, doc: dict) -> None:
    """Writes a result document atomically."""

    def dump(tmp):
        with open(tmp, "w") as f:
            json.dump(doc, f)

    write_atomic(path, dump)


def read_result(path: str | os.PathLike) -> dict:
    """A `jaxgrasp.result/1` document, or one InputError that says what is wrong with the file."""
    path = os.fspath(path)
    try:
        with open(path, encoding="utf-8") as f:
            doc = json.load(f)
    except OSError as e:
        raise InputError(f"cannot read {path}: {e.strerror or e}") from None
    except ValueError:
        raise InputError(f"{path} is not a JSON file (expected {SCHEMA})") from None
    if not isinstance(doc, dict) or doc.get("schema") != SCHEMA:
        got = doc.get("schema") if isinstance(doc, dict) else type(doc).__name__
        raise InputError(f"{path} is not a {SCHEMA} file (schema: {got!r})")
    if not all(k in doc for k in ("object", "model", "runs")) or not doc["runs"]:
        raise InputError(f"{path} has no runs, or lacks its object or model")
    return doc


# -------------------------------------------------------------------------- the per-restart table


def table_rows(doc: dict, **fixed) -> dict:
    """A result document's runs as the table's columns: {column: list}.

    Args:
      doc: a `jaxgrasp.result/1` document.
      fixed: the columns that the document does not hold (cell, object, strategy, seed, seconds);
        fingers, mu and cone_edges come from the document's model. A restart without an FC grasp
        has qualities 0, no iterations of Algorithm 2 and no contacts.
    """
    model = doc["model"]
    fixed = {
        "fingers": int(model["fingers"]),
        "mu": float(model["mu"]),
        "cone_edges": int(model["cone_edges"]),
        **fixed,
    }
    rows = []
    for run in doc["runs"]:
        found = bool(run["found"])
        rows.append(
            {
                **fixed,
                "restart": run["restart"],
                "found": found,
                "status": run["status"],
                "q_initial": run["initial"]["quality"] if found else 0.0,
                "q_final": run["final"]["quality"] if found else 0.0,
                "alg1_iterations": run["alg1"]["iterations"],
                "alg2_iterations": run["alg2"]["iterations"] if found else 0,
                "alg1_completions": run["alg1"]["fc_grasps"],
                "contacts_initial": run["initial"]["contacts"] if found else [],
                "contacts_final": run["final"]["contacts"] if found else [],
                **_region_columns(run.get("regions", []) if found else []),
                "sim_success": run["simulation"]["success"] if "simulation" in run else None,
                "sim_held": (
                    float(np.mean(run["simulation"]["held"])) if "simulation" in run else None
                ),
            }
        )
    return {c: [row[c] for row in rows] for c in COLUMNS}


def _region_columns(blocks):
    margins = [[np.inf if x is None else x for x in b["margin"]] for b in blocks]
    return {
        "region_ratios": [b["ratio"] for b in blocks],
        "region_size_mean": [float(np.mean(b["sizes"])) for b in blocks],
        "region_margin_median": [float(np.median(m)) for m in margins],
        "region_margin_min": [float(np.min(m)) for m in margins],
    }


def arrow_table(rows: dict):
    """The table's columns {column: list} as a pyarrow Table with the table's types."""
    import pyarrow as pa

    types = {
        "string": pa.string(),
        "int64": pa.int64(),
        "float64": pa.float64(),
        "bool": pa.bool_(),
        "list<int64>": pa.list_(pa.int64()),
        "list<float64>": pa.list_(pa.float64()),
    }
    schema = pa.schema([(name, types[kind]) for name, kind in TABLE_COLUMNS])
    return pa.Table.from_pydict({c: rows[c] for c in COLUMNS}, schema=schema)


def add_simulation(doc: dict, sim, which: str = "final") -> None:
    """Writes a SimulationResult of the runs that found a grasp (in order) into the document."""
    runs = [r for r in doc["runs"] if r.get("found")]
    for k, run in enumerate(runs):
        run["simulation"] = dict(sim.block(k), grasp=which)
    doc["simulation"] = {"settings": sim.settings, "disturbances": sim.disturbances.tolist()}


def result_model(doc: dict) -> ContactModel:
    """The ContactModel of a result document."""
    m = doc["model"]
    return ContactModel(int(m["fingers"]), float(m["mu"]), int(m["cone_edges"]))


def result_object(doc: dict, source: str | None = None):
    """The GraspObject a result document was computed on, and a warning line (or None).

    A mesh is loaded again from `source` (default the document's own) with the document's
    centre and torque scale, for its triangles: contact regions grow over them. When it cannot
    be loaded, or is a point cloud, the object is the document's own points and normals, whose
    neighbour graph is the k-nearest-neighbour one. A `source` given that is not the object of
    the document (another number of points, or other points) is an InputError.
    """
    import warnings

    from jaxgrasp._src.objects import BUILTIN_OBJECTS, GraspObject, load_object
    from jaxgrasp._src.pointcloud import is_cloud_file

    o = doc["object"]
    points = np.asarray(o["points"], dtype=np.float64)
    path = source or o["source"]
    obj, note = None, None
    cloud = path not in BUILTIN_OBJECTS and os.path.isfile(path) and is_cloud_file(path)
    if not cloud:  # a point cloud is not loaded again: its points and normals are in the file
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                obj = load_object(path, center=o["center"], torque_scale=o["torque_scale"])
        except InputError as err:
            if source is not None:
                raise
            note = f"cannot load {o['source']} ({err})"
    if obj is not None and obj.mesh is not None:
        same = obj.n_points == len(points) and np.allclose(
            obj.points, points, rtol=0, atol=1e-9 * float(np.ptp(points))
        )
        if same:
            return obj, None
        if source is not None:
            raise InputError(
                f"{source} is not the object of this result: {obj.n_points} points, the "
                f"result has {len(points)} (or the points differ)"
            )
        note = f"{o['source']} has changed since the result was made"
    if note is not None:
        note += (
            ": regions grow over the k-nearest-neighbour graph of the result's points; "
            "pass --object MESH for the mesh's triangles"
        )
    own = GraspObject.from_points(
        points, o["normals"], o["center"], torque_scale=o["torque_scale"], source=o["source"]
    )
    return own, note


def quality_histories(doc: dict) -> list:
    """The quality at each Algorithm 2 iteration of every run that found an FC grasp."""
    return [r["alg2"]["history"] for r in doc["runs"] if r.get("found") and "alg2" in r]
