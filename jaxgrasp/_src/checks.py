"""Validation at the API boundary: user input becomes clean arrays, or one InputError."""

from __future__ import annotations

import numpy as np

from jaxgrasp._src.errors import InputError


def check_count(value, name: str, minimum: int = 1) -> int:
    """An integer >= minimum from the user, or an InputError."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise InputError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def check_choice(value, name: str, choices) -> str:
    """One of `choices`, or an InputError that lists them."""
    if value not in choices:
        listed = " or ".join(repr(c) for c in choices)
        raise InputError(f"{name} must be {listed}, got {value!r}")
    return value


def check_grasps(obj, model, grasps, *, allow_missing: bool = False) -> np.ndarray:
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
        if not (
            np.issubdtype(g.dtype, np.floating)
            and np.all(np.isfinite(g))
            and np.all(g == np.round(g))
        ):
            raise InputError("contacts must be integer indices into the object's points")
    g = g.astype(np.int64)
    if g.ndim == 0 or g.shape[-1] != model.fingers:
        raise InputError(
            f"a grasp needs {model.fingers} contacts (the model's fingers), got shape {g.shape}"
        )
    rows = g.reshape(-1, model.fingers)
    missing = np.all(rows == -1, axis=1) if allow_missing else np.zeros(len(rows), bool)
    live = rows[~missing]
    bad = (live < 0) | (live >= obj.n_points)
    if np.any(bad):
        raise InputError(
            f"contact index {int(live[bad][0])} is out of range: the object has "
            f"{obj.n_points} points (0..{obj.n_points - 1})"
        )
    ordered = np.sort(live, axis=1)
    repeated = ordered[:, 1:] == ordered[:, :-1]
    if np.any(repeated):
        raise InputError(
            f"contact {int(ordered[:, 1:][repeated][0])} is repeated in a grasp: "
            f"each finger needs its own point"
        )
    return g
