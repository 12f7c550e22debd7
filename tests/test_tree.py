"""Tests of rigwarp.tree.build_skeleton_tree on curve voxels drawn by hand into small grids."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from rigwarp import tree as tree_module
from rigwarp import tree_ends
from rigwarp.errors import InputError, SkeletonError
from rigwarp.tree_thickness import SolidSurface
from rigwarp.types import NodeKind, VoxelGrid


def build_skeleton_tree(*args, **kwargs):
    """The tree without end extension, so hand-drawn curves keep their exact node counts."""
    kwargs.setdefault("extend_ends", False)
    return tree_module.build_skeleton_tree(*args, **kwargs)


def _draw(occupancy: np.ndarray, a, b) -> None:
    """Mark the voxels of a 26-connected digital segment from voxel a to voxel b (both included)."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    steps = int(np.max(np.abs(b - a)))
    for t in np.linspace(0.0, 1.0, steps + 1):
        occupancy[tuple(np.rint(a + t * (b - a)).astype(int))] = 1


def _grids(curve: np.ndarray, solid: np.ndarray | None = None, *, origin=(0.0, 0.0, 0.0), voxel_size=1.0):
    """Curve and solid VoxelGrids; the default solid is the curve dilated by a ball of radius 2."""
    if solid is None:
        ball = ndimage.generate_binary_structure(3, 1)
        solid = ndimage.binary_dilation(curve, structure=ball, iterations=2)
    origin = np.asarray(origin, dtype=np.float64)
    return (
        VoxelGrid(curve.astype(np.uint8), origin, voxel_size),
        VoxelGrid(np.asarray(solid, dtype=np.uint8), origin.copy(), voxel_size),
    )


def _check_tree(sk) -> None:
    """Assert the structural invariants every skeleton has."""
    n = sk.node_count
    assert sk.positions.shape == (n, 3) and sk.thickness.shape == (n,) and sk.kinds.shape == (n,)
    assert sk.root == 0 and sk.parents[0] == -1
    assert np.all(sk.parents[1:] < np.arange(1, n)) and np.all(sk.parents[1:] >= 0)
    degree = np.bincount(sk.parents[1:], minlength=n) + (sk.parents >= 0)
    expected = np.where(degree <= 1, NodeKind.END, np.where(degree == 2, NodeKind.FLOW, NodeKind.CONNECTION))
    np.testing.assert_array_equal(sk.kinds, expected)


