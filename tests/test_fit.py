"""Tests of limb assignment, root choice and arc-length fitting (rigwarp.fit) on hand-built skeletons."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from rigwarp.fit import assign_root, fit
from rigwarp.types import GeometricSkeleton, LogicSkeleton, NodeKind, Segment, VoxelGrid


def _polyline(a, b, step=0.01):
    a, b = np.asarray(a, float), np.asarray(b, float)
    n = max(2, round(np.linalg.norm(b - a) / step) + 1)
    return a + np.linspace(0, 1, n)[:, None] * (b - a)


def build_geometric(branches: dict[str, list], root_point) -> tuple[GeometricSkeleton, dict[str, int]]:
    """A tree from named polylines, each given as a list of corner points starting at an existing node.

    Returns the skeleton and the node id of each branch's last point.
    """
    positions = [np.asarray(root_point, float)]
    parents = [-1]
    tips = {}
    for name, corners in branches.items():
        start = int(np.argmin(np.linalg.norm(np.asarray(positions) - np.asarray(corners[0]), axis=1)))
        assert np.linalg.norm(positions[start] - np.asarray(corners[0])) < 1e-9, name
        parent = start
        for a, b in itertools.pairwise(corners):
            for p in _polyline(a, b)[1:]:
                positions.append(p)
                parents.append(parent)
                parent = len(positions) - 1
        tips[name] = parent
    positions = np.asarray(positions)
    parents = np.asarray(parents, dtype=np.int64)
    degree = np.bincount(parents[parents >= 0], minlength=len(parents)) + (parents >= 0)
    kinds = np.where(degree == 1, NodeKind.END, np.where(degree == 2, NodeKind.FLOW, NodeKind.CONNECTION))
    grid = VoxelGrid(np.zeros((2, 2, 2), np.uint8), np.zeros(3), 0.01)
    skeleton = GeometricSkeleton(
        positions=positions,
        parents=parents,
        kinds=kinds.astype(np.int8),
        thickness=np.full(len(positions), 0.05),
        segments=[],
        root=0,
        solid=grid,
        curve=grid,
    )
    for end in skeleton.end_nodes:
        node = int(end)
        path = [node]
        while skeleton.kinds[path[-1]] != NodeKind.CONNECTION and skeleton.parents[path[-1]] >= 0:
            path.append(int(skeleton.parents[path[-1]]))
        nodes = np.array(path[::-1])
        skeleton.segments.append(Segment(int(nodes[0]), node, nodes, skeleton.path_length(nodes)))
    return skeleton, tips


HIP = (0.0, 1.0, 0.0)
CHEST = (0.0, 1.45, 0.0)


def stick_figure(*, split_shoulders: bool = False, fingers: bool = False, clasped_hands: bool = False):
    """A figure in a non-T pose: right arm bent at the elbow, left leg raised, head tilted.

    With ``clasped_hands`` the right arm reaches across so that its tip lies 0.09 from the left hand's.
    """
    branches = {
        "spine": [HIP, CHEST],
        "head": [CHEST, (0.02, 1.6, 0.0), (0.06, 1.8, 0.0)],
        "left_leg": [HIP, (0.1, 0.9, 0.0), (0.1, 0.9, 0.45), (0.1, 0.45, 0.5), (0.1, 0.45, 0.6)],
        "right_leg": [HIP, (-0.1, 0.9, 0.0), (-0.1, 0.45, 0.0), (-0.1, 0.05, 0.0), (-0.1, 0.02, 0.12)],
    }
    if split_shoulders:
        # Each arm forks off the spine at its own node: 3 connection nodes in all.
        branches["spine"] = [HIP, (0.0, 1.4, 0.0), CHEST]
        branches["left_arm"] = [(0.0, 1.4, 0.0), (0.18, 1.42, 0.0), (0.45, 1.42, 0.0), (0.7, 1.42, 0.0)]
    else:
        branches["left_arm"] = [CHEST, (0.18, 1.42, 0.0), (0.45, 1.42, 0.0), (0.7, 1.42, 0.0)]
    branches["right_arm"] = [CHEST, (-0.18, 1.42, 0.0), (-0.45, 1.2, 0.0), (-0.3, 1.0, 0.15), (-0.25, 0.95, 0.2)]
    if clasped_hands:
        branches["right_arm"] = [CHEST, (-0.18, 1.42, 0.0), (-0.2, 1.2, 0.3), (0.3, 1.25, 0.3), (0.62, 1.38, 0.0)]
    return build_geometric(branches, HIP)


def logic_skeleton(*, fingers: bool = False) -> LogicSkeleton:
    """A BVH-like T-pose skeleton in centimetres with five end sites (and two extra fingers)."""
    joints = [  # name, parent, offset (cm)
        ("Hips", None, (0, 95, 0)),
        ("Spine", "Hips", (0, 15, 0)),
        ("Chest", "Spine", (0, 25, 0)),
        ("Neck", "Chest", (0, 12, 0)),
        ("Head", "Neck", (0, 10, 0)),
        ("Head_end", "Head", (0, 18, 0)),
        ("LeftShoulder", "Chest", (5, 5, 0)),
        ("LeftArm", "LeftShoulder", (12, 0, 0)),
        ("LeftForeArm", "LeftArm", (28, 0, 0)),
        ("LeftHand", "LeftForeArm", (25, 0, 0)),
        ("LeftHand_end", "LeftHand", (18, 0, 0)),
        ("RightShoulder", "Chest", (-5, 5, 0)),
        ("RightArm", "RightShoulder", (-12, 0, 0)),
        ("RightForeArm", "RightArm", (-28, 0, 0)),
        ("RightHand", "RightForeArm", (-25, 0, 0)),
        ("RightHand_end", "RightHand", (-18, 0, 0)),
        ("LeftUpLeg", "Hips", (9, -5, 0)),
        ("LeftLeg", "LeftUpLeg", (0, -42, 0)),
        ("LeftFoot", "LeftLeg", (0, -42, 0)),
        ("LeftFoot_end", "LeftFoot", (0, -5, 14)),
        ("RightUpLeg", "Hips", (-9, -5, 0)),
        ("RightLeg", "RightUpLeg", (0, -42, 0)),
        ("RightFoot", "RightLeg", (0, -42, 0)),
        ("RightFoot_end", "RightFoot", (0, -5, 14)),
    ]
    if fingers:
        joints += [("LeftThumb", "LeftHand", (4, 0, 5)), ("LeftThumb_end", "LeftThumb", (5, 0, 3))]
    names = [j[0] for j in joints]
    parents = np.array([-1 if p is None else names.index(p) for _, p, _ in joints])
    rest = np.tile(np.eye(4), (len(joints), 1, 1))
    rest[:, :3, 3] = [o for _, _, o in joints]
    return LogicSkeleton(names, parents, rest, np.array([n.endswith("_end") for n in names]), None, "test.bvh")


def _distance_to_polyline(point, polyline):
    a, b = polyline[:-1], polyline[1:]
    ab = b - a
    t = np.clip(np.einsum("ij,ij->i", point - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-30), 0, 1)
    return float(np.min(np.linalg.norm(a + t[:, None] * ab - point, axis=1)))


def _limbs(tips):
    return {
        "head": tips["head"],
        "left_hand": tips["left_arm"],
        "right_hand": tips["right_arm"],
        "left_foot": tips["left_leg"],
        "right_foot": tips["right_leg"],
    }


def test_assign_root_two_connection_nodes():
    """Pick the node with fewer limb segments as the hip and the other as the chest."""
    geometric, tips = stick_figure()
    hip, chest = assign_root(geometric, _limbs(tips))
    assert np.allclose(geometric.positions[hip], HIP)
    assert np.allclose(geometric.positions[chest], CHEST)


def test_assign_root_three_connection_nodes():
    """With shoulders forking separately, keep the far node as hip and the lower chest node as chest."""
    geometric, tips = stick_figure(split_shoulders=True)
    hip, chest = assign_root(geometric, _limbs(tips))
    assert np.allclose(geometric.positions[hip], HIP)
    assert np.allclose(geometric.positions[chest], (0.0, 1.4, 0.0))


def test_fit_places_chain_joints_on_the_curve_at_their_fractions():
    """Place each chain joint on its geometric path at the logic joint's normalized arc length."""
    geometric, tips = stick_figure()
    logic = logic_skeleton()
    rig = fit(logic, geometric, limbs=_limbs(tips), joint_placement="arclength")
    names = rig.joint_names
    positions = rig.positions
    assert np.allclose(positions[names.index("Hips")], HIP)
    assert np.allclose(positions[names.index("Chest")], CHEST)
    for tag, end in (("head", "Head_end"), ("right_arm", "RightHand_end"), ("left_leg", "LeftFoot_end")):
        assert np.allclose(positions[names.index(end)], geometric.positions[tips[tag]])
    arm_path = geometric.positions[geometric.path(rig.chest_node, tips["right_arm"])]
    chain = ["Chest", "RightShoulder", "RightArm", "RightForeArm", "RightHand", "RightHand_end"]
    rest = logic.world_rest_transforms()[:, :3, 3]
    logic_steps = np.linalg.norm(np.diff(rest[[names.index(n) for n in chain]], axis=0), axis=1)
    logic_fraction = np.cumsum(logic_steps) / logic_steps.sum()
    geo_steps = np.linalg.norm(np.diff(arm_path, axis=0), axis=1)
    geo_cumulative = np.concatenate([[0], np.cumsum(geo_steps)]) / geo_steps.sum()
    for name, fraction in zip(chain[1:], logic_fraction, strict=True):
        p = positions[names.index(name)]
        assert _distance_to_polyline(p, arm_path) < 1e-9
        nearest = int(np.argmin(np.linalg.norm(arm_path - p, axis=1)))
        assert abs(geo_cumulative[nearest] - fraction) < 0.02


