"""The contact-region guarantee on every object x contact model x ratio, not just the suite's.

    python scripts/regions_guarantee.py

tests/test_regions.py checks the knight and the box with all five models, and each YCB scan with
the frictionless model and one frictional one, to keep the suite under 10 minutes. This runs the
whole product (5 objects x {7:0, 3:0.2, 3:0.5, 4:0.2, 4:0.5} x ratios 0.25, 0.5, 0.75, about two
minutes) with the same helpers and the same independent Qhull reference, and fails if any pick of
one point per region falls short of q_min by more than 1e-9 relative. CI runs it.
"""

import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests"))

import numpy as np  # noqa: E402
import test_regions as T  # noqa: E402

import jaxgrasp as jg  # noqa: E402

objects = {n: T.load(n) for n in ("knight", "box", "011_banana", "025_mug", "003_cracker_box")}
worst = -np.inf
count = 0
start = time.perf_counter()
for name, obj in objects.items():
    for model in [T.FRICTIONLESS, *T.FRICTIONAL]:
        e = T.edges(obj, model)
        grasp = T.fc_grasps(obj, model, 1, seed=3)
        rng = np.random.default_rng(0)
        for ratio in T.RATIOS:
            reg = jg.contact_regions(obj, model, grasp, ratio=ratio)
            assert reg.status[0] == "ok"
            picks = T.picks(reg.regions[0], rng)
            w = T.worst_shortfall(obj, e, picks, reg.q_min[0])
            worst = max(worst, w)
            count += len(picks)
            print(
                f"{name} {model.fingers}:{model.mu:g} ratio {ratio}: {len(picks)} picks, "
                f"worst shortfall {w:.3g}",
                flush=True,
            )
print(
    f"{count} picks in all, worst (q_min - Q) / q_min = {worst:.3g} (must be <= 1e-9); "
    f"{time.perf_counter() - start:.0f} s"
)
sys.exit(0 if worst <= T.QRTOL else 1)
