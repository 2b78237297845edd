"""The facets of the hull of three frictional contacts' wrenches, and of the cone they
generate, without Qhull.

Frictional Algorithm 2 bounds candidates along the facet normals of the hull of the grasp
without each contact (`alg2_hull._directions`): with four fingers, three contacts, 3m wrenches
in R^6. A contact's m wrenches w_j = o + cos θ_j a + sin θ_j b (θ_j = 2πj/m, the linearised cone
of `contact.edge_directions` mapped linearly into wrench space) are a convex m-gon in a plane. A
supporting hyperplane of the three m-gons meets each in a face: nothing, a vertex, an edge or
the whole polygon. Its part in the hyperplane spans five dimensions, which leaves three kinds
of facet in general position: an edge of each polygon (m^3 of them), a vertex of one, an edge
of another and the whole third (6 m^2), and two whole polygons (3).

Each kind is a 3x3 linear system. With c the centroid of the wrenches, write a facet as
{x : n·(x - c) = 1} and z_k = (n·o_k', n·a_k, n·b_k) (o_k' = o_k - c), so that n·(w_kj - c) =
g_j·z_k with g_j = (1, cos θ_j, sin θ_j). n ranges over R^6 and z = L n over the 6-D column space
of L = [o'; a; b] (9 x 6): N^T z = 0 for N a basis of L's left null space. A polygon's face fixes
z_k up to a few parameters: its whole self z_k = e1 (g_j·e1 = 1 for every j), an edge (e, e+1)
z_k = e1 + t (g_e x g_{e+1}), a vertex e z_k = e1 + (any vector orthogonal to g_e), a polygon
the facet misses any z_k. The three kinds have three parameters in all, and N^T z = 0 gives
them (Cramer's rule, for every candidate at once). A candidate is a facet when no wrench lies
outside it; that test is on the wrenches themselves.

The candidates are enumerated in a compiled loop (numba), in float64: each set's 3x3 systems,
the edges' signs, and its support over the wrenches, which stops at the first wrench outside.
The small dense parts (each polygon's fit, the SVD of L) are NumPy calls over every set at once.
The jitted XLA kernel it replaced gave Qhull's unique normals, rounded to nine decimals, on W2's
and W6's recorded rest hulls (241 on the knight, 263 on the YCB drill), and this loop finds the
same facets as that kernel to 1.4e-13 (400 of the knight's sets, 3 to 16 edges). An
iteration asks for the sets it has not cached, 2.7-3.1 on average: 0.13 ms for three (0.05 a
set on 8 edges), against 0.27-0.30 for the XLA kernel (four sets a call, its one compiled
shape) and 0.45 a set through Qhull (`alg2_hull._rest_directions`; timeit, in session 27's
quick sitting). The bound needs no more: any unit direction gives one, and the results are
Qhull's (tests/test_polygon_facets.py). A set not of the form above (a fit that leaves more
than rounding, or wrenches that do not span R^6) is None, and the caller asks Qhull.

`three_contact_cone_facets` does the same for cone(S) of frictional Algorithm 1 with four
fingers (its facets pass through the origin, so each kind has one parameter more, fixed up to
scale: see the comment above it): 0.32 ms a set on the YCB drill against Qhull's 2.76.

`polygon_form` writes a whole wrench table in that form, (o, a, b) of each point, for
frictional Algorithm 2's float32 first pass (`bound_loops`), and `polygon_terms` the (cos θ_e,
sin θ_e) that it and Algorithm 1's screen (`cone_screen`) write out.
"""

from __future__ import annotations

import functools
import itertools

import numba
import numpy as np

from jaxgrasp._src.tolerances import RANK_RTOL

# A wrench may lie this far (relative to the largest centred coordinate) from the plane
# o + cos θ a + sin θ b fitted to its polygon: rounding, not a polygon of another form.
FIT_RTOL = 1e-12

# Cone edges up to which the loop is used: its m^3 + 6m^2 + 3 candidates took 0.021, 0.051,
# 0.13, 0.29 and 0.96 ms a set with 4, 8, 12, 16 and 24 edges, Qhull 0.065, 0.45, 1.3, 2.7 and
# 8.4 ms (the knight's wrenches, three sets a call; session 27's quick sitting).
MAX_EDGES = 24

# Cone edges up to which polygon_form writes a table's terms out (the loops that read it are
# written out for that many).
POLYGON_TERMS = 8

