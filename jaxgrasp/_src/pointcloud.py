"""Point clouds: reading PLY, text, NPZ and PCD files, and estimating inward normals.

Host side only (NumPy and SciPy). Without normals in the file, each point's normal is the
direction of least variance of its k nearest neighbours (PCA), and the signs are made consistent
by propagation along a minimum spanning tree of the neighbour graph (Hoppe et al., "Surface
reconstruction from unorganized points", SIGGRAPH 1992).
"""

from __future__ import annotations

import os
import warnings
import zipfile
from typing import NamedTuple

import numpy as np

# (SciPy: imported in the functions that use it, as importing it takes 0.3-0.5 s of a command.)
from jaxgrasp._src.checks import check_count
from jaxgrasp._src.errors import InputError, one_line

# Neighbours per PCA normal: enough to average out scanner noise, few enough to keep an edge's
# influence narrow.
NORMALS_K = 16

# Singular values of the centred points below this (relative to the largest) mean the cloud is
# flat: text files written with 7 significant digits put a plane's points ~1e-7 off the plane.
FLAT_RTOL = 1e-6

# Added to every edge weight 1 - |n_i . n_j|: scipy's sparse graphs drop zero weights, which
# would cut the edges between parallel normals out of the spanning tree.
MST_WEIGHT_EPS = 1e-9

# A normal shorter than this has no direction (the same bound as GraspObject.from_points).
ZERO_NORMAL_ATOL = 1e-12

# Points are gathered, centred and reduced in blocks of this many, to bound the temporaries.
_PCA_BLOCK = 65536

TEXT_SUFFIXES = (".xyz", ".txt", ".csv")
CLOUD_SUFFIXES = TEXT_SUFFIXES + (".npz", ".pcd")


class Cloud(NamedTuple):
    """A validated point cloud.

    points: (N, 3) float64, object frame; distinct unless given normals differ.
    normals: (N, 3) float64, unit, pointing into the object.
    normals_kind: "given" or "estimated (PCA, k=K)".
    """

    points: np.ndarray
    normals: np.ndarray
    normals_kind: str


def is_cloud_file(path: str) -> bool:
    """True for the suffixes of CLOUD_SUFFIXES, and for a PLY file with no faces."""
    suffix = os.path.splitext(path)[1].lower()
    return suffix in CLOUD_SUFFIXES or (suffix == ".ply" and _ply_without_faces(path))


def load_cloud(path: str, *, normals_k: int = NORMALS_K) -> Cloud:
    """Reads and validates a point-cloud file (see objects.load_object for the rules).

    Args:
      path: a .ply (without faces), .xyz, .txt, .csv, .npz or .pcd file.
      normals_k: neighbours per estimated normal, when the file has no normals.

    Returns:
      The Cloud, with file normals flipped to point inward.
    """
    suffix = os.path.splitext(path)[1].lower()
    reader = {".ply": _read_ply, ".npz": _read_npz, ".pcd": _read_pcd}.get(suffix, _read_text)
    points, outward = reader(path)
    return cloud_from_arrays(points, outward, name=path, normals_k=normals_k)


def cloud_from_arrays(
    points, outward_normals=None, *, name: str, normals_k: int = NORMALS_K
) -> Cloud:
    """Validates a cloud, drops exact duplicates and gives it inward unit normals.

    Args:
      points: (N, 3) positions, object frame.
      outward_normals: (N, 3) outward normals (any length > 0), or None to estimate them.
      name: the cloud's name in error messages.
      normals_k: neighbours per estimated normal; k = N - 1 when there are fewer than k + 1
        distinct points.

    Returns:
      The Cloud. A row equal to an earlier one (the point, and its normal when given) is
      dropped; the rest keep their order.
    """
    k = check_k(normals_k)
    points = _finite_rows(points, name, "points")
    if outward_normals is not None:
        normals = _finite_rows(outward_normals, name, "normals")
        if normals.shape != points.shape:
            raise InputError(f"{name}: {len(normals)} normals for {len(points)} points")
        lengths = np.linalg.norm(normals, axis=1)
        short = lengths < ZERO_NORMAL_ATOL
        if np.any(short):
            raise InputError(
                f"{name}: {int(np.sum(short))} normals have zero length "
                f"(the first is row {int(np.argmax(short))}, counting from 0)"
            )
        normals = -normals / lengths[:, None]  # files store outward normals
        rows = np.concatenate([points, normals], axis=1)
    else:
        normals, rows = None, points
    # Duplicates would give a PCA neighbourhood of one repeated point; order is kept.
    keep = np.sort(np.unique(rows, axis=0, return_index=True)[1])
    points = points[keep]
    distinct = len(points) if normals is None else len(np.unique(points, axis=0))
    if distinct < 4:
        raise InputError(
            f"{name} has only {distinct} distinct points: a solid needs at least "
            f"4 that are not on one plane"
        )
    s = np.linalg.svd(points - points.mean(axis=0), compute_uv=False)
    rank = int(np.sum(s > FLAT_RTOL * s[0]))
    if rank < 3:
        shape = "a line" if rank == 1 else "a plane"
        raise InputError(
            f"all {len(points)} points of {name} lie on {shape}: "
            f"a point cloud must enclose a volume"
        )
    if normals is not None:
        return Cloud(points, normals[keep], "given")
    k = min(k, len(points) - 1)
    return Cloud(points, estimate_normals(points, k=k), f"estimated (PCA, k={k})")


