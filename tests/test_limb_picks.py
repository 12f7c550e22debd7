"""Tests for rigwarp.limb_picks: the user's limb picks (ids or points) to end nodes."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from groundtruth.characters import default_data_dir
from rigwarp.errors import InputError
from rigwarp.fit import fit
from rigwarp.limb_picks import end_listing, resolve_limb_nodes
from rigwarp.types import VoxelGrid
from tests.test_fit import CHEST, HIP, _limbs, build_geometric, logic_skeleton, stick_figure

VOXEL = 0.02
RADIUS = 0.05


def _solid(tubes: list[tuple[np.ndarray, float]], *, pad: float = 0.1) -> VoxelGrid:
    """A solid of voxels [VOXEL] whose centre lies within each tube's radius of one of its points (P, 3)."""
    from scipy.spatial import cKDTree

    corners = np.concatenate([points for points, _ in tubes])
    origin = corners.min(axis=0) - pad
    shape = np.ceil((corners.max(axis=0) + pad - origin) / VOXEL).astype(int)
    grid = VoxelGrid(np.zeros(shape, np.uint8), origin, VOXEL)
    ijk = np.stack(np.meshgrid(*[np.arange(n) for n in shape], indexing="ij"), axis=-1).reshape(-1, 3)
    centres = grid.centers(ijk)
    inside = np.zeros(len(ijk), bool)
    for points, radius in tubes:
        inside |= cKDTree(points).query(centres, distance_upper_bound=radius)[0] <= radius
    grid.occupancy[tuple(ijk[inside].T)] = 1
    return grid


def _with_solid(geometric, extra: list[tuple[np.ndarray, float]] = ()):
    """The tree with a body: a tube of RADIUS around its nodes, plus ``extra`` (points, radius) parts."""
    solid = _solid([(geometric.positions, RADIUS), *extra])
    return dataclasses.replace(geometric, solid=solid, curve=solid)


def _segment(a, b, step=0.005) -> np.ndarray:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return a + np.linspace(0.0, 1.0, max(2, round(np.linalg.norm(b - a) / step) + 1))[:, None] * (b - a)


def _tip_on_surface(geometric, end: int) -> tuple[float, float, float]:
    """The point on the tube's surface straight beyond end node ``end`` (where a user clicks a limb's tip)."""
    p, q = geometric.positions[end], geometric.positions[geometric.parents[end]]
    return tuple(p + RADIUS * (p - q) / np.linalg.norm(p - q))


def test_resolve_limb_nodes_takes_points_and_ids():
    """Accept end-node ids and points; a point at an end node picks it (a tree without a solid, too)."""
    bare, tips = stick_figure()
    for geometric in (bare, _with_solid(bare)):
        limbs = _limbs(tips)
        limbs["head"] = tuple(geometric.positions[tips["head"]] + 0.01)
        assert resolve_limb_nodes(geometric, limbs) == _limbs(tips)


def test_points_at_the_tips_give_the_rig_of_the_ids():
    """Points on the surface at each limb's tip pick the ids' ends, and fit gives the same rig bit for bit."""
    geometric, tips = stick_figure()
    geometric = _with_solid(geometric)
    ids = _limbs(tips)
    points = {tag: _tip_on_surface(geometric, end) for tag, end in ids.items()}
    assert resolve_limb_nodes(geometric, points) == ids
    by_points, by_ids = fit(logic_skeleton(), geometric, limbs=points), fit(logic_skeleton(), geometric, limbs=ids)
    assert by_points.limb_nodes == by_ids.limb_nodes
    np.testing.assert_array_equal(by_points.bind_transforms, by_ids.bind_transforms)


