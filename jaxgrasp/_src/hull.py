"""Host-side convex hulls of wrench sets (SciPy's Qhull), where a hull is really needed.

Qhull writes each facet as a unit normal e and an offset d with e·x + d <= 0 inside, so the
distance from the origin to a facet is -d when the origin is inside.
"""

from __future__ import annotations

import typing

import numpy as np

# (SciPy: imported in the functions that use it, as importing it takes 0.3-0.5 s of a command.)
from jaxgrasp._src.tolerances import FC_TOL, ORIGIN_FACET_TOL, RANK_RTOL, SUPPORT_TOL


def rank(vectors) -> int:
    """Numerical rank of (k, d) vectors."""
    if len(vectors) == 0:
        return 0
    s = np.linalg.svd(vectors, compute_uv=False)
    return int(np.sum(s > RANK_RTOL * s[0]))


def spans_r6(wrenches) -> bool:
    """True when the (k, 6) wrenches span R^6, the first condition for force closure."""
    return rank(wrenches) == 6


def hull(points):
    """Qhull of (k, d) points, or None when they are not full-dimensional.

    A plain Qhull run first; joggled input ("QJ") when Qhull gives up on a nearly flat set, which
    moves the answer by about 1e-11 relative.
    """
    from scipy.spatial import ConvexHull, QhullError

    if rank(points - points.mean(axis=0)) < points.shape[1]:
        return None
    for options in (None, "QJ"):
        try:
            return ConvexHull(points, qhull_options=options)
        except QhullError:
            continue
    return None


class Facets(typing.NamedTuple):
    """What is read of a hull here: (F, d + 1) facet equations and (F, d) simplices (point
    indices), as ConvexHull names them."""

    equations: np.ndarray
    simplices: np.ndarray


def _unmerged(points):
    """Qhull of (k, d) points without pre-merging ("Q0"), as Facets.

    SciPy's ConvexHull also computes the hull's volume and area, which nothing here reads:
    0.30 of its 2.23 ms on 32 wrenches in 6-D, 0.16 of 1.03 on 24. So its Qhull wrapper is
    called as ConvexHull calls it (the same run: the same facets, bit for bit), and
    ConvexHull itself where that private class is not what this SciPy has."""
    from scipy.spatial import ConvexHull

    points = np.ascontiguousarray(points, dtype=np.float64)
    try:
        from scipy.spatial._qhull import _Qhull

        qhull = _Qhull(b"i", points, b"Q0", required_options=b"Qt")
    except (ImportError, AttributeError, TypeError):
        return ConvexHull(points, qhull_options="Q0")
    try:
        simplices, _, equations, _, _ = qhull.get_simplex_facet_array()
    finally:
        qhull.close()
    return Facets(equations, simplices)


def quality_hull(points):
    """The hull that grasp qualities come from: Qhull without pre-merging ("Q0", about 3.5x
    faster in 6-D than the default's exact merges), kept only when every facet is a supporting
    hyperplane of the points (no point more than SUPPORT_TOL outside). Any supporting hyperplane
    is at least the largest-ball radius away, and the facets close up around the points, so
    their nearest is the radius to rounding; otherwise (a precision error, or a facet the
    points cross) the merged hull decides. None when the points are not full-dimensional."""
    from scipy.spatial import QhullError

    points = np.asarray(points, dtype=np.float64)
    try:
        h = _unmerged(points)
    except (QhullError, ValueError):  # flat input among others: hull() says None
        return hull(points)
    eq = h.equations
    # (facets, points) as the facet-major product: a facet's normal is a strided row of eq, and
    # points @ eq[:, :-1].T took 0.28 ms on 32 wrenches and 1,000 facets, this 0.12
    if np.max(eq[:, :-1] @ points.T + eq[:, -1:]) > SUPPORT_TOL:
        return hull(points)
    # hull()'s rank test, only where it can matter: points that fail it lie within 2e-9 of a
    # hyperplane (their smallest singular value is under RANK_RTOL of the largest, itself under
    # 16 for wrench sets), so their radius is below 1e-8 whenever the origin is inside.
    if -np.max(eq[:, -1]) < 1e-8 and rank(points - points.mean(axis=0)) < points.shape[1]:
        return None
    return h