# A candidate is a facet when no wrench lies more than this outside it (wrench coordinates are
# of order one); an edge's parameter may exceed 0 by this much (rounding) and still be tried.
FACET_TOL = 1e-9


def _free_parameters(m):
    """Each kind of face's free parameters in a polygon's z, as rows of _kinds' vectors: a
    whole polygon none, edge e one (g_e x g_{e+1}), vertex e two (its complement), a polygon
    missed three (the unit vectors)."""
    return {
        "F": lambda e: [],
        "E": lambda e: [e],
        "V": lambda e: [m + 2 * e, m + 2 * e + 1],
        "U": lambda e: [3 * m, 3 * m + 1, 3 * m + 2],
    }


def _candidate_faces(m, kinds):
    """Every (shape, faces) of three m-gons: each permutation of the kinds (three letters of
    _free_parameters), in sorted order, with every edge or vertex index where it has one."""
    shapes = set().union(*(itertools.permutations(kind) for kind in kinds))
    for shape in sorted(shapes):
        for faces in itertools.product(*[range(m) if s in "EV" else [0] for s in shape]):
            yield shape, faces


@functools.lru_cache(maxsize=16)
def _kinds(m):
    """Every candidate facet of three m-gons, as arrays (the kernel's constants).

    Returns:
      g: (m, 3) the rows (1, cos θ_j, sin θ_j); fit: (3, m) its pseudo-inverse, which gives a
      polygon's (o - c, a, b) from its centred wrenches; vectors: (V, 3) the free directions of
      a face's z_k: edge e's g_e x g_{e+1} (m), two spanning g_e's orthogonal complement for
      vertex e (2m: z_k stays on g_e·z = 1), and the unit vectors for a polygon the facet
      misses (3); columns: (3, K) each candidate's
      three parameters as polygon * V + vector; touched: (K, 3) 1 where the candidate's z_k
      starts at e1 (the facet meets polygon k), 0 where it is free; edges: (3, K) whether the
      parameter is an edge's.
    """
    theta = 2 * np.pi * np.arange(m) / m
    g = np.stack([np.ones(m), np.cos(theta), np.sin(theta)], axis=1)
    edge = np.cross(g, np.roll(g, -1, axis=0))
    vertex = np.linalg.svd(g[:, None, :])[2][:, 1:, :]  # (m, 2, 3): g_e's complement
    vectors = np.concatenate([edge, vertex.reshape(-1, 3), np.eye(3)])
    free = _free_parameters(m)
    columns, touched, edges = [], [], []
    for shape, faces in _candidate_faces(m, ("EEE", "VEF", "FFU")):
        column, is_edge = [], []
        for k, (s, e) in enumerate(zip(shape, faces)):
            column += [k * len(vectors) + v for v in free[s](e)]
            is_edge += [s == "E"] * len(free[s](e))
        columns.append(column)
        touched.append([s != "U" for s in shape])
        edges.append(is_edge)
    columns, edges = np.array(columns).T.copy(), np.array(edges).T.copy()
    return g, np.linalg.pinv(g), vectors, columns, np.array(touched, float), edges


@numba.njit(cache=True)
def _det(a, b, c):
    """a·(b x c) of three 3-vectors: the determinant with rows a, b, c."""
    return (
        a[0] * (b[1] * c[2] - b[2] * c[1])
        + a[1] * (b[2] * c[0] - b[0] * c[2])
        + a[2] * (b[0] * c[1] - b[1] * c[0])
    )


