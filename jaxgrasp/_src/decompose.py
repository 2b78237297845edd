"""Convex pieces of a mesh for a physics engine, which collides a mesh as its convex hull.

A convex mesh is its own piece. Otherwise CoACD (Wei et al. 2022, the `coacd` package of the
`sim` extra) decomposes it; the pieces are cached on disk under the mesh's content hash, so an
object is decomposed once per machine.
"""

from __future__ import annotations

import hashlib
import os

import numpy as np

from jaxgrasp._src.compilation import cache_folder
from jaxgrasp._src.errors import InputError
from jaxgrasp._src.stored import cached_arrays

# CoACD settings: concavity threshold (relative to the object's size), and a cap on the pieces.
CONCAVITY = 0.05
MAX_PIECES = 24
_VERSION = "coacd-1"  # part of the cache key: bump it when the settings change


def convex_pieces(mesh) -> list[np.ndarray]:
    """The vertices (k, 3) of each convex piece of a trimesh.Trimesh, in its frame and units."""
    vertices, faces = np.asarray(mesh.vertices, float), np.asarray(mesh.faces)
    if mesh.is_convex:
        return [vertices]
    key = hashlib.sha256(
        _VERSION.encode() + vertices.tobytes() + faces.astype(np.int64).tobytes()
    ).hexdigest()[:32]
    path = os.path.join(cache_folder(), "convex", f"{key}.npz")
    saved = cached_arrays(path, lambda: _decompose(vertices, faces))
    return [saved[f"piece{i}"] for i in range(len(saved))]


def _decompose(vertices, faces) -> dict[str, np.ndarray]:
    """CoACD's pieces of a mesh, as piece0, piece1, ... arrays of vertices."""
    try:
        import coacd
    except ImportError:
        raise InputError(
            'simulation needs the sim extra (MuJoCo, CoACD): pip install -e ".[sim]"'
        ) from None
    coacd.set_log_level("error")
    parts = coacd.run_coacd(
        coacd.Mesh(vertices, faces),
        threshold=CONCAVITY,
        max_convex_hull=MAX_PIECES,
        preprocess_mode="off",
        seed=0,
    )
    return {f"piece{i}": np.asarray(v, float) for i, (v, _) in enumerate(parts)}
