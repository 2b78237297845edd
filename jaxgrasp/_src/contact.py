"""Contact models and primitive wrenches.

A frictionless contact has one primitive wrench, w = (n, (p - c) x n / ρ). A frictional contact
(Coulomb, coefficient μ) has m, one per edge of the linearised friction cone:
s_j = normalise(n + μ (cos θ_j t1 + sin θ_j t2)), θ_j = 2πj/m, w_j = (s_j, (p - c) x s_j / ρ).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from jaxgrasp._src.errors import InputError
from jaxgrasp._src.sizes import WRENCH_BLOCK

MIN_FINGERS_FRICTIONLESS = 7
MIN_FINGERS_FRICTIONAL = 3


@dataclasses.dataclass(frozen=True)
class ContactModel:
    """How fingers touch the object.

    Attributes:
      fingers: number of contacts n (>= 7 frictionless, >= 3 frictional).
      mu: Coulomb friction coefficient; 0 for frictionless contacts.
      cone_edges: m, the sides of the linearised friction cone (ignored when mu == 0).
    """

    fingers: int = 7
    mu: float = 0.0
    cone_edges: int = 8

    def __post_init__(self):
        for name in ("fingers", "cone_edges"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
                raise InputError(f"{name} must be an integer, got {value!r}")
            object.__setattr__(self, name, int(value))
        try:
            mu = float(self.mu)
        except (TypeError, ValueError):
            raise InputError(f"mu must be a number, got {self.mu!r}") from None
        if not np.isfinite(mu) or mu < 0:
            raise InputError(f"mu must be a finite number >= 0, got {self.mu!r}")
        object.__setattr__(self, "mu", mu)
        if mu > 0 and self.cone_edges < 3:
            raise InputError(f"cone_edges must be at least 3, got {self.cone_edges}")
        minimum = MIN_FINGERS_FRICTIONAL if mu > 0 else MIN_FINGERS_FRICTIONLESS
        if self.fingers < minimum:
            kind = f"frictional (mu={mu:g})" if mu > 0 else "frictionless"
            raise InputError(
                f"a {kind} force-closure grasp needs at least {minimum} fingers, got {self.fingers}"
            )

    @property
    def frictional(self) -> bool:
        return self.mu > 0

    @property
    def wrenches_per_contact(self) -> int:
        """m: primitive wrenches per contact (1 without friction)."""
        return self.cone_edges if self.frictional else 1

    @property
    def simplex(self) -> bool:
        """True when a grasp's wrench hull is a 6-simplex (7 frictionless contacts)."""
        return not self.frictional and self.fingers == MIN_FINGERS_FRICTIONLESS


def tangent_basis(normals):
    """An orthonormal tangent basis (t1, t2) at each normal, with t1 x t2 = n.

    t1 is the normalised cross product of n with the coordinate axis least aligned with it, so
    the basis is continuous except where that axis changes.

    Args:
      normals: (..., 3) unit normals.
    Returns:
      (t1, t2), each (..., 3).
    """
    xp = jnp if isinstance(normals, jax.Array) else np
    axis = xp.argmin(xp.abs(normals), axis=-1)
    e = xp.eye(3, dtype=normals.dtype)[axis]
    t1 = xp.cross(normals, e)
    t1 = t1 / xp.linalg.norm(t1, axis=-1, keepdims=True)
    return t1, xp.cross(normals, t1)


def edge_directions(normals, model: ContactModel):
    """Unit force directions of each contact's primitive wrenches.

    Args:
      normals: (..., 3) inward unit normals.
    Returns:
      (..., m, 3): the cone edges s_j (frictional), or the normal itself with m = 1.
    """
    xp = jnp if isinstance(normals, jax.Array) else np
    if not model.frictional:
        return normals[..., None, :]
    t1, t2 = tangent_basis(normals)
    theta = 2 * np.pi * np.arange(model.cone_edges) / model.cone_edges
    cos, sin = xp.asarray(np.cos(theta)), xp.asarray(np.sin(theta))
    s = normals[..., None, :] + model.mu * (
        cos[:, None] * t1[..., None, :] + sin[:, None] * t2[..., None, :]
    )
    return s / xp.linalg.norm(s, axis=-1, keepdims=True)


def primitive_wrenches(points, normals, center, torque_scale, model: ContactModel):
    """All primitive wrenches of each contact.

    Args:
      points: (..., 3) contact positions; normals: (..., 3) inward unit normals.
      center: (3,) torque centre; torque_scale: ρ.
    Returns:
      (..., m, 6) wrenches (force, torque / ρ).
    """
    xp = jnp if isinstance(points, jax.Array) else np
    s = edge_directions(normals, model)
    arm = (points - center)[..., None, :]
    return xp.concatenate([s, xp.cross(arm, s) / torque_scale], axis=-1)


def polygon_wrenches(points, normals, center, torque_scale, model: ContactModel):
    """(..., 3, 6) float64 (o, a, b) of each frictional contact, with its primitive wrenches
    w_e = o + cos θ_e a + sin θ_e b (θ_e = 2πe/m, to rounding): edge_directions' s_e is
    (n + μ (cos θ_e t1 + sin θ_e t2)) / sqrt(1 + μ²), and a wrench is linear in its force.
    The polygon form (`polygon_facets.polygon_form`) without the (..., m, 6) wrenches."""
    t1, t2 = tangent_basis(normals)
    scale = 1.0 / np.sqrt(1.0 + model.mu**2)
    forces = np.stack([normals * scale, t1 * (model.mu * scale), t2 * (model.mu * scale)], -2)
    arm = (points - center)[..., None, :]
    return np.concatenate([forces, np.cross(arm, forces) / torque_scale], axis=-1)


def object_wrenches(obj, model: ContactModel):
    """(N, m, 6) float64: the primitive wrenches of every point of an object (NumPy)."""
    return primitive_wrenches(obj.points, obj.normals, obj.center, obj.torque_scale, model)


def point_wrenches(obj, model: ContactModel, contacts):
    """(k, m, 6) float64: object_wrenches(obj, model)[contacts], bit for bit, without the table
    of all N points (NumPy computes each row alike, whatever the rows around it)."""
    idx = np.asarray(contacts, dtype=np.int64)
    return primitive_wrenches(
        obj.points[idx], obj.normals[idx], obj.center, obj.torque_scale, model
    )


def wrench_blocks(obj, model: ContactModel, block: int = WRENCH_BLOCK):
    """object_wrenches(obj, model) in consecutive blocks of points, bit for bit: (start, (B, m,
    6)) pairs, so that a pass over every wrench never holds all N·m of them (at 330k points and
    8 cone edges the table is 127 MB)."""
    for start in range(0, obj.n_points, block):
        yield start, point_wrenches(obj, model, np.arange(start, min(start + block, obj.n_points)))


def frame_wrenches(obj) -> np.ndarray:
    """(N, 3, 6) float64: the wrenches of each point's inward normal n and tangents t1, t2.

    Every primitive wrench of a point is their combination: edge j is (w_n + μ (cos θ_j w_t1 +
    sin θ_j w_t2)) / sqrt(1 + μ²), so for any direction u, u · w_j <= (u · w_n + μ |(u · w_t1,
    u · w_t2)|) / sqrt(1 + μ²): a bound on a point's best wrench from three products, not m.
    """
    t1, t2 = tangent_basis(obj.normals)
    forces = np.stack([obj.normals, t1, t2], axis=1)  # (N, 3, 3)
    arm = (obj.points - obj.center)[:, None, :]
    return np.concatenate([forces, np.cross(arm, forces) / obj.torque_scale], axis=-1)
