"""Objects to grasp: surface points with inward normals, a torque centre and a torque scale.

Host side only (NumPy and trimesh). From a triangle mesh the contact candidates are the
triangle centroids with the inward face normals, as in the paper; from a point-cloud file they
are its points, with its normals or estimated ones (pointcloud.py).
"""

from __future__ import annotations

import dataclasses
import importlib.resources
import os
import sys
import typing
import warnings

import numpy as np
from numpy.typing import ArrayLike

from jaxgrasp._src import compilation, pointcloud
from jaxgrasp._src.errors import InputError, one_line

if typing.TYPE_CHECKING:  # imported where it is used: loading trimesh takes a while
    import trimesh

BUILTIN_OBJECTS = ("knight", "box")

# The paper's Example 1: a parallelepiped of 1628 triangles. A 19 x 13 x 5 grid of 10 mm cells
# gives 2 * (19*13 + 13*5 + 19*5) = 814 square cells, two triangles each; like the paper's, it has
# two large faces that attract most random contacts.
_BOX_CELLS = (19, 13, 5)
_BOX_CELL_SIZE = 10.0


class CenterWarning(UserWarning):
    """The torque centre is not the centre of mass (the mesh is not watertight, or a point
    cloud's centroid is used)."""


CentreWarning = CenterWarning  # its former name, kept so that code written for it still runs


@dataclasses.dataclass(frozen=True, eq=False)
class GraspObject:
    """A discretised object Ω.

    Attributes:
      points: (N, 3) float64, contact candidates in the object's own frame and units.
      normals: (N, 3) float64, unit normals pointing into the object.
      center: (3,) float64, the point torques are taken about.
      torque_scale: ρ > 0; torques are (p - c) x f / ρ. Default max_i |p_i - c|.
      source: where the object came from (a path, a built-in name, "points").
      center_kind: "center of mass", "surface centroid", "point centroid" or "given".
      mesh: the trimesh.Trimesh it came from, or None for a point cloud.
      normals_kind: where the normals came from: "face normals" (a mesh), "given" (from_points
        or a file's normals) or "estimated (PCA, k=K)".

    The arrays are read-only copies, so that nothing keyed on the object can go stale.
    """

    points: np.ndarray
    normals: np.ndarray
    center: np.ndarray
    torque_scale: float
    source: str
    center_kind: str
    mesh: object = None
    normals_kind: str = "given"

    def __post_init__(self):
        for name in ("points", "normals", "center"):
            array = np.array(getattr(self, name), dtype=np.float64)  # a copy the caller can't see
            array.flags.writeable = False
            object.__setattr__(self, name, array)

    @property
    def n_points(self) -> int:
        return int(self.points.shape[0])

    @classmethod
    def from_points(
        cls,
        points: ArrayLike,
        normals: ArrayLike,
        center: ArrayLike,
        *,
        torque_scale: float | None = None,
        source: str = "points",
    ) -> GraspObject:
        """An object from a point cloud with inward normals.

        Args:
          points: (N, 3) positions.
          normals: (N, 3) normals pointing into the object; normalised here.
          center: (3,) torque centre.
          torque_scale: ρ; default max_i |p_i - center|.
        """
        points = _as_xyz(points, "points")
        normals = _as_xyz(normals, "normals")
        if normals.shape != points.shape:
            raise InputError(
                f"normals have shape {normals.shape}, points {points.shape}: they must match"
            )
        lengths = np.linalg.norm(normals, axis=1)
        if np.any(lengths < 1e-12):
            raise InputError(f"{int(np.sum(lengths < 1e-12))} normals have zero length")
        center = _as_center(center)
        return cls(
            points,
            normals / lengths[:, None],
            center,
            _torque_scale(points, center, torque_scale),
            str(source),
            "given",
        )

    def __repr__(self):
        return (
            f"GraspObject(source={self.source!r}, n_points={self.n_points}, "
            f"center={np.round(self.center, 6).tolist()} ({self.center_kind}), "
            f"torque_scale={self.torque_scale:.6g}, normals={self.normals_kind!r})"
        )


