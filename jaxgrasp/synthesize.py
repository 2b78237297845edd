"""The batched driver: Algorithm 1 then Algorithm 2 over many restarts, and its result file."""

from __future__ import annotations

import dataclasses
import json
import os
import tempfile
import time

import numpy as np

from jaxgrasp import _jax
from jaxgrasp.alg1 import FCResult, find_fc_grasps
from jaxgrasp.alg2 import OptResult, optimize
from jaxgrasp.contact import ContactModel, edge_directions
from jaxgrasp.errors import InputError
from jaxgrasp.quality import grasp_qualities

SCHEMA = "jaxgrasp.result/1"
INITIAL_CHOICES = ("random", "best")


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
    """

    object: object
    model: ContactModel
    fc: FCResult
    opt: OptResult
    initial: np.ndarray
    timing: dict
    first_restart: int = 0
    settings: dict = dataclasses.field(default_factory=dict)

    def to_dict(self) -> dict:
        """The `jaxgrasp.result/1` document (plain JSON types)."""
        obj, model = self.object, self.model
        return {
            "schema": SCHEMA,
            "object": {"source": obj.source, "n_points": obj.n_points,
                       "center": obj.center.tolist(), "center_kind": obj.center_kind,
                       "torque_scale": obj.torque_scale,
                       "points": obj.points.tolist(), "normals": obj.normals.tolist()},
            "model": {"fingers": model.fingers, "mu": model.mu, "cone_edges": model.cone_edges},
            "settings": dict(self.settings),
            "runs": [self._run(r) for r in range(len(self.initial))],
            "timing": dict(self.timing),
        }

    def _run(self, r):
        found = bool(self.fc.found[r])
        run = {"restart": self.first_restart + r, "found": found, "status": str(self.fc.status[r]),
               "alg1": {"iterations": int(self.fc.iterations[r]),
                        "fc_grasps": int(len(self.fc.completions[r]))}}
        if found:
            history = self.opt.history[r]
            run["initial"] = self._grasp(self.initial[r], self.opt.initial_quality[r])
            run["final"] = self._grasp(self.opt.grasps[r], self.opt.quality[r])
            run["alg2"] = {"iterations": int(self.opt.iterations[r]),
                           "history": history[~np.isnan(history)].tolist()}
        return run

    def _grasp(self, contacts, quality):
        obj = self.object
        grasp = {"contacts": [int(i) for i in contacts], "points": obj.points[contacts].tolist(),
                 "normals": obj.normals[contacts].tolist()}
        if self.model.frictional:
            grasp["edges"] = edge_directions(obj.normals[contacts], self.model).tolist()
        grasp["quality"] = float(quality)
        return grasp

    def save(self, path):
        """Writes the result file atomically (a partial file is never left under `path`)."""
        path = os.fspath(path)
        folder = os.path.dirname(os.path.abspath(path))
        os.makedirs(folder, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=".tmp-", suffix=".json")
        try:
            with os.fdopen(fd, "w") as f:
                json.dump(self.to_dict(), f)
            os.replace(tmp, path)
        except BaseException:
            if os.path.exists(tmp):
                os.unlink(tmp)
            raise

    def summary(self) -> str:
        """A few lines a person can read."""
        found = self.fc.found
        r = len(found)
        obj, model = self.object, self.model
        friction = f"mu={model.mu:g}, m={model.cone_edges}" if model.frictional else "frictionless"
        lines = [f"{obj.source}: {obj.n_points} points, centre {np.round(obj.center, 4).tolist()} "
                 f"({obj.center_kind}), torque scale {obj.torque_scale:.6g}",
                 f"model: {model.fingers} fingers, {friction}",
                 f"restarts with an FC grasp: {int(found.sum())}/{r}"]
        if found.any():
            q0, q1 = self.opt.initial_quality[found], self.opt.quality[found]
            factor = q1 / q0
            lines += [
                f"quality  initial: mean {q0.mean():.4g}  median {np.median(q0):.4g}",
                f"quality  final:   mean {q1.mean():.4g}  median {np.median(q1):.4g}",
                f"mean improvement factor: {factor.mean():.3g} (median {np.median(factor):.3g})",
                f"Algorithm 1: mean {self.fc.iterations[found].mean():.3g} iterations, "
                f"mean {np.mean([len(c) for c, f in zip(self.fc.completions, found) if f]):.3g} FC grasps",
                f"Algorithm 2: mean {self.opt.iterations[found].mean():.3g} iterations"]
        else:
            statuses, counts = np.unique(self.fc.status, return_counts=True)
            lines.append("no FC grasp: " + ", ".join(f"{s} x{c}" for s, c in zip(statuses, counts)))
        t = self.timing
        lines.append(f"time: compile {t['compile_s']:.2f} s, Algorithm 1 {t['alg1_s']:.3f} s, "
                     f"Algorithm 2 {t['alg2_s']:.3f} s, {1e3 * (t['alg1_s'] + t['alg2_s']) / r:.2f} ms "
                     f"per restart after compilation")
        return "\n".join(lines)


@_jax.x64
def synthesize(obj, model: ContactModel, restarts=64, seed=0, initial="random", strategy="best",
               mode="any", max_iter_fc=1000, max_iter_opt=200, first_restart=0) -> SynthesisResult:
    """Algorithm 1, then Algorithm 2 from one of each restart's FC grasps.

    Args:
      obj: a GraspObject; model: a ContactModel.
      restarts, seed, mode, max_iter_fc, first_restart: as find_fc_grasps (restart i is the same
        alone, in a batch or in chunks).
      initial: the completion Algorithm 2 starts from: "random" (a seeded choice, that of
        find_fc_grasps) or "best" (the highest quality).
      strategy, max_iter_opt: as optimize.
    Returns:
      SynthesisResult.
    """
    if initial not in INITIAL_CHOICES:
        raise InputError(f"initial must be 'random' or 'best', got {initial!r}")
    start = time.perf_counter()
    compiled_before = _jax.COMPILE_SECONDS[0]
    fc = find_fc_grasps(obj, model, restarts, seed, mode, max_iter_fc, first_restart)
    grasps = fc.grasps if initial == "random" else _best_completions(obj, model, fc)
    compile_1 = _jax.COMPILE_SECONDS[0] - compiled_before
    middle = time.perf_counter()
    opt = optimize(obj, model, grasps, strategy, max_iter_opt)
    end = time.perf_counter()
    compile_s = _jax.COMPILE_SECONDS[0] - compiled_before
    timing = {"compile_s": compile_s, "alg1_s": middle - start - compile_1,
              "alg2_s": end - middle - (compile_s - compile_1), "total_s": end - start}
    settings = {"seed": int(seed), "strategy": strategy, "mode": mode, "initial": initial,
                "max_iter_fc": int(max_iter_fc), "max_iter_opt": int(max_iter_opt),
                "first_restart": int(first_restart)}
    return SynthesisResult(obj, model, fc, opt, grasps, timing, int(first_restart), settings)


def _best_completions(obj, model, fc):
    grasps = fc.grasps.copy()
    for r in np.flatnonzero(fc.found):
        options = np.column_stack([np.repeat(fc.bases[r][None], len(fc.completions[r]), 0),
                                   fc.completions[r]])
        grasps[r] = options[np.argmax(grasp_qualities(obj, model, options))]
    return grasps
