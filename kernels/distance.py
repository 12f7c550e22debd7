"""Warp kernels for the exact Euclidean distance from listed voxels to a solid's background.

The squared distance from voxel ``(i, j, k)`` to the nearest background voxel centre is
``min over (i', j') of (i - i')^2 + (j - j')^2 + gap(i', j', k)^2``, where ``gap`` is the distance
along k to the nearest background voxel of the k line through ``(i', j')`` (a separable
distance transform, Saito & Toriwaki 1994, stopped after its first pass). Voxels outside the grid
are background: ``gap`` counts the virtual voxels at k = -1 and k = nz, and the planes i = -1,
i = nx, j = -1, j = ny bound the result from the start.

Only the listed voxels need the distance, so the second and third passes are replaced by a search
of the (i', j') disc around each listed voxel, which stops where ``di^2 + dj^2`` reaches the best
value found: work about ``distance^2`` per voxel instead of two more sweeps of the grid. Everything
is integer arithmetic, so the result is exact and the same on every device.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.kernel
def line_gap_kernel(occupancy: wp.array3d[wp.uint8], gap: wp.array3d[wp.uint16]):
    """``gap[i, j, k]``: voxels along k from (i, j, k) to the nearest background voxel of its k line.

    0 on background voxels; the virtual voxels at k = -1 and k = nz are background. One thread per
    k line, two sweeps. The caller keeps the k extent below 65535 so the distance fits.
    """
    i, j = wp.tid()
    nz = occupancy.shape[2]
    run = wp.int32(0)
    for k in range(nz):
        run = wp.where(occupancy[i, j, k] == wp.uint8(0), 0, run + 1)
        gap[i, j, k] = wp.uint16(run)
    back = wp.int32(0)
    for step in range(nz):
        k = nz - 1 - step
        back = wp.where(occupancy[i, j, k] == wp.uint8(0), 0, back + 1)
        gap[i, j, k] = wp.min(gap[i, j, k], wp.uint16(back))


@wp.func
def _gap_squared(gap: wp.array3d[wp.uint16], i: int, j: int, k: int) -> wp.int64:
    g = wp.int64(gap[i, j, k])
    return g * g


@wp.kernel
def background_distance_squared_kernel(
    gap: wp.array3d[wp.uint16],
    voxels: wp.array[wp.vec3i],
    distance_squared: wp.array[wp.int64],
):
    """Squared distance [voxels^2] from each listed voxel (inside the grid) to the nearest background voxel."""
    tid = wp.tid()
    v = voxels[tid]
    i, j, k = v[0], v[1], v[2]
    nx, ny = gap.shape[0], gap.shape[1]
    best = _gap_squared(gap, i, j, k)
    best = wp.min(best, wp.min(wp.int64((i + 1) * (i + 1)), wp.int64((nx - i) * (nx - i))))
    best = wp.min(best, wp.min(wp.int64((j + 1) * (j + 1)), wp.int64((ny - j) * (ny - j))))
    di = wp.int32(0)
    while wp.int64(di * di) < best:
        for side in range(2):
            if side == 0 or di > 0:
                row = i + wp.where(side == 0, di, -di)
                if row >= 0 and row < nx:
                    dj = wp.int32(0)
                    while wp.int64(di * di + dj * dj) < best:
                        for turn in range(2):
                            if turn == 0 or dj > 0:
                                column = j + wp.where(turn == 0, dj, -dj)
                                if column >= 0 and column < ny:
                                    candidate = wp.int64(di * di + dj * dj) + _gap_squared(gap, row, column, k)
                                    best = wp.min(best, candidate)
                        dj += 1
        di += 1
    distance_squared[tid] = best