def load_object(
    source: str | os.PathLike | trimesh.Trimesh,
    *,
    center: ArrayLike | None = None,
    torque_scale: float | None = None,
    normals_k: int = pointcloud.NORMALS_K,
) -> GraspObject:
    """Loads an object to grasp: a mesh or a point cloud.

    A mesh gives the triangle centroids with the inward face normals. A point-cloud file (a PLY
    file without faces; .xyz, .txt or .csv with columns x y z or x y z nx ny nz, whitespace or
    comma separated, after an optional header line; .npz with "points" and optionally "normals";
    .pcd with pypcd4 installed) gives its points:

    - Normals in the file are taken to point OUTWARD (the convention of PLY and PCD files and of
      scanners) and are flipped to point inward, as everywhere in jaxgrasp; their length does not
      matter. (GraspObject.from_points takes inward normals.)
    - Without normals, each normal is the least-variance direction of the point's normals_k
      nearest neighbours (PCA), and the signs are propagated along a minimum spanning tree of the
      neighbour graph. Which side is inside: in each connected component of that graph, the point
      p farthest from the centroid c of the cloud has its inward normal n with n . (c - p) > 0.
      With fewer than normals_k + 1 points, k is the number of points less one.
    - A row equal to an earlier one (the point, and its normal when given) is dropped.
    - The default centre is the centroid of the points, with a CenterWarning: a single-view
      scan's centroid is not the object's centre, so pass center=.

    With the persistent cache on (enable_persistent_cache; every command turns it on), a mesh
    file's object is kept there and a later load reads it back (object_cache.py): the same
    arrays and warning, and its `mesh` read from the file only when first asked for.

    Args:
      source: a mesh or point-cloud path (any mesh format trimesh reads), a trimesh.Trimesh,
        or a built-in name: "knight" (the 4750-triangle Staunton knight, mm) or "box" (1628
        triangles, mm).
      center: (3,) torque centre; default the centre of mass when the mesh is watertight,
        otherwise the area-weighted surface centroid (with a CenterWarning); for a point cloud
        the centroid of its points (with a CenterWarning).
      torque_scale: ρ; default max_i |p_i - c|.
      normals_k: neighbours per estimated normal (point clouds without normals only).

    Returns:
      A GraspObject; its normals_kind says where the normals came from.

    Raises:
      InputError: a missing or unreadable file, or a bad cloud (no points, NaN or infinite
        coordinates, fewer than 4 distinct points, all points on a plane or a line, normals of
        zero length or not one per point, a text file without 3 or 6 columns).
    """
    pointcloud.check_k(normals_k)
    trimesh = sys.modules.get("trimesh")  # not imported yet: source cannot be a Trimesh
    if trimesh is not None and isinstance(source, trimesh.Trimesh):
        mesh, name = source.copy(), "trimesh.Trimesh"
    elif isinstance(source, (str, os.PathLike)):
        path = os.fspath(source)
        if path not in BUILTIN_OBJECTS and _check_file(path) and pointcloud.is_cloud_file(path):
            cloud = pointcloud.load_cloud(path, normals_k=normals_k)
            return _from_cloud(cloud, path, center, torque_scale)
        if compilation.persistent_folder() is not None:
            from jaxgrasp._src.object_cache import cached_mesh_object  # it imports this module

            return cached_mesh_object(
                path, center, torque_scale, _MeshLoad(path, center, torque_scale)
            )
        mesh, name = _read_mesh(path)
    else:
        raise InputError(
            f"cannot load an object from a {type(source).__name__}: give a mesh or "
            f"point-cloud path, a trimesh.Trimesh or one of "
            f"{', '.join(BUILTIN_OBJECTS)}"
        )
    return _from_mesh(mesh, name, center, torque_scale)


class _MeshLoad:
    """load_object of a mesh path or built-in name, as a callable the object cache keeps (and
    can pickle) to read the mesh again when it is asked for."""

    def __init__(self, path, center, torque_scale):
        self.path, self.center, self.torque_scale = path, center, torque_scale

    def __call__(self, notes):
        return _from_mesh(*_read_mesh(self.path), self.center, self.torque_scale, notes)


def box_mesh():
    """The built-in parallelepiped: 190 x 130 x 50 mm, 1628 triangles, centred at the origin."""
    import trimesh

    cells = np.array(_BOX_CELLS)
    half = cells * _BOX_CELL_SIZE / 2
    vertices, faces = [], []
    for axis in range(3):
        u, v = [a for a in range(3) if a != axis]
        for sign in (-1.0, 1.0):
            gu = np.linspace(-half[u], half[u], cells[u] + 1)
            gv = np.linspace(-half[v], half[v], cells[v] + 1)
            uu, vv = np.meshgrid(gu, gv, indexing="ij")
            grid = np.zeros(uu.shape + (3,))
            grid[..., axis], grid[..., u], grid[..., v] = sign * half[axis], uu, vv
            base = sum(len(x) for x in vertices)
            vertices.append(grid.reshape(-1, 3))
            idx = base + np.arange(uu.size).reshape(uu.shape)
            a, b = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel()
            c, d = idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
            tri = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
            # (u, v, axis) is right-handed for axis 0 and 2, left-handed for axis 1.
            outward = (sign > 0) == (axis != 1)
            faces.append(tri if outward else tri[:, ::-1])
    return trimesh.Trimesh(np.concatenate(vertices), np.concatenate(faces), process=True)


def knight_file():
    """The built-in knight's STL file, as importlib.resources gives it."""
    return importlib.resources.files("jaxgrasp") / "data" / "knight_4750.stl"


def _read_mesh(path):
    import trimesh

    if path == "knight":
        with importlib.resources.as_file(knight_file()) as file:
            return trimesh.load(file, force="mesh"), "knight"
    if path == "box":
        return box_mesh(), "box"
    try:
        with np.errstate(invalid="ignore"):  # trimesh casts NaN texture coordinates
            mesh = trimesh.load(path, force="mesh", process=False)
    except Exception as err:  # trimesh raises many types for unreadable files
        raise InputError(f"cannot read {path} as a mesh: {one_line(err)}") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise InputError(f"{path} holds no triangles: it is not a surface mesh")
    return mesh, path


