"""Algorithm 2 for hulls that are not simplices: frictional contacts, or more than seven.

A candidate (replace contact j of F_Q by point c) changes m wrenches at once, so its hull must
be recomputed. A cheap bound prunes most of them: the largest ball of CH(W) fits under every
supporting hyperplane, so Q(W) <= h_W(u) = max_{w in W} u·w for any unit u. With each point's
support on a few hundred directions precomputed in one product, a candidate's bound is
min_u max(h_rest_j(u), h_c(u)). Candidates are tried in order of their bound, and Qhull runs only
while a bound can still beat the best exact quality found.
"""

from __future__ import annotations

import numpy as np

from jaxgrasp._tolerances import CLASSIFY_TOL, IMPROVE_RTOL
from jaxgrasp.hull import closest_facet, hull, largest_ball


def _directions(table, grasp, facet_contacts, current_hull):
    """Unit directions for the bound: the current hull's facet normals and those of the hull
    without each contact of F_Q (the facets a candidate must push out to win). All of them:
    keeping only the nearest facets loosens the bound enough to cost 30x more exact hulls."""
    normals = [current_hull.equations[:, :6]]
    for j in facet_contacts:
        rest = hull(np.delete(table[grasp], j, axis=0).reshape(-1, 6))
        if rest is not None:
            normals.append(rest.equations[:, :6])
    # The hull without contact j keeps every facet of the current hull that avoids j's wrenches,
    # and Qhull's triangulation repeats the normal of a non-simplicial facet: drop repeats.
    normals = np.concatenate(normals)
    _, first = np.unique(np.round(normals, 9), axis=0, return_index=True)
    return normals[np.sort(first)]


def candidate_bounds(support, grasp, facet_contacts, candidates):
    """Upper bounds on candidate qualities.

    Args:
      support: (P, U) support of each point's wrenches on U unit directions.
      grasp: (n,) rows of support for the grasp's contacts; facet_contacts: (J,) positions in
        the grasp that may be replaced.
      candidates: (C,) rows of support for the candidate points.
    Returns:
      (C, J) bound on the quality of the grasp with grasp[facet_contacts[j]] replaced by
      candidates[c].
    """
    own = support[grasp]                                           # (n, U)
    bounds = np.empty((len(candidates), len(facet_contacts)))
    for col, j in enumerate(facet_contacts):
        rest = np.max(np.delete(own, j, axis=0), axis=0)           # (U,)
        bounds[:, col] = np.min(np.maximum(rest[None, :], support[candidates]), axis=1)
    return bounds


def hull_optimize(table, grasp, first, max_iter):
    """One restart of Algorithm 2 with exact hulls.

    Args:
      table: (N, m, 6) primitive wrenches of every point.
      grasp: (n,) initial contacts.
      first: accept the first improving candidate (in bound order) instead of the best.
      max_iter: most swaps.
    Returns:
      (grasp (n,), history (k+1,) of qualities).
    """
    n_points, m, _ = table.shape
    grasp = np.array(grasp)
    quality = largest_ball(table[grasp].reshape(-1, 6))
    history = [quality]
    while quality > 0 and len(history) <= max_iter:
        current = hull(table[grasp].reshape(-1, 6))
        plane, facet_contacts = closest_facet(current, m)
        beyond = np.max(table @ plane[:6] + plane[6], axis=1) > CLASSIFY_TOL   # Ω_C
        beyond[grasp] = False
        candidates = np.flatnonzero(beyond)
        if len(candidates) == 0:
            break
        directions = _directions(table, grasp, facet_contacts, current)
        rows = np.concatenate([grasp, candidates])
        support = np.max(table[rows] @ directions.T, axis=1)                    # (n + C, U)
        n = len(grasp)
        bounds = candidate_bounds(support, np.arange(n), facet_contacts, np.arange(n, len(rows)))
        threshold = quality * (1 + IMPROVE_RTOL)
        best_q, best = threshold, None
        for flat in np.argsort(-bounds, axis=None, kind="stable"):
            c, col = divmod(int(flat), len(facet_contacts))
            if bounds[c, col] <= best_q:
                break                          # no remaining bound can win
            trial = grasp.copy()
            trial[facet_contacts[col]] = candidates[c]
            q = largest_ball(table[trial].reshape(-1, 6))
            if q > best_q:
                best_q, best = q, trial
                if first:
                    break
        if best is None:
            break
        grasp, quality = best, best_q
        history.append(quality)
    return grasp, np.array(history)