def largest_ball(wrenches) -> float:
    """Largest-ball quality of CH(wrenches): distance from the origin to the nearest facet.

    Args:
      wrenches: (k, 6) primitive wrenches of one grasp.
    Returns:
      The radius, or 0.0 when the origin is not strictly inside the hull.
    """
    return ball_radius(quality_hull(wrenches))


def ball_radius(h) -> float:
    """largest_ball from a grasp's hull (None: not full-dimensional, 0.0)."""
    if h is None:
        return 0.0
    q = float(-np.max(h.equations[:, -1]))
    return q if q > FC_TOL else 0.0


def estimate_hull(wrenches):
    """A Qhull run without pre-merging ("Q0"), cheaper than hull, or None if it fails.

    Unchecked, so it only gives directions (any unit vector bounds a quality from above); the
    qualities come from quality_hull, which checks the same run.
    """
    from scipy.spatial import QhullError

    try:
        return _unmerged(wrenches)
    except (QhullError, ValueError):
        return None


def cone_facets(wrenches):
    """The facets of cone(S): the facets of CH(S ∪ {O}) through the origin.

    Two frictional contacts span only a hyperplane H0 of R^6 (their force subspaces share the
    line through both points), so cone(S) may be five-dimensional: its facets are then found
    inside H0.

    Args:
      wrenches: (k, 6) the set S.
    Returns:
      (normals, u), or None when S spans less than a hyperplane (C2 is empty).
      normals: (F, 6) unit, each facet once, pointing away from S (a_f·s <= 0 for s in S),
        lying in span(S): a wrench w of span(S) is in C2 = -int cone(S) when a_f·w > 0 for
        every f. (0, 6) when the origin is inside the hull of S, where every wrench is in C2.
      u: None when S spans R^6, else (6,) the unit normal of H0.
    """
    s = np.asarray(wrenches, dtype=np.float64)
    r = rank(s)
    if r < 5:
        return None
    if r == 6:
        basis, u = np.eye(6), None
    else:
        _, _, vt = np.linalg.svd(s)
        basis, u = vt[:5].T, vt[5]  # (6, 5) orthonormal basis of span(S)
    local = s @ basis
    h = hull(np.vstack([local, np.zeros((1, local.shape[1]))]))
    if h is None:
        return None
    normals = h.equations[np.abs(h.equations[:, -1]) < ORIGIN_FACET_TOL, :-1]
    # Qhull's triangulated output repeats a non-simplicial facet's equation for each of its
    # simplices, bit for bit: 59 % of the rows on the YCB drill with four fingers, 64 % on the
    # knight, 39 % with three. A repeat changes no classification (each is a minimum or a
    # maximum over the facets), so each is kept once, in Qhull's order.
    normals = normals[np.sort(np.unique(normals, axis=0, return_index=True)[1])]
    return np.ascontiguousarray(normals @ basis.T), u


def closest_facet(h, edges: int):
    """The facet F_Q of a grasp's hull nearest the origin, and the contacts it touches.

    Qhull triangulates non-simplicial facets; every piece on the same hyperplane belongs to F_Q.

    Args:
      h: the hull (Facets or ConvexHull) of a grasp's (n*m, 6) wrenches, rows ordered
        contact-major.
      edges: wrenches per contact (m).
    Returns:
      (equation (7,), contacts): F_Q's hyperplane and the sorted positions in the grasp of the
      contacts contributing a vertex to it.
    """
    eq = h.equations
    f = int(np.argmax(eq[:, -1]))
    same = np.all(np.abs(eq - eq[f]) < ORIGIN_FACET_TOL, axis=1)
    vertices = np.unique(h.simplices[same])
    return eq[f], np.unique(vertices // edges)