@numba.njit(cache=True)
def _candidate_facets(q, u, s, vt, vectors, columns, touched, edges):
    """(normals (R, K, 6), facet (R, K)) of R sets' K candidates, from each set's centred
    (3, m, 6) wrenches q and the SVD u, s, vt of its (9, 6) L = [o'; a; b] (rows polygon-major).

    For each set: N's rows (u's last three columns) and L^+ (from the first six), each free
    direction's column of N^T z and part of n, then per candidate its 3x3 system by Cramer's
    rule, the edges' signs, and its support over the wrenches, which stops at the first wrench
    outside. A candidate whose system is singular (|det| at most RANK_RTOL of the set's largest,
    as the XLA kernel before it had it) is none."""
    sets, m = q.shape[0], q.shape[2]
    V, K = vectors.shape[0], columns.shape[1]
    normals = np.zeros((sets, K, 6))
    facet = np.zeros((sets, K), np.bool_)
    null = np.empty((3, 3, 3))  # polygon k's rows of N
    inverse = np.empty((3, 3, 6))  # L^+'s columns, by polygon and row
    system = np.empty((3 * V, 3))  # each free parameter's column of N^T z
    normal = np.empty((3 * V, 6))  # its part of n
    det = np.empty(K)
    rhs, n = np.empty(3), np.empty(6)
    for r in range(sets):
        for k in range(3):
            for i in range(3):
                for j in range(3):
                    null[k, i, j] = u[r, 3 * k + i, 6 + j]
                for c in range(6):
                    x = 0.0
                    for j in range(6):
                        x += vt[r, j, c] / s[r, j] * u[r, 3 * k + i, j]
                    inverse[k, i, c] = x
        for k in range(3):
            for v in range(V):
                for j in range(3):
                    x = 0.0
                    for i in range(3):
                        x += vectors[v, i] * null[k, i, j]
                    system[k * V + v, j] = x
                for c in range(6):
                    x = 0.0
                    for i in range(3):
                        x += vectors[v, i] * inverse[k, i, c]
                    normal[k * V + v, c] = x
        top = 0.0
        for e in range(K):
            det[e] = _det(system[columns[0, e]], system[columns[1, e]], system[columns[2, e]])
            top = max(top, abs(det[e]))
        for e in range(K):
            if not abs(det[e]) > RANK_RTOL * top:
                continue
            for j in range(3):  # the e1 of each touched z_k, moved over
                rhs[j] = -(
                    touched[e, 0] * null[0, 0, j]
                    + touched[e, 1] * null[1, 0, j]
                    + touched[e, 2] * null[2, 0, j]
                )
            col_a, col_b = system[columns[0, e]], system[columns[1, e]]
            col_c = system[columns[2, e]]
            t0 = _det(rhs, col_b, col_c) / det[e]
            t1 = _det(col_a, rhs, col_c) / det[e]
            t2 = _det(col_a, col_b, rhs) / det[e]
            # an edge's parameter above 0 puts its polygon's other vertices outside (for a
            # convex polygon in counter-clockwise order, g_l·(g_e x g_e+1) > 0 for every
            # other vertex l)
            if (edges[0, e] and t0 > FACET_TOL) or (edges[1, e] and t1 > FACET_TOL):
                continue
            if edges[2, e] and t2 > FACET_TOL:
                continue
            length = 0.0
            for c in range(6):
                n[c] = (
                    touched[e, 0] * inverse[0, 0, c]
                    + touched[e, 1] * inverse[1, 0, c]
                    + touched[e, 2] * inverse[2, 0, c]
                    + t0 * normal[columns[0, e], c]
                    + t1 * normal[columns[1, e], c]
                    + t2 * normal[columns[2, e], c]
                )
                length += n[c] * n[c]
            length = np.sqrt(length)
            for c in range(6):
                n[c] /= length  # unit, at 1 / length from the centroid
            inside = True
            for k in range(3):
                for i in range(m):
                    x = 0.0
                    for c in range(6):
                        x += n[c] * q[r, k, i, c]
                    if x > 1 / length + FACET_TOL:
                        inside = False
                        break
                if not inside:
                    break
            if inside:
                facet[r, e] = True
                normals[r, e] = n
    return normals, facet


def three_contact_facets(wrenches):
    """The unit outward facet normals of the hull of three contacts' wrenches, in float64.

    Args:
      wrenches: (R, 3, m, 6) R sets of three contacts' m cone-edge wrenches, in the order of
        `contact.edge_directions` (m >= 3).
    Returns:
      A list of R entries: (F, 6) unit normals (each facet once, up to rounding), or None for a
      set not of the form in the module docstring (or where fewer than seven facets are found).
    """
    wrenches = np.asarray(wrenches, dtype=np.float64)
    g, fit, vectors, columns, touched, edges = _kinds(wrenches.shape[2])
    q = wrenches - wrenches.reshape(len(wrenches), -1, 6).mean(axis=1)[:, None, None, :]
    planes = fit @ q  # (R, 3, 3, 6): each polygon's (o - c, a, b)
    scale = np.abs(q).reshape(len(q), -1).max(axis=1)
    fits = np.abs(g @ planes - q).reshape(len(q), -1).max(axis=1) <= FIT_RTOL * scale
    u, s, vt = np.linalg.svd(planes.reshape(-1, 9, 6))
    fits &= s[:, -1] > RANK_RTOL * s[:, 0]  # the wrenches span R^6
    s = np.where(fits[:, None], s, 1.0)  # a set that fails is enumerated without dividing by 0,
    # and dropped
    n, facet = _candidate_facets(q, u, s, vt, vectors, columns, touched, edges)
    # (a hull in R^6 has at least seven facets: fewer found would be a case this misses)
    return [n[r][facet[r]] if fits[r] and facet[r].sum() > 6 else None for r in range(len(n))]


