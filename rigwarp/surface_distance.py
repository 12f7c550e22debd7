"""Path lengths along a mesh's surface (its welded edge graph) between points on or near it.

Where two body parts touch, the voxel solid joins them and the curve skeleton's paths can take the
shortcut through the contact: a hand pressed on the face is a few voxels from the crown along the
tree. The mesh's own connectivity does not change with the pose: along its surface that hand is
still joined to the head only through the arm, the shoulders and the neck. :mod:`rigwarp.auto_limbs`
measures the limbs' chain lengths this way where the mesh allows it.

Edge paths run a few per cent longer than true geodesics (they zig-zag along the triangles), by
about the same share on every limb, which is all length ratios need. Separate parts of a mesh
(a head, eyes or clothing as meshes of their own) are at infinite distance from each other.
"""

from __future__ import annotations

import numpy as np

from .mesh_topology import weld_vertices
from .types import Mesh

__all__ = ["SurfaceDistance"]

# Above this many welded vertices the graph is built on a cell grid of the surface's own mean vertex
# spacing, so a million-triangle mesh costs what a ~50K-vertex one does (scipy's Dijkstra takes
# ~30 ms a source there). Only surfaces closer than a cell (about 0.2% of a body's height, a third
# of the default voxel) are merged, below what the voxel solid already fuses.
_MAX_GRAPH_VERTICES = 50_000
_KEPT_ROWS = 256  # Dijkstra rows kept for reuse: at most 256 x 50K x 8 bytes = 100 MB


class SurfaceDistance:
    """The surface graph of a mesh, for path lengths between points near its surface.

    Args:
        mesh: The mesh [mesh units]; vertices at equal positions (UV seams, triangle soups) are welded.
    """

    def __init__(self, mesh: Mesh):
        from scipy.sparse import coo_matrix
        from scipy.spatial import cKDTree

        vertices = np.asarray(mesh.vertices, dtype=np.float64)
        faces = np.asarray(mesh.faces, dtype=np.int64).reshape(-1, 3)
        weld = weld_vertices(vertices)
        count = int(weld.max()) + 1 if len(weld) else 0
        if count > _MAX_GRAPH_VERTICES:
            triangles = vertices[faces]
            edge1, edge2 = triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0]
            area = 0.5 * np.linalg.norm(np.cross(edge1, edge2), axis=1)
            cell = float(np.sqrt(area.sum() / _MAX_GRAPH_VERTICES))
            cells = np.floor((vertices - vertices.min(axis=0)) / cell).astype(np.int64)
            span = cells.max(axis=0) + 1
            _, weld = np.unique((cells[:, 0] * span[1] + cells[:, 1]) * span[2] + cells[:, 2], return_inverse=True)
            weld = weld.reshape(-1)
            count = int(weld.max()) + 1
        members = np.maximum(np.bincount(weld, minlength=count), 1)
        sums = np.stack([np.bincount(weld, vertices[:, k], count) for k in range(3)], axis=1)
        self.positions = sums / members[:, None]  # a welded vertex's (a cell's) mean position
        corners = weld[faces]
        start, end = corners.ravel(), corners[:, [1, 2, 0]].ravel()
        low, high = np.minimum(start, end), np.maximum(start, end)
        keys = np.unique((low * count + high)[low != high])  # each undirected edge once
        edges = np.stack([keys // max(count, 1), keys % max(count, 1)], axis=1)
        # Each undirected edge once per direction: a coo matrix sums duplicates, which would double lengths.
        length = np.linalg.norm(self.positions[edges[:, 0]] - self.positions[edges[:, 1]], axis=1)
        length = np.maximum(length, 1e-12)  # csgraph drops explicit zeros
        rows = np.concatenate([edges[:, 0], edges[:, 1]])
        cols = np.concatenate([edges[:, 1], edges[:, 0]])
        self.graph = coo_matrix((np.concatenate([length, length]), (rows, cols)), (count, count)).tocsr()
        self._index = cKDTree(self.positions) if count else None
        self._rows: dict[int, np.ndarray] = {}  # source vertex -> path lengths to every vertex

    def between(self, points: np.ndarray) -> np.ndarray:
        """Surface path lengths [mesh units] between every two points, shape (P, P), float64.

        Each point stands for its nearest surface vertex; ``inf`` between points on separate parts.

        Args:
            points: Points on or inside the surface [mesh units], shape (P, 3).
        """
        from scipy.sparse.csgraph import dijkstra

        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        if self._index is None or not len(points):
            return np.full((len(points), len(points)), np.inf)
        _, nearest = self._index.query(points)
        # Rows are kept per source vertex: the finer grids that extract_labelled tries put most ends
        # on the same skin vertices again.
        missing = np.unique([v for v in nearest.tolist() if v not in self._rows])
        if len(missing) + len(self._rows) > _KEPT_ROWS:
            self._rows.clear()  # bound the memory: a long picking session re-extracts many times
            missing = np.unique(nearest)
        if len(missing):
            for v, row in zip(missing.tolist(), dijkstra(self.graph, directed=False, indices=missing), strict=True):
                self._rows[v] = row
        return np.stack([self._rows[v][nearest] for v in nearest.tolist()])
