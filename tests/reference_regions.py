"""Independent NumPy/SciPy reference for independent contact regions (Roa & Suárez's primitive
search zones) and the neighbour graphs they grow over.

Nothing here imports jaxgrasp, and it was written without reading the library's kernels. It is the
plain way: Qhull (scipy.spatial.ConvexHull, default options) for the facets of CH(W), a Python loop
over surface points and zones, a breadth-first search (collections.deque) for connectivity, and
neighbour graphs built from a dict (mesh) or a k-d tree (point cloud). Wrenches follow reference.py:
w = (e, (p - c) x e / rho), normals point into the object, contact-major rows.
"""

from __future__ import annotations

from collections import defaultdict, deque

import numpy as np
from reference import INSIDE_ATOL, contact_wrenches, ref_wrenches
from scipy.spatial import ConvexHull, QhullError, cKDTree


def ref_mesh_neighbours(faces):
    """Triangle adjacency by shared vertex: triangles s != t are neighbours when they have at least
    one vertex index in common. Built from a dict vertex -> triangles using it.

    Args:
      faces: (F, 3) int vertex indices.

    Returns:
      list of F sets of triangle indices (a triangle is never its own neighbour).
    """
    faces = np.asarray(faces)
    assert faces.ndim == 2 and faces.shape[1] == 3, faces.shape
    users = defaultdict(list)
    for t, tri in enumerate(faces.tolist()):
        for v in tri:
            users[v].append(t)
    nbrs = [set() for _ in range(len(faces))]
    for ts in users.values():
        for t in ts:
            nbrs[t].update(ts)
    for t, s in enumerate(nbrs):
        s.discard(t)
    return nbrs


def ref_knn_neighbours(points, k):
    """Symmetrised k-nearest-neighbour graph: i and j are neighbours when j is among the k nearest
    other points of i, or i among those of j (cKDTree query of k + 1, the point itself dropped).

    Args:
      points: (N, 3); k: int, 1 <= k < N.

    Returns:
      list of N sets of point indices.
    """
    points = np.asarray(points, float)
    N = len(points)
    assert points.ndim == 2 and 1 <= k < N, (points.shape, k)
    _, idx = cKDTree(points).query(points, k=k + 1)
    nbrs = [set() for _ in range(N)]
    for i in range(N):
        others = [int(j) for j in idx[i] if j != i][:k]
        for j in others:
            nbrs[i].add(j)
            nbrs[j].add(i)
    return nbrs


def _hull(W):
    """ConvexHull of W (k, 6), or None when W is not full-rank or Qhull fails."""
    if W.shape[0] < 7 or np.linalg.matrix_rank(W) < 6 or np.linalg.matrix_rank(W - W.mean(0)) < 6:
        return None
    try:
        return ConvexHull(W)
    except (QhullError, ValueError):
        return None


def ref_contact_regions(
    points,
    normals,
    center,
    rho,
    grasp,
    neighbours,
    *,
    mu=0.0,
    m=8,
    q_min=None,
    ratio=None,
    task=None,
    connected=True,
    edges=None,
):
    """Independent contact regions of a force-closure grasp.

    H = CH(W) of the grasp's primitive wrenches W (n * m', 6); facet h of Qhull's triangulation has
    unit outward normal a_h and offset e_h = -d_h; Q = min_h e_h. Every hull vertex v gets the zone
    S_v = {w : a_h . w >= t_h for every facet h incident to v}, with t_h = q_min (given, or ratio *
    Q) or, for a task T (K, 6), t_h = max_t a_h . t. A point qualifies for contact i when every zone
    of contact i's hull vertices holds at least one of the point's primitive wrenches. R_i is the
    connected component (BFS over `neighbours`) of contact i's own point among its qualifying points
    (empty if that point does not qualify, possible only for a task outside H), or every qualifying
    point when connected=False. Margin: distance from contact i's point to the nearest point not in
    R_i (inf when R_i is everything).

    edges: (N, m, 3) the cone edges of every point, when the library's (checked against the cone
    convention by reference.ref_cone_edges_ok) are to be used; default reference.ref_cone_edges,
    whose tangent basis differs, so its linearised cones are rotated and its hulls differ.

    Returns:
      dict fc=True, quality, q_min (None for a task), regions (n sorted int arrays), margin (n,),
      unconstrained (n,) bool (contact without hull vertex); or {'fc': False}.
    """
    points = np.asarray(points, float)
    normals = np.asarray(normals, float)
    grasp = np.asarray(grasp, int)
    N = len(points)
    assert points.shape == (N, 3) and normals.shape == (N, 3), (points.shape, normals.shape)
    assert grasp.ndim == 1 and np.all((grasp >= 0) & (grasp < N)), grasp
    assert len(neighbours) == N, len(neighbours)
    assert sum(x is not None for x in (q_min, ratio, task)) == 1, "give one of q_min, ratio, task"
    if edges is None:
        allw = contact_wrenches(points, normals, center, rho, mu, m)  # (N, m', 6)
    else:
        edges = np.asarray(edges, float)
        assert edges.shape[0] == N and edges.shape[2] == 3, edges.shape
        allw = ref_wrenches(points, edges, center, rho).reshape(N, edges.shape[1], 6)
    mm = allw.shape[1]
    n = len(grasp)
    W = allw[grasp].reshape(n * mm, 6)
    hull = _hull(W)
    if hull is None:
        return {"fc": False}
    a, e = hull.equations[:, :6], -hull.equations[:, 6]
    Q = float(e.min())
    if not Q > INSIDE_ATOL:
        return {"fc": False}
    if task is not None:
        T = np.asarray(task, float).reshape(-1, 6)
        thr = (a @ T.T).max(axis=1)
        q_used = None
    else:
        q_used = float(ratio) * Q if ratio is not None else float(q_min)
        assert 0 < q_used < Q, (q_used, Q)
        thr = np.full(len(e), q_used)
    incident = defaultdict(list)  # hull vertex -> facets containing it
    for h, simplex in enumerate(hull.simplices):
        for v in simplex:
            incident[int(v)].append(h)
    zones = [[] for _ in range(n)]  # per contact: (A_v (k, 6), t_v (k,)) of each of its vertices
    for v in hull.vertices:
        hs = incident[int(v)]
        zones[int(v) // mm].append((a[hs], thr[hs]))
    unconstrained = np.array([not z for z in zones])

    def qualifies(p, i):
        wp = allw[p]  # (m', 6)
        for A, t in zones[i]:
            if not np.any(np.all(A @ wp.T >= t[:, None], axis=0)):
                return False
        return True

    regions, margin = [], np.empty(n)
    for i in range(n):
        ok = np.array([qualifies(p, i) for p in range(N)])
        if not connected:
            reg = np.nonzero(ok)[0]
        elif not ok[grasp[i]]:
            reg = np.zeros(0, int)
        else:
            seen = {int(grasp[i])}
            queue = deque(seen)
            while queue:
                p = queue.popleft()
                for r in neighbours[p]:
                    if ok[r] and r not in seen:
                        seen.add(r)
                        queue.append(r)
            reg = np.array(sorted(seen), int)
        regions.append(reg)
        outside = np.setdiff1d(np.arange(N), reg)
        margin[i] = (
            np.linalg.norm(points[outside] - points[grasp[i]], axis=1).min()
            if outside.size
            else np.inf
        )
    return {
        "fc": True,
        "quality": Q,
        "q_min": q_used,
        "regions": regions,
        "margin": margin,
        "unconstrained": unconstrained,
    }
