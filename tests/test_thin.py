"""Tests of curve thinning (rigwarp.thin, rigwarp.kernels.thin)."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp
from scipy import ndimage

from rigwarp.errors import InputError
from rigwarp.thin import ThinStats, thin_device, thin_voxels, thin_voxels_with_stats
from rigwarp.types import VoxelGrid

from .kernels_for_tests import simple_mask

STRUCTURE_26 = np.ones((3, 3, 3), dtype=bool)
STRUCTURE_6 = ndimage.generate_binary_structure(3, 1)
CENTER = 13


# --- helpers -----------------------------------------------------------------------------------


def bit_of(di: int, dj: int, dk: int) -> int:
    """Bit of neighbour (di, dj, dk) in a 27-bit neighbourhood mask (the kernels' convention)."""
    return 9 * (di + 1) + 3 * (dj + 1) + (dk + 1)


def mask_of(offsets) -> np.uint32:
    """Neighbourhood mask with the given neighbour offsets set."""
    return np.uint32(sum(1 << bit_of(*o) for o in offsets))


def cubes_of(configs: np.ndarray) -> np.ndarray:
    """Neighbourhood masks (N,) as boolean 3x3x3 cubes (N, 3, 3, 3), index [n, di+1, dj+1, dk+1]."""
    bits = (configs[:, None].astype(np.int64) >> np.arange(27)) & 1
    return bits.astype(bool).reshape(-1, 3, 3, 3)


def reference_simple(configs: np.ndarray) -> np.ndarray:
    """(26, 6)-simplicity of the centre by scipy labelling: T26 == 1 and T6 == 1, shape (N,) bool."""
    cubes = cubes_of(configs)
    n = len(cubes)
    objects = cubes.copy()
    objects[:, 1, 1, 1] = False
    corners = np.zeros((3, 3, 3), dtype=bool)
    corners[::2, ::2, ::2] = True
    background = ~cubes & ~corners
    background[:, 1, 1, 1] = False

    def stacked(blocks: np.ndarray) -> np.ndarray:
        # Blocks along axis 0, each followed by an empty slab so no component spans two blocks.
        out = np.zeros((n, 4, 3, 3), dtype=bool)
        out[:, :3] = blocks
        return out.reshape(4 * n, 3, 3)

    object_labels, _ = ndimage.label(stacked(objects), structure=STRUCTURE_26)
    # Labels are given in raster order, block by block, so each block's labels form one range.
    block_max = np.maximum.accumulate(object_labels.reshape(n, -1).max(axis=1))
    t26 = np.diff(np.concatenate([[0], block_max]))

    background_labels, _ = ndimage.label(stacked(background), structure=STRUCTURE_6)
    faces = background_labels.reshape(n, 4, 3, 3)[:, :3][:, [0, 2, 1, 1, 1, 1], [1, 1, 0, 2, 1, 1], [1, 1, 1, 1, 0, 2]]
    faces = np.sort(faces, axis=1)
    distinct = (faces[:, :1] > 0).sum(axis=1) + ((faces[:, 1:] != faces[:, :-1]) & (faces[:, 1:] > 0)).sum(axis=1)
    return (t26 == 1) & (distinct == 1)


def neighbourhood_masks(occupancy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Indices (M, 3) of the object voxels and their 27-bit neighbourhood masks (M,) uint32."""
    padded = np.pad(occupancy != 0, 1)
    nx, ny, nz = occupancy.shape
    masks = np.zeros(occupancy.shape, dtype=np.uint32)
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            for dk in (-1, 0, 1):
                shifted = padded[1 + di : 1 + di + nx, 1 + dj : 1 + dj + ny, 1 + dk : 1 + dk + nz]
                masks |= shifted.astype(np.uint32) << np.uint32(bit_of(di, dj, dk))
    ijk = np.argwhere(occupancy != 0)
    return ijk, masks[tuple(ijk.T)]


def neighbour_counts(occupancy: np.ndarray) -> np.ndarray:
    """Number of object 26-neighbours of every object voxel, in np.argwhere order."""
    padded = np.pad(occupancy != 0, 1).astype(np.int32)
    counts = ndimage.convolve(padded, np.ones((3, 3, 3), np.int32), mode="constant")[1:-1, 1:-1, 1:-1] - 1
    return counts[occupancy != 0]


def object_components(occupancy: np.ndarray) -> int:
    return ndimage.label(occupancy != 0, structure=STRUCTURE_26)[1]


def background_components(occupancy: np.ndarray) -> int:
    """6-components of the background, the outside of the grid included (one layer of padding)."""
    return ndimage.label(np.pad(occupancy == 0, 1, constant_values=True), structure=STRUCTURE_6)[1]


def euler_characteristic(occupancy: np.ndarray) -> int:
    """Euler characteristic of the union of closed unit cubes at the object voxels ((26, 6) topology)."""
    p = np.pad(occupancy != 0, 1)

    def cells(axes_spanned: tuple[bool, bool, bool]) -> int:
        # A cell spanning an axis lies in one voxel along it; otherwise it touches the two voxels beside it.
        present = np.zeros(tuple(s - 1 for s in p.shape), dtype=bool)
        for a in (0,) if axes_spanned[0] else (0, 1):
            for b in (0,) if axes_spanned[1] else (0, 1):
                for c in (0,) if axes_spanned[2] else (0, 1):
                    present |= p[a : a + present.shape[0], b : b + present.shape[1], c : c + present.shape[2]]
        return int(present.sum())

    kinds = [(x, y, z) for x in (False, True) for y in (False, True) for z in (False, True)]
    return sum((-1) ** sum(kind) * cells(kind) for kind in kinds)


def grid_of(occupancy: np.ndarray) -> VoxelGrid:
    return VoxelGrid(occupancy=occupancy.astype(np.uint8), origin=np.array([0.5, -1.0, 2.0]), voxel_length=0.25)


def random_blobs(rng: np.random.Generator) -> np.ndarray:
    """A union of random balls and boxes on a random grid of at most 20^3."""
    shape = tuple(int(s) for s in rng.integers(6, 21, size=3))
    i, j, k = np.indices(shape)
    occupancy = np.zeros(shape, dtype=bool)
    for _ in range(int(rng.integers(1, 6))):
        centre = rng.uniform(0, shape)
        if rng.random() < 0.5:
            radius = rng.uniform(1.0, 0.45 * min(shape) + 1.0)
            occupancy |= (i - centre[0]) ** 2 + (j - centre[1]) ** 2 + (k - centre[2]) ** 2 <= radius**2
        else:
            half = rng.uniform(0.5, 0.4 * np.array(shape) + 0.5)
            occupancy |= (
                (np.abs(i - centre[0]) <= half[0])
                & (np.abs(j - centre[1]) <= half[1])
                & (np.abs(k - centre[2]) <= half[2])
            )
    return occupancy


def random_noise(rng: np.random.Generator) -> np.ndarray:
    """Random voxels (full of cavities and tunnels) on a small grid."""
    shape = tuple(int(s) for s in rng.integers(4, 11, size=3))
    return rng.random(shape) < rng.uniform(0.2, 0.8)


def assert_thinned_invariants(solid: np.ndarray, curve: np.ndarray) -> None:
    """Topology kept, result a subset of the input, and no voxel left that the algorithm could delete."""
    assert curve.dtype == np.uint8 and curve.shape == solid.shape
    assert not np.any(curve & ~(solid != 0)), "result is not a subset of the input"
    assert object_components(curve) == object_components(solid)
    assert background_components(curve) == background_components(solid)
    assert euler_characteristic(curve) == euler_characteristic(solid)
    if curve.any():
        _, masks = neighbourhood_masks(curve)
        deletable = simple_mask(masks, device="cpu") & (neighbour_counts(curve) != 1)
        assert not deletable.any(), f"{int(deletable.sum())} simple non-end voxels remain"


# --- the simple-point test -----------------------------------------------------------------------


def test_simple_point_matches_scipy_reference_on_random_configurations():
    """Check the kernel's simple test against scipy labelling on 60,000 random neighbourhoods."""
    rng = np.random.default_rng(20100621)
    count = 60_000
    density = rng.uniform(0.02, 0.98, size=(count, 1))
    bits = rng.random((count, 27)) < density
    configs = (bits.astype(np.uint64) << np.arange(27, dtype=np.uint64)).sum(axis=1).astype(np.uint32)
    expected = reference_simple(configs)
    assert 0.2 < expected.mean() < 0.8  # both answers well represented
    np.testing.assert_array_equal(simple_mask(configs, device="cpu"), expected)


def test_simple_point_matches_scipy_reference_on_blob_neighbourhoods():
    """Check the simple test against scipy on every voxel neighbourhood of random blobs and noise."""
    rng = np.random.default_rng(7)
    configs = np.concatenate(
        [neighbourhood_masks(random_blobs(rng))[1] for _ in range(10)]
        + [neighbourhood_masks(random_noise(rng))[1] for _ in range(10)]
    )
    assert len(configs) > 5000
    np.testing.assert_array_equal(simple_mask(configs, device="cpu"), reference_simple(configs))


FACES = [(-1, 0, 0), (1, 0, 0), (0, -1, 0), (0, 1, 0), (0, 0, -1), (0, 0, 1)]
ALL_NEIGHBOURS = [(a, b, c) for a in (-1, 0, 1) for b in (-1, 0, 1) for c in (-1, 0, 1) if (a, b, c) != (0, 0, 0)]
PLANE_K0 = [(a, b, 0) for a in (-1, 0, 1) for b in (-1, 0, 1) if (a, b) != (0, 0)]

HAND_PICKED = {
    "isolated point": ([], False),
    "interior point": (ALL_NEIGHBOURS, False),
    "tip of a line": ([(1, 0, 0)], True),
    "tip of a diagonal line": ([(1, 1, 1)], True),
    "middle of a line": ([(-1, 0, 0), (1, 0, 0)], False),
    "middle of a diagonal line": ([(-1, -1, -1), (1, 1, 1)], False),
    "corner of a 6-path": ([(1, 0, 0), (0, 1, 0)], True),  # the two arms are 26-adjacent
    "bend of a line": ([(1, 0, 0), (-1, 1, 0)], False),  # the two arms touch only through p
    "corner of a thick corner": ([(1, 0, 0), (0, 1, 0), (1, 1, 0)], True),
    "inside a plane": (PLANE_K0, False),
    "edge of a half plane": ([(a, b, 0) for a in (-1, 0, 1) for b in (0, 1) if (a, b) != (0, 0)], True),
    "corner of a box": ([(a, b, c) for a in (0, 1) for b in (0, 1) for c in (0, 1) if (a, b, c) != (0, 0, 0)], True),
    "face of a box": (
        [(a, b, c) for a in (-1, 0, 1) for b in (-1, 0, 1) for c in (0, 1) if (a, b, c) != (0, 0, 0)],
        True,
    ),
    "ring around p (a tunnel)": ([o for o in PLANE_K0 if o not in FACES], False),
    "closing a cavity": ([o for o in ALL_NEIGHBOURS if o != (0, 0, 1)], True),
    "six faces only": (FACES, False),
    "two touching corners only": ([(1, 1, 1), (1, 1, 0)], True),
}


@pytest.mark.parametrize("name", sorted(HAND_PICKED))
def test_simple_point_hand_picked(name):
    """Check the simple test and the scipy reference on a named neighbourhood."""
    offsets, simple = HAND_PICKED[name]
    configs = np.array([mask_of(offsets), mask_of(offsets) | np.uint32(1 << CENTER)], dtype=np.uint32)
    np.testing.assert_array_equal(simple_mask(configs, device="cpu"), [simple, simple])
    np.testing.assert_array_equal(reference_simple(configs), [simple, simple])


# --- invariants on random shapes -----------------------------------------------------------------


@pytest.mark.parametrize("seed", range(12))
def test_thinning_keeps_topology_on_random_blobs(seed):
    """Thin 15 random blob grids: topology kept, subset, fixed point, deterministic."""
    rng = np.random.default_rng(1000 + seed)
    for _ in range(15):
        solid = random_blobs(rng)
        grid = grid_of(solid)
        curve, stats = thin_voxels_with_stats(grid, device="cpu")
        assert_thinned_invariants(solid, curve.occupancy)
        assert stats.deleted_count == int(solid.sum()) - curve.voxel_count
        again = thin_voxels(grid, device="cpu")
        np.testing.assert_array_equal(again.occupancy, curve.occupancy)


@pytest.mark.parametrize("seed", range(4))
def test_thinning_keeps_topology_on_random_noise(seed):
    """Thin 15 random-noise grids (many cavities and tunnels): topology kept, subset, fixed point."""
    rng = np.random.default_rng(2000 + seed)
    for _ in range(15):
        solid = random_noise(rng)
        curve = thin_voxels(grid_of(solid), device="cpu")
        assert_thinned_invariants(solid, curve.occupancy)


def test_thinning_keeps_grid_placement():
    """Keep shape, origin and voxel size, and leave the input untouched."""
    solid = random_blobs(np.random.default_rng(3)).astype(np.uint8)
    grid = grid_of(solid)
    before = grid.occupancy.copy()
    curve = thin_voxels(grid, device="cpu")
    assert curve.shape == grid.shape
    np.testing.assert_array_equal(curve.origin, grid.origin)
    assert curve.origin is not grid.origin
    assert curve.voxel_length == grid.voxel_length
    np.testing.assert_array_equal(grid.occupancy, before)


# --- known shapes ----------------------------------------------------------------------------------


def capsule(shape, a, b, radius) -> np.ndarray:
    """Voxels whose centre lies within ``radius`` of the segment a-b (grid index units)."""
    points = np.indices(shape).reshape(3, -1).T.astype(np.float64)
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    t = np.clip((points - a) @ (b - a) / np.dot(b - a, b - a), 0.0, 1.0)
    distance = np.linalg.norm(points - (a + t[:, None] * (b - a)), axis=1)
    return (distance <= radius).reshape(shape)


def test_capsule_thins_to_one_line():
    """Thin a capsule to a simple path with two ends spanning most of its axis."""
    solid = capsule((36, 13, 14), (6, 6, 6.5), (29, 6, 6.5), 4.2)
    curve = thin_voxels(grid_of(solid), device="cpu").occupancy
    assert_thinned_invariants(solid, curve)
    counts = neighbour_counts(curve)
    assert np.count_nonzero(counts == 1) == 2
    assert np.all((counts == 1) | (counts == 2))
    ijk = np.argwhere(curve)
    assert ijk[:, 0].min() <= 6 + 2 and ijk[:, 0].max() >= 29 - 2  # reaches the ends of the axis


def test_cylinder_thins_to_one_line():
    """Thin a box-ended cylinder along y to a path with two ends."""
    i, j, k = np.indices((15, 30, 16))
    solid = ((i - 7) ** 2 + (k - 7.5) ** 2 <= 20) & (j >= 3) & (j <= 26)
    curve = thin_voxels(grid_of(solid), device="cpu").occupancy
    assert_thinned_invariants(solid, curve)
    counts = neighbour_counts(curve)
    assert np.count_nonzero(counts == 1) == 2
    assert np.count_nonzero(counts > 2) <= 2


def test_torus_thins_to_one_loop():
    """Thin a solid torus to one closed loop: no ends, Euler characteristic 0, every voxel on the cycle."""
    i, j, k = np.indices((30, 30, 12)).astype(np.float64)
    ring = np.hypot(i - 14.5, j - 14.5)
    solid = (ring - 9.0) ** 2 + (k - 5.5) ** 2 <= 3.2**2
    curve = thin_voxels(grid_of(solid), device="cpu").occupancy
    assert_thinned_invariants(solid, curve)
    assert object_components(curve) == 1
    assert background_components(curve) == background_components(solid) == 1
    assert euler_characteristic(curve) == 0  # one component with one tunnel: the loop is not contractible
    counts = neighbour_counts(curve)
    assert np.all(counts >= 2)
    assert np.mean(counts == 2) >= 0.9
    assert np.count_nonzero(curve) >= 2 * np.pi * 9.0 * 0.7


@pytest.mark.parametrize("arm_count", [3, 4, 5, 6])
def test_star_thins_to_one_junction_with_arm_ends(arm_count):
    """Thin a star of capsules to a tree with one end per arm and one junction cluster."""
    shape = (41, 41, 41)
    centre = np.array([20.0, 20.0, 20.0])
    directions = np.array([(1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)], dtype=np.float64)[
        :arm_count
    ]
    directions[2:] = directions[2:] + np.array([0.3, 0.2, 0.1])  # not all arms axis-aligned
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    solid = np.zeros(shape, dtype=bool)
    for direction in directions:
        solid |= capsule(shape, centre, centre + 16.0 * direction, 3.0)
    curve = thin_voxels(grid_of(solid), device="cpu").occupancy
    assert_thinned_invariants(solid, curve)
    counts = neighbour_counts(curve)
    assert np.count_nonzero(counts == 1) == arm_count
    junction = np.zeros_like(curve)
    junction[tuple(np.argwhere(curve)[counts > 2].T)] = 1
    assert object_components(junction) == 1
    assert np.linalg.norm(np.argwhere(junction).mean(axis=0) - centre) <= 4.0


@pytest.mark.parametrize("size", [(5, 5, 5), (9, 9, 9), (16, 7, 5)])
def test_solid_box_thins_to_a_short_line_or_point(size):
    """Thin a solid box to one short unbranched curve."""
    solid = np.zeros(tuple(s + 4 for s in size), dtype=bool)
    solid[2:-2, 2:-2, 2:-2] = True
    curve = thin_voxels(grid_of(solid), device="cpu").occupancy
    assert_thinned_invariants(solid, curve)
    counts = neighbour_counts(curve)
    assert np.all(counts <= 2)
    assert np.count_nonzero(curve) <= max(size)


@pytest.mark.parametrize(
    "path",
    [
        [(x, 3, 4) for x in range(1, 12)],
        [(2, y, 2) for y in range(0, 9)],
        [(5, 5, z) for z in range(1, 10)],
        [(t + 1, t + 1, t + 1) for t in range(8)],
        [(t + 1, 2, t + 1) for t in range(8)],
        # a polyline that bends through diagonal steps (a 6-step corner would be simple)
        [(1, 1, 1), (2, 1, 1), (3, 1, 1), (4, 2, 1), (4, 3, 1), (4, 4, 2), (4, 4, 3), (5, 5, 4)],
    ],
)
def test_one_voxel_thick_curve_thins_to_itself(path):
    """Keep a one-voxel-thick bar or polyline unchanged."""
    solid = np.zeros((13, 10, 11), dtype=np.uint8)
    solid[tuple(np.array(path).T)] = 1
    curve, stats = thin_voxels_with_stats(grid_of(solid), device="cpu")
    np.testing.assert_array_equal(curve.occupancy, solid)
    assert stats.deleted_count == 0


@pytest.mark.parametrize("shape", [(0, 0, 0), (0, 4, 5), (6, 5, 4)])
def test_empty_grid_returns_empty(shape):
    """Return an empty grid of the same shape for an empty input."""
    curve, stats = thin_voxels_with_stats(grid_of(np.zeros(shape, dtype=np.uint8)), device="cpu")
    assert curve.shape == shape and curve.occupancy.dtype == np.uint8
    assert curve.voxel_count == 0
    assert stats.deleted_count == 0


@pytest.mark.parametrize("position", [(0, 0, 0), (2, 3, 1), (4, 4, 4)])
def test_single_voxel_stays(position):
    """Keep a lone voxel, also at the grid's corner."""
    solid = np.zeros((5, 5, 5), dtype=np.uint8)
    solid[position] = 1
    np.testing.assert_array_equal(thin_voxels(grid_of(solid), device="cpu").occupancy, solid)


def test_full_grid_touching_every_side_thins():
    """Thin a grid that is object everywhere (voxels beyond the grid count as background)."""
    solid = np.ones((7, 6, 5), dtype=np.uint8)
    curve = thin_voxels(grid_of(solid), device="cpu").occupancy
    assert_thinned_invariants(solid, curve)
    assert 1 <= np.count_nonzero(curve) <= 7


def test_accepts_bool_and_strided_occupancy():
    """Treat any non-zero value as object, for bool, int and non-contiguous inputs alike."""
    solid = random_blobs(np.random.default_rng(11))
    expected = thin_voxels(grid_of(solid), device="cpu").occupancy
    as_bool = VoxelGrid(occupancy=solid, origin=np.zeros(3), voxel_length=1.0)
    as_int = VoxelGrid(occupancy=solid.astype(np.int64) * 7, origin=np.zeros(3), voxel_length=1.0)
    fortran = VoxelGrid(occupancy=np.asfortranarray(solid), origin=np.zeros(3), voxel_length=1.0)
    for grid in (as_bool, as_int, fortran):
        np.testing.assert_array_equal(thin_voxels(grid, device="cpu").occupancy, expected)


def test_max_iterations_stops_early():
    """Stop after max_iterations, with an intermediate result that keeps topology."""
    solid = np.zeros((20, 20, 20), dtype=np.uint8)
    solid[2:18, 3:17, 4:16] = 1
    full, full_stats = thin_voxels_with_stats(grid_of(solid), device="cpu")
    assert full_stats.iterations > 2
    partial, stats = thin_voxels_with_stats(grid_of(solid), max_iterations=2, device="cpu")
    assert stats.iterations == 2
    assert full.voxel_count < partial.voxel_count < int(solid.sum())
    assert object_components(partial.occupancy) == 1
    assert euler_characteristic(partial.occupancy) == 1
    untouched, zero_stats = thin_voxels_with_stats(grid_of(solid), max_iterations=0, device="cpu")
    np.testing.assert_array_equal(untouched.occupancy, solid)
    assert zero_stats == ThinStats(0, 0, zero_stats.seconds)


def test_stats_count_iterations_to_the_fixed_point():
    """Count iterations up to and including the one that deleted nothing."""
    solid = np.zeros((12, 12, 12), dtype=np.uint8)
    solid[2:10, 2:10, 2:10] = 1
    curve, stats = thin_voxels_with_stats(grid_of(solid), device="cpu")
    again, limited = thin_voxels_with_stats(grid_of(solid), max_iterations=stats.iterations - 1, device="cpu")
    np.testing.assert_array_equal(again.occupancy, curve.occupancy)  # the last iteration changed nothing
    assert limited.iterations == stats.iterations - 1
    assert stats.deleted_count == int(solid.sum()) - curve.voxel_count
    assert stats.seconds > 0.0


@pytest.mark.parametrize("bad", [-1, 1.5, "3", True])
def test_rejects_bad_max_iterations(bad):
    """Reject a max_iterations that is negative or not an integer."""
    with pytest.raises(InputError, match="max_iterations"):
        thin_voxels(grid_of(np.ones((3, 3, 3))), max_iterations=bad, device="cpu")


def test_rejects_non_3d_occupancy():
    """Reject an occupancy that is not 3-D, naming its shape."""
    grid = VoxelGrid(occupancy=np.ones((4, 4), dtype=np.uint8), origin=np.zeros(3), voxel_length=1.0)
    with pytest.raises(InputError, match=r"3-D.*\(4, 4\)"):
        thin_voxels(grid, device="cpu")


def test_rejects_non_grid():
    """Reject an argument that is not a VoxelGrid."""
    with pytest.raises(InputError, match="VoxelGrid"):
        thin_voxels(np.ones((3, 3, 3)), device="cpu")


# --- device-resident loop -----------------------------------------------------------------------------


@pytest.mark.parametrize(("check_every", "max_threads"), [(1, None), (3, None), (8, None), (1, 1), (3, 7), (8, 64)])
def test_bounded_loop_matches_exact_loop(check_every, max_threads):
    """Give the same curve and stats with fixed-size grid-stride launches (capacity-sized, or capped so one
    thread walks many entries) and rare status reads as with exact launches."""
    rng = np.random.default_rng(11)
    for solid in [random_blobs(rng) for _ in range(4)] + [random_noise(rng) for _ in range(2)]:
        occupancy = wp.array(solid.astype(np.uint8), dtype=wp.uint8, device="cpu")
        exact, exact_stats = thin_device(occupancy, loop="exact")
        bounded, bounded_stats = thin_device(
            occupancy, loop="bounded", check_every=check_every, max_threads=max_threads
        )
        np.testing.assert_array_equal(exact.numpy(), bounded.numpy())
        assert (exact_stats.iterations, exact_stats.deleted_count) == (
            bounded_stats.iterations,
            bounded_stats.deleted_count,
        )


@pytest.mark.parametrize("limit", [1, 2, 5])
def test_bounded_loop_honours_max_iterations(limit):
    """Stop the bounded loop after max_iterations, like the exact loop, mid-way between status reads."""
    solid = capsule((30, 15, 15), (6, 7, 7), (23, 7, 7), 5.5)
    occupancy = wp.array(solid.astype(np.uint8), dtype=wp.uint8, device="cpu")
    exact, exact_stats = thin_device(occupancy, loop="exact", max_iterations=limit)
    bounded, bounded_stats = thin_device(occupancy, loop="bounded", check_every=4, max_iterations=limit)
    assert exact_stats.iterations == bounded_stats.iterations == limit
    np.testing.assert_array_equal(exact.numpy(), bounded.numpy())


def test_thin_device_keeps_the_input_and_matches_thin_voxels():
    """Leave the device input unchanged and return the curve thin_voxels returns, on the device."""
    solid = capsule((24, 11, 11), (5, 5, 5), (18, 5, 5), 3.5).astype(np.uint8) * 3
    occupancy = wp.array(solid, dtype=wp.uint8, device="cpu")
    curve, stats = thin_device(occupancy)
    assert isinstance(curve, wp.array) and curve.shape == solid.shape and curve.dtype == wp.uint8
    np.testing.assert_array_equal(occupancy.numpy(), solid)
    np.testing.assert_array_equal(curve.numpy(), thin_voxels(grid_of(solid), device="cpu").occupancy)
    assert stats.deleted_count == np.count_nonzero(solid) - np.count_nonzero(curve.numpy())


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"check_every": 0}, "check_every"),
        ({"loop": "fast"}, "loop"),
        ({"loop": "graph"}, "graph"),
        ({"max_threads": 0}, "max_threads"),
        ({"max_threads": 2.5}, "max_threads"),
    ],
)
def test_thin_device_rejects_bad_options(kwargs, match):
    """Reject a bad check_every, an unknown loop, a graph loop on the CPU, and a bad thread limit."""
    occupancy = wp.array(np.ones((3, 3, 3), np.uint8), dtype=wp.uint8, device="cpu")
    with pytest.raises(InputError, match=match):
        thin_device(occupancy, **kwargs)