def test_fit_orientations_carry_rest_bones_onto_fitted_bones():
    """Rotate each single-child joint so its rest bone direction points along the fitted bone."""
    geometric, tips = stick_figure()
    logic = logic_skeleton()
    rig = fit(logic, geometric, limbs=_limbs(tips))
    rotations = rig.bind_transforms[:, :3, :3]
    assert np.allclose(np.einsum("jab,jac->jbc", rotations, rotations), np.eye(3), atol=1e-9)
    assert np.allclose(np.linalg.det(rotations), 1.0)
    for j, p in enumerate(rig.parents):
        if p < 0 or len(logic.children(p)) != 1:
            continue
        fitted = rig.positions[j] - rig.positions[p]
        carried = rotations[p] @ logic.offsets[j]
        if np.linalg.norm(fitted) > 1e-9:
            cosine = fitted @ carried / np.linalg.norm(fitted) / np.linalg.norm(carried)
            assert cosine > 1 - 1e-9, logic.joint_names[j]


def test_fit_rest_transforms_compose_to_bind_transforms():
    """Compose the local restTransforms parents first to get the world bindTransforms back."""
    geometric, tips = stick_figure()
    rig = fit(logic_skeleton(), geometric, limbs=_limbs(tips))
    world = np.empty_like(rig.rest_transforms)
    for j, p in enumerate(rig.parents):
        world[j] = rig.rest_transforms[j] if p < 0 else world[p] @ rig.rest_transforms[j]
    assert np.allclose(world, rig.bind_transforms, atol=1e-9)


