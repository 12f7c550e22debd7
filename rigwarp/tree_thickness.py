"""The solid's surface layers and the thickness of the curve skeleton: how far each node is from the surface.

Used by :func:`rigwarp.tree.build_skeleton_tree` for node thickness (loops, spurs, fitting) and by
:mod:`rigwarp.tree_ends` for the end extension; the surface is listed once per tree.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from rigwarp.distance import GAP_LIMIT, background_distance_at
from rigwarp.types import VoxelGrid
from rigwarp.voxel_lists import surface_layers

__all__ = ["SolidSurface", "thickness_at"]


# A k-d tree built without median balancing or node compaction: several times faster to build on
# surface voxels (a regular lattice) and faster to query; the answers are the same exact distances.
_FAST_KDTREE = {"leafsize": 32, "balanced_tree": False, "compact_nodes": False}


class SolidSurface:
    """A solid's occupancy on the host with the voxel layers of its surface, found once per tree.

    ``inside`` (M, 3) int64: object voxels with a background (or out-of-grid) face neighbour, and
    ``inside_linear`` (M,) int64 their linear C-order indices into the grid, ascending (for the end
    extension). ``outside`` (N, 3) int64: background voxels with an object face neighbour (grid
    indices; they may lie one layer outside the grid, where everything counts as background), for
    the host's thickness query. See :func:`rigwarp.voxel_lists.surface_layers`.

    With the solid still on a CUDA device (``device_occupancy``), the layers are listed there and
    the thickness is computed there too (:func:`rigwarp.distance.background_distance_at`), so
    ``outside`` is not listed; ``device_occupancy`` is then kept, else it is None.
    """

    def __init__(self, solid: VoxelGrid, device_occupancy=None):
        self.occupancy = np.ascontiguousarray(solid.occupancy)
        self.shape = np.array(self.occupancy.shape)
        on_cuda = device_occupancy is not None and device_occupancy.device.is_cuda and self.shape[2] < GAP_LIMIT
        self.device_occupancy = device_occupancy if on_cuda else None
        self.outside, self.inside = surface_layers(
            self.occupancy if device_occupancy is None else device_occupancy, outside=not on_cuda
        )
        self.inside_linear = np.ravel_multi_index(self.inside.T, tuple(self.shape)).astype(np.int64)


def thickness_at(surface: SolidSurface, ijk: np.ndarray) -> np.ndarray:
    """Distance [voxels] from each voxel centre ``ijk`` (N, 3) to the nearest background voxel centre.

    Voxels outside the grid count as background; a voxel outside the solid gets 0. On the host, the
    nearest background voxel of an object voxel always touches the object across a face (else a
    step toward the object voxel would give a nearer background voxel), so a k-d tree of
    ``surface.outside`` gives the exact Euclidean distance transform at the asked voxels without the
    dense transform of the whole grid. A solid on a CUDA device answers with
    :func:`rigwarp.distance.background_distance_at`, which is exact too: the values are equal.
    """
    if surface.device_occupancy is not None:
        return background_distance_at(surface.device_occupancy, ijk)
    occupancy, shape = surface.occupancy, surface.shape
    out = np.zeros(len(ijk))
    if len(surface.outside) == 0:
        return out
    inside_grid = np.all((ijk >= 0) & (ijk < shape), axis=1)
    in_solid = np.zeros(len(ijk), dtype=bool)
    in_solid[inside_grid] = occupancy[tuple(ijk[inside_grid].T)] != 0
    if in_solid.any():
        out[in_solid] = cKDTree(surface.outside, **_FAST_KDTREE).query(ijk[in_solid], workers=-1)[0]
    return out
