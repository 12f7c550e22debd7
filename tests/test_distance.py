"""Exact distance from listed voxels to a solid's background (the tree's thickness on CUDA)."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp
from scipy import ndimage

from rigwarp.distance import GAP_LIMIT, background_distance_at
from rigwarp.errors import InputError
from rigwarp.types import VoxelGrid


def _solids():
    rng = np.random.default_rng(5)
    solids = [(rng.random(tuple(rng.integers(1, 16, size=3))) < p).astype(np.uint8) for p in (0.3, 0.8, 0.97)]
    solids.append(np.ones((6, 5, 7), np.uint8))  # object up to every face: the grid's outside is the background
    solids.append(np.zeros((3, 4, 2), np.uint8))
    solids.append(np.ones((1, 9, 1), np.uint8))
    ii, jj, kk = np.indices((23, 19, 17))
    solids.append(((ii - 11) ** 2 + 2 * (jj - 9) ** 2 + (kk - 8) ** 2 <= 60).astype(np.uint8))
    return solids


@pytest.mark.parametrize("index", range(7))
def test_background_distance_is_the_padded_distance_transform(index, device):
    """At every voxel: scipy's exact Euclidean distance transform of the grid padded by one background
    layer (voxels outside the grid are background), bit for bit; background voxels get 0."""
    occupancy = _solids()[index]
    expected = ndimage.distance_transform_edt(np.pad(occupancy, 1))[1:-1, 1:-1, 1:-1]
    voxels = np.argwhere(np.ones(occupancy.shape, dtype=bool))
    found = background_distance_at(wp.array(occupancy, dtype=wp.uint8, device=device), voxels)
    np.testing.assert_array_equal(found, expected[tuple(voxels.T)])


def test_voxels_outside_the_grid_get_zero(device):
    occupancy = wp.array(np.ones((4, 4, 4), np.uint8), dtype=wp.uint8, device=device)
    found = background_distance_at(occupancy, np.array([[-1, 0, 0], [1, 1, 1], [4, 2, 2], [2, 9, 2]]))
    np.testing.assert_array_equal(found, [0.0, 2.0, 0.0, 0.0])
    assert background_distance_at(occupancy, np.zeros((0, 3), np.int64)).shape == (0,)


def test_host_kd_tree_thickness_equals_the_device_kernels():
    """The tree's two thickness paths (a k-d tree of the outside layer on the host, the kernels for a
    CUDA solid) give equal values; here the kernels run on the CPU device."""
    from rigwarp.tree_thickness import SolidSurface as _SolidSurface
    from rigwarp.tree_thickness import thickness_at as _thickness_at

    for occupancy in _solids():
        voxels = np.argwhere(np.ones(occupancy.shape, dtype=bool))
        host = _thickness_at(_SolidSurface(VoxelGrid(occupancy, np.zeros(3), 1.0)), voxels)
        kernels = background_distance_at(wp.array(occupancy, dtype=wp.uint8, device="cpu"), voxels)
        np.testing.assert_array_equal(host, kernels)


def test_bad_input_is_refused():
    with pytest.raises(InputError, match="3-D uint8 Warp array"):
        background_distance_at(np.ones((2, 2, 2), np.uint8), np.zeros((1, 3), int))
    with pytest.raises(InputError, match=r"\(N, 3\)"):
        background_distance_at(wp.ones((2, 2, 2), dtype=wp.uint8, device="cpu"), np.zeros(3, int))
    with pytest.raises(InputError, match="k extent"):
        background_distance_at(wp.zeros((1, 1, GAP_LIMIT), dtype=wp.uint8, device="cpu"), np.zeros((1, 3), int))