def polygon_terms(edges):
    """(POLYGON_TERMS, 2) float32 (cos θ_e, sin θ_e), θ_e = 2πe/m for m = edges, the last
    edge repeated after the m-th (a repeated maximand or minimand changes no maximum or
    minimum): the terms the loops on the polygon form write out."""
    theta = 2 * np.pi * np.minimum(np.arange(POLYGON_TERMS), edges - 1) / edges
    return np.stack([np.cos(theta), np.sin(theta)], axis=1).astype(np.float32)


def polygon_form(table, fit_rtol=FIT_RTOL):
    """A table's wrenches as polygons, for frictional Algorithm 2's first pass: (N, 3, 6)
    float32 (o, a, b) of each point, with table[:, e] = o + cos θ_e a + sin θ_e b (θ_e =
    2πe/m), and polygon_terms(m). None where m > POLYGON_TERMS, or where a wrench lies farther
    than fit_rtol (of the largest coordinate) from its polygon. One to three edges always fit
    exactly. (Algorithm 1's screen builds the same form from points and normals instead:
    `contact.polygon_wrenches`.)"""
    table = np.asarray(table, dtype=np.float64)
    edges = table.shape[1]
    if edges > POLYGON_TERMS:
        return None
    theta = 2 * np.pi * np.arange(edges) / edges
    g = np.stack([np.ones(edges), np.cos(theta), np.sin(theta)], axis=1)  # (m, 3)
    polygons = np.einsum("je,nek->njk", np.linalg.pinv(g), table)
    scale = np.max(np.abs(table))
    for start in range(0, len(table), 1 << 12):  # the fit's check in blocks: no (N, m, 6) copy
        part = slice(start, start + (1 << 12))
        if np.max(np.abs(np.einsum("ej,njk->nek", g, polygons[part]) - table[part])) > (
            fit_rtol * scale
        ):
            return None
    return polygons.astype(np.float32), polygon_terms(edges)


# cone(S) of three contacts (frictional Algorithm 1, four fingers): the facets of the cone
# their wrenches generate are hyperplanes through the origin, n·w <= 0 for every wrench.
# With z_k = (n·o_k, n·a_k, n·b_k) (not centred), n·w_kj = g_j·z_k, and a face fixes z_k up to
# homogeneous parameters: the whole polygon z_k = 0, an edge (e, e+1) t (g_e x g_{e+1}), a
# vertex e any vector orthogonal to g_e, a polygon missed any z_k. A hyperplane through the
# origin spanned by five of the wrenches has four parameters in all, and N^T z = 0 (three
# equations) fixes them up to scale: a whole polygon, an edge and a missed one (6 m), a whole
# one and two vertices (3 m^2), two edges and a vertex (3 m^3).


@functools.lru_cache(maxsize=16)
def _cone_kinds(m):
    """Every candidate facet of the cone of three m-gons: vectors (V, 3) as in _kinds, and
    columns (4, K): each candidate's four parameters as polygon * V + vector."""
    _, _, vectors, _, _, _ = _kinds(m)
    free = _free_parameters(m)
    columns = []
    for shape, faces in _candidate_faces(m, ("FEU", "FVV", "EEV")):
        parameters = zip(shape, faces)
        columns.append(
            [k * len(vectors) + v for k, (s, e) in enumerate(parameters) for v in free[s](e)]
        )
    return vectors, np.array(columns).T.copy()