def test_fit_carries_extra_branches_rigidly():
    """Carry a thumb off the hand chain rigidly with the hand, scaled by the arm's scale."""
    geometric, tips = stick_figure()
    logic = logic_skeleton(fingers=True)
    rig = fit(logic, geometric, limbs=_limbs(tips))
    names = logic.joint_names
    hand, thumb, tip = names.index("LeftHand"), names.index("LeftThumb"), names.index("LeftThumb_end")
    arm = ["Chest", "LeftShoulder", "LeftArm", "LeftForeArm", "LeftHand", "LeftHand_end"]
    rest = logic.world_rest_transforms()[:, :3, 3]
    logic_length = np.linalg.norm(np.diff(rest[[names.index(n) for n in arm]], axis=0), axis=1).sum()
    scale = geometric.path_length(geometric.path(rig.chest_node, tips["left_arm"])) / logic_length
    assert np.isclose(
        np.linalg.norm(rig.positions[thumb] - rig.positions[hand]), scale * np.linalg.norm(logic.offsets[thumb])
    )
    assert np.isclose(
        np.linalg.norm(rig.positions[tip] - rig.positions[thumb]), scale * np.linalg.norm(logic.offsets[tip])
    )
    assert np.allclose(rig.bind_transforms[thumb, :3, :3], rig.bind_transforms[hand, :3, :3])


