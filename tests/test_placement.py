"""Refined joint placement (rigwarp/placement.py) on synthetic paths with known joints."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from rigwarp.errors import InputError
from rigwarp.placement import FUSED_LEGS_EXTREME, HIP_DROP, fused_legs_shift, hips_below_node, refine_fractions
from rigwarp.types import VoxelGrid

VOXEL = 0.25


def _resampled(corners: list[tuple[float, float, float]], step: float = VOXEL) -> np.ndarray:
    """A polyline through ``corners`` with nodes every ``step`` (like a voxel path)."""
    corners = np.asarray(corners, dtype=np.float64)
    points = [corners[0]]
    for a, b in itertools.pairwise(corners):
        n = round(np.linalg.norm(b - a) / step)
        points.extend(a + (b - a) * t for t in np.linspace(0, 1, n + 1)[1:])
    return np.asarray(points)


def _arc(polyline: np.ndarray) -> np.ndarray:
    steps = np.linalg.norm(np.diff(polyline, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(steps)])
    return s / s[-1]


def test_bend_moves_elbow_to_corner():
    """An L-shaped path pulls an elbow estimate that is off by 8% of the length onto the corner."""
    path = _resampled([(0, 0, 0), (10, 0, 0), (10, 10, 0)])
    out = refine_fractions(
        path, np.full(len(path), 1.0), np.array([0.0, 0.42, 1.0]), chain="left_hand", voxel_length=VOXEL
    )
    assert out[1] == pytest.approx(0.5, abs=VOXEL / 20)


def test_thickness_minimum_moves_knee_on_straight_tube():
    """On a straight tube the estimate moves to the thickness minimum (a knee between thigh and calf)."""
    path = _resampled([(0, 0, 0), (0, -20, 0)])
    s = _arc(path) * 20
    thickness = 1.0 - 0.3 * np.exp(-(((s - 12.0) / 0.8) ** 2))
    out = refine_fractions(path, thickness, np.array([0.0, 0.52, 1.0]), chain="left_foot", voxel_length=VOXEL)
    assert out[1] == pytest.approx(0.6, abs=VOXEL / 20)


def test_weak_evidence_keeps_arc_length():
    """A straight path of uniform thickness (and a faint wobble of it) keeps every estimate."""
    path = _resampled([(0, 0, 0), (0, 0, 20)])
    fractions = np.array([0.0, 0.3, 0.55, 0.8, 1.0])
    s = _arc(path) * 20
    for thickness in (np.full(len(path), 1.0), 1.0 + 0.01 * np.sin(s)):
        out = refine_fractions(path, thickness, fractions, chain="spine", voxel_length=VOXEL)
        np.testing.assert_array_equal(out, fractions)


def test_evidence_outside_window_is_ignored():
    """A corner far beyond the search window does not move the joint."""
    path = _resampled([(0, 0, 0), (10, 0, 0), (10, 10, 0)])
    fractions = np.array([0.0, 0.2, 1.0])
    out = refine_fractions(path, np.full(len(path), 1.0), fractions, chain="left_hand", voxel_length=VOXEL)
    np.testing.assert_array_equal(out, fractions)


def test_output_monotone_and_ends_fixed():
    """Random bent, noisy paths and random joint fractions give non-decreasing fractions with fixed ends."""
    rng = np.random.default_rng(7)
    for _ in range(40):
        corners = np.cumsum(rng.normal(scale=4.0, size=(rng.integers(2, 6), 3)), axis=0)
        path = _resampled([tuple(c) for c in corners]) + rng.normal(scale=0.05, size=(1, 3))
        if len(path) < 3:
            continue
        thickness = 1.0 + 0.4 * rng.random(len(path))
        fractions = np.sort(np.concatenate([[0.0, 1.0], rng.random(rng.integers(1, 7))]))
        out = refine_fractions(path, thickness, fractions, chain="right_foot", voxel_length=VOXEL)
        assert out.shape == fractions.shape
        assert out[0] == fractions[0] and out[-1] == fractions[-1]
        assert np.all(np.diff(out) >= 0)


def test_two_joint_chain_and_short_path_unchanged():
    """A chain without inner joints, or a path of two nodes, comes back unchanged."""
    path = _resampled([(0, 0, 0), (5, 0, 0), (5, 5, 0)])
    np.testing.assert_array_equal(
        refine_fractions(path, np.ones(len(path)), np.array([0.0, 1.0]), chain="head", voxel_length=VOXEL), [0.0, 1.0]
    )
    short = np.array([[0.0, 0, 0], [1.0, 0, 0]])
    np.testing.assert_array_equal(
        refine_fractions(short, np.ones(2), np.array([0.0, 0.5, 1.0]), chain="head", voxel_length=VOXEL),
        [0.0, 0.5, 1.0],
    )


def test_rejects_bad_input():
    """Mismatched thickness, a non-(n, 3) path or a non-positive voxel size raise InputError."""
    path = _resampled([(0, 0, 0), (5, 0, 0)])
    with pytest.raises(InputError, match="thickness"):
        refine_fractions(path, np.ones(3), np.array([0.0, 0.5, 1.0]), chain="spine", voxel_length=VOXEL)
    with pytest.raises(InputError, match="polyline"):
        refine_fractions(path[:, :2], np.ones(len(path)), np.array([0.0, 0.5, 1.0]), chain="spine", voxel_length=VOXEL)
    with pytest.raises(InputError, match="voxel_length"):
        refine_fractions(path, np.ones(len(path)), np.array([0.0, 0.5, 1.0]), chain="spine", voxel_length=0.0)


def _spine_with_thickness(profile: list[float], step: float = VOXEL) -> tuple[np.ndarray, np.ndarray]:
    """A straight vertical spine path from the origin with the given thickness at each node."""
    points = np.zeros((len(profile), 3))
    points[:, 1] = np.arange(len(profile)) * step
    return points, np.asarray(profile, dtype=np.float64)


def test_fused_legs_shift_restores_the_logic_proportions():
    """Short legs over a thickening trunk move the hip point by the shift that restores leg/upper."""
    spine, thickness = _spine_with_thickness([1.0] * 2 + list(np.linspace(1.0, 1.6, 6)) + [1.6] * 30)
    legs, upper, ratio = 6.0, 8.0, 1.2  # legs / upper = 0.75, far below 0.85 * 1.2
    shift = fused_legs_shift(spine, thickness, legs, upper, ratio, voxel_length=VOXEL)
    assert shift > 0
    assert (legs + shift) / (upper - shift) == pytest.approx(ratio)


def test_fused_legs_shift_keeps_the_node_where_the_proportions_agree():
    """Legs matching the logic proportion leave the hip point where it is, whatever the thickness."""
    spine, thickness = _spine_with_thickness(list(np.linspace(1.0, 1.6, 30)))
    assert fused_legs_shift(spine, thickness, 9.5, 8.0, 1.2, voxel_length=VOXEL) == 0.0


def test_fused_legs_shift_ignores_a_waist():
    """Short legs over a path that first narrows (a waist, then the chest) do not count as fused thighs."""
    spine, thickness = _spine_with_thickness(list(np.linspace(1.0, 0.8, 10)) + list(np.linspace(0.8, 1.6, 30)))
    assert fused_legs_shift(spine, thickness, 6.0, 8.0, 1.2, voxel_length=VOXEL) == 0.0


def test_fused_legs_shift_accepts_the_dip_below_a_crotch_junction():
    """Fused thighs split in a junction blob a little thicker than the trunk above it: a 10 % dip
    before the pelvis's rise still counts (posed MakeHuman bodies show 7-10 %), a 20 % waist not."""
    step = 0.05

    def shift_for(dip: float) -> float:
        profile = list(np.linspace(1.0, 1.0 - dip, 8)) + [1.0 - dip] * 6 + list(np.linspace(1.0 - dip, 1.4, 10))
        spine, thickness = _spine_with_thickness(profile + [1.4] * 60, step=step)
        return fused_legs_shift(spine, thickness, 6.0, 8.0, 1.2, voxel_length=step)

    assert shift_for(0.10) == pytest.approx((1.2 * 8.0 - 6.0) / 2.2)
    assert shift_for(0.20) == 0.0


