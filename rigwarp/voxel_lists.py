"""Voxel lists of a grid, in C order, made where the grid lives: :func:`object_voxels`, :func:`surface_layers`.

The skeleton tree works on lists of voxels, never on dense sweeps, but its inputs are dense grids
(512^3 and more at fine voxel sizes). These two functions turn a grid into the lists the tree
needs where the grid lives: a grid on a CUDA device is listed there by Warp kernels
(``kernels/voxel_lists.py``) and only the lists cross to the host; a host grid is listed by numpy,
whose vectorised passes are several times faster than Warp's one CPU thread on this dense work.
Both paths return the same voxels in the same (C) order.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .errors import InputError
from .kernels import voxel_lists as kernels

__all__ = ["grid_from_voxels", "object_voxels", "surface_layers"]


def object_voxels(occupancy) -> np.ndarray:
    """Linear C-order indices of the object voxels of a grid, ascending.

    Args:
        occupancy: (nx, ny, nz) grid, non-zero = object: a numpy array, or a Warp uint8 array (listed
            by Warp kernels where it is on a CUDA device, by numpy otherwise).

    Returns:
        (N,) int64 indices into ``occupancy.reshape(-1)``, ascending.

    Raises:
        InputError: If ``occupancy`` is not 3-D (or, as a Warp array, not uint8).
    """
    _check_grid(occupancy)
    if _on_cuda(occupancy):
        return _object_voxels_warp(occupancy)
    return np.flatnonzero(_host(occupancy).reshape(-1) != 0)  # a bool mask: far faster than uint8


def grid_from_voxels(linear: np.ndarray, shape: tuple[int, int, int]) -> np.ndarray:
    """The (nx, ny, nz) uint8 grid with 1 at the linear C-order indices ``linear`` (as :func:`object_voxels`
    gives them), 0 elsewhere.

    For a sparse grid (a thinned curve: about 1e4 voxels of 1e8) this is far cheaper than reading the
    dense grid back from a device: the zero-filled allocation is lazy, so only the pages holding a
    voxel are touched.
    """
    grid = np.zeros(shape, dtype=np.uint8)
    grid.reshape(-1)[linear] = 1
    return grid


def surface_layers(occupancy, *, outside: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """The voxels on either side of a solid's surface (face neighbours; outside the grid is background).

    Args:
        occupancy: (nx, ny, nz) solid, non-zero = object, as for :func:`object_voxels`.
        outside: List the outside layer; False returns it empty (a CUDA grid then sends only the
            inside layer to the host).

    Returns:
        ``outside`` (N, 3) int64: background voxels with an object face neighbour, as grid indices
        (one layer outside the grid included: -1 or n along an axis); ``inside`` (M, 3) int64: object
        voxels with a background face neighbour. Both in C order.

    Raises:
        InputError: As for :func:`object_voxels`.
    """
    _check_grid(occupancy)
    if _on_cuda(occupancy):
        layers = _surface_layers_warp(occupancy, outside)
    else:
        layers = _surface_layers_numpy(_host(occupancy))
    return (layers[0] if outside else np.zeros((0, 3), dtype=np.int64)), layers[1]


def _check_grid(occupancy) -> None:
    if isinstance(occupancy, wp.array):
        if occupancy.ndim != 3 or occupancy.dtype != wp.uint8:
            raise InputError(
                f"a voxel grid must be a 3-D uint8 Warp array or a 3-D numpy array, got a {occupancy.ndim}-D "
                f"{wp.types.type_repr(occupancy.dtype)} Warp array"
            )
    elif np.ndim(occupancy) != 3:
        raise InputError(f"a voxel grid must be 3-D (nx, ny, nz), got shape {np.shape(occupancy)}")


def _on_cuda(occupancy) -> bool:
    return isinstance(occupancy, wp.array) and occupancy.device.is_cuda


def _host(occupancy) -> np.ndarray:
    return occupancy.numpy() if isinstance(occupancy, wp.array) else np.asarray(occupancy)


def _surface_layers_numpy(occupancy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`surface_layers` by boolean shifts over the solid's bounding box plus one layer (host grids:
    numpy's vector passes beat one Warp CPU thread here)."""
    shape = np.array(occupancy.shape)
    nonempty = [np.flatnonzero(occupancy.any(axis=tuple(a for a in range(3) if a != axis))) for axis in range(3)]
    if nonempty[0].size == 0:
        return np.zeros((0, 3), dtype=np.int64), np.zeros((0, 3), dtype=np.int64)
    lo = np.array([idx[0] for idx in nonempty]) - 1
    hi = np.array([idx[-1] for idx in nonempty]) + 2
    crop_lo, crop_hi = np.maximum(lo, 0), np.minimum(hi, shape)
    box = occupancy[tuple(slice(a, b) for a, b in zip(crop_lo, crop_hi, strict=True))] != 0
    box = np.pad(box, list(zip(crop_lo - lo, hi - crop_hi, strict=True)))
    touches = np.zeros_like(box)  # some face neighbour is object
    enclosed = box.copy()  # object, and every face neighbour is object
    for axis in range(3):
        head = [slice(None)] * 3
        tail = [slice(None)] * 3
        head[axis], tail[axis] = slice(1, None), slice(None, -1)
        touches[tuple(head)] |= box[tuple(tail)]
        touches[tuple(tail)] |= box[tuple(head)]
        enclosed[tuple(head)] &= box[tuple(tail)]
        enclosed[tuple(tail)] &= box[tuple(head)]

    def listed(mask):  # flatnonzero + unravel: several times faster than argwhere, the same C order
        return np.stack(np.unravel_index(np.flatnonzero(mask), mask.shape), axis=1) + lo

    # The box's outer layer is background, so no object voxel there is enclosed.
    return listed(touches & ~box), listed(box & ~enclosed)