def test_fit_refined_drops_hips_and_measures_arms_from_the_hand():
    """Refined placement puts the hips below the hip node and arm joints at scaled distances from the hand."""
    from rigwarp.placement import HIP_DROP

    geometric, tips = stick_figure()
    rig = fit(logic_skeleton(), geometric, limbs=_limbs(tips), joint_placement="refined")
    names, positions = rig.joint_names, rig.positions
    thickness = geometric.thickness[rig.hip_node]
    assert np.allclose(positions[names.index("Hips")], np.asarray(HIP) - (0.0, HIP_DROP * thickness, 0.0))
    arm = geometric.positions[geometric.path(rig.chest_node, tips["left_arm"])]
    along = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(arm, axis=0), axis=1))])

    def from_end(name):
        nearest = int(np.argmin(np.linalg.norm(arm - positions[names.index(name)], axis=1)))
        return along[-1] - along[nearest]

    assert from_end("LeftHand") / from_end("LeftForeArm") == pytest.approx(18 / (25 + 18), abs=0.03)


def test_fit_refined_raises_a_chest_whose_arms_join_the_spine_low():
    """Arms leaving the spine far below the logic chest move the chest joint up to the logic proportion."""
    low = (0.0, 1.15, 0.0)
    geometric, tips = build_geometric(
        {
            "spine": [HIP, low],
            "head": [low, (0.0, 1.8, 0.0)],
            "left_arm": [low, (0.3, 1.15, 0.0), (0.9, 1.15, 0.0)],
            "right_arm": [low, (-0.3, 1.15, 0.0), (-0.9, 1.15, 0.0)],
            "left_leg": [HIP, (0.1, 0.9, 0.0), (0.1, 0.05, 0.0)],
            "right_leg": [HIP, (-0.1, 0.9, 0.0), (-0.1, 0.05, 0.0)],
        },
        HIP,
    )
    chest = logic_skeleton().joint_names.index("Chest")
    arclength = fit(logic_skeleton(), geometric, limbs=_limbs(tips), joint_placement="arclength")
    refined = fit(logic_skeleton(), geometric, limbs=_limbs(tips), joint_placement="refined")
    assert np.allclose(arclength.positions[chest], low)
    # Logic spine (40 cm) = head chain (40 cm): the chest point moves up by (0.65 - 0.15) / 2.
    assert np.allclose(refined.positions[chest], (0.0, 1.4, 0.0), atol=1e-6)


# A star: every limb leaves the hip node on a straight line, so each root -> end path is a segment.
STAR_ENDS = {
    "head": (0.0, 1.8, 0.0),
    "left_arm": (0.7, 1.6, 0.0),
    "right_arm": (-0.7, 1.6, 0.1),
    "left_leg": (0.1, 0.02, 0.1),
    "right_leg": (-0.1, 0.02, 0.0),
}