def estimate_normals(points: np.ndarray, *, k: int = NORMALS_K) -> np.ndarray:
    """Inward unit normals of a cloud by PCA, with signs made consistent along an MST.

    The normal at p is the eigenvector of least eigenvalue of the covariance of p and its k
    nearest neighbours. Signs: in the symmetrised k-nearest-neighbour graph with edge weights
    1 - |n_i . n_j|, each point's sign follows its parent's in a minimum spanning tree, so that
    neighbours agree where the surface is smooth. The root of each connected component is its
    point farthest from the centroid of the whole cloud; the cloud lies inside the sphere about
    the centroid through that point, which touches the surface there, so the outward normal points
    away from the centroid and the root's inward normal n is chosen with n . (centroid - p) > 0.

    Args:
      points: (N, 3) float64, distinct, object frame; N >= k + 1.
      k: neighbours per normal, >= 2.

    Returns:
      (N, 3) float64 unit normals pointing into the object.
    """
    from scipy.spatial import cKDTree

    points = np.asarray(points, dtype=np.float64)
    _, neighbours = cKDTree(points).query(points, k=k + 1)
    normals = np.empty_like(points)
    for start in range(0, len(points), _PCA_BLOCK):
        block = points[neighbours[start : start + _PCA_BLOCK]]  # (B, k + 1, 3)
        block = block - block.mean(axis=1, keepdims=True)
        cov = np.einsum("bki,bkj->bij", block, block)
        normals[start : start + _PCA_BLOCK] = np.linalg.eigh(cov)[1][:, :, 0]
    return normals * _inward_signs(points, normals, neighbours)[:, None]


