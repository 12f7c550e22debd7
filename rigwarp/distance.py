"""Exact Euclidean distance from listed voxels to a solid's background, computed where the solid lives.

The skeleton tree's thickness is this distance at the curve voxels. On the host a k-d tree of the
solid's outside surface layer answers it (:func:`rigwarp.tree.build_skeleton_tree`); for a solid
still on a CUDA device the kernels of ``kernels/distance.py`` do, and only the listed voxels cross.
Both are exact (squared distances between voxel centres are integers), so the values are equal.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .errors import InputError
from .kernels import distance as _kernels

__all__ = ["GAP_LIMIT", "background_distance_at"]

GAP_LIMIT = 65535
"""Grid extent along k from which :func:`background_distance_at` refuses (its line gaps are uint16)."""


def background_distance_at(occupancy: wp.array, voxels: np.ndarray) -> np.ndarray:
    """Distance [voxels] (N,) float64 from each voxel centre to the nearest background voxel centre.

    Args:
        occupancy: (nx, ny, nz) uint8 Warp array, non-zero = object; voxels outside the grid count as
            background. Its device runs the kernels.
        voxels: (N, 3) integer grid indices. A voxel outside the grid or on the background gets 0.

    Returns:
        ``sqrt`` of the exact integer squared distance, float64; equal to
        ``scipy.ndimage.distance_transform_edt`` of the grid padded by one background layer, at ``voxels``.

    Raises:
        InputError: If ``occupancy`` is not a 3-D uint8 Warp array, ``voxels`` is not (N, 3), or the
            grid's k extent reaches :data:`GAP_LIMIT`.
    """
    if not isinstance(occupancy, wp.array) or occupancy.ndim != 3 or occupancy.dtype != wp.uint8:
        raise InputError("occupancy must be a 3-D uint8 Warp array (nx, ny, nz)")
    voxels = np.asarray(voxels)
    if voxels.ndim != 2 or voxels.shape[1] != 3:
        raise InputError(f"voxels must be (N, 3) grid indices, got shape {voxels.shape}")
    shape = np.array(occupancy.shape)
    if shape[2] >= GAP_LIMIT:
        raise InputError(f"the grid's k extent {shape[2]} is too long for the line gaps (< {GAP_LIMIT})")
    out = np.zeros(len(voxels))
    inside = np.all((voxels >= 0) & (voxels < shape), axis=1)
    if not inside.any() or 0 in shape:
        return out
    device = occupancy.device
    gap = wp.empty(tuple(int(n) for n in shape), dtype=wp.uint16, device=device)
    wp.launch(
        _kernels.line_gap_kernel, dim=(int(shape[0]), int(shape[1])), inputs=[occupancy], outputs=[gap], device=device
    )
    listed = wp.array(voxels[inside].astype(np.int32), dtype=wp.vec3i, device=device)
    squared = wp.empty(len(listed), dtype=wp.int64, device=device)
    wp.launch(
        _kernels.background_distance_squared_kernel,
        dim=len(listed),
        inputs=[gap, listed],
        outputs=[squared],
        device=device,
    )
    out[inside] = np.sqrt(squared.numpy().astype(np.float64))
    return out
