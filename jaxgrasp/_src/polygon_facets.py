"""The facets of the hull of three frictional contacts' wrenches, without Qhull.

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

One jitted float64 kernel does every candidate of up to four sets (an iteration's rest hulls)
at once: one compiled shape per m. On W2's and W6's recorded rest hulls (241 on the knight, 263
on the YCB drill) its normals are Qhull's unique ones, rounded to nine decimals, and it took
0.20-0.25 ms a set against 1.0-1.2 ms through Qhull (`alg2_hull._rest_directions`). The bound
needs no more: any unit direction gives one, and the results are Qhull's (tests/
test_polygon_facets.py). A set not of the form above (a fit that leaves more than rounding, or
wrenches that do not span R^6) is None, and the caller asks Qhull.
"""

from __future__ import annotations

import functools
import itertools

import jax
import jax.numpy as jnp
import numpy as np

from jaxgrasp._src import compilation
from jaxgrasp._src.tolerances import RANK_RTOL

# A wrench may lie this far (relative to the largest centred coordinate) from the plane
# o + cos θ a + sin θ b fitted to its polygon: rounding, not a polygon of another form.
FIT_RTOL = 1e-12

# Cone edges up to which the kernel is used: its m^3 + 6m^2 + 3 candidates took 0.11, 0.25, 0.79,
# 1.9 and 10.7 ms a set with 4, 8, 12, 16 and 24 edges, Qhull 0.32, 1.2, 2.8, 5.5 and 17.3 ms
# (the knight's wrenches, by four sets a call).
MAX_EDGES = 24

# Sets a kernel call takes (fewer are padded), so that the kernel has one shape per m: an
# iteration's hulls without each contact, at most one a finger of four.
SETS = 4

# A candidate is a facet when no wrench lies more than this outside it (wrench coordinates are
# of order one); an edge's parameter may exceed 0 by this much (rounding) and still be tried.
FACET_TOL = 1e-9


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
    free = {
        "F": lambda e: [],
        "E": lambda e: [e],
        "V": lambda e: [m + 2 * e, m + 2 * e + 1],
        "U": lambda e: [3 * m, 3 * m + 1, 3 * m + 2],
    }
    shapes = set(itertools.permutations("EEE")) | set(itertools.permutations("VEF"))
    shapes |= set(itertools.permutations("FFU"))
    columns, touched, edges = [], [], []
    for shape in sorted(shapes):
        for faces in itertools.product(*[range(m) if s in "EV" else [0] for s in shape]):
            column, is_edge = [], []
            for k, (s, e) in enumerate(zip(shape, faces)):
                column += [k * len(vectors) + v for v in free[s](e)]
                is_edge += [s == "E"] * len(free[s](e))
            columns.append(column)
            touched.append([s != "U" for s in shape])
            edges.append(is_edge)
    columns, edges = np.array(columns).T.copy(), np.array(edges).T.copy()
    return g, np.linalg.pinv(g), vectors, columns, np.array(touched, float), edges


def _cross(a, b):
    """a x b for (3, K) columns."""
    return jnp.stack(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _one_set(wrenches):
    """(normals (K, 6), facet (K,), fits ()) for one (3, m, 6) set: the kernel's body."""
    g, fit, vectors, columns, touched, edges = _kinds(wrenches.shape[1])
    q = wrenches - jnp.mean(wrenches.reshape(-1, 6), axis=0)
    planes = fit @ q  # (3, 3, 6)
    fits = jnp.max(jnp.abs(g @ planes - q)) <= FIT_RTOL * jnp.max(jnp.abs(q))
    u, s, vt = jnp.linalg.svd(planes.reshape(9, 6))
    fits &= s[-1] > RANK_RTOL * s[0]  # the wrenches span R^6
    null = u[:, 6:].reshape(3, 3, 3)  # polygon k's rows of N
    inverse = ((vt.T / s) @ u[:, :6].T).reshape(6, 3, 3).transpose(1, 2, 0)  # (k, 3, 6): L^+
    system = (vectors @ null).reshape(-1, 3).T  # (3, 3V): each parameter's column of N^T z
    normal = (vectors @ inverse).reshape(-1, 6)  # (3V, 6): its part of n
    rhs = -(touched @ null[:, 0, :]).T  # (3, K): the e1 of each touched z_k, moved over
    a, b, c = system[:, columns[0]], system[:, columns[1]], system[:, columns[2]]
    bc = _cross(b, c)
    det = _dot(a, bc)
    solvable = jnp.abs(det) > RANK_RTOL * jnp.max(jnp.abs(det))
    det = jnp.where(solvable, det, 1.0)
    t = jnp.stack([_dot(rhs, bc), _dot(a, _cross(rhs, c)), _dot(a, _cross(b, rhs))]) / det
    n = touched @ inverse[:, 0, :] + sum(t[i, :, None] * normal[columns[i]] for i in range(3))
    length = jnp.sqrt(jnp.sum(n * n, axis=1))
    n = n / length[:, None]  # unit, at 1 / length from the centroid
    support = jnp.max(n @ q.reshape(-1, 6).T, axis=1)
    # an edge's parameter above 0 puts its polygon's other vertices outside (for a convex
    # polygon in counter-clockwise order, g_l·(g_e x g_e+1) > 0 for every other vertex l)
    facet = solvable & jnp.all((t <= FACET_TOL) | ~edges, axis=0)
    return n, facet & (support <= 1 / length + FACET_TOL), fits


_kernel = jax.jit(jax.vmap(_one_set))


@compilation.x64
def prefetch(edges):
    """Starts loading (or compiling) the kernel for m = edges in the background
    (compilation.prefetch): 0.4 s from the persistent cache in a new process, 1.3-1.6 s to
    compile."""
    compilation.prefetch(_kernel, jax.ShapeDtypeStruct((SETS, 3, edges, 6), jnp.float64))


@compilation.x64
def three_contact_facets(wrenches):
    """The unit outward facet normals of the hull of three contacts' wrenches (in float64,
    whatever the caller's JAX setting).

    Args:
      wrenches: (R, 3, m, 6) R sets of three contacts' m cone-edge wrenches, in the order of
        `contact.edge_directions` (m >= 3); R = SETS for the one compiled shape.
    Returns:
      A list of R entries: (F, 6) unit normals (each facet once, up to rounding), or None for a
      set not of the form in the module docstring (or where fewer than seven facets are found).
    """
    n, facet, fits = (np.asarray(x) for x in compilation.run(_kernel, np.asarray(wrenches, float)))
    # (a hull in R^6 has at least seven facets: fewer found would be a case this misses)
    return [n[r][facet[r]] if fits[r] and facet[r].sum() > 6 else None for r in range(len(n))]
