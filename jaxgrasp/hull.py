"""Host-side convex hulls of wrench sets (SciPy's Qhull), where a hull is really needed.

Qhull writes each facet as a unit normal e and an offset d with e·x + d <= 0 inside, so the
distance from the origin to a facet is -d when the origin is inside.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from jaxgrasp._tolerances import FC_TOL, ORIGIN_FACET_TOL, RANK_RTOL


def spans_r6(wrenches) -> bool:
    """True when the (k, 6) wrenches span R^6, the first condition for force closure."""
    if wrenches.shape[0] < 6:
        return False
    s = np.linalg.svd(wrenches, compute_uv=False)
    return bool(s[5] > RANK_RTOL * s[0])


def hull(points):
    """Qhull of (k, 6) points, or None when they are not full-dimensional.

    A plain Qhull run first; joggled input ("QJ") when Qhull gives up on a nearly flat set, which
    moves the answer by about 1e-11 relative.
    """
    if not spans_r6(points - points.mean(axis=0)):
        return None
    for options in (None, "QJ"):
        try:
            return ConvexHull(points, qhull_options=options)
        except QhullError:
            continue
    return None


def largest_ball(wrenches) -> float:
    """Largest-ball quality of CH(wrenches): distance from the origin to the nearest facet.

    Args:
      wrenches: (k, 6) primitive wrenches of one grasp.
    Returns:
      The radius, or 0.0 when the origin is not strictly inside the hull.
    """
    h = hull(np.asarray(wrenches, dtype=np.float64))
    if h is None:
        return 0.0
    q = float(-np.max(h.equations[:, -1]))
    return q if q > FC_TOL else 0.0


def cone_facet_normals(wrenches):
    """Facet normals of cone(S) = the facets of CH(S ∪ {O}) through the origin.

    Args:
      wrenches: (k, 6) the set S.
    Returns:
      (F, 6) unit normals a_f pointing away from S (a_f·s <= 0 for every s in S): a wrench w is in
      the opposite cone C2 when a_f·w > 0 for every f. An empty (0, 6) array when the origin is
      inside CH(S), so every wrench is in C2. None when S does not span R^6 (C2 is empty).
    """
    s = np.asarray(wrenches, dtype=np.float64)
    if not spans_r6(s):
        return None
    h = hull(np.vstack([s, np.zeros((1, 6))]))
    if h is None:
        return None
    through_origin = np.abs(h.equations[:, -1]) < ORIGIN_FACET_TOL
    return np.ascontiguousarray(h.equations[through_origin, :6])


def closest_facet(h, m):
    """The facet F_Q of a grasp's hull nearest the origin, and the contacts it touches.

    Qhull triangulates non-simplicial facets; every piece on the same hyperplane belongs to F_Q.

    Args:
      h: the ConvexHull of a grasp's (n*m, 6) wrenches, rows ordered contact-major.
      m: wrenches per contact.
    Returns:
      (equation (7,), contacts): F_Q's hyperplane and the sorted positions in the grasp of the
      contacts contributing a vertex to it.
    """
    eq = h.equations
    f = int(np.argmax(eq[:, -1]))
    same = np.all(np.abs(eq - eq[f]) < ORIGIN_FACET_TOL, axis=1)
    vertices = np.unique(h.simplices[same])
    return eq[f], np.unique(vertices // m)