def _star(arm_vectors, *, size=41):
    center = np.array([size // 2] * 3)
    occupancy = np.zeros((size,) * 3, dtype=np.uint8)
    for v in arm_vectors:
        _draw(occupancy, center, center + np.asarray(v))
    return occupancy, center


def test_straight_line_has_two_ends_and_no_segments():
    """Walk a straight line into two ends, flow nodes between them and no segments."""
    occupancy = np.zeros((24, 9, 9), dtype=np.uint8)
    occupancy[2:22, 4, 4] = 1
    sk = build_skeleton_tree(*_grids(occupancy))
    _check_tree(sk)
    assert sk.node_count == 20
    assert len(sk.end_nodes) == 2 and len(sk.connection_nodes) == 0
    assert sk.segments == []
    assert sk.kinds[sk.root] == NodeKind.END


def test_star_arms_become_segments_with_drawn_lengths():
    """Give a five-arm star one connection node, five ends and segments as long as the drawn arms."""
    arms = [(12, 0, 0), (-9, 0, 0), (0, 15, 0), (0, -10, -10), (7, 7, 7)]
    occupancy, center = _star(arms)
    sk = build_skeleton_tree(*_grids(occupancy))
    _check_tree(sk)
    assert len(sk.connection_nodes) == 1 and len(sk.end_nodes) == 5 and len(sk.segments) == 5
    hub = sk.connection_nodes[0]
    assert sk.root == hub
    # Arms touch each other diagonally next to the centre, so the hub merges a few voxels.
    assert np.linalg.norm(sk.positions[hub] - (center + 0.5)) < 1.0
    drawn = sorted(float(np.linalg.norm(v)) for v in arms)
    measured = sorted(s.length for s in sk.segments)
    np.testing.assert_allclose(measured, drawn, atol=1.0)
    tips = sorted(map(tuple, (center + np.asarray(arms) + 0.5).tolist()))
    assert sorted(map(tuple, sk.positions[sk.end_nodes].tolist())) == tips


def test_thick_junction_cluster_merges_into_one_node():
    """Merge a 2x2x2 block of junction voxels with four arms into one connection node at its centre."""
    occupancy = np.zeros((40, 40, 40), dtype=np.uint8)
    occupancy[19:21, 19:21, 19:21] = 1
    _draw(occupancy, (18, 19, 19), (5, 19, 19))
    _draw(occupancy, (21, 20, 20), (34, 20, 20))
    _draw(occupancy, (19, 21, 20), (19, 35, 20))
    _draw(occupancy, (20, 19, 18), (20, 19, 4))
    sk = build_skeleton_tree(*_grids(occupancy))
    _check_tree(sk)
    assert len(sk.connection_nodes) == 1 and len(sk.end_nodes) == 4
    np.testing.assert_allclose(sk.positions[sk.connection_nodes[0]], [20.0, 20.0, 20.0])


def test_staircase_corner_triangles_make_no_fake_junctions():
    """Walk a face-connected staircase (full of 26-connectivity triangles) into a plain line."""
    occupancy = np.zeros((30, 30, 5), dtype=np.uint8)
    for step in range(12):
        occupancy[2 + step, 2 + step, 2] = 1
        occupancy[3 + step, 2 + step, 2] = 1
    sk = build_skeleton_tree(*_grids(occupancy), spur_ratio=0.0)
    _check_tree(sk)
    assert len(sk.connection_nodes) == 0 and len(sk.end_nodes) == 2
    assert sk.node_count == int(occupancy.sum())  # no voxel was merged into a fake junction


def _lollipop(notch_angle: float):
    """A ring of radius 10 with a stick, in a solid that is 3 voxels thick except for a notch."""
    size = 48
    occupancy = np.zeros((size, size, 9), dtype=np.uint8)
    c = np.array([20.0, 24.0])
    angles = np.linspace(0.0, 2 * np.pi, 400, endpoint=False)
    ring = np.rint(c + 10 * np.stack([np.cos(angles), np.sin(angles)], axis=1)).astype(int)
    occupancy[ring[:, 0], ring[:, 1], 4] = 1
    occupancy[31:46, 24, 4] = 1  # the stick leaves the ring at angle 0
    distance = ndimage.distance_transform_edt(occupancy == 0)
    solid = distance <= 3.0
    notch = np.rint(c + 10 * np.array([np.cos(notch_angle), np.sin(notch_angle)])).astype(int)
    ii, jj, _ = np.indices(occupancy.shape)
    near_notch = (ii - notch[0]) ** 2 + (jj - notch[1]) ** 2 <= 9
    solid &= ~near_notch | (distance <= 1.0)
    return occupancy, solid, np.array([notch[0], notch[1], 4]) + 0.5


def test_loop_is_cut_at_its_thinnest_point():
    """Break a lollipop's ring at the notch where the solid is thinnest, leaving a three-ended tree."""
    occupancy, solid, notch = _lollipop(notch_angle=np.pi * 0.8)
    sk = build_skeleton_tree(*_grids(occupancy, solid))
    _check_tree(sk)
    assert len(sk.connection_nodes) == 1 and len(sk.end_nodes) == 3
    np.testing.assert_allclose(sk.positions[sk.connection_nodes[0]][:2], [30.5, 24.5], atol=1.5)
    cut_ends = [e for e in sk.end_nodes if sk.positions[e][0] < 30]
    assert len(cut_ends) == 2
    assert np.linalg.norm(np.subtract(*sk.positions[cut_ends])) < 1.8  # one edge of the ring was cut
    for e in cut_ends:
        assert np.linalg.norm(sk.positions[e] - notch) < 2.5
    # The notch decides: moving it moves the cut.
    occupancy, solid, notch = _lollipop(notch_angle=np.pi * 1.3)
    sk = build_skeleton_tree(*_grids(occupancy, solid))
    assert all(np.linalg.norm(sk.positions[e] - notch) < 2.5 for e in sk.end_nodes if sk.positions[e][0] < 30)


def _line_with_branches(branch_lengths):
    occupancy = np.zeros((60, 40, 20), dtype=np.uint8)
    occupancy[5:55, 10, 10] = 1
    for x, length in zip((20, 40), branch_lengths, strict=True):
        occupancy[x, 11 : 11 + length, 10] = 1
    ii, jj, kk = np.indices(occupancy.shape)
    solid = ((jj - 10) ** 2 + (kk - 10) ** 2 <= 36) & (ii >= 2) & (ii < 58)  # a radius-6 cylinder
    solid |= ndimage.binary_dilation(occupancy, iterations=2)
    return occupancy, solid


def test_short_spur_is_pruned_and_long_branch_kept():
    """Prune a 2-voxel spur off a thick cylinder's axis and keep a 20-voxel branch."""
    occupancy, solid = _line_with_branches((2, 20))
    sk = build_skeleton_tree(*_grids(occupancy, solid))
    _check_tree(sk)
    assert len(sk.connection_nodes) == 1 and len(sk.end_nodes) == 3
    np.testing.assert_allclose(sk.positions[sk.connection_nodes[0]], [40.5, 10.5, 10.5])
    assert sk.node_count == 50 + 20
    unpruned = build_skeleton_tree(*_grids(occupancy, solid), spur_ratio=0.0)
    assert len(unpruned.end_nodes) == 4 and unpruned.node_count == 50 + 22
    by_length = build_skeleton_tree(*_grids(occupancy, solid), spur_ratio=0.0, min_spur_length=5.0)
    assert len(by_length.end_nodes) == 3


def test_pruning_keeps_two_ends_of_a_star_of_short_arms():
    """Keep the two longest arms of a star whose arms are all spurs, so the line keeps its ends."""
    occupancy, center = _star([(4, 0, 0), (-3, 0, 0), (0, 2, 0)], size=15)
    solid = np.zeros_like(occupancy)
    solid[1:-1, 1:-1, 1:-1] = 1  # thick everywhere: every arm is shorter than 1.5 * thickness
    sk = build_skeleton_tree(*_grids(occupancy, solid))
    _check_tree(sk)
    assert len(sk.end_nodes) == 2 and len(sk.connection_nodes) == 0
    ends = sorted(sk.positions[sk.end_nodes][:, 0].tolist())
    np.testing.assert_allclose(ends, [center[0] - 3 + 0.5, center[0] + 4 + 0.5])


def test_root_is_the_most_central_connection_node():
    """Root an H-shaped tree at the connection node nearer the middle, or at the one nearest ``root``."""
    occupancy = np.zeros((60, 40, 5), dtype=np.uint8)
    occupancy[10:50, 20, 2] = 1
    occupancy[20, 5:35, 2] = 1
    occupancy[32, 8:33, 2] = 1
    sk = build_skeleton_tree(*_grids(occupancy), spur_ratio=0.0)
    _check_tree(sk)
    assert sk.kinds[sk.root] == NodeKind.CONNECTION
    connections = sk.connection_nodes
    assert len(connections) == 2
    np.testing.assert_allclose(sk.positions[sk.root][:2], [32.5, 20.5])
    start = int(np.ravel_multi_index((12, 20, 2), occupancy.shape))
    rooted = build_skeleton_tree(*_grids(occupancy), spur_ratio=0.0, root=start)
    np.testing.assert_allclose(rooted.positions[rooted.root][:2], [20.5, 20.5])
    _check_tree(rooted)


def test_smoothing_fixes_ends_and_flattens_a_staircase():
    """Smooth a zig-zag staircase branch toward its diagonal while ends and connections stay put."""
    occupancy = np.zeros((50, 50, 5), dtype=np.uint8)
    occupancy[2:40, 2, 2] = 1
    for step in range(14):
        occupancy[20 + step, 3 + step, 2] = 1
        occupancy[20 + step, 4 + step, 2] = 1
    raw = build_skeleton_tree(*_grids(occupancy), spur_ratio=0.0, smooth_window=1)
    smooth = build_skeleton_tree(*_grids(occupancy), spur_ratio=0.0, smooth_window=5)
    np.testing.assert_array_equal(raw.parents, smooth.parents)
    fixed = raw.kinds != NodeKind.FLOW
    assert fixed.sum() == 4
    np.testing.assert_array_equal(raw.positions[fixed], smooth.positions[fixed])

    def zigzag(sk):
        segment = max(sk.segments, key=lambda s: np.ptp(sk.positions[s.nodes][:, 1]))
        across = sk.positions[segment.nodes] @ np.array([1.0, -1.0, 0.0])  # across the stair's diagonal
        return np.abs(np.diff(across, 2)).mean()

    assert zigzag(smooth) < 0.5 * zigzag(raw)
    # The straight flow nodes of the long arm do not move.
    straight = (raw.kinds == NodeKind.FLOW) & (raw.positions[:, 1] == 2.5)
    np.testing.assert_allclose(raw.positions[straight], smooth.positions[straight], atol=1e-12)


def test_positions_are_in_mesh_units():
    """Place nodes at origin + (ijk + 0.5) * voxel_size and measure segments in mesh units."""
    arms = [(10, 0, 0), (0, 8, 0), (0, 0, -6)]
    occupancy, _ = _star(arms, size=25)
    origin, voxel_size = np.array([-3.0, 2.0, 10.0]), 0.25
    sk = build_skeleton_tree(*_grids(occupancy, origin=origin, voxel_size=voxel_size), smooth_window=1)
    unit = build_skeleton_tree(*_grids(occupancy), smooth_window=1)
    np.testing.assert_allclose(sk.positions, origin + unit.positions * voxel_size)
    np.testing.assert_allclose(sk.thickness, unit.thickness * voxel_size)
    np.testing.assert_allclose(sorted(s.length for s in sk.segments), np.sort(np.linalg.norm(arms, axis=1)) * 0.25)
    ijk = sk.curve.indices(sk.positions)
    assert np.all(sk.curve.occupancy[tuple(ijk.T)] == 1)


def test_path_and_path_length_agree_with_segments():
    """Match GeometricSkeleton.path and path_length with every segment's nodes and length."""
    occupancy, _ = _star([(12, 3, 0), (-9, 0, 4), (0, 15, 0), (0, -10, -10)])
    sk = build_skeleton_tree(*_grids(occupancy))
    assert len(sk.segments) == 4
    for s in sk.segments:
        assert sk.kinds[s.start] == NodeKind.CONNECTION and sk.kinds[s.end] == NodeKind.END
        np.testing.assert_array_equal(sk.path(s.start, s.end), s.nodes)
        assert sk.path_length(s.nodes) == pytest.approx(s.length)
    assert sorted(s.end for s in sk.segments) == sk.end_nodes.tolist()


def test_thickness_is_the_distance_transform_of_a_cylinder():
    """Sample the solid's Euclidean distance transform, in mesh units, at every node's voxel."""
    ii, jj, kk = np.indices((40, 21, 21))
    solid = ((jj - 10) ** 2 + (kk - 10) ** 2 <= 49) & (ii >= 3) & (ii < 37)
    occupancy = np.zeros(solid.shape, dtype=np.uint8)
    occupancy[6:34, 10, 10] = 1
    voxel_size = 0.5
    sk = build_skeleton_tree(*_grids(occupancy, solid, voxel_size=voxel_size, origin=(1.0, 1.0, 1.0)))
    edt = ndimage.distance_transform_edt(solid) * voxel_size
    ijk = sk.solid.indices(sk.positions)
    np.testing.assert_allclose(sk.thickness, edt[tuple(ijk.T)])
    assert sk.thickness.min() == pytest.approx(4 * voxel_size)  # the ends, 4 voxels from the caps' outside
    assert sk.thickness.max() == pytest.approx(np.sqrt(50) * voxel_size)  # (5, 5) off the axis: 50 > 49


def test_merged_node_thickness_is_the_max_over_its_voxels():
    """Give a merged junction the largest distance-transform value of its voxels."""
    occupancy = np.zeros((40, 40, 40), dtype=np.uint8)
    occupancy[19:21, 19:21, 19:21] = 1
    _draw(occupancy, (18, 19, 19), (5, 19, 19))
    _draw(occupancy, (21, 20, 20), (34, 20, 20))
    _draw(occupancy, (19, 21, 20), (19, 35, 20))
    ii, jj, kk = np.indices(occupancy.shape)
    solid = ndimage.binary_dilation(occupancy, iterations=2) | ((ii - 21) ** 2 + (jj - 21) ** 2 + (kk - 21) ** 2 <= 25)
    sk = build_skeleton_tree(*_grids(occupancy, solid))
    edt = ndimage.distance_transform_edt(solid)
    assert sk.thickness[sk.connection_nodes[0]] == pytest.approx(edt[19:21, 19:21, 19:21].max())


def test_build_is_deterministic():
    """Return identical arrays and segments when run twice on the same noisy input."""
    rng = np.random.default_rng(7)
    occupancy, _ = _star([tuple(v) for v in rng.integers(-14, 15, size=(6, 3))])
    occupancy[rng.integers(0, 41, 40), rng.integers(0, 41, 40), rng.integers(0, 41, 40)] = 1
    a = build_skeleton_tree(*_grids(occupancy))
    b = build_skeleton_tree(*_grids(occupancy))
    _check_tree(a)
    for name in ("positions", "parents", "kinds", "thickness"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert [(s.start, s.end, s.length) for s in a.segments] == [(s.start, s.end, s.length) for s in b.segments]


def test_only_the_largest_component_is_kept():
    """Drop small separate components (eyes) and keep the body."""
    occupancy = np.zeros((30, 30, 10), dtype=np.uint8)
    occupancy[2:25, 5, 5] = 1
    occupancy[10:13, 20, 5] = 1
    occupancy[27, 27, 5] = 1
    sk = build_skeleton_tree(*_grids(occupancy))
    assert sk.node_count == 23
    assert np.all(sk.positions[:, 1] == 5.5)


def test_single_voxel_is_one_end_node():
    """Turn a one-voxel curve into one END node that is its own root."""
    occupancy = np.zeros((5, 5, 5), dtype=np.uint8)
    occupancy[2, 2, 2] = 1
    sk = build_skeleton_tree(*_grids(occupancy))
    assert sk.node_count == 1 and sk.kinds.tolist() == [NodeKind.END] and sk.parents.tolist() == [-1]
    assert sk.segments == [] and "tree" in sk.timings


def test_empty_curve_raises_skeleton_error():
    """Reject an empty curve grid with a SkeletonError naming the problem."""
    occupancy = np.zeros((5, 5, 5), dtype=np.uint8)
    with pytest.raises(SkeletonError, match="no skeleton voxels"):
        build_skeleton_tree(*_grids(occupancy, np.ones_like(occupancy)))


def test_rejects_bad_arguments():
    """Reject mismatched grids, out-of-range parameters and a root that is no curve voxel."""
    occupancy = np.zeros((9, 9, 9), dtype=np.uint8)
    occupancy[2:7, 4, 4] = 1
    curve, solid = _grids(occupancy)
    with pytest.raises(InputError, match="shape"):
        build_skeleton_tree(curve, VoxelGrid(solid.occupancy[:-1], solid.origin, 1.0))
    with pytest.raises(InputError, match="origin"):
        build_skeleton_tree(curve, VoxelGrid(solid.occupancy, solid.origin + 1.0, 1.0))
    with pytest.raises(InputError, match="spur_ratio"):
        build_skeleton_tree(curve, solid, spur_ratio=-1.0)
    with pytest.raises(InputError, match="smooth_window"):
        build_skeleton_tree(curve, solid, smooth_window=-2)
    with pytest.raises(InputError, match="root"):
        build_skeleton_tree(curve, solid, root=0)
    with pytest.raises(InputError, match="VoxelGrid"):
        build_skeleton_tree(occupancy, solid)


def _capsule_star(size=96, radius=5.0):
    """A ball with five capsule arms, each with a bump half-way that a thinning turns into a spur."""
    center = np.full(3, size / 2)
    directions = np.array([[1, 0, 0], [-0.5, 0.85, 0], [-0.5, -0.85, 0], [0.2, 0.3, 0.93], [0.1, -0.2, -0.97]])
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    bump_sides = np.array([[0, 1, 0], [0, 0, 1], [0, 0, 1], [1, 0, 0], [1, 0, 0]])
    lengths = np.array([26.0, 22.0, 24.0, 20.0, 25.0]) * size / 72
    tips = center + directions * lengths[:, None]
    points = np.indices((size,) * 3).reshape(3, -1).T + 0.5
    solid = np.linalg.norm(points - center, axis=1) <= radius * 1.8
    for tip, side in zip(tips, bump_sides, strict=True):
        axis = tip - center
        t = np.clip((points - center) @ axis / (axis @ axis), 0.0, 1.0)
        solid |= np.linalg.norm(points - center - t[:, None] * axis, axis=1) <= radius
        solid |= np.linalg.norm(points - (center + 0.6 * axis + radius * side), axis=1) <= 0.7 * radius
    return solid.reshape((size,) * 3), tips, radius


def test_skeletonized_capsule_star_has_five_ends_near_the_tips():
    """Prune skimage's skeleton of a bumpy five-capsule star down to five ends near the capsule tips."""
    morphology = pytest.importorskip("skimage.morphology")
    solid, tips, radius = _capsule_star()
    curve = morphology.skeletonize(solid).astype(np.uint8)
    unpruned = build_skeleton_tree(*_grids(curve, solid), spur_ratio=0.0)
    assert len(unpruned.end_nodes) > 5  # the bumps left spurs
    sk = build_skeleton_tree(*_grids(curve, solid))
    _check_tree(sk)
    ends = sk.positions[sk.end_nodes]
    assert len(ends) == 5 and len(sk.segments) == 5 and len(sk.connection_nodes) == 1
    distance = np.linalg.norm(ends[:, None] - tips[None], axis=2)
    assert sorted(distance.argmin(axis=1).tolist()) == [0, 1, 2, 3, 4]
    assert distance.min(axis=1).max() < radius + 1.5  # thinning stops about a radius short of a tip


def test_end_extension_reaches_the_surface():
    """Extend each end node along its chain until it leaves the solid, a blob's centre to its top."""
    occupancy = np.zeros((15, 40, 15), dtype=np.uint8)
    occupancy[7, 3:26, 7] = 1  # the curve ends at the blob's centre, y = 25
    solid = np.zeros_like(occupancy)
    solid[6:9, 2:26, 6:9] = 1
    ii, jj, kk = np.indices(occupancy.shape)
    solid[(ii - 7) ** 2 + (jj - 25) ** 2 + (kk - 7) ** 2 <= 36] = 1  # radius-6 head on a neck
    plain = build_skeleton_tree(*_grids(occupancy, solid))
    extended = tree_module.build_skeleton_tree(*_grids(occupancy, solid))
    top = max(extended.positions[e][1] for e in extended.end_nodes)
    assert max(plain.positions[e][1] for e in plain.end_nodes) < 26.0
    assert 30.5 <= top <= 32.0  # the blob's surface is at y = 25.5 + 6
    assert np.all(extended.parents[plain.node_count :] < np.arange(plain.node_count, extended.node_count))
    assert len(extended.end_nodes) == len(plain.end_nodes)


def _dense_region_boundary(occupancy, lo, hi, first_center, size, point, reach):
    """The search set by its definition, over the whole box (the reference for the sparse search)."""
    box = occupancy[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]] > 0
    axes = [(first_center[a] + size * np.arange(hi[a] - lo[a]) - point[a]) ** 2 for a in range(3)]
    region = box & ((axes[0][:, None, None] + axes[1][None, :, None] + axes[2][None, None, :]) <= reach * reach)
    interior = ndimage.binary_erosion(region, structure=ndimage.generate_binary_structure(3, 1), border_value=0)
    return np.argwhere(region & ~interior)


@pytest.mark.parametrize("seed", range(8))
def test_region_boundary_is_the_solid_ball_boundary(seed):
    """The end-extension search set: voxels of solid ∩ ball ∩ box with a face neighbour outside it, in C
    order, the same as a dense sweep of the box finds; balls inside the grid, clipped by its faces and by
    a box smaller than the ball, on solids of random noise and of a sphere."""
    from rigwarp.tree_ends import _region_boundary

    rng = np.random.default_rng(seed)
    shape = tuple(rng.integers(8, 24, size=3))
    if seed % 2:
        occupancy = (rng.random(shape) < 0.7).astype(np.uint8)
    else:
        ii, jj, kk = np.indices(shape)
        centre = np.array(shape) * rng.uniform(0.3, 0.7, size=3)
        occupancy = ((ii - centre[0]) ** 2 + (jj - centre[1]) ** 2 + (kk - centre[2]) ** 2 <= 30).astype(np.uint8)
    size, origin = rng.uniform(0.2, 1.5), rng.normal(size=3)
    surface = SolidSurface(VoxelGrid(occupancy, origin, size))
    for _ in range(12):
        point = origin + rng.uniform(-1, np.array(shape) + 1) * size
        reach = rng.uniform(0.5, 9.0) * size
        lo = np.maximum(np.floor((point - reach - origin) / size).astype(int), 0)
        hi = np.minimum(np.floor((point + reach - origin) / size).astype(int) + 1, shape)
        if rng.random() < 0.3:  # a box that clips the ball
            lo = np.minimum(lo + rng.integers(0, 3, size=3), hi - 1)
        if np.any(hi <= lo):
            continue
        first_center = origin + (lo + 0.5) * size
        found = _region_boundary(surface, lo, hi, first_center, size, point, reach)
        expected = _dense_region_boundary(occupancy, lo, hi, first_center, size, point, reach)
        np.testing.assert_array_equal(found, expected.reshape(-1, 3))


@pytest.mark.parametrize("seed", range(6))
def test_pruned_end_search_equals_the_whole_boundary_search(seed, monkeypatch):
    """Bounding columns by the score at their runs' ends and gathering the best first finds the same
    extension target as scoring the whole region boundary, on a sphere and on dense noise, while it
    gathers fewer columns."""
    rng = np.random.default_rng(seed)
    shape = (30, 28, 26)
    if seed % 2:
        occupancy = (rng.random(shape) < 0.93).astype(np.uint8)
    else:
        ii, jj, kk = np.indices(shape)
        occupancy = ((ii - 15.0) ** 2 + (jj - 13.5) ** 2 + (kk - 12.0) ** 2 <= 121).astype(np.uint8)
    size, origin = rng.uniform(0.2, 1.5), rng.normal(size=3)
    solid = VoxelGrid(occupancy, origin, size)
    surface = SolidSurface(solid)
    gathered = []
    boundary_in_columns = tree_ends._boundary_in_columns

    def counted(surface, runs, columns):
        gathered[-1] += len(columns)
        return boundary_in_columns(surface, runs, columns)

    monkeypatch.setattr(tree_ends, "_boundary_in_columns", counted)
    found_targets = pruned_less = 0
    for _ in range(15):
        direction = rng.normal(size=3)
        positions = np.stack([origin + rng.uniform(8, 20, size=3) * size, origin + rng.uniform(0, 28, size=3) * size])
        search = tree_ends._EndSearch(0, 1, direction / np.linalg.norm(direction), rng.uniform(3.0, 11.0) * size)
        targets = []
        for unpruned in (10**9, 0):
            monkeypatch.setattr(tree_ends, "_UNPRUNED_COLUMNS", unpruned)
            gathered.append(0)
            targets.append(
                tree_ends._extension_target(search, positions, solid, surface, weights=(1.0, 1.0), min_cos=0.0)
            )
        whole, pruned = targets
        assert (whole is None) == (pruned is None)
        if whole is not None:
            np.testing.assert_array_equal(pruned, whole)
            found_targets += 1
        pruned_less += gathered[-1] < gathered[-2]
    assert found_targets >= 5 and pruned_less >= 5


def test_solid_surface_layers():
    """The two layers beside a solid's surface: background voxels touching it across a face (also outside
    the grid) and object voxels with a background face neighbour (the grid's faces count as background)."""

    occupancy = (np.random.default_rng(4).random((9, 7, 8)) < 0.6).astype(np.uint8)
    surface = SolidSurface(VoxelGrid(occupancy, np.zeros(3), 1.0))
    padded = np.pad(occupancy > 0, 1)
    face = ndimage.generate_binary_structure(3, 1)
    outside = np.argwhere(ndimage.binary_dilation(padded, face) & ~padded) - 1
    inside = np.argwhere(padded & ~ndimage.binary_erosion(padded, face, border_value=0)) - 1
    np.testing.assert_array_equal(surface.outside, outside)
    np.testing.assert_array_equal(surface.inside, inside)
    empty = SolidSurface(VoxelGrid(np.zeros((3, 3, 3), np.uint8), np.zeros(3), 1.0))
    assert empty.outside.shape == empty.inside.shape == (0, 3)