def test_thin_device_rejects_a_numpy_array():
    """Reject an occupancy that is not a 3-D uint8 Warp array."""
    with pytest.raises(InputError, match="3-D uint8 Warp array"):
        thin_device(np.ones((3, 3, 3), np.uint8))


# --- devices -----------------------------------------------------------------------------------------


@pytest.mark.skipif(not wp.is_cuda_available(), reason="needs a CUDA device")
@pytest.mark.parametrize(("loop", "max_threads"), [("bounded", None), ("graph", None), ("graph", 97)])
def test_cuda_loops_match_cpu(loop, max_threads):
    """Give the CPU's curve and stats with each CUDA loop (graph where conditional nodes exist), with the
    default thread limit and with one small enough that every thread walks many entries."""
    if loop == "graph" and not wp.is_conditional_graph_supported():
        pytest.skip("CUDA conditional graph nodes unavailable")
    rng = np.random.default_rng(12)
    for solid in [random_blobs(rng) for _ in range(5)]:
        cpu, cpu_stats = thin_device(wp.array(solid.astype(np.uint8), dtype=wp.uint8, device="cpu"))
        cuda, cuda_stats = thin_device(
            wp.array(solid.astype(np.uint8), dtype=wp.uint8, device="cuda:0"),
            loop=loop,
            check_every=3,
            max_threads=max_threads,
        )
        np.testing.assert_array_equal(cpu.numpy(), cuda.numpy())
        assert (cpu_stats.iterations, cpu_stats.deleted_count) == (cuda_stats.iterations, cuda_stats.deleted_count)


