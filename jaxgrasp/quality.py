"""Grasp quality (largest-ball criterion) and the force-closure test.

Seven frictionless contacts make a 6-simplex, whose facets come from one 7x7 inverse: the rows
(a_k, b_k) of M^-1, M = [[v_1 .. v_7], [1 .. 1]], are barycentric coordinate functions, the
origin is inside when every b_k > 0, and the facet opposite v_k is b_k / |a_k| away. That kernel
runs in JAX over any batch of grasps. Every other model takes a Qhull hull per grasp.
"""

from __future__ import annotations


import jax
import jax.numpy as jnp
import numpy as np

from jaxgrasp import _jax
from jaxgrasp._tolerances import FC_TOL
from jaxgrasp.contact import ContactModel, edge_directions, object_wrenches
from jaxgrasp.errors import InputError
from jaxgrasp.hull import largest_ball

_SINGULAR_RESIDUAL = 1e-8  # |M M^-1 - I| above this: the seven wrenches do not span R^6


def simplex_facets(vertices):
    """Barycentric rows of a 6-simplex.

    Args:
      vertices: (7, 6) wrenches v_k.
    Returns:
      (a, b, ok): a (7, 6) and b (7,) with β_k(x) = a_k·x + b_k, and ok, False when the
      wrenches are affinely dependent (no simplex).
    """
    m = jnp.concatenate([vertices.T, jnp.ones((1, 7), vertices.dtype)], axis=0)
    inv = jnp.linalg.inv(m)
    residual = jnp.max(jnp.abs(m @ inv - jnp.eye(7, dtype=m.dtype)))
    ok = jnp.isfinite(residual) & (residual < _SINGULAR_RESIDUAL)
    return inv[:, :6], inv[:, 6], ok


def simplex_quality(vertices):
    """Largest-ball radius of a 6-simplex about the origin, 0 when the origin is not inside.

    Args:
      vertices: (7, 6) wrenches.
    Returns:
      () float.
    """
    a, b, ok = simplex_facets(vertices)
    distance = jnp.min(b / jnp.linalg.norm(a, axis=1))
    inside = ok & jnp.all(b > 0) & (distance > FC_TOL)
    return jnp.where(inside, distance, 0.0)


@jax.jit
def _simplex_quality_batch(table, grasps):
    """table (N, 6) wrenches, grasps (B, 7) int -> (B,) qualities."""
    return jax.vmap(lambda g: simplex_quality(table[g]))(grasps)


def check_grasps(obj, model: ContactModel, grasps, allow_missing=False):
    """Validates contact indices at the API boundary.

    Args:
      grasps: (..., fingers) integer indices into obj.points.
      allow_missing: accept rows of -1 (a restart that found no grasp).
    Returns:
      the grasps as an int64 array.
    """
    try:
        g = np.asarray(grasps)
    except (TypeError, ValueError):
        raise InputError("contacts must be an array of integer indices") from None
    if g.size and not np.issubdtype(g.dtype, np.integer):
        if not (np.issubdtype(g.dtype, np.floating) and np.all(np.isfinite(g)) and np.all(g == np.round(g))):
            raise InputError("contacts must be integer indices into the object's points")
    g = g.astype(np.int64)
    if g.ndim == 0 or g.shape[-1] != model.fingers:
        raise InputError(f"a grasp needs {model.fingers} contacts (the model's fingers), "
                         f"got shape {g.shape}")
    rows = g.reshape(-1, model.fingers)
    missing = np.all(rows == -1, axis=1) if allow_missing else np.zeros(len(rows), bool)
    live = rows[~missing]
    bad = (live < 0) | (live >= obj.n_points)
    if np.any(bad):
        raise InputError(f"contact index {int(live[bad][0])} is out of range: the object has "
                         f"{obj.n_points} points (0..{obj.n_points - 1})")
    ordered = np.sort(live, axis=1)
    repeated = ordered[:, 1:] == ordered[:, :-1]
    if np.any(repeated):
        raise InputError(f"contact {int(ordered[:, 1:][repeated][0])} is repeated in a grasp: "
                         f"each finger needs its own point")
    return g


def cone_edges(obj, model: ContactModel, contacts=None):
    """Unit force directions of each contact's primitive wrenches.

    Args:
      contacts: (k,) indices, default all points.
    Returns:
      (k, m, 3): the m friction-cone edges, or the normal itself (m = 1) without friction.
    """
    idx = slice(None) if contacts is None else np.asarray(contacts, dtype=np.int64)
    return edge_directions(obj.normals[idx], model)


def grasp_wrenches(obj, model: ContactModel, grasp):
    """(n*m, 6) float64 primitive wrenches of one grasp, contact-major."""
    g = check_grasps(obj, model, grasp)
    return object_wrenches(obj, model)[g].reshape(-1, 6)


@_jax.x64
def quality(obj, model: ContactModel, grasps):
    """Largest-ball quality of grasps.

    Args:
      obj: a GraspObject; model: a ContactModel.
      grasps: (..., fingers) int indices into obj.points.
    Returns:
      (...) float64: the distance from the wrench-space origin to the nearest facet of the hull
      of each grasp's primitive wrenches (torques divided by obj.torque_scale); 0 when the grasp
      is not force closure.
    """
    g = check_grasps(obj, model, grasps)
    return grasp_qualities(obj, model, g.reshape(-1, model.fingers)).reshape(g.shape[:-1])


def is_force_closure(obj, model: ContactModel, grasps):
    """(...) bool: whether the origin is strictly inside each grasp's wrench hull."""
    return quality(obj, model, grasps) > 0


def grasp_qualities(obj, model, grasps, table=None):
    """Qualities of validated (B, fingers) grasps; rows of -1 get 0. table: (N, m, 6) or None."""
    table = object_wrenches(obj, model) if table is None else table
    out = np.zeros(len(grasps))
    live = np.flatnonzero(grasps[:, 0] >= 0)
    if len(live) == 0:
        return out
    if model.simplex:
        chunk = 1 << 16  # bounded memory for huge batches, few distinct shapes
        flat = jnp.asarray(table[:, 0, :])
        for start in range(0, len(live), chunk):
            rows = live[start:start + chunk]
            padded = np.zeros((_jax.bucket(len(rows)), 7), np.int64)
            padded[:len(rows)] = grasps[rows]
            padded[len(rows):] = np.arange(7)  # any valid grasp; its result is dropped
            q = _jax.run(_simplex_quality_batch, flat, jnp.asarray(padded))
            out[rows] = np.asarray(q)[:len(rows)]
    else:
        for r in live:
            out[r] = largest_ball(table[grasps[r]].reshape(-1, 6))
    return out