def _scan(counts: wp.array) -> tuple[wp.array, int]:
    """Exclusive prefix sum of int32 ``counts`` on their device, and the total (one host read)."""
    starts = wp.empty_like(counts)
    wp.utils.array_scan(counts, starts, inclusive=False)
    total = int(starts[-1:].numpy()[0]) + int(counts[-1:].numpy()[0])  # (synchronization point!)
    return starts, total


def _object_voxels_warp(grid: wp.array) -> np.ndarray:
    """:func:`object_voxels` by Warp kernels on ``grid``'s device (3-D uint8)."""
    nx, ny, _ = grid.shape
    if grid.size == 0:
        return np.zeros(0, dtype=np.int64)
    counts = wp.empty(nx * ny, dtype=wp.int32, device=grid.device)
    wp.launch(kernels.count_objects_kernel, dim=(nx, ny), inputs=[grid], outputs=[counts], device=grid.device)
    starts, total = _scan(counts)
    linear = wp.empty(max(total, 1), dtype=wp.int32, device=grid.device)
    wp.launch(kernels.write_objects_kernel, dim=(nx, ny), inputs=[grid, starts], outputs=[linear], device=grid.device)
    return linear.numpy()[:total].astype(np.int64)


def _surface_layers_warp(grid: wp.array, outside_wanted: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """:func:`surface_layers` by Warp kernels on ``grid``'s device (3-D uint8); only the lists come back."""
    nx, ny, _ = grid.shape
    if grid.size == 0:
        return np.zeros((0, 3), dtype=np.int64), np.zeros((0, 3), dtype=np.int64)
    device = grid.device
    columns = (nx + 2) * (ny + 2)
    outside_counts = wp.empty(columns, dtype=wp.int32, device=device)
    inside_counts = wp.empty(columns, dtype=wp.int32, device=device)
    wp.launch(
        kernels.count_surface_kernel,
        dim=(nx + 2, ny + 2),
        inputs=[grid],
        outputs=[outside_counts, inside_counts],
        device=device,
    )
    outside_starts, outside_total = _scan(outside_counts)
    inside_starts, inside_total = _scan(inside_counts)
    outside = wp.empty(max(outside_total, 1), dtype=wp.vec3i, device=device)
    inside = wp.empty(max(inside_total, 1), dtype=wp.vec3i, device=device)
    wp.launch(
        kernels.write_surface_kernel,
        dim=(nx + 2, ny + 2),
        inputs=[grid, outside_starts, inside_starts],
        outputs=[outside, inside],
        device=device,
    )
    return (
        outside.numpy()[:outside_total].astype(np.int64) if outside_wanted else np.zeros((0, 3), dtype=np.int64),
        inside.numpy()[:inside_total].astype(np.int64),
    )