def test_fit_paper_places_joints_at_their_fraction_of_the_root_to_end_segment():
    """Put each joint at its hips -> end fraction of the straight hip -> end path; the head chain places shared ones."""
    geometric, tips = build_geometric({name: [HIP, end] for name, end in STAR_ENDS.items()}, HIP)
    rig = fit(logic_skeleton(), geometric, limbs=_limbs(tips), joint_placement="paper")
    hip = np.asarray(HIP)

    def on(limb, fraction):
        return hip + fraction * (np.asarray(STAR_ENDS[limb]) - hip)

    clavicle = np.sqrt(5.0**2 + 5.0**2)
    arm = 15 + 25 + clavicle + 12 + 28 + 25 + 18  # Hips -> LeftHand_end [cm]
    thigh = np.sqrt(9.0**2 + 5.0**2)
    leg = thigh + 42 + 42 + np.sqrt(5.0**2 + 14.0**2)  # Hips -> LeftFoot_end [cm]
    expected = {
        "Hips": hip,
        # The head chain (hips 0 -> head end 80 cm) comes first and places the spine joints.
        "Spine": on("head", 15 / 80),
        "Chest": on("head", 40 / 80),
        "Neck": on("head", 52 / 80),
        "Head": on("head", 62 / 80),
        "Head_end": on("head", 1.0),
        "LeftShoulder": on("left_arm", (40 + clavicle) / arm),
        "LeftArm": on("left_arm", (52 + clavicle) / arm),
        "LeftForeArm": on("left_arm", (80 + clavicle) / arm),
        "RightHand": on("right_arm", (105 + clavicle) / arm),
        "RightHand_end": on("right_arm", 1.0),
        "LeftUpLeg": on("left_leg", thigh / leg),
        "LeftLeg": on("left_leg", (thigh + 42) / leg),
        "RightFoot": on("right_leg", (thigh + 84) / leg),
    }
    for name, point in expected.items():
        np.testing.assert_allclose(rig.positions[rig.joint_names.index(name)], point, atol=1e-9, err_msg=name)


def test_fit_paper_differs_from_arclength_where_the_chains_split_at_the_chest():
    """On a bent figure, paper places an arm joint by the whole hips -> hand chain, arclength by chest -> hand."""
    geometric, tips = stick_figure()
    names = logic_skeleton().joint_names
    paper = fit(logic_skeleton(), geometric, limbs=_limbs(tips), joint_placement="paper")
    arclength = fit(logic_skeleton(), geometric, limbs=_limbs(tips), joint_placement="arclength")
    path = geometric.positions[geometric.path(paper.hip_node, tips["left_arm"])]
    along = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
    arm = 15 + 25 + np.sqrt(50.0) + 12 + 28 + 25 + 18
    elbow = paper.positions[names.index("LeftForeArm")]
    nearest = int(np.argmin(np.linalg.norm(path - elbow, axis=1)))
    assert _distance_to_polyline(elbow, path) < 1e-9
    assert along[nearest] / along[-1] == pytest.approx((80 + np.sqrt(50.0)) / arm, abs=0.02)
    assert not np.allclose(elbow, arclength.positions[names.index("LeftForeArm")], atol=1e-3)


def test_fit_rejects_an_unknown_joint_placement():
    """Refuse a joint_placement that is not one of JOINT_PLACEMENTS, naming the value."""
    from rigwarp.errors import InputError

    geometric, tips = stick_figure()
    with pytest.raises(InputError, match="'straight'"):
        fit(logic_skeleton(), geometric, limbs=_limbs(tips), joint_placement="straight")


def _tube_solid(geometric: GeometricSkeleton, radius_voxels: int = 1) -> VoxelGrid:
    """A thin solid: the voxels within ``radius_voxels`` (Chebyshev) of the skeleton's nodes (voxel 0.01)."""
    voxel = 0.01
    origin = geometric.positions.min(axis=0) - 10 * voxel
    shape = np.ceil((geometric.positions.max(axis=0) + 10 * voxel - origin) / voxel).astype(int)
    occupancy = np.zeros(shape, np.uint8)
    ijk = np.floor((geometric.positions - origin) / voxel).astype(int)
    r = radius_voxels
    for offset in itertools.product(range(-r, r + 1), repeat=3):
        cells = ijk + offset
        occupancy[cells[:, 0], cells[:, 1], cells[:, 2]] = 1
    return VoxelGrid(occupancy, origin, voxel)