def test_hips_below_node_drops_against_the_spine_direction():
    """The hips joint lies HIP_DROP of the node's thickness below it, opposite the spine's direction."""
    spine = _resampled([(0, 0, 0), (0, 0, 10)])
    hips = hips_below_node(spine, 2.0)
    assert np.allclose(hips, (0.0, 0.0, -HIP_DROP * 2.0))


def test_shoulder_on_torso_moves_a_low_shoulder_beside_the_torso():
    """A curve shoulder far below its logic level goes beside the torso line, toward the elbow."""
    from rigwarp.placement import shoulder_on_torso

    torso = np.array([[0.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 2.0, 0.0]])
    elbow = np.array([0.5, 1.0, 0.0])
    moved = shoulder_on_torso(torso, 0.75, 0.3, elbow, np.array([0.2, 0.6, 0.0]))
    assert np.allclose(moved, [0.3, 1.5, 0.0])


def test_shoulder_on_torso_keeps_a_shoulder_near_its_level():
    """A curve shoulder at about the logic level (or above it) stays where the curve put it."""
    from rigwarp.placement import shoulder_on_torso

    torso = np.array([[0.0, 0.0, 0.0], [0.0, 2.0, 0.0]])
    for curve_shoulder in ([0.3, 1.45, 0.0], [0.3, 1.8, 0.0]):
        kept = shoulder_on_torso(torso, 0.75, 0.3, np.array([0.5, 1.0, 0.0]), np.array(curve_shoulder))
        assert np.allclose(kept, curve_shoulder)


def _plate(thickness: int = 1) -> VoxelGrid:
    """A 20 x ``thickness`` x 20 plate of object voxels at y = 10 in a 20^3 grid of voxel 0.1 at the origin."""
    occupancy = np.zeros((20, 20, 20), np.uint8)
    occupancy[:, 10 : 10 + thickness, :] = 1
    return VoxelGrid(occupancy, np.zeros(3), 0.1)