def _face_ended_head():
    """A figure whose head curve ends at the face, in a ball reaching 0.28 above it; the left hand is raised beside it.

    The hand does not touch the head (a gap of about a voxel), but its end is nearer the crown than the face end.

    Returns the skeleton (with its solid), the branch tips, and the crown point (the top of the ball).
    """
    branches = {
        "spine": [HIP, CHEST],
        "head": [CHEST, (0.0, 1.62, 0.0), (0.0, 1.66, 0.1)],  # the neck, then forward to the face
        "left_leg": [HIP, (0.1, 0.9, 0.0), (0.1, 0.05, 0.0)],
        "right_leg": [HIP, (-0.1, 0.9, 0.0), (-0.1, 0.05, 0.0)],
        "left_arm": [CHEST, (0.18, 1.42, 0.0), (0.28, 1.6, 0.0), (0.28, 1.85, 0.0), (0.25, 1.98, 0.0)],  # raised
        "right_arm": [CHEST, (-0.18, 1.42, 0.0), (-0.7, 1.42, 0.0)],
    }
    geometric, tips = build_geometric(branches, HIP)
    centre, radius = np.array([0.0, 1.76, 0.02]), 0.18
    ijk = np.stack(np.meshgrid(*[np.arange(-10, 11)] * 3, indexing="ij"), -1).reshape(-1, 3) * (radius / 10)
    ball = centre + ijk[np.linalg.norm(ijk, axis=1) <= radius]
    geometric = _with_solid(geometric, [(ball, VOXEL)])
    return geometric, tips, tuple(np.add(centre, (0.0, radius, 0.0)))


def test_a_point_on_the_crown_picks_the_head_whose_curve_ends_at_the_face():
    """The crown is 0.29 from the face end, 0.25 from a raised hand in a straight line: through the body, the head."""
    geometric, tips, crown = _face_ended_head()
    face, hand = geometric.positions[tips["head"]], geometric.positions[tips["left_arm"]]
    assert np.linalg.norm(hand - crown) < np.linalg.norm(face - crown) - 0.03  # the hand is nearer in a line
    picks = {tag: _tip_on_surface(geometric, end) for tag, end in _limbs(tips).items()}
    picks["head"] = crown
    assert resolve_limb_nodes(geometric, picks) == _limbs(tips)
    # Alone (the hand not picked), the crown still takes the face end, not the hand's nearer free end.
    assert resolve_limb_nodes(geometric, {"head": crown}, partial=True) == {"head": tips["head"]}


def test_a_point_on_a_pruned_fingertip_picks_the_hands_end():
    """The hand's tree ends at the palm (thumb and index stubs); a click on the middle fingertip takes the index.

    The middle finger is in the solid but has no branch of its own (pruned): its tip is 0.13 from the
    index's end, beyond the old nearest-end reach only where the model is small, so the check here is
    that the pick stays on the hand and takes the stub nearest through the body.
    """
    branches = {
        "spine": [HIP, CHEST],
        "head": [CHEST, (0.0, 1.8, 0.0)],
        "left_leg": [HIP, (0.1, 0.9, 0.0), (0.1, 0.05, 0.0)],
        "right_leg": [HIP, (-0.1, 0.9, 0.0), (-0.1, 0.05, 0.0)],
        "left_arm": [CHEST, (0.18, 1.42, 0.0), (0.7, 1.42, 0.0)],
        "left_index": [(0.7, 1.42, 0.0), (0.78, 1.42, 0.04)],
        "left_thumb": [(0.7, 1.42, 0.0), (0.74, 1.42, 0.12)],
        "right_arm": [CHEST, (-0.18, 1.42, 0.0), (-0.7, 1.42, 0.0)],
    }
    geometric, tips = build_geometric(branches, HIP)
    middle = _segment((0.7, 1.42, 0.0), (0.9, 1.42, -0.02))  # the pruned finger: solid only
    geometric = _with_solid(geometric, [(middle, 0.02)])
    limbs = {"head": tips["head"], "left_foot": tips["left_leg"], "right_foot": tips["right_leg"]}
    limbs.update(left_hand=tuple(middle[-1] + (0.02, 0.0, 0.0)), right_hand=tips["right_arm"])
    assert resolve_limb_nodes(geometric, limbs)["left_hand"] == tips["left_index"]
    # A click on the thumb's tip takes the thumb: where a branch splits, the end nearest the click.
    limbs["left_hand"] = _tip_on_surface(geometric, tips["left_thumb"])
    assert resolve_limb_nodes(geometric, limbs)["left_hand"] == tips["left_thumb"]


