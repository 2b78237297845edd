"""The neighbour graph of an object's surface points, over which contact regions grow.

A mesh's points are its triangles: two are neighbours when they share a vertex (vertices are
merged when the mesh is loaded, so a UV seam does not cut the surface). A point cloud has no
triangles: its graph is the symmetrised k-nearest-neighbour graph.
"""

from __future__ import annotations

import typing

import numpy as np

# (SciPy: imported in the functions that use it, as importing it takes 0.3-0.5 s of a command.)
from jaxgrasp._src.checks import check_count

if typing.TYPE_CHECKING:
    from scipy.sparse import csr_matrix

CLOUD_K = 8  # neighbours per point of a point cloud's graph (before symmetrising)


def neighbour_graph(obj, k: int = CLOUD_K) -> tuple[csr_matrix, str]:
    """(N, N) symmetric boolean CSR adjacency without self-loops, and a line that says which.

    Args:
      obj: a GraspObject; k: neighbours per point when it is a point cloud (ignored for a mesh).
    """
    from scipy.sparse import coo_matrix, csr_matrix
    from scipy.spatial import cKDTree

    n = obj.n_points
    if obj.mesh is not None:
        faces = np.asarray(obj.mesh.faces)
        incidence = coo_matrix(
            (np.ones(faces.size, bool), (np.repeat(np.arange(n), 3), faces.ravel())),
            shape=(n, int(faces.max()) + 1),
        ).tocsr()
        graph = (incidence @ incidence.T).tocoo()
        description = "mesh: triangles that share a vertex"
    else:
        k = min(check_count(k, "graph_k"), n - 1)
        _, near = cKDTree(obj.points).query(obj.points, k=k + 1)
        rows = np.repeat(np.arange(n), near.shape[1])
        graph = coo_matrix((np.ones(rows.size, bool), (rows, near.ravel())), shape=(n, n))
        graph = (graph + graph.T).tocoo()
        description = f"point cloud: symmetrised {k}-nearest-neighbour graph"
    off_diagonal = graph.row != graph.col
    rows, cols = graph.row[off_diagonal], graph.col[off_diagonal]
    return csr_matrix((np.ones(rows.size, bool), (rows, cols)), shape=(n, n)), description
