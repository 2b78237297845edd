"""The best completion of a frictional S (`--initial best`) with a hull for few completions.

All completions of one S share its n-1 contacts, so one hull bounds the others: for any unit
direction u, the largest ball B(0, q) inside CH(S ∪ c) gives q <= h(u) = max(h_S(u), h_c(u)),
the supports of S's and c's wrenches along u. The completions are taken in order of that bound,
highest first; each hull's CUTS_PER_HULL nearest facets become directions that lower the
bounds of the rest, and a completion whose bound is below the best quality found (by more than
CUT_RTOL, far outside rounding) cannot be the best and gets no hull. On the knight (20 restarts)
that left 165 hulls of 2,849 completions with 4 fingers (0.27 s against 4.06), 384 of 3,597
with 3 (0.30 against 2.68).
"""

from __future__ import annotations

import numpy as np

from jaxgrasp._src.contact import point_wrenches
from jaxgrasp._src.hull import ball_radius, quality_hull
from jaxgrasp._src.sizes import CUTS_PER_HULL
from jaxgrasp._src.tolerances import CUT_RTOL


def best_completion(obj, model, base, completions) -> int:
    """The index in `completions` of the first completion of S = `base` whose grasp has the
    greatest largest-ball quality: np.argmax over every completion's jg.quality, bit for bit.
    A quality is never below 0, so a bound under 0 counts as 0 and nothing is cut while the best
    found is 0."""
    from jaxgrasp._src.alg2_hull import _supports  # (numba: imported where it is used)

    rest = point_wrenches(obj, model, base).reshape(-1, 6)
    wrenches = point_wrenches(obj, model, completions)  # (C, m, 6)
    bound = np.full(len(completions), np.inf)
    quality = np.full(len(completions), -np.inf)  # -inf: no hull (cut, or not reached)
    open_ = np.ones(len(completions), bool)
    best = 0.0
    while True:
        # max(bound, 0) < best (1 - CUT_RTOL): the completion's quality is below the best found
        left = np.flatnonzero(open_ & (np.maximum(bound, 0.0) >= best * (1.0 - CUT_RTOL)))
        if len(left) == 0:
            break
        c = left[np.argmax(bound[left])]  # the highest bound; among equal ones the first
        h = quality_hull(np.vstack([rest, wrenches[c]]))
        quality[c], open_[c] = ball_radius(h), False
        best = max(best, quality[c])
        if h is None:
            continue
        eq = h.equations
        normals = eq[np.argsort(eq[:, -1])[-CUTS_PER_HULL:], :-1]  # offsets -d nearest 0
        supports = np.maximum((rest @ normals.T).max(axis=0), _supports(wrenches, normals))
        bound = np.minimum(bound, supports.min(axis=1))
    return int(np.flatnonzero(quality == quality.max())[0])
