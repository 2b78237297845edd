"""Grasp quality (largest-ball criterion) and the force-closure test.

Seven frictionless contacts make a 6-simplex, whose facets come from one 7x7 inverse: the rows
(a_k, b_k) of M^-1, M = [[v_1 .. v_7], [1 .. 1]], are barycentric coordinate functions, the
origin is inside when every b_k > 0, and the facet opposite v_k is b_k / |a_k| away. A batched
kernel gets the same rows from the 6x6 edge matrix of each simplex, for any number of grasps.
Every other model takes a Qhull hull per grasp, except the
grasps that a cheap separating direction proves not force closure.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from numpy.typing import ArrayLike

from jaxgrasp._src import batching, compilation
from jaxgrasp._src.checks import check_grasps
from jaxgrasp._src.contact import (
    ContactModel,
    edge_directions,
    object_wrenches,
    point_wrenches,
)
from jaxgrasp._src.hull import largest_ball
from jaxgrasp._src.objects import GraspObject
from jaxgrasp._src.sizes import SEPARATION_CALL, SIMPLEX_BLOCK, SIMPLEX_CALL, bucket
from jaxgrasp._src.tolerances import FC_TOL

_SINGULAR_RESIDUAL = 1e-8  # |M M^-1 - I| above this: the seven wrenches do not span R^6


def simplex_facets(vertices):
    """Barycentric rows of a 6-simplex.

    Args:
      vertices: (7, 6) wrenches v_k.
    Returns:
      (a, b, ok): a (7, 6) and b (7,) with β_k(x) = a_k·x + b_k, and ok, False when the
      wrenches are affinely dependent (no simplex).
    """
    matrix = jnp.concatenate([vertices.T, jnp.ones((1, 7), vertices.dtype)], axis=0)  # M
    inv = jnp.linalg.inv(matrix)
    residual = jnp.max(jnp.abs(matrix @ inv - jnp.eye(7, dtype=matrix.dtype)))
    ok = jnp.isfinite(residual) & (residual < _SINGULAR_RESIDUAL)
    return inv[:, :6], inv[:, 6], ok


def _simplex_qualities(columns):
    """Largest-ball radii of B 6-simplices at once, 0 when the origin is not strictly inside.

    The same quantity as simplex_facets, for many grasps, from the 6x6 matrix D of edges
    v_k - v_7: the barycentric rows are a_k = (D^-1)_k, b_k = -a_k·v_7 for k < 7, and
    a_7 = -Σ a_k, b_7 = 1 - Σ b_k. The batch runs along the minor axis and the Gauss-Jordan
    elimination (partial pivoting) is unrolled into scalar operations on (B,) vectors, so XLA
    makes it one vectorised loop, faster on a CPU than a batched jnp.linalg.inv.

    Args:
      columns: (6, 7, B) the seven wrenches v_k of each simplex.
    Returns:
      (B,) float.
    """
    n, batch = 6, columns.shape[-1]
    one, zero = jnp.ones(batch, columns.dtype), jnp.zeros(batch, columns.dtype)
    d = [[columns[i, k] - columns[i, 6] for k in range(n)] for i in range(n)]  # D[i][k]
    rows = [d[r] + [one if c == r else zero for c in range(n)] for r in range(n)]  # [D | I]
    for k in range(n):
        pivot, size = rows[k], jnp.abs(rows[k][k])
        for i in range(k + 1, n):  # bring the largest |entry| of column k to row k
            candidate = jnp.abs(rows[i][k])
            larger = candidate > size
            rows[i], pivot = (
                [jnp.where(larger, p, x) for p, x in zip(pivot, rows[i])],
                [jnp.where(larger, x, p) for p, x in zip(pivot, rows[i])],
            )
            size = jnp.maximum(size, candidate)
        scale = 1.0 / pivot[k]
        rows[k] = [x * scale for x in pivot]
        for i in range(n):
            if i != k:
                rows[i] = [x - rows[i][k] * y for x, y in zip(rows[i], rows[k])]
    inv = [row[n:] for row in rows]  # rows a_k of D^-1
    residual = zero  # D D^-1 = I, else no simplex
    for r in range(n):
        for c in range(n):
            entry = sum(d[r][j] * inv[j][c] for j in range(n)) - (1.0 if r == c else 0.0)
            residual = jnp.maximum(residual, jnp.abs(entry))
    a = inv + [[-sum(inv[k][c] for k in range(n)) for c in range(n)]]
    b = [-sum(inv[k][c] * columns[c, 6] for c in range(n)) for k in range(n)]
    b.append(1.0 - sum(b))
    distance = functools.reduce(
        jnp.minimum, [b[k] / jnp.sqrt(sum(a[k][c] ** 2 for c in range(n))) for k in range(n + 1)]
    )
    inside = (
        (residual < _SINGULAR_RESIDUAL)
        & functools.reduce(jnp.logical_and, [x > 0 for x in b])
        & (distance > FC_TOL)
    )
    return jnp.where(inside, distance, 0.0)


@jax.jit
def _simplex_quality_batch(table_t, grasps):
    """table_t (6, N) wrenches, grasps (B, 7) int, B a multiple of SIMPLEX_BLOCK: (B,) qualities."""
    blocks = grasps.reshape(-1, SIMPLEX_BLOCK, 7)
    return jax.lax.map(lambda g: _simplex_qualities(table_t[:, g.T]), blocks).reshape(-1)


_SEPARATION_STEPS = 128


@jax.jit
def _separated(wrenches):
    """(B,) True where the origin is certainly outside the hull of each (B, K, 6) wrench set.

    Gilbert's algorithm walks toward the point p of the hull nearest the origin; a p with
    p·w > 0 for every w is a strict separating direction, checked here in float64. A grasp it
    certifies is not force closure; an uncertified one still gets its exact Qhull hull. Random
    frictional grasps are mostly not FC, and most of them are certified in these steps.
    """

    def one(w):
        scale = jnp.max(jnp.abs(w))

        def step(_, p):
            s = w @ p  # once: the support point and the stopping test
            d = w[jnp.argmin(s)] - p
            t = jnp.clip(-(p @ d) / jnp.maximum(d @ d, 1e-300), 0.0, 1.0)
            return jnp.where(jnp.min(s) > 0, p, p + t * d)

        p = jax.lax.fori_loop(0, _SEPARATION_STEPS, step, w[jnp.argmin(jnp.sum(w * w, axis=1))])
        return jnp.min(w @ p) > 1e-12 * jnp.linalg.norm(p) * scale

    return jax.vmap(one)(wrenches)


def force_directions(
    obj: GraspObject, model: ContactModel, contacts: ArrayLike | None = None
) -> np.ndarray:
    """Unit force directions of each contact's primitive wrenches (the friction cone's edges).

    Args:
      obj: a GraspObject; model: a ContactModel.
      contacts: (k,) indices into obj.points, default all points.
    Returns:
      (k, m, 3) float64, object frame: the m = model.cone_edges edges of each contact's
      linearised cone, or the inward normal itself (m = 1) without friction.

    Examples:
      >>> import jaxgrasp as jg
      >>> obj = jg.load_object("knight")
      >>> jg.force_directions(obj, jg.ContactModel(4, mu=0.2), [0, 1, 2, 3]).shape
      (4, 8, 3)
    """
    idx = slice(None) if contacts is None else np.asarray(contacts, dtype=np.int64)
    return edge_directions(obj.normals[idx], model)


def grasp_wrenches(obj: GraspObject, model: ContactModel, grasp: ArrayLike) -> np.ndarray:
    """(n*m, 6) float64 primitive wrenches of one grasp (n,), contact-major: (force, torque / ρ)."""
    g = check_grasps(obj, model, grasp)
    return object_wrenches(obj, model)[g].reshape(-1, 6)


@compilation.x64
def quality(obj: GraspObject, model: ContactModel, grasps: ArrayLike) -> np.ndarray:
    """Largest-ball quality of grasps.

    Args:
      obj: a GraspObject; model: a ContactModel.
      grasps: (..., fingers) int indices into obj.points.
    Returns:
      (...) float64: the distance from the wrench-space origin to the nearest facet of the hull
      of each grasp's primitive wrenches (torques divided by obj.torque_scale); 0 when the grasp
      is not force closure.

    Examples:
      >>> import jaxgrasp as jg
      >>> obj, model = jg.load_object("knight"), jg.ContactModel(7)
      >>> q = jg.quality(obj, model, [[0, 1, 2, 3, 4, 5, 6]])
      >>> q.shape
      (1,)
    """
    g = check_grasps(obj, model, grasps)
    return grasp_qualities(obj, model, g.reshape(-1, model.fingers)).reshape(g.shape[:-1])


def is_force_closure(obj: GraspObject, model: ContactModel, grasps: ArrayLike) -> np.ndarray:
    """(...) bool: whether the origin is strictly inside each grasp's (..., fingers) wrench hull."""
    return quality(obj, model, grasps) > 0