def _check_file(path):
    """True, or an InputError for a path that is missing, a directory or empty."""
    if not os.path.exists(path):
        raise InputError(f"no such file: {path} (built-in objects: {', '.join(BUILTIN_OBJECTS)})")
    if os.path.isdir(path):
        raise InputError(f"{path} is a directory, not a mesh or point-cloud file")
    if os.path.getsize(path) == 0:
        raise InputError(f"{path} is empty")
    return True


def _from_cloud(cloud, name, center, torque_scale):
    if center is not None:
        c, kind = _as_center(center), "given"
    else:
        c, kind = cloud.points.mean(axis=0), "point centroid"
        warnings.warn(
            f"{name} is a point cloud: torques are taken about the centroid of its "
            f"points {np.round(c, 6).tolist()}, and a single-view scan's centroid is "
            f"not the object's centre; pass center= (the command's --center X,Y,Z)",
            CenterWarning,
            stacklevel=3,
        )
    return GraspObject(
        cloud.points,
        cloud.normals,
        c,
        _torque_scale(cloud.points, c, torque_scale),
        name,
        kind,
        None,
        cloud.normals_kind,
    )


def _from_mesh(mesh, name, center, torque_scale, notes=None):
    """The GraspObject of a trimesh.Trimesh. notes: a list that takes the CenterWarning's
    message instead of its being given (the object cache gives it itself)."""
    if not np.all(np.isfinite(mesh.vertices)):
        raise InputError(f"{name} has NaN or infinite vertex coordinates")
    had_area = len(mesh.faces) > 0 and np.sum(mesh.area_faces) > 0
    with np.errstate(invalid="ignore"):
        mesh.process()
    # UV seams and split normals duplicate vertices; merged, a closed scan reads as watertight.
    with np.errstate(invalid="ignore"):
        mesh.merge_vertices(merge_tex=True, merge_norm=True)
    areas = mesh.area_faces
    if len(areas) == 0 or not np.sum(areas) > 0:
        if had_area:  # trimesh merges vertices closer than an absolute 1e-8
            raise InputError(
                f"{name} is too small: its vertices merge into one another "
                f"(closer than 1e-8); scale it up"
            )
        raise InputError(f"{name} has no surface area")
    # A triangle of (nearly) zero area has no normal: trimesh gives it a zero one.
    unit = np.linalg.norm(mesh.face_normals, axis=1) > 0.5
    keep = (areas > 1e-12 * np.max(areas)) & unit
    if not np.any(keep):
        raise InputError(f"{name} has no surface area: every triangle is degenerate")
    if not np.all(keep):
        mesh.update_faces(keep)
        mesh.remove_unreferenced_vertices()
    watertight = bool(mesh.is_watertight)
    if watertight and center is None and not abs(mesh.volume) > 1e-12 * np.ptp(mesh.vertices) ** 3:
        raise InputError(
            f"{name} is closed but flat: it encloses no volume, so it has no centre "
            f"of mass; pass center="
        )
    if watertight and mesh.volume < 0:
        mesh.invert()  # inside out: its normals pointed in
    points = np.asarray(mesh.triangles_center, dtype=np.float64)
    normals = -np.asarray(mesh.face_normals, dtype=np.float64)
    if center is not None:
        c, kind = _as_center(center), "given"
    elif watertight:
        c, kind = np.asarray(mesh.center_mass, dtype=np.float64), "center of mass"
    else:
        a = mesh.area_faces
        c, kind = (a @ points) / np.sum(a), "surface centroid"
        note = (
            f"{name} is not watertight, so its centre of mass is undefined: torques are "
            f"taken about the area-weighted surface centroid {np.round(c, 6).tolist()}; "
            f"pass center= to choose another"
        )
        if notes is None:
            warnings.warn(note, CenterWarning, stacklevel=3)
        else:
            notes.append(note)
    return GraspObject(
        points, normals, c, _torque_scale(points, c, torque_scale), name, kind, mesh, "face normals"
    )


def _as_xyz(array, name):
    try:
        array = np.asarray(array, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be an (N, 3) array of numbers") from None
    if array.ndim != 2 or array.shape[1] != 3 or array.shape[0] == 0:
        raise InputError(f"{name} must be an (N, 3) array with N >= 1, got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise InputError(f"{name} contain NaN or infinite values")
    return array


def _as_center(center):
    c = np.asarray(center, dtype=np.float64).reshape(-1)
    if c.shape != (3,) or not np.all(np.isfinite(c)):
        raise InputError(f"center must be three finite numbers, got {center!r}")
    return c


def _torque_scale(points, center, torque_scale):
    if torque_scale is None:
        rho = float(np.max(np.linalg.norm(points - center, axis=1)))
        if not rho > 0:
            raise InputError("every point coincides with the centre: the torque scale would be 0")
        return rho
    rho = float(torque_scale)
    if not (np.isfinite(rho) and rho > 0):
        raise InputError(f"torque_scale must be a positive number, got {torque_scale!r}")
    return rho
