"""The batched driver: Algorithm 1, then Algorithm 2 from one of each restart's FC grasps."""

from __future__ import annotations

import time

import numpy as np

from jaxgrasp._src import alg2, batching, compilation
from jaxgrasp._src.alg1 import fc_possible_cached, find_fc_grasps
from jaxgrasp._src.alg2 import optimize
from jaxgrasp._src.best_completion import best_completion
from jaxgrasp._src.checks import check_choice, check_count
from jaxgrasp._src.contact import ContactModel
from jaxgrasp._src.objects import GraspObject
from jaxgrasp._src.progress import bar
from jaxgrasp._src.quality import grasp_qualities
from jaxgrasp._src.regions import check_ratio, contact_regions
from jaxgrasp._src.results import SynthesisResult, completion_grasps

INITIAL_CHOICES = ("random", "best")


@compilation.x64
def synthesize(
    obj: GraspObject,
    model: ContactModel,
    *,
    restarts: int = 64,
    seed: int = 0,
    initial: str = "random",
    strategy: str = "best",
    mode: str = "any",
    max_iter_fc: int = 1000,
    max_iter_opt: int = 200,
    first_restart: int = 0,
    regions: tuple[float, ...] = (),
    progress: bool = False,
) -> SynthesisResult:
    """Algorithm 1, then Algorithm 2 from one of each restart's FC grasps.

    Args:
      obj: a GraspObject; model: a ContactModel.
      restarts, seed, mode, first_restart: as find_fc_grasps (restart i is the same alone, in a
        batch or in chunks); max_iter_fc: its max_iter.
      initial: the completion Algorithm 2 starts from: "random" (a seeded choice, that of
        find_fc_grasps) or "best" (the highest quality).
      strategy: as optimize; max_iter_opt: its max_iter.
      regions: ratios q_min / Q: the contact regions of every final grasp at each
        (contact_regions), in result.regions and in each run of the result file.
      progress: show a bar of restarts done on stderr (each algorithm in turn) while it runs.
    Returns:
      SynthesisResult.

    Examples:
      >>> import jaxgrasp as jg
      >>> res = jg.synthesize(jg.load_object("knight"), jg.ContactModel(7), restarts=4)
      >>> bool(res.fc.found.all())
      True
    """
    check_choice(initial, "initial", INITIAL_CHOICES)
    ratios = tuple(regions)
    for ratio in ratios:  # bad input fails before the work, not after it
        check_ratio(ratio)
    restarts = check_count(restarts, "restarts")
    start = time.perf_counter()
    compiled_before = compilation.compile_seconds()
    # Seven fingers' Algorithm 2 and quality kernels load beside Algorithm 1, where it can find
    # a grasp at all; frictional Algorithms 1 and 2 run on helper processes, started now
    # (Algorithm 1 takes them as soon as they are up).
    if model.simplex and fc_possible_cached(obj, model):
        alg2.prefetch(obj, model, strategy, max_iter_opt)
    with batching.helpers_ahead(0 if model.simplex else restarts):
        with bar("Algorithm 1", restarts, progress):
            fc = find_fc_grasps(
                obj,
                model,
                restarts=restarts,
                seed=seed,
                mode=mode,
                max_iter=max_iter_fc,
                first_restart=first_restart,
            )
        grasps = fc.grasps if initial == "random" else _best_completions(obj, model, fc)
        compile_1 = compilation.compile_seconds() - compiled_before
        middle = time.perf_counter()
        with bar("Algorithm 2", int(fc.found.sum()), progress):
            opt = optimize(obj, model, grasps, strategy=strategy, max_iter=max_iter_opt)
    end = time.perf_counter()
    compile_2 = compilation.compile_seconds() - compiled_before
    found_grasps = np.where(fc.found[:, None], opt.grasps, -1)
    found_regions = tuple(
        contact_regions(obj, model, found_grasps, ratio=ratio, progress=progress)
        for ratio in ratios
    )
    after = time.perf_counter()
    compile_s = compilation.compile_seconds() - compiled_before
    timing = {
        "compile_s": compile_s,
        "alg1_s": middle - start - compile_1,
        "alg2_s": end - middle - (compile_2 - compile_1),
        "total_s": after - start,
    }
    if ratios:
        timing["regions_s"] = after - end - (compile_s - compile_2)
    settings = {
        "seed": int(seed),
        "strategy": strategy,
        "mode": mode,
        "initial": initial,
        "max_iter_fc": int(max_iter_fc),
        "max_iter_opt": int(max_iter_opt),
        "first_restart": int(first_restart),
        "regions": list(ratios),
    }
    return SynthesisResult(
        obj, model, fc, opt, grasps, timing, int(first_restart), settings, found_regions
    )


def _best_completions(obj, model, fc):
    """Each restart's best completion of its S (the first of equal qualities). Seven
    frictionless fingers: every completion's quality, all restarts' in one call (the simplex
    kernel). Frictional: best_completion, a hull for the few completions whose bound can reach
    the best (165 of 2,849 on the knight with 4 fingers), the restarts spread over the threads."""
    grasps = fc.grasps.copy()
    found = np.flatnonzero(fc.found)
    if len(found) == 0:
        return grasps
    if model.simplex:
        options = [completion_grasps(fc.bases[r], fc.completions[r]) for r in found]
        qualities = grasp_qualities(obj, model, np.concatenate(options))
        ends = np.cumsum([len(o) for o in options])[:-1]
        picks = [int(np.argmax(q)) for q in np.split(qualities, ends)]
    else:
        picks = batching.thread_map(
            lambda r: best_completion(obj, model, fc.bases[r], fc.completions[r]), found
        )
    for r, pick in zip(found, picks):
        grasps[r] = completion_grasps(fc.bases[r], fc.completions[r][pick : pick + 1])[0]
    return grasps
