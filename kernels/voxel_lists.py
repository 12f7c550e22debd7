"""Warp kernels that list voxels of a grid in C order: object voxels, and the two layers of a solid's surface.

Each list is made in two launches over the grid's k columns: the first counts what each column
holds, an exclusive prefix sum of the counts (``wp.utils.array_scan``) gives every column's first
slot, and the second writes the column's voxels from there in increasing k. The output is
therefore in C order (i, then j, then k) on every device, with no sort and no atomics.

Surface layers (face neighbours; voxels outside the grid are background):

* outside layer: background voxels with an object face neighbour. They may lie one layer outside
  the grid, so the launch covers the grid grown by one voxel on every side;
* inside layer: object voxels with a background face neighbour.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})

OUTSIDE = wp.constant(1)
INSIDE = wp.constant(2)


@wp.func
def is_object(occupancy: wp.array3d[wp.uint8], i: int, j: int, k: int) -> int:
    """1 for an object voxel of the grid, 0 for background and for any voxel outside the grid."""
    if i < 0 or j < 0 or k < 0 or i >= occupancy.shape[0] or j >= occupancy.shape[1] or k >= occupancy.shape[2]:
        return 0
    return wp.where(occupancy[i, j, k] != wp.uint8(0), 1, 0)


@wp.func
def surface_layer(occupancy: wp.array3d[wp.uint8], i: int, j: int, k: int) -> int:
    """OUTSIDE, INSIDE or 0 for voxel (i, j, k), which may lie outside the grid."""
    faces = (
        is_object(occupancy, i - 1, j, k)
        + is_object(occupancy, i + 1, j, k)
        + is_object(occupancy, i, j - 1, k)
        + is_object(occupancy, i, j + 1, k)
        + is_object(occupancy, i, j, k - 1)
        + is_object(occupancy, i, j, k + 1)
    )
    if is_object(occupancy, i, j, k) == 0:
        return wp.where(faces > 0, OUTSIDE, 0)
    return wp.where(faces < 6, INSIDE, 0)


@wp.kernel
def count_surface_kernel(
    occupancy: wp.array3d[wp.uint8], outside_counts: wp.array[wp.int32], inside_counts: wp.array[wp.int32]
):
    """Count each grown column's outside- and inside-layer voxels. Launch with ``dim=(nx + 2, ny + 2)``."""
    a, b = wp.tid()
    outside = int(0)  # noqa: RUF046 (Warp needs a typed declaration for a loop-mutated local)
    inside = int(0)  # noqa: RUF046
    for k in range(-1, occupancy.shape[2] + 1):
        layer = surface_layer(occupancy, a - 1, b - 1, k)
        if layer == OUTSIDE:
            outside += 1
        elif layer == INSIDE:
            inside += 1
    column = a * (occupancy.shape[1] + 2) + b
    outside_counts[column] = outside
    inside_counts[column] = inside


# Typed Warp arrays, one per buffer: the same signature shape as other kernels, not repeated logic.
@wp.kernel
def write_surface_kernel(
    occupancy: wp.array3d[wp.uint8],
    outside_starts: wp.array[wp.int32],
    inside_starts: wp.array[wp.int32],
    outside: wp.array[wp.vec3i],
    inside: wp.array[wp.vec3i],
):
    """Write each grown column's layer voxels (grid indices) from its first slot on; ``dim=(nx + 2, ny + 2)``."""
    a, b = wp.tid()
    column = a * (occupancy.shape[1] + 2) + b
    next_outside = outside_starts[column]
    next_inside = inside_starts[column]
    for k in range(-1, occupancy.shape[2] + 1):
        layer = surface_layer(occupancy, a - 1, b - 1, k)
        if layer == OUTSIDE:
            outside[next_outside] = wp.vec3i(a - 1, b - 1, k)
            next_outside += 1
        elif layer == INSIDE:
            inside[next_inside] = wp.vec3i(a - 1, b - 1, k)
            next_inside += 1


@wp.kernel
def count_objects_kernel(occupancy: wp.array3d[wp.uint8], counts: wp.array[wp.int32]):
    """Count each column's object voxels. Launch with ``dim=(nx, ny)``."""
    i, j = wp.tid()
    count = int(0)  # noqa: RUF046 (Warp needs a typed declaration for a loop-mutated local)
    for k in range(occupancy.shape[2]):
        if occupancy[i, j, k] != wp.uint8(0):
            count += 1
    counts[i * occupancy.shape[1] + j] = count


@wp.kernel
def write_objects_kernel(occupancy: wp.array3d[wp.uint8], starts: wp.array[wp.int32], linear: wp.array[wp.int32]):
    """Write each column's object voxels as linear C-order indices from its first slot on; ``dim=(nx, ny)``."""
    i, j = wp.tid()
    slot = starts[i * occupancy.shape[1] + j]
    base = (i * occupancy.shape[1] + j) * occupancy.shape[2]
    for k in range(occupancy.shape[2]):
        if occupancy[i, j, k] != wp.uint8(0):
            linear[slot] = base + k
            slot += 1