def prefetch_simplex_qualities(table):
    """Starts loading grasp_qualities' seven-finger kernel for an (N, 1, 6) table in the
    background (compilation.prefetch)."""
    grasps = jax.ShapeDtypeStruct((SIMPLEX_CALL, 7), jnp.int64)
    wrenches = jax.ShapeDtypeStruct((6, len(table)), jnp.float64)  # grasp_qualities' `flat`
    compilation.prefetch(_simplex_quality_batch, wrenches, grasps)


def grasp_qualities(obj, model, grasps, table=None):
    """Qualities of validated (B, fingers) grasps; rows of -1 get 0. table: (N, m, 6) or None.

    Without a table, a frictional call builds the wrenches of the contacts its grasps use, not
    of every point: ten grasps of the 330k-point knight (4 fingers, 8 edges) took 0.37 s and
    284 MiB for the table of all of them. (Seven frictionless fingers keep every point's: their
    kernel gathers from an (6, N) table, one compiled shape per object.)"""
    out = np.zeros(len(grasps))
    live = np.flatnonzero(grasps[:, 0] >= 0)
    if len(live) == 0:
        return out
    if table is None and not model.simplex:
        used, inverse = np.unique(grasps[live].ravel(), return_inverse=True)
        table = point_wrenches(obj, model, used)  # the rows of object_wrenches, bit for bit
        grasps = np.full(grasps.shape, -1, np.int64)
        grasps[live] = inverse.reshape(len(live), -1)
    table = object_wrenches(obj, model) if table is None else table
    if model.simplex:
        flat = jnp.asarray(np.ascontiguousarray(table[:, 0, :].T))
        chunk = SIMPLEX_CALL  # one compiled shape; chunks spread over threads

        def one(start):
            rows = live[start : start + chunk]
            padded = np.zeros((chunk, 7), np.int64)
            padded[: len(rows)] = grasps[rows]
            padded[len(rows) :] = np.arange(7)  # any valid grasp; its result is dropped
            return np.asarray(compilation.run(_simplex_quality_batch, flat, jnp.asarray(padded)))[
                : len(rows)
            ]

        out[live] = np.concatenate(batching.thread_map(one, range(0, len(live), chunk)))
        return out
    chunk = SEPARATION_CALL
    hard = []
    for start in range(0, len(live), chunk):
        rows = live[start : start + chunk]
        padded = np.resize(grasps[rows], (bucket(len(rows)), grasps.shape[1]))
        outside = np.asarray(
            compilation.run(_separated, jnp.asarray(table[padded].reshape(len(padded), -1, 6)))
        )
        hard.append(rows[~outside[: len(rows)]])
    hard = np.concatenate(hard)
    out[hard] = batching.thread_map(lambda r: largest_ball(table[grasps[r]].reshape(-1, 6)), hard)
    return out