def test_a_point_off_the_body_is_refused_with_its_distance():
    """Far from the solid: refused, saying how far (mesh units and % of the model size); near the surface: taken."""
    geometric, tips = stick_figure()
    geometric = _with_solid(geometric)
    limbs = _limbs(tips)
    limbs["head"] = (0.06, 2.5, 0.0)
    solid = geometric.solid
    gap = np.min(np.linalg.norm(solid.centers(np.argwhere(solid.occupancy)) - limbs["head"], axis=1))
    with pytest.raises(InputError, match=rf"head=\(0.06, 2.5, 0.0\): the point is {gap:.4g} away from the body \(3"):
        resolve_limb_nodes(geometric, limbs)
    # 2 voxels beyond the surface (a point from a coarser copy of the mesh) is still on the body.
    limbs["head"] = tuple(np.add(_tip_on_surface(geometric, tips["head"]), (0.0, 2 * VOXEL, 0.0)))
    assert resolve_limb_nodes(geometric, limbs)["head"] == tips["head"]


def test_a_point_on_a_loose_part_enters_the_skeleton_at_the_nearest_node():
    """A piece of the solid the tree does not reach (a prop beside the hand): the nearest node in a straight line."""
    geometric, tips = stick_figure()
    ijk = np.stack(np.meshgrid(*[np.arange(-3, 4)] * 3, indexing="ij"), -1).reshape(-1, 3) * 0.01
    blob = np.array([0.86, 1.42, 0.0]) + ijk[np.linalg.norm(ijk, axis=1) <= 0.03]  # 3 voxels beyond the hand
    geometric = _with_solid(geometric, [(blob, VOXEL)])
    limbs = _limbs(tips)
    limbs["left_hand"] = (0.9, 1.42, 0.0)
    assert resolve_limb_nodes(geometric, limbs)["left_hand"] == tips["left_arm"]


def test_resolve_limb_nodes_gives_touching_points_their_own_end_nodes():
    """Two points nearest the same end node (clasped hands, one blob in the solid) get distinct end nodes."""
    geometric, tips = stick_figure(clasped_hands=True)
    geometric = _with_solid(geometric)
    left, right = geometric.positions[tips["left_arm"]], geometric.positions[tips["right_arm"]]
    limbs = _limbs(tips)
    limbs["left_hand"] = tuple(left + 0.3 * (right - left))  # both points are nearest the left hand's end
    limbs["right_hand"] = tuple(left + 0.1 * (right - left))
    nodes = resolve_limb_nodes(geometric, limbs)
    # Least total distance: the point nearer the left end keeps it, the other takes the right end.
    assert (nodes["right_hand"], nodes["left_hand"]) == (tips["left_arm"], tips["right_arm"])


def test_resolve_limb_nodes_points_avoid_ids():
    """A point does not take an end node already named by id; two picks on one limb are refused."""
    geometric, tips = stick_figure(clasped_hands=True)
    geometric = _with_solid(geometric)
    limbs = _limbs(tips)
    limbs["right_hand"] = tuple(geometric.positions[tips["left_arm"]])
    assert resolve_limb_nodes(geometric, limbs)["right_hand"] == tips["right_arm"]
    limbs["right_hand"] = tuple(geometric.positions[tips["head"]])  # the head's end is taken by id
    with pytest.raises(InputError, match=rf"limb of end node {tips['head']}, which head takes, and the end node left"):
        resolve_limb_nodes(geometric, limbs)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda l: l.pop("head"), "missing for head"),
        (lambda l: l.update(left_hand=l["right_hand"]), "both got end node"),
        (lambda l: l.update(left_hand=1), "is not an end node"),
        (lambda l: l.update(left_hand=(5.0, 5.0, 5.0)), r"the point is \d.* away from the body"),
        (lambda l: l.update(tail=3), "unknown limb name"),
        (lambda l: l.update(head="abc"), "end-node id or a point"),
    ],
)
def test_resolve_limb_nodes_rejects_bad_picks(change, message):
    """Reject missing, duplicate, non-end, off-body and unknown limb picks with a specific message."""
    geometric, tips = stick_figure()
    limbs = _limbs(tips)
    change(limbs)
    with pytest.raises(InputError, match=message):
        resolve_limb_nodes(geometric, limbs)


