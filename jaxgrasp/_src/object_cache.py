"""A mesh file's object kept in the persistent cache: a new process loads it without trimesh.

Reading the 62,500-face knight with trimesh and preparing it (merged vertices, degenerate
triangles dropped, the watertight test, the centre) took 0.1 s, and importing trimesh 0.45 s
(it imports SciPy): a sixth of a 200-restart `jaxgrasp synth` on it. With the persistent cache
on (every command turns it on), the object's points, normals, centre, torque scale and
CenterWarning are kept under objects/ in the cache folder, named by a hash of what they depend
on: the file's bytes, the centre and torque scale asked for, jaxgrasp's source and trimesh's and
NumPy's versions. A later load reads them back and warns the same; the mesh itself is read from
the file only when something asks for `obj.mesh` (a simulation, a picture, a region's neighbour
graph), and must give the same points.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import os
import warnings

import numpy as np

from jaxgrasp._src import compilation
from jaxgrasp._src.errors import InputError
from jaxgrasp._src.objects import CenterWarning, GraspObject, knight_file
from jaxgrasp._src.stored import cached_arrays

_VERSION = b"objects-1"  # part of the key: bump it when what is kept changes


def cached_mesh_object(path: str, center, torque_scale, make):
    """make(notes) (load_object of the mesh at path, or of the built-in object of that name,
    with this centre and torque scale; its CenterWarning's message appended to notes), or its
    arrays from the cache when it is on and holds them. The CenterWarning is given here, with
    stacklevel 3: at the line that called load_object."""
    folder = compilation.persistent_folder()
    key = None if folder is None else _key(path, center, torque_scale)
    notes, made = [], []

    def load():
        made.append(make(notes))
        obj = made[0]
        return {
            "points": obj.points,
            "normals": obj.normals,
            "center": obj.center,
            "torque_scale": np.float64(obj.torque_scale),
            "center_kind": np.array(obj.center_kind),
            "center_warnings": np.array(notes, dtype=str),
        }

    if key is None:
        load()
    else:
        saved = cached_arrays(os.path.join(folder, "objects", f"{key}.npz"), load)
        if not made:
            notes = [str(note) for note in saved["center_warnings"]]
    for note in notes:
        warnings.warn(note, CenterWarning, stacklevel=3)
    if made:
        return made[0]
    return _CachedMeshObject(
        saved["points"],
        saved["normals"],
        saved["center"],
        float(saved["torque_scale"]),
        path,
        str(saved["center_kind"]),
        _MeshAgain(make),
        "face normals",
    )


def _key(path, center, torque_scale):
    """The cache file's name for this load, or None when it is not kept (a centre, torque scale
    or file that load_object will refuse: it says why)."""
    try:
        c = None if center is None else np.asarray(center, dtype=np.float64).reshape(3).tolist()
        rho = None if torque_scale is None else float(torque_scale)
    except (TypeError, ValueError):
        return None
    digest = hashlib.sha256(_VERSION)
    for part in (
        compilation.source_digest(),
        importlib.metadata.version("trimesh"),
        np.__version__,
        repr((path, c, rho)),
    ):
        digest.update(str(part).encode() + b"\0")
    try:
        digest.update(_file_bytes(path))
    except OSError:  # unreadable: the load itself says so
        return None
    return digest.hexdigest()[:32]


def _file_bytes(path):
    if path == "knight":
        return knight_file().read_bytes()
    if path == "box":
        return b""  # made by code: its source is in the key
    with open(path, "rb") as f:
        return f.read()


class _MeshAgain:
    """The mesh of a cached object, loaded again by the load it came from."""

    def __init__(self, make):
        self.make = make

    def __call__(self, points):
        obj = self.make([])  # its CenterWarning was given when the object was loaded
        if not np.array_equal(obj.points, points):
            raise InputError(f"{obj.source} has changed since it was loaded: load it again")
        return obj.mesh


class _CachedMeshObject(GraspObject):
    """A GraspObject from the cache: its mesh is loaded when it is first asked for."""

    @property
    def mesh(self):
        mesh = self.__dict__["_mesh"]
        if isinstance(mesh, _MeshAgain):
            mesh = mesh(self.points)
            self.__dict__["_mesh"] = mesh
        return mesh

    @mesh.setter
    def mesh(self, value):  # GraspObject's __init__ sets it
        self.__dict__["_mesh"] = value
