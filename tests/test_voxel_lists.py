"""Voxel lists in C order: the numpy path, the Warp kernels on every device, and the tree fed from the device."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp
from scipy import ndimage

from rigwarp.errors import InputError
from rigwarp.types import VoxelGrid
from rigwarp.voxel_lists import (
    _object_voxels_warp,
    _surface_layers_warp,
    grid_from_voxels,
    object_voxels,
    surface_layers,
)


def _grids():
    rng = np.random.default_rng(21)
    grids = [(rng.random(tuple(rng.integers(1, 14, size=3))) < p).astype(np.uint8) for p in (0.1, 0.5, 0.9)]
    grids.append(np.ones((4, 5, 6), np.uint8))  # object up to every face of the grid
    grids.append(np.zeros((3, 4, 5), np.uint8))
    ball = np.zeros((15, 13, 11), np.uint8)
    ii, jj, kk = np.indices(ball.shape)
    ball[(ii - 7) ** 2 + (jj - 6) ** 2 + (kk - 5) ** 2 <= 20] = 3  # any non-zero value is object
    grids.append(ball)
    return grids


def _reference_layers(occupancy):
    padded = np.pad(occupancy != 0, 1)
    face = ndimage.generate_binary_structure(3, 1)
    outside = np.argwhere(ndimage.binary_dilation(padded, face) & ~padded) - 1
    inside = np.argwhere(padded & ~ndimage.binary_erosion(padded, face, border_value=0)) - 1
    return outside, inside


def test_numpy_lists_match_their_definition():
    """Object voxels ascending; the outside layer (also beyond the grid's faces) and the inside layer in
    C order, as dilation and erosion by the face neighbourhood define them."""
    for occupancy in _grids():
        np.testing.assert_array_equal(object_voxels(occupancy), np.flatnonzero(occupancy.reshape(-1)))
        outside, inside = surface_layers(occupancy)
        expected_outside, expected_inside = _reference_layers(occupancy)
        np.testing.assert_array_equal(outside, expected_outside.reshape(-1, 3))
        np.testing.assert_array_equal(inside, expected_inside.reshape(-1, 3))
        assert outside.dtype == inside.dtype == np.int64


def test_warp_kernels_match_numpy(device):
    """The Warp kernels (used on CUDA grids) list the same voxels in the same order as numpy, on every device."""
    for occupancy in _grids():
        grid = wp.array(np.ascontiguousarray(occupancy), dtype=wp.uint8, device=device)
        np.testing.assert_array_equal(_object_voxels_warp(grid), object_voxels(occupancy))
        for found, expected in zip(_surface_layers_warp(grid), surface_layers(occupancy), strict=True):
            np.testing.assert_array_equal(found, expected)


def test_warp_arrays_are_listed_where_they_live(device):
    """A Warp array is accepted on any device and gives the host result."""
    occupancy = _grids()[1]
    grid = wp.array(occupancy, dtype=wp.uint8, device=device)
    np.testing.assert_array_equal(object_voxels(grid), object_voxels(occupancy))
    for found, expected in zip(surface_layers(grid), surface_layers(occupancy), strict=True):
        np.testing.assert_array_equal(found, expected)


def test_tree_from_device_grids_is_the_host_tree(device):
    """build_skeleton_tree gives the same tree fed from the device: the solid's copy there (its layers listed
    there) and the curve's voxels listed there."""
    from rigwarp.thin import thin_voxels
    from rigwarp.tree import build_skeleton_tree

    solid = np.zeros((40, 24, 16), np.uint8)
    solid[4:36, 10:14, 6:10] = 1  # a bar with two arms and a ball at one end
    solid[18:22, 2:22, 6:10] = 1
    ii, jj, kk = np.indices(solid.shape)
    solid[(ii - 32) ** 2 + (jj - 12) ** 2 + (kk - 8) ** 2 <= 25] = 1
    solid_grid = VoxelGrid(solid, np.zeros(3), 0.5)
    curve_grid = thin_voxels(solid_grid, device="cpu")
    host = build_skeleton_tree(curve_grid, solid_grid)
    from_device = build_skeleton_tree(
        curve_grid,
        solid_grid,
        curve_voxels=object_voxels(wp.array(curve_grid.occupancy, dtype=wp.uint8, device=device)),
        solid_device=wp.array(solid, dtype=wp.uint8, device=device),
    )
    for name in ("positions", "parents", "kinds", "thickness"):
        np.testing.assert_array_equal(getattr(from_device, name), getattr(host, name))


def test_tree_rejects_a_device_grid_of_another_shape():
    """A device copy that is not the grid's shape and dtype is refused with the shape it should have, and
    curve voxels that are not the curve's ascending voxel indices are refused."""
    from rigwarp.tree import build_skeleton_tree

    solid = np.zeros((8, 8, 8), np.uint8)
    solid[2:6, 2:6, 2:6] = 1
    grid = VoxelGrid(solid, np.zeros(3), 1.0)
    with pytest.raises(InputError, match=r"solid_device must be the grid's \(nx, ny, nz\) = \(8, 8, 8\)"):
        build_skeleton_tree(grid, grid, solid_device=wp.zeros((8, 8, 7), dtype=wp.uint8, device="cpu"))
    with pytest.raises(InputError, match="curve_voxels"):
        build_skeleton_tree(grid, grid, curve_voxels=solid)
    with pytest.raises(InputError, match="curve_voxels"):  # not ascending, or not curve voxels
        build_skeleton_tree(grid, grid, curve_voxels=object_voxels(solid)[::-1])
    with pytest.raises(InputError, match="curve_voxels"):
        build_skeleton_tree(grid, grid, curve_voxels=np.array([0, 1]))


def test_grid_from_voxels_inverts_object_voxels():
    """Rebuilding a grid from its object voxels gives back its 0/1 occupancy."""
    for occupancy in _grids():
        rebuilt = grid_from_voxels(object_voxels(occupancy), occupancy.shape)
        assert rebuilt.dtype == np.uint8 and rebuilt.shape == occupancy.shape
        np.testing.assert_array_equal(rebuilt, (occupancy != 0).astype(np.uint8))


def test_to_host_copies_device_arrays(device):
    """to_host gives the array's contents on the host, from any device."""
    from rigwarp.device import to_host

    values = np.arange(60, dtype=np.uint8).reshape(3, 4, 5)
    np.testing.assert_array_equal(to_host(wp.array(values, dtype=wp.uint8, device=device)), values)


def test_lists_reject_grids_that_are_not_3d_uint8():
    """A 2-D array or a Warp array of another dtype is refused with a clear message, not a numpy traceback."""
    for bad in (np.ones((4, 4), np.uint8), wp.zeros((2, 2, 2), dtype=wp.float32, device="cpu")):
        for lister in (object_voxels, surface_layers):
            with pytest.raises(InputError, match="voxel grid must be"):
                lister(bad)


def test_surface_layers_can_leave_the_outside_layer_out(device):
    """``outside=False`` (the tree on CUDA, whose thickness needs no outside list) returns it empty and
    the same inside layer."""
    for grid in _grids():
        on_device = wp.array(grid, dtype=wp.uint8, device=device)
        outside, inside = surface_layers(on_device, outside=False)
        assert outside.shape == (0, 3)
        np.testing.assert_array_equal(inside, surface_layers(grid)[1])