def test_solid_distance_is_zero_inside_and_exact_outside():
    """Give 0 for points in object voxels and the distance to the nearest object voxel centre elsewhere."""
    from rigwarp.placement import SolidDistance

    solid = SolidDistance(_plate())
    assert np.array_equal(solid.distance(np.array([[0.55, 1.05, 0.55], [1.2, 1.01, 0.3]])), [0.0, 0.0])
    # 0.5 above the plate's centre plane, straight above a voxel centre: 5 voxels.
    assert solid.distance(np.array([0.55, 1.55, 0.55]))[0] == pytest.approx(5.0)
    assert not solid.inside(np.array([[5.0, 1.05, 0.5]]))[0]  # outside the grid
    # Far from a single voxel (beyond the first search cubes): the exact distance still.
    occupancy = np.zeros((40, 40, 40), np.uint8)
    occupancy[3, 5, 7] = 1
    lone = SolidDistance(VoxelGrid(occupancy, np.zeros(3), 0.1))
    assert lone.distance(np.array([3.85, 3.55, 3.75]))[0] == pytest.approx(np.linalg.norm([35, 30, 30]))


def test_pull_inside_stops_at_the_first_inside_point_toward_the_target():
    """Walk a point above a thin plate toward a point below it and stop on entering the plate."""
    from rigwarp.placement import SolidDistance, pull_inside

    solid = SolidDistance(_plate())
    point = pull_inside(np.array([0.55, 1.6, 0.55]), np.array([0.55, 0.4, 0.55]), solid)
    assert solid.inside(point[None])[0]
    assert point[1] == pytest.approx(1.1, abs=0.05)  # the plate's top face, within half a voxel
    # A target that is itself outside, beside the plate: the nearest object voxel's centre.
    fallback = pull_inside(np.array([0.55, 1.6, 0.55]), np.array([0.55, 1.5, 0.55]), solid)
    assert np.allclose(fallback, (0.55, 1.05, 0.55))


def test_shoulder_on_torso_pulls_a_shoulder_off_the_body_toward_the_curve_shoulder():
    """Move a shoulder beside the torso that is off the solid (a neck) toward the curve's, to the body's edge."""
    from rigwarp.placement import SolidDistance, shoulder_on_torso

    torso = np.array([[1.0, 0.0, 1.0], [1.0, 1.0, 1.0], [1.0, 2.0, 1.0]])
    occupancy = np.zeros((20, 22, 20), np.uint8)
    occupancy[9:11, 0:20, 9:11] = 1  # a thin column: nothing beside the torso line
    occupancy[9:14, 4:8, 9:11] = 1  # where the arm leaves it, low
    thin = SolidDistance(VoxelGrid(occupancy, np.zeros(3), 0.1))
    elbow, curve_shoulder = np.array([1.5, 1.0, 1.0]), np.array([1.2, 0.6, 1.0])
    pulled = shoulder_on_torso(torso, 0.75, 0.3, elbow, curve_shoulder, solid=thin)
    # On the segment (1.3, 1.5) -> (1.2, 0.6), half a voxel into the arm's block (top face y = 0.8).
    assert thin.inside(pulled[None])[0]
    assert 0.75 < pulled[1] < 0.8
    assert np.allclose(pulled, [1.3 - 0.1 * (1.5 - pulled[1]) / 0.9, pulled[1], 1.0])
    occupancy[9:15, 12:17, 9:11] = 1  # a torso wide at the shoulder level: the arm is fused there
    wide = SolidDistance(VoxelGrid(occupancy, np.zeros(3), 0.1))
    assert np.allclose(shoulder_on_torso(torso, 0.75, 0.3, elbow, curve_shoulder, solid=wide), [1.3, 1.5, 1.0])


def test_fused_legs_shift_without_thickness_where_the_legs_split_at_the_feet():
    """Legs a tenth as long as the logic proportion (split at the feet) move the hip point even over
    a waist-like dip (the ankles and knees on the way up), by the shift that restores the proportion,
    but a short leg above FUSED_LEGS_EXTREME of it over the same path does not, and the shift never
    reaches the chest."""
    profile = list(np.linspace(1.0, 0.5, 10)) + list(np.linspace(0.5, 1.6, 30)) + [1.6] * 60
    spine, thickness = _spine_with_thickness(profile)
    upper, ratio = 10.0, 1.2
    legs = 0.1 * ratio * upper
    shift = fused_legs_shift(spine, thickness, legs, upper, ratio, voxel_length=VOXEL)
    assert (legs + shift) / (upper - shift) == pytest.approx(ratio)
    above = 2.0 * FUSED_LEGS_EXTREME * ratio * upper
    assert fused_legs_shift(spine, thickness, above, upper, ratio, voxel_length=VOXEL) == 0.0
    short_spine, short_thickness = spine[:20], thickness[:20]
    assert fused_legs_shift(short_spine, short_thickness, legs, upper, ratio, voxel_length=VOXEL) == 0.0