def _inward_signs(points, normals, neighbours):
    """(N,) +-1 that make normals (N, 3) consistent and inward (see estimate_normals)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import (
        breadth_first_order,
        connected_components,
        minimum_spanning_tree,
    )

    n = len(points)
    rows = np.repeat(np.arange(n), neighbours.shape[1])
    cols = neighbours.ravel()
    edge = rows != cols  # the query returns each point as its own nearest neighbour
    rows, cols = rows[edge], cols[edge]
    dots = np.abs(np.einsum("ei,ei->e", normals[rows], normals[cols]))
    weights = np.maximum(1.0 - dots, 0.0) + MST_WEIGHT_EPS
    graph = coo_matrix((weights, (rows, cols)), shape=(n, n)).tocsr()
    tree = minimum_spanning_tree(graph).tocoo()  # reads i -> j or j -> i as an edge: symmetrised
    n_comp, labels = connected_components(tree, directed=False)
    centroid = points.mean(axis=0)
    distance = np.linalg.norm(points - centroid, axis=1)
    order = np.lexsort((-distance, labels))
    roots = order[np.searchsorted(labels[order], np.arange(n_comp))]
    # One BFS from an extra node n joined to every root covers all components at once.
    forest = coo_matrix(
        (
            np.concatenate([tree.data, np.ones(n_comp)]),
            (np.concatenate([tree.row, np.full(n_comp, n)]), np.concatenate([tree.col, roots])),
        ),
        shape=(n + 1, n + 1),
    ).tocsr()
    _, parent = breadth_first_order(forest, n, directed=False, return_predecessors=True)
    parent = parent[:n].astype(np.intp)  # the roots' parent is the extra node
    child = parent < n
    relative = np.empty(n)
    relative[child] = np.einsum("ij,ij->i", normals[child], normals[parent[child]])
    relative[roots] = np.einsum("ij,ij->i", normals[roots], centroid - points[roots])
    sign = np.append(np.where(relative < 0, -1.0, 1.0), 1.0)
    pointer = np.append(parent, n)
    # Pointer jumping: sign[i] becomes the product of the relative signs from i up to its root.
    while np.any(pointer != n):
        sign = sign * sign[pointer]
        pointer = pointer[pointer]
    return sign[:n]


def check_k(normals_k) -> int:
    """normals_k as an int >= 2 (a plane needs three points), or an InputError."""
    return check_count(normals_k, "normals_k", minimum=2)


def _finite_rows(array, name, what):
    try:
        array = np.asarray(array, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{name}: {what} must be an (N, 3) array of numbers") from None
    if array.size == 0:
        raise InputError(f"{name} holds no points")
    if array.ndim != 2 or array.shape[1] != 3:
        raise InputError(f"{name}: {what} must be (N, 3), got shape {array.shape}")
    bad = ~np.all(np.isfinite(array), axis=1)
    if np.any(bad):
        raise InputError(
            f"{name}: {int(np.sum(bad))} of {len(array)} {what} have NaN or infinite "
            f"coordinates (the first is row {int(np.argmax(bad))}, counting from 0)"
        )
    return array


def _ply_without_faces(path):
    """True when the PLY header has a vertex element and no faces. False when it has faces or
    cannot be read: then it goes to the mesh reader, which says what is wrong."""
    elements = {}
    try:
        with open(path, "rb") as f:
            if f.readline().strip() != b"ply":
                return False
            for _ in range(100_000):
                words = f.readline().decode("ascii").split()
                if words[:1] == ["end_header"]:
                    return "vertex" in elements and not any(
                        elements.get(e, 0) > 0 for e in ("face", "tristrips")
                    )
                if words[:1] == ["element"] and len(words) == 3:
                    elements[words[1]] = int(words[2])
    except (OSError, ValueError, UnicodeDecodeError):
        pass
    return False


def _read_ply(path):
    from trimesh.exchange.ply import load_ply

    try:
        with open(path, "rb") as f:
            kwargs = load_ply(f)
    except Exception as err:  # trimesh raises many types for unreadable files
        raise InputError(f"cannot read {path} as a point cloud: {one_line(err)}") from None
    points = kwargs.get("vertices")
    if points is None:
        raise InputError(f"{path} holds no points")
    return points, kwargs.get("vertex_normals")


def _read_text(path):
    skip, header, first = 0, False, ""
    with open(path, encoding="utf-8", errors="replace") as f:
        for line in f:
            text = line.strip()
            if text and not text.startswith("#"):
                if header or _numbers(text):
                    first = text  # the first data row says which delimiter the file uses
                    break
                header = True  # one line of column names may come before the numbers
            skip += 1
    delimiter = "," if "," in first else None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # loadtxt warns on a file with no data
            table = np.loadtxt(
                path,
                dtype=np.float64,
                delimiter=delimiter,
                skiprows=skip,
                ndmin=2,
                encoding="utf-8",
            )
    except (ValueError, UnicodeDecodeError) as err:
        reason = one_line(err).split("; use `usecols`")[0]  # numpy's advice is not the user's
        raise InputError(f"cannot read {path} as a point cloud: {reason}") from None
    if table.size == 0:
        raise InputError(f"{path} holds no points")
    if table.shape[1] not in (3, 6):
        raise InputError(
            f"{path} has {table.shape[1]} columns: a point-cloud text file has 3 "
            f"(x y z) or 6 (x y z nx ny nz)"
        )
    return table[:, :3], (table[:, 3:] if table.shape[1] == 6 else None)


def _numbers(text):
    try:
        [float(w) for w in text.replace(",", " ").split()]
    except ValueError:
        return False
    return True


def _read_npz(path):
    if not zipfile.is_zipfile(path):  # np.load would try to unpickle it
        raise InputError(f"{path} is not an .npz archive (a zip file of .npy arrays)")
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {key: data[key] for key in data.files}
    except Exception as err:  # zipfile, pickle and format errors
        raise InputError(f"cannot read {path} as an .npz archive: {one_line(err)}") from None
    if "points" not in arrays:
        raise InputError(
            f"{path} has no 'points' array (it has: {', '.join(sorted(arrays)) or 'nothing'})"
        )
    return arrays["points"], arrays.get("normals")


def _read_pcd(path):
    try:
        from pypcd4 import PointCloud
    except ImportError:
        raise InputError("reading .pcd files needs pypcd4: pip install pypcd4") from None
    try:
        cloud = PointCloud.from_path(path)
        fields = set(cloud.fields)
        if not {"x", "y", "z"} <= fields:
            raise ValueError(f"no x, y, z fields (fields: {', '.join(cloud.fields)})")
        points = cloud.numpy(("x", "y", "z"))
        normal_fields = ("normal_x", "normal_y", "normal_z")
        normals = cloud.numpy(normal_fields) if set(normal_fields) <= fields else None
    except Exception as err:  # pypcd4 raises many types for unreadable files
        raise InputError(f"cannot read {path} as a .pcd file: {one_line(err)}") from None
    return points, normals