def test_resolve_limb_nodes_partial_resolves_only_the_given_tags():
    """With partial=True the tags given are resolved (ids and points) and nothing is required."""
    geometric, tips = stick_figure()
    picks = {"head": tips["head"], "left_foot": tuple(geometric.positions[tips["left_leg"]])}
    assert resolve_limb_nodes(geometric, picks, partial=True) == {"head": tips["head"], "left_foot": tips["left_leg"]}
    with pytest.raises(InputError, match="missing for left_hand"):
        resolve_limb_nodes(geometric, picks)


def test_end_listing_names_ids_and_positions():
    """Each end node appears as 'id at (x, y, z)'; past the limit the rest is counted."""
    geometric, _ = stick_figure()
    first = int(geometric.end_nodes[0])
    assert end_listing(geometric).startswith(f"{first} at (")
    assert end_listing(geometric, limit=1).endswith(f"{len(geometric.end_nodes) - 1} more")


CESIUM_MAN = default_data_dir() / "characters" / "khronos" / "CesiumMan.glb"


@pytest.mark.skipif(not CESIUM_MAN.exists(), reason="shared test data absent")
def test_points_at_cesium_mans_tips_pick_ends_on_the_right_limbs():
    """Tips computed from the mesh (highest vertex; extremes along the arms; lowest-forward toes) pick ends there.

    An end is on the right limb when it lies in that limb's part of the body: the head's above the
    shoulders, a hand's beyond the shoulder on its side, a foot's in the lowest tenth on its side.
    """
    from rigwarp import load_mesh
    from rigwarp.pipeline import extract_skeleton

    mesh = load_mesh(CESIUM_MAN)
    v = mesh.vertices
    up = 1 if mesh.up_axis == "Y" else 2
    lo, hi = v.min(axis=0), v.max(axis=0)
    height = hi[up] - lo[up]
    side = 0  # CesiumMan's arms reach along x in its T-pose
    forward = 3 - up - side
    low = v[v[:, up] < lo[up] + 0.1 * height]
    toe_sign = np.sign(np.mean(low[:, forward]) - np.mean(v[:, forward])) or 1.0
    tips = {
        "head": v[np.argmax(v[:, up])],
        "left_hand": v[np.argmax(v[:, side])],
        "right_hand": v[np.argmin(v[:, side])],
        "left_foot": max((p for p in low if p[side] > 0), key=lambda p: toe_sign * p[forward]),
        "right_foot": max((p for p in low if p[side] < 0), key=lambda p: toe_sign * p[forward]),
    }
    geometric = extract_skeleton(mesh)
    nodes = resolve_limb_nodes(geometric, tips)
    at = {tag: geometric.positions[node] for tag, node in nodes.items()}
    shoulder = lo[up] + 0.75 * height
    assert at["head"][up] > shoulder and abs(at["head"][side]) < 0.1 * height
    reach = 0.2 * height
    assert at["left_hand"][side] > reach and at["right_hand"][side] < -reach
    assert all(at[f][up] < lo[up] + 0.1 * height for f in ("left_foot", "right_foot"))
    assert at["left_foot"][side] > 0 > at["right_foot"][side]
    # The ids of those ends give the same rig as the points.
    assert resolve_limb_nodes(geometric, nodes) == nodes