def test_fit_moves_joints_outside_a_thin_solid_inside():
    """Move the dropped hips and the carried thumb off a one-voxel tube back inside it, the thumb toward its hand."""
    from rigwarp.placement import SolidDistance

    geometric, tips = stick_figure()
    geometric.thickness[:] = 0.1  # the hips joint drops HIP_DROP * 0.1 = 6 voxels below the hip node
    logic = logic_skeleton(fingers=True)
    loose = fit(logic, geometric, limbs=_limbs(tips))  # empty solid: nothing to keep joints in
    geometric.solid = _tube_solid(geometric)
    rig = fit(logic, geometric, limbs=_limbs(tips))
    solid = SolidDistance(geometric.solid)
    names = logic.joint_names
    hand, thumb, tip = (names.index(n) for n in ("LeftHand", "LeftThumb", "LeftThumb_end"))
    before = solid.distance(loose.positions)
    assert before[names.index("Hips")] > 1.0 and before[thumb] > 1.0 and before[tip] > 1.0
    assert loose.diagnostics["joints_moved_inside"] == 0
    assert np.all(solid.distance(rig.positions) <= 1.0)
    assert rig.diagnostics["chain_joints_moved_inside"] >= 1
    assert rig.diagnostics["carried_joints_moved_inside"] >= 2
    assert rig.diagnostics["joints_moved_inside"] == (
        rig.diagnostics["chain_joints_moved_inside"] + rig.diagnostics["carried_joints_moved_inside"]
    )
    # The thumb moved back along its bone: same direction from the hand, shorter.
    loose_bone = loose.positions[thumb] - loose.positions[hand]
    bone = rig.positions[thumb] - rig.positions[hand]
    assert np.linalg.norm(bone) < np.linalg.norm(loose_bone)
    assert bone @ loose_bone / np.linalg.norm(bone) / np.linalg.norm(loose_bone) == pytest.approx(1.0)


@pytest.fixture(scope="module")
def demo_skeleton():
    from rigwarp.pipeline import extract_skeleton
    from rigwarp.scenes.mannequin import build_mannequin

    return extract_skeleton(build_mannequin(pose="demo").mesh, device="cpu")


@pytest.mark.parametrize("placement", ["refined", "arclength", "paper"])
def test_fit_keeps_every_joint_of_the_demo_rig_inside_the_body(demo_skeleton, placement):
    """Leave no joint of the demo BVH, chain or carried, farther than one voxel from the mannequin's solid."""
    from rigwarp.placement import SolidDistance
    from rigwarp.scenes.mannequin import DEMO_BVH_PATH, load_demo_limbs
    from rigwarp.skeleton_io import read_bvh

    rig = fit(read_bvh(DEMO_BVH_PATH), demo_skeleton, limbs=load_demo_limbs(), joint_placement=placement)
    distance = SolidDistance(demo_skeleton.solid).distance(rig.positions)
    assert distance.max() <= 1.0, rig.joint_names[int(np.argmax(distance))]


@pytest.fixture(scope="module")
def cesiumman_skeleton():
    from tests.conftest import SHARED_DATA

    path = SHARED_DATA / "characters" / "khronos" / "CesiumMan.glb"
    if not path.is_file():
        pytest.skip(f"shared test data not found at {path}")
    from rigwarp.mesh_io import load_mesh
    from rigwarp.pipeline import extract_skeleton

    mesh = load_mesh(path)
    return mesh, extract_skeleton(mesh, device="cpu")


def _extreme_picks(mesh) -> dict[str, np.ndarray]:
    """Limb picks of a Y-up character facing +Z: top vertex, outermost vertex per side, foremost low one per side."""
    v = mesh.vertices
    low = v[:, 1] < v[:, 1].min() + 0.1 * np.ptp(v[:, 1])
    return {
        "head": v[np.argmax(v[:, 1])],
        "left_hand": v[np.argmax(v[:, 0])],
        "right_hand": v[np.argmin(v[:, 0])],
        "left_foot": v[low & (v[:, 0] > 0)][np.argmax(v[low & (v[:, 0] > 0), 2])],
        "right_foot": v[low & (v[:, 0] < 0)][np.argmax(v[low & (v[:, 0] < 0), 2])],
    }