@numba.njit(cache=True)
def _cone_candidates(w, u, s, vt, vectors, columns):
    """(normals (K, 6), facet (K,)) of one set's K candidates, from its (3, m, 6) wrenches w
    and the SVD u, s, vt of its (9, 6) L = [o; a; b] (rows polygon-major): for each, the null
    vector of its (3, 4) system by cofactors, the normal n = L^+ z, unit, and its side: a facet
    when every wrench is on one side of it (within FACET_TOL), with n pointing away from them.
    A candidate whose cofactors are all at most RANK_RTOL of the set's largest is none."""
    m = w.shape[1]
    V, K = vectors.shape[0], columns.shape[1]
    system = np.empty((3 * V, 3))  # each free parameter's column of N^T z
    normal = np.empty((3 * V, 6))  # its part of n
    inverse = np.empty((9, 6))  # L^+'s columns, row by row of L
    for r in range(9):
        for c in range(6):
            x = 0.0
            for j in range(6):
                x += vt[j, c] / s[j] * u[r, j]
            inverse[r, c] = x
    for k in range(3):
        for v in range(V):
            for j in range(3):
                x = 0.0
                for i in range(3):
                    x += vectors[v, i] * u[3 * k + i, 6 + j]
                system[k * V + v, j] = x
            for c in range(6):
                x = 0.0
                for i in range(3):
                    x += vectors[v, i] * inverse[3 * k + i, c]
                normal[k * V + v, c] = x
    cofactors = np.empty((K, 4))
    top = 0.0
    for e in range(K):
        a, b = system[columns[0, e]], system[columns[1, e]]
        c, d = system[columns[2, e]], system[columns[3, e]]
        cofactors[e, 0] = _det(b, c, d)
        cofactors[e, 1] = -_det(a, c, d)
        cofactors[e, 2] = _det(a, b, d)
        cofactors[e, 3] = -_det(a, b, c)
        for i in range(4):
            top = max(top, abs(cofactors[e, i]))
    normals = np.zeros((K, 6))
    facet = np.zeros(K, np.bool_)
    n = np.empty(6)
    for e in range(K):
        size = 0.0
        for i in range(4):
            size = max(size, abs(cofactors[e, i]))
        if not size > RANK_RTOL * top:
            continue
        length = 0.0
        for c in range(6):
            x = 0.0
            for i in range(4):
                x += cofactors[e, i] * normal[columns[i, e], c]
            n[c] = x
            length += x * x
        length = np.sqrt(length)
        if not length > 0.0:
            continue
        high, low = -np.inf, np.inf
        for k in range(3):
            for i in range(m):
                x = 0.0
                for c in range(6):
                    x += n[c] * w[k, i, c]
                x /= length
                high, low = max(high, x), min(low, x)
            if high > FACET_TOL and low < -FACET_TOL:
                break
        if high <= FACET_TOL:
            facet[e] = True
            for c in range(6):
                normals[e, c] = n[c] / length
        elif low >= -FACET_TOL:
            facet[e] = True
            for c in range(6):
                normals[e, c] = -n[c] / length
    return normals, facet


def three_contact_cone_facets(wrenches):
    """The unit facet normals of the cone that three contacts' wrenches generate, pointing away
    from them (n·w <= 0), in float64, each facet once, or None for a set not of the module's
    form (a fit that leaves more than rounding) or whose wrenches do not span R^6.

    Args:
      wrenches: (3, m, 6) the three contacts' m cone-edge wrenches, in the order of
        `contact.edge_directions` (m >= 3).
    Returns:
      (F, 6) normals ((0, 6) when the cone is all of R^6), or None.
    """
    w = np.asarray(wrenches, dtype=np.float64)
    if w.shape[1] > MAX_EDGES:  # (its candidates grow as m^3)
        return None
    g, fit, _, _, _, _ = _kinds(w.shape[1])
    planes = fit @ w  # (3, 3, 6): each polygon's (o, a, b)
    if np.max(np.abs(g @ planes - w)) > FIT_RTOL * np.max(np.abs(w)):
        return None
    u, s, vt = np.linalg.svd(planes.reshape(9, 6))
    if not s[-1] > RANK_RTOL * s[0]:
        return None
    vectors, columns = _cone_kinds(w.shape[1])
    normals, facet = _cone_candidates(w, u, s, vt, vectors, columns)
    normals = normals[facet]
    # a facet through more wrenches than it needs is found once for each five of them
    first = np.unique(np.round(normals, 9) + 0.0, axis=0, return_index=True)[1]
    return normals[np.sort(first)]