@pytest.mark.skipif(not wp.is_cuda_available(), reason="needs a CUDA device")
def test_cpu_and_cuda_agree_bit_for_bit():
    """Give identical curves and stats on CPU and CUDA for random blobs and a star."""
    rng = np.random.default_rng(5)
    grids = [random_blobs(rng) for _ in range(20)] + [random_noise(rng) for _ in range(10)]
    star = np.zeros((41, 41, 41), dtype=bool)
    for direction in np.eye(3):
        star |= capsule(star.shape, (20, 20, 20), 20 + 16 * direction, 3.0)
        star |= capsule(star.shape, (20, 20, 20), 20 - 16 * direction, 2.5)
    grids.append(star)
    for solid in grids:
        cpu, cpu_stats = thin_voxels_with_stats(grid_of(solid), device="cpu")
        cuda, cuda_stats = thin_voxels_with_stats(grid_of(solid), device="cuda:0")
        np.testing.assert_array_equal(cpu.occupancy, cuda.occupancy)
        assert (cpu_stats.iterations, cpu_stats.deleted_count) == (cuda_stats.iterations, cuda_stats.deleted_count)
    configs = np.random.default_rng(6).integers(0, 2**27, size=20_000, dtype=np.uint32)
    np.testing.assert_array_equal(simple_mask(configs, device="cpu"), simple_mask(configs, device="cuda:0"))


def test_device_fixture_runs(device):
    """Thin a capsule on every available device and keep its topology."""
    solid = capsule((24, 11, 11), (5, 5, 5), (18, 5, 5), 3.5)
    curve = thin_voxels(grid_of(solid), device=device).occupancy
    assert_thinned_invariants(solid, curve)