@pytest.mark.parametrize("bvh", ["misc/test_mocapbank.bvh", "cmu/01_01.bvh", "makehuman/walk1.bvh"])
@pytest.mark.parametrize("placement", ["refined", "arclength", "paper"])
def test_fit_keeps_every_joint_of_cesiumman_inside_the_body(cesiumman_skeleton, bvh, placement):
    """Leave no joint of a foreign skeleton on CesiumMan (big head, short torso) off the solid, shoulders included."""
    from rigwarp.placement import SolidDistance
    from rigwarp.skeleton_io import read_bvh
    from tests.conftest import SHARED_DATA

    mesh, geometric = cesiumman_skeleton
    logic = read_bvh(SHARED_DATA / "bvh" / bvh)
    rig = fit(logic, geometric, limbs=_extreme_picks(mesh), joint_placement=placement)
    distance = SolidDistance(geometric.solid).distance(rig.positions)
    assert distance.max() <= 1.0, rig.joint_names[int(np.argmax(distance))]
    if placement == "refined":
        # The arms leave the torso at the shoulders: the logic skeleton's shoulder level (in the neck of
        # this big-headed body) must not pull them off the body, so the chain joints need no clamping.
        assert rig.diagnostics["chain_joints_moved_inside"] == 0


def test_fit_refined_sets_the_hip_joints_as_far_apart_as_the_logic_skeleton():
    """Leg curves meeting at the crotch put arc-length hips too close; refined spreads them to the logic width."""
    geometric, tips = build_geometric(
        {
            "spine": [HIP, (0.0, 1.4, 0.0)],
            "head": [(0.0, 1.4, 0.0), (0.0, 1.8, 0.0)],
            "left_arm": [(0.0, 1.4, 0.0), (0.35, 1.45, 0.0), (0.95, 1.45, 0.0)],
            "right_arm": [(0.0, 1.4, 0.0), (-0.35, 1.45, 0.0), (-0.95, 1.45, 0.0)],
            "left_leg": [HIP, (0.02, 0.9, 0.0), (0.02, 0.05, 0.0)],
            "right_leg": [HIP, (-0.02, 0.9, 0.0), (-0.02, 0.05, 0.0)],
        },
        HIP,
    )
    logic = logic_skeleton()
    left, right = logic.joint_names.index("LeftUpLeg"), logic.joint_names.index("RightUpLeg")
    arclength = fit(logic, geometric, limbs=_limbs(tips), joint_placement="arclength")
    refined = fit(logic, geometric, limbs=_limbs(tips), joint_placement="refined")
    narrow = np.linalg.norm(arclength.positions[left] - arclength.positions[right])
    wide = np.linalg.norm(refined.positions[left] - refined.positions[right])
    assert narrow < 0.06
    # The logic hips are 18 cm apart on a body of about 1.8 m; the curves here are about as long.
    assert 0.14 < wide < 0.22
    # Outward along the line between them, each by half: the midpoint stays where it was.
    mid = 0.5 * (refined.positions[left] + refined.positions[right])
    assert abs(mid[0]) < 1e-6
    assert refined.positions[left][0] > 0 > refined.positions[right][0]


def test_hip_joints_are_not_spread_along_the_spine():
    """Spreading widens the pelvis: hip joints one above the other (thighs fused into one trunk) stay put,
    hip joints side by side move apart to the logic width."""
    from types import SimpleNamespace

    from rigwarp.fit import _spread_hip_joints

    rest = np.array(
        [[0, 1.0, 0], [0, 1.3, 0], [0.09, 0.98, 0], [-0.09, 0.98, 0], [0.09, 0.5, 0], [-0.09, 0.5, 0]], dtype=float
    )
    chains = {"spine": [0, 1], "head": [1], "left_foot": [0, 2, 4], "right_foot": [0, 3, 5]}
    no_solid = SimpleNamespace(empty=True)
    stacked = rest.copy()
    stacked[2], stacked[3] = (0, 0.95, 0), (0, 1.0, 0)
    before = stacked.copy()
    _spread_hip_joints(stacked, chains, rest, 1.0, no_solid)
    np.testing.assert_array_equal(stacked, before)
    side = rest.copy()
    side[2], side[3] = (0.02, 0.97, 0), (-0.02, 0.97, 0)
    _spread_hip_joints(side, chains, rest, 1.0, no_solid)
    np.testing.assert_allclose(side[2], (0.09, 0.97, 0), atol=1e-12)
    np.testing.assert_allclose(side[3], (-0.09, 0.97, 0), atol=1e-12)
