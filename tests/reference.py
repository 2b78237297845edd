"""Independent NumPy/SciPy reference for the grasp computations of jaxgrasp.

Nothing here imports jaxgrasp. The reference is deliberately plain: Qhull (scipy.spatial.ConvexHull)
for the largest-ball quality and the facets of CH(W), an LP (scipy.optimize.linprog, HiGHS) for
force closure, and brute force for the neighbourhood of Algorithm 2 (Roa & Suárez 2007). Conventions
follow ALGORITHMS.md: wrenches w = (f, (p - c) x f / rho) in R^6, normals point into the object.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

import numpy as np
from scipy.optimize import linprog
from scipy.spatial import ConvexHull, QhullError

# The knight file itself, read from the repository (not through the library).
KNIGHT_STL = Path(__file__).resolve().parents[1] / "jaxgrasp" / "data" / "knight_4750.stl"

RANK_RTOL = 1e-10  # singular values below RANK_RTOL * s_max count as zero
INSIDE_ATOL = 1e-12  # the origin is strictly inside when every facet is farther than this
ON_FACET_ATOL = 1e-9  # |a . w + b| below this (times the wrench scale): w lies on the facet


# ----------------------------------------------------------------------------------------- wrenches
def ref_wrenches(points, edges, center, rho):
    """Primitive wrenches of a grasp.

    Args:
      points: (n, 3) contact positions, object frame.
      edges: (n, m, 3) unit force directions at each contact (m = 1: the inward normal).
      center: (3,) torque origin.
      rho: torque scale (> 0).

    Returns:
      (n * m, 6) wrenches (e, (p - c) x e / rho), contact-major: row i * m + j is edge j of
      contact i.
    """
    points = np.asarray(points, float)
    edges = np.asarray(edges, float)
    n, m, _ = edges.shape
    r = np.broadcast_to((points - np.asarray(center, float))[:, None, :], edges.shape)
    torque = np.cross(r, edges) / float(rho)
    return np.concatenate([edges, torque], axis=-1).reshape(n * m, 6)


def contact_wrenches(points, normals, center, rho, mu=0.0, m=8):
    """Primitive wrenches of every surface point with a reference cone (for brute-force searches).

    Args:
      points: (N, 3); normals: (N, 3) inward unit; center: (3,); rho: float.
      mu: friction coefficient (0: frictionless, one wrench per point); m: cone edges when mu > 0.

    Returns:
      (N, m', 6) with m' = 1 if mu == 0 else m.
    """
    edges = ref_cone_edges(normals, mu, m)
    N, mm, _ = edges.shape
    return ref_wrenches(points, edges, center, rho).reshape(N, mm, 6)


def ref_cone_edges(normals, mu, m):
    """Evenly spaced unit edges of the linearised friction cone (any tangent basis).

    Args:
      normals: (N, 3) inward unit normals.  mu: friction coefficient.  m: number of edges.

    Returns:
      (N, m, 3) edges normalise(n + mu (cos t_j t1 + sin t_j t2)), t_j = 2 pi j / m;
      (N, 1, 3) if mu == 0.
    """
    normals = np.asarray(normals, float)
    if mu == 0:
        return normals[:, None, :].copy()
    t1, t2 = _tangent_basis(normals)
    th = 2 * np.pi * np.arange(m) / m
    e = normals[:, None, :] + mu * (
        np.cos(th)[None, :, None] * t1[:, None, :] + np.sin(th)[None, :, None] * t2[:, None, :]
    )
    return e / np.linalg.norm(e, axis=-1, keepdims=True)


def _tangent_basis(normals):
    """(N, 3) unit normals -> two (N, 3) unit tangents with (t1, t2, n) orthonormal."""
    ref = np.where(np.abs(normals[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])
    t1 = np.cross(normals, ref)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    return t1, np.cross(normals, t1)


def _cone_edge_errors(normals, edges, mu):
    """Worst deviations of edges (k, m, 3) from the cone convention about normals (k, 3).

    Returns dict: 'unit' (max ||e| - 1|), 'angle' (max |angle(e, n) - atan(mu)|), 'spacing' (max
    deviation of the signed angle between consecutive edges about n from +-2 pi / m, with one sign
    per contact), 'm1' (0 when mu == 0 and m == 1, else inf for mu == 0).
    """
    normals = np.asarray(normals, float)
    edges = np.asarray(edges, float)
    k, m, _ = edges.shape
    out = {"unit": float(np.max(np.abs(np.linalg.norm(edges, axis=-1) - 1.0)))}
    en = edges / np.linalg.norm(edges, axis=-1, keepdims=True)
    cosang = np.einsum("kmi,ki->km", en, normals)
    sinang = np.linalg.norm(np.cross(en, normals[:, None, :]), axis=-1)
    out["angle"] = float(np.max(np.abs(np.arctan2(sinang, cosang) - np.arctan(mu))))
    if mu == 0:
        out["m1"] = 0.0 if m == 1 else np.inf
        out["spacing"] = 0.0
        return out
    out["m1"] = 0.0
    t = en - cosang[..., None] * normals[:, None, :]  # tangential parts (k, m, 3)
    t_next = np.roll(t, -1, axis=1)
    sin = np.einsum("kmi,ki->km", np.cross(t, t_next), normals)
    cos = np.einsum("kmi,kmi->km", t, t_next)
    step = np.arctan2(sin, cos)  # (k, m) signed angle about n
    sign = np.where(step[:, :1] >= 0, 1.0, -1.0)
    out["spacing"] = float(np.max(np.abs(step - sign * 2 * np.pi / m)))
    return out


def ref_cone_edges_ok(normals, edges, mu, atol=1e-9):
    """True when edges (k, m, 3) are unit, at angle atan(mu) from normals (k, 3), and evenly spaced
    about each normal (consecutive edges 2 pi / m apart, in one consistent direction). For
    mu == 0 the only edge (m = 1) must be the normal itself."""
    err = _cone_edge_errors(normals, edges, mu)
    return all(v <= atol for v in err.values())


# ------------------------------------------------------------------------------------ rank and hull
def _rank(X, rtol=RANK_RTOL):
    s = np.linalg.svd(np.asarray(X, float), compute_uv=False)
    return int(np.sum(s > rtol * max(s[0], 1e-300))) if s.size else 0


def _hull_planes(W):
    """Facet hyperplanes of CH(W), W (k, 6) full-dimensional.

    Returns (F, 7) rows (a, b) with |a| = 1 and a . w + b <= 0 for w in CH(W) (b = -distance of the
    origin to the hyperplane when the origin is inside), or None if Qhull fails. Each Qhull
    simplex's plane is recomputed from its six vertices by SVD (backward stable); degenerate
    simplices that Qhull's triangulation produces keep Qhull's own equation.
    """
    try:
        hull = ConvexHull(W)
    except (QhullError, ValueError):
        return None
    eq = hull.equations.copy()
    simp = hull.simplices
    A = np.concatenate([W[simp], np.ones(simp.shape + (1,))], axis=-1)  # (F, 6, 7): [v | 1]
    _, s, vt = np.linalg.svd(A)
    x = vt[:, -1, :]  # null vector: V a + b = 0
    a, b = x[:, :6], x[:, 6]
    nrm = np.linalg.norm(a, axis=1)
    good = (s[:, -1] > 1e-9 * s[:, 0]) & (nrm > 1e-12)
    a = a / np.where(nrm > 0, nrm, 1.0)[:, None]
    b = b / np.where(nrm > 0, nrm, 1.0)
    flip = np.einsum("fi,fi->f", a, eq[:, :6]) < 0
    a[flip], b[flip] = -a[flip], -b[flip]
    eq[good, :6], eq[good, 6] = a[good], b[good]
    return eq


def ref_quality(W, atol=INSIDE_ATOL):
    """Largest-ball quality: distance from the origin to the nearest facet of CH(W).

    Args:
      W: (k, 6) primitive wrenches.

    Returns:
      float; 0.0 if the origin is not strictly inside CH(W), if CH(W) is not 6-dimensional (SVD rank
      check of W - mean) or if Qhull fails.
    """
    W = np.asarray(W, float)
    if W.shape[0] < 7 or _rank(W - W.mean(0)) < 6 or _rank(W) < 6:
        return 0.0
    eq = _hull_planes(W)
    if eq is None:
        return 0.0
    q = float(np.min(-eq[:, 6]))
    return q if q > atol else 0.0


def ref_force_closure_lp(W):
    """Force closure by LP (no Qhull): rank(W) = 6 and some lambda >= 1 has W^T lambda = 0.

    Args:
      W: (k, 6) primitive wrenches.

    Returns:
      bool: the origin lies strictly inside CH(W).
    """
    W = np.asarray(W, float)
    k = W.shape[0]
    if k < 7 or _rank(W) < 6:
        return False
    res = linprog(np.zeros(k), A_eq=W.T, b_eq=np.zeros(6), bounds=[(1.0, None)] * k, method="highs")
    if res.status != 0:
        return False
    lam = res.x  # guard against HiGHS' feasibility tolerance: demand a small relative residual
    return bool(np.linalg.norm(W.T @ lam) <= 1e-7 * np.sum(lam) * max(1.0, np.abs(W).max()))


def ref_in_hull_lp(W, x):
    """True when x (6,) lies in CH(W), W (k, 6), by LP: lambda >= 0, sum lambda = 1,
    W^T lambda = x."""
    W = np.asarray(W, float)
    k = W.shape[0]
    A = np.vstack([W.T, np.ones((1, k))])
    res = linprog(np.zeros(k), A_eq=A, b_eq=np.r_[x, 1.0], bounds=[(0.0, None)] * k, method="highs")
    return res.status == 0


class Facet(NamedTuple):
    """A facet of CH(W): vertices (v,) int indices into W; normal (6,) unit, outward; offset float
    with normal . w + offset <= 0 on CH(W); distance = -offset (from the origin)."""

    vertices: np.ndarray
    normal: np.ndarray
    offset: float

    @property
    def distance(self):
        return -self.offset


def ref_closest_facets(W, rtol=1e-9):
    """Facets of CH(W) whose distance from the origin is within rtol of the minimum.

    Args:
      W: (k, 6) wrenches, CH(W) full-dimensional.
      rtol: relative tie tolerance.

    Returns:
      list of Facet, nearest first; vertices of a facet are all rows of W on its hyperplane (so a
      non-simplicial facet that Qhull triangulated appears once). Empty if Qhull fails.
    """
    W = np.asarray(W, float)
    eq = _hull_planes(W)
    if eq is None:
        return []
    d = -eq[:, 6]
    dmin = d.min()
    sel = np.nonzero(d <= dmin + rtol * abs(dmin) + 1e-15)[0]
    scale = max(1.0, np.abs(W).max())
    out, seen = [], set()
    for f in sel[np.argsort(d[sel])]:
        a, b = eq[f, :6], eq[f, 6]
        verts = np.nonzero(np.abs(W @ a + b) <= ON_FACET_ATOL * scale)[0]
        key = tuple(verts)
        if key not in seen:
            seen.add(key)
            out.append(Facet(verts, a.copy(), float(b)))
    return out


# ------------------------------------------------------------------------ Algorithm-2 neighbourhood
class NeighbourhoodBest(NamedTuple):
    """quality: best candidate quality (0.0 if no candidate); grasp: (n,) int achieving it, or None;
    n_candidates: number of distinct candidate grasps evaluated; current: quality of the grasp."""

    quality: float
    grasp: np.ndarray | None
    n_candidates: int
    current: float


def ref_neighbourhood_best(wrench_fn: Callable | np.ndarray, grasp, candidates, rtol=1e-9):
    """Brute force over the Algorithm-2 neighbourhood of a grasp.

    For every facet F_Q of CH(W) within rtol of the nearest (ties: the union), the candidate points
    are those of `candidates` (not in the grasp) with at least one primitive wrench strictly beyond
    F_Q's hyperplane, away from the origin; a candidate grasp replaces one contact that contributes
    a vertex to F_Q by one candidate point. Each candidate grasp is scored by ref_quality (Qhull).

    Args:
      wrench_fn: callable (k,) int -> (k, m, 6) primitive wrenches of those surface points, or an
        (N, m, 6) array of all of them.
      grasp: (n,) int contact indices.
      candidates: (K,) int surface point indices to consider (e.g. np.arange(N)).
      rtol: tie tolerance for the nearest facets.

    Returns:
      NeighbourhoodBest.
    """
    if not callable(wrench_fn):
        table = np.asarray(wrench_fn, float)
        wrench_fn = lambda idx: table[np.asarray(idx)]  # noqa: E731
    grasp = np.asarray(grasp, int)
    candidates = np.setdiff1d(np.asarray(candidates, int), grasp)
    Wg = wrench_fn(grasp)
    n, m, _ = Wg.shape
    W = Wg.reshape(n * m, 6)
    owner = np.repeat(np.arange(n), m)
    current = ref_quality(W)
    cand_w = wrench_fn(candidates)  # (K, m, 6)
    moves = set()
    for f in ref_closest_facets(W, rtol):
        beyond = candidates[np.any(cand_w @ f.normal + f.offset > 0.0, axis=1)]
        for slot in np.unique(owner[f.vertices]):
            moves.update((int(slot), int(p)) for p in beyond)
    best_q, best_g = 0.0, None
    for slot, p in sorted(moves):
        g = grasp.copy()
        g[slot] = p
        q = ref_quality(wrench_fn(g).reshape(n * m, 6))
        if best_g is None or q > best_q:
            best_q, best_g = q, g
    return NeighbourhoodBest(best_q, best_g, len(moves), current)


def ref_best_single_swap(wrench_fn, grasp, candidates):
    """Brute force over ALL single-contact replacements (any slot, any candidate point not in the
    grasp), for checking that the Algorithm-2 neighbourhood misses no improving swap.

    Returns (quality, (n,) grasp) of the best swap."""
    if not callable(wrench_fn):
        table = np.asarray(wrench_fn, float)
        wrench_fn = lambda idx: table[np.asarray(idx)]  # noqa: E731
    grasp = np.asarray(grasp, int)
    best_q, best_g = -1.0, None
    for slot in range(len(grasp)):
        for p in np.setdiff1d(np.asarray(candidates, int), grasp):
            g = grasp.copy()
            g[slot] = p
            Wg = wrench_fn(g)
            q = ref_quality(Wg.reshape(-1, 6))
            if q > best_q:
                best_q, best_g = q, g
    return best_q, best_g


# ------------------------------------------------------------------------------------- test objects
def ellipsoid_object(n=150, seed=0, axes=(1.0, 0.7, 0.45), jitter=0.05):
    """Points on a triaxial ellipsoid with analytic inward normals, centre 0.

    The points are a Fibonacci lattice on the sphere, each direction jittered by ~jitter rad at
    random (so there is no symmetry), mapped radially onto the ellipsoid; the normal is the analytic
    one at the point.

    Returns:
      points (n, 3), normals (n, 3) inward unit, center (3,) zeros.
    """
    rng = np.random.default_rng(seed)
    axes = np.asarray(axes, float)
    i = np.arange(n) + 0.5
    z = 1 - 2 * i / n
    phi = np.pi * (1 + 5**0.5) * i
    u = np.stack([np.sqrt(1 - z**2) * np.cos(phi), np.sqrt(1 - z**2) * np.sin(phi), z], axis=1)
    u += jitter * rng.normal(size=u.shape)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    p = u / np.sqrt(np.sum((u / axes) ** 2, axis=1, keepdims=True))
    g = p / axes**2  # outward gradient of sum (x_k / a_k)^2
    normals = -g / np.linalg.norm(g, axis=1, keepdims=True)
    return p, normals, np.zeros(3)


def subsample_knight(k=24):
    """Every k-th triangle of the 4750-triangle knight: centroids, inward normals (-face_normals)
    and the solid's centre of mass.

    Returns:
      points (ceil(4750 / k), 3), normals (same, 3) inward unit, center (3,).
    """
    import trimesh

    mesh = trimesh.load(str(KNIGHT_STL), force="mesh")
    pts = np.asarray(mesh.triangles_center, float)[::k]
    nrm = -np.asarray(mesh.face_normals, float)[::k]
    return pts, nrm, np.asarray(mesh.center_mass, float)


def default_torque_scale(points, center):
    """rho = max_i |p_i - c|."""
    return float(np.max(np.linalg.norm(np.asarray(points) - np.asarray(center), axis=1)))
