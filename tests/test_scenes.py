"""The bundled demo scene: procedural mannequin, demo BVH and stored limb picks."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from rigwarp.mesh_topology import boundary_edge_count
from rigwarp.scenes import mannequin as mq

LIMB_TAGS = ("head", "left_hand", "right_hand", "left_foot", "right_foot")
VOXEL_FRACTION = 0.0065  # the voxel size the pipeline uses, as a fraction of the height
REQUIRED_GAP_VOXELS = 3

# Bones of the mannequin's joint tree, grouped into body parts, to label surface vertices.
PARTS = {
    "torso": [("hips", "spine"), ("spine", "chest"), ("chest", "neck")],
    "head": [("neck", "head"), ("head", "head_top")],
    **{
        f"{side}_{part}": [(f"{side}_{a}", f"{side}_{b}")]
        for side in ("left", "right")
        for part, (a, b) in {
            "upper_arm": ("shoulder", "elbow"),
            "forearm": ("elbow", "wrist"),
            "hand": ("wrist", "hand_tip"),
            "thigh": ("hip", "knee"),
            "shin": ("knee", "ankle"),
            "foot": ("ankle", "toe"),
        }.items()
    },
}


@pytest.fixture(scope="module")
def mannequin() -> mq.Mannequin:
    return mq.build_mannequin()


@pytest.fixture(scope="module")
def part_of_vertex(mannequin) -> np.ndarray:
    """Name of the body part whose bone is nearest to each vertex."""
    vertices = mannequin.mesh.vertices
    names = list(PARTS)
    distances = np.stack(
        [
            np.min([_segment_distance(vertices, mannequin.joints[a], mannequin.joints[b]) for a, b in PARTS[n]], axis=0)
            for n in names
        ],
        axis=1,
    )
    return np.array(names)[np.argmin(distances, axis=1)]


def _segment_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    t = np.clip((points - a) @ ab / (ab @ ab), 0.0, 1.0)
    return np.linalg.norm(points - (a + t[:, None] * ab), axis=1)


def _winding_numbers(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Generalised winding number of each point (1 inside a closed outward mesh, 0 outside)."""
    a, b, c = (vertices[faces[:, i]][None] - points[:, None] for i in range(3))
    la, lb, lc = (np.linalg.norm(x, axis=2) for x in (a, b, c))
    det = np.einsum("pfi,pfi->pf", a, np.cross(b, c))
    dots = np.einsum("pfi,pfi->pf", a, b) * lc + np.einsum("pfi,pfi->pf", b, c) * la
    dots += np.einsum("pfi,pfi->pf", c, a) * lb
    return (2.0 * np.arctan2(det, la * lb * lc + dots)).sum(axis=1) / (4.0 * np.pi)


def _angle_degrees(u: np.ndarray, v: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip(u @ v / np.linalg.norm(u) / np.linalg.norm(v), -1.0, 1.0))))


def test_mannequin_is_closed_manifold_sphere(mannequin):
    """Build a watertight, consistently wound, outward, single-component genus-0 mesh."""
    mesh = trimesh.Trimesh(mannequin.mesh.vertices, mannequin.mesh.faces, process=False)
    assert boundary_edge_count(mannequin.mesh.faces) == 0
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert mesh.euler_number == 2
    assert len(mesh.split(only_watertight=False)) == 1
    assert mesh.volume > 0.03  # outward normals; a slim adult is about 0.05-0.08 m^3
    assert np.all(mesh.area_faces > 0)


def test_mannequin_is_deterministic(mannequin):
    """Build the same vertices and faces, bit for bit, on a second call."""
    again = mq.build_mannequin()
    np.testing.assert_array_equal(again.mesh.vertices, mannequin.mesh.vertices)
    np.testing.assert_array_equal(again.mesh.faces, mannequin.mesh.faces)
    for name in mq.JOINT_NAMES:
        np.testing.assert_array_equal(again.joints[name], mannequin.joints[name])


def test_mannequin_triangle_count_in_range(mannequin):
    """Keep the default mesh between 15K and 30K triangles, and let resolution scale it."""
    assert 15_000 <= len(mannequin.mesh.faces) <= 30_000
    coarse = mq.build_mannequin(resolution=60)
    assert len(coarse.mesh.faces) < len(mannequin.mesh.faces) / 3


def test_mannequin_is_y_up_human_height(mannequin):
    """Stand about 1.8 m tall along +Y with the standing foot on y = 0."""
    lo, hi = mannequin.mesh.bounds
    assert 1.75 < hi[1] - lo[1] < 1.85
    assert abs(lo[1]) < 0.02
    assert np.argmax(hi - lo) == 1
    assert mannequin.mesh.meters_per_unit == 1.0 and mannequin.mesh.up_axis == "Y"


def test_mannequin_joints_are_inside_and_left_is_plus_x(mannequin):
    """Put every inner joint inside the mesh and the mannequin's left side at +X."""
    inner = [n for n in mq.JOINT_NAMES if n not in mq.LIMB_JOINTS.values()]
    points = np.array([mannequin.joints[n] for n in inner])
    winding = _winding_numbers(points, mannequin.mesh.vertices, mannequin.mesh.faces)
    np.testing.assert_allclose(winding, 1.0, atol=1e-6)
    for part in ("shoulder", "elbow", "wrist", "hand_tip", "hip", "knee", "ankle", "toe"):
        assert mannequin.joints[f"left_{part}"][0] > mannequin.joints[f"right_{part}"][0]
    assert mannequin.joints["left_toe"][2] > mannequin.joints["left_ankle"][2]  # feet point +Z (facing)


def test_mannequin_is_in_the_described_non_t_pose(mannequin):
    """Bend the left elbow, lower the right arm ~45 degrees, raise the left thigh ~60 degrees."""
    j = mannequin.joints
    down = np.array([0.0, -1.0, 0.0])
    elbow_angle = _angle_degrees(j["left_shoulder"] - j["left_elbow"], j["left_wrist"] - j["left_elbow"])
    assert elbow_angle < 120.0
    assert 35.0 < _angle_degrees(j["right_elbow"] - j["right_shoulder"], down) < 55.0
    assert 50.0 < _angle_degrees(j["left_knee"] - j["left_hip"], down) < 70.0
    assert _angle_degrees(j["left_ankle"] - j["left_knee"], j["left_knee"] - j["left_hip"]) > 40.0  # knee bent
    assert j["left_toe"][1] > 0.15  # the raised foot is off the ground
    assert 1.0 < j["left_hand_tip"][1] < 1.5 and j["left_hand_tip"][2] > 0.2  # in front of the chest


def test_mannequin_head_is_turned(mannequin):
    """Turn the face (the nose, the farthest-forward head vertex) toward the mannequin's left."""
    vertices, j = mannequin.mesh.vertices, mannequin.joints
    head = vertices[(vertices[:, 1] > j["head"][1] + 0.03)]
    centre = head.mean(axis=0)
    nose = head[np.argmax(np.linalg.norm((head - centre)[:, [0, 2]], axis=1))]
    yaw = np.degrees(np.arctan2(nose[0] - centre[0], nose[2] - centre[2]))
    assert 20.0 < yaw < 40.0


@pytest.mark.parametrize("tag", LIMB_TAGS)
def test_mannequin_limb_tip_is_an_extremity(mannequin, tag):
    """Put each limb tip on the surface (within 4 mm) and beyond every nearby vertex along its last bone."""
    j = mannequin.joints
    tip_name = mq.LIMB_JOINTS[tag]
    base = {"head": "head", "left_hand": "left_wrist", "right_hand": "right_wrist"}.get(tag)
    base = base or tag.replace("foot", "ankle")
    tip = j[tip_name]
    direction = (tip - j[base]) / np.linalg.norm(tip - j[base])
    vertices = mannequin.mesh.vertices
    probes = np.array([tip - 0.004 * direction, tip + 0.004 * direction])
    np.testing.assert_allclose(_winding_numbers(probes, vertices, mannequin.mesh.faces), [1.0, 0.0], atol=1e-6)
    near = vertices[np.linalg.norm(vertices - tip, axis=1) < 0.15]
    assert ((near - tip) @ direction).max() < 0.003


@pytest.mark.parametrize(
    ("limb", "others"),
    [
        ("left_hand", ("torso", "head", "left_thigh", "right_thigh", "right_upper_arm")),
        ("left_forearm", ("torso", "head", "left_thigh")),
        ("right_hand", ("torso", "right_thigh", "left_thigh")),
        ("right_forearm", ("torso", "right_thigh")),
        ("left_shin", ("right_thigh", "right_shin", "right_foot", "torso")),
        ("left_foot", ("right_thigh", "right_shin", "right_foot")),
        ("right_foot", ("left_foot", "left_shin")),
    ],
)
def test_mannequin_limbs_are_clear_of_the_body(mannequin, part_of_vertex, limb, others):
    """Keep hands, forearms, the raised shin and the feet >= 3 voxels (0.65 % of height) from other parts."""
    lo, hi = mannequin.mesh.bounds
    required = REQUIRED_GAP_VOXELS * VOXEL_FRACTION * (hi[1] - lo[1])
    vertices = mannequin.mesh.vertices
    limb_points = vertices[part_of_vertex == limb]
    assert len(limb_points) > 50
    for other in others:
        gap = cKDTree(vertices[part_of_vertex == other]).query(limb_points)[0].min()
        assert gap > required, f"{limb} is {gap:.3f} m from the {other}, needs {required:.3f} m"


def test_build_mannequin_rejects_bad_arguments():
    """Raise ValueError naming an unknown pose or a too-small resolution."""
    with pytest.raises(ValueError, match="pose"):
        mq.build_mannequin(pose="t-pose")
    with pytest.raises(ValueError, match="resolution"):
        mq.build_mannequin(resolution=8)


def test_demo_limbs_json_matches_the_mannequin(mannequin):
    """Store the five limb picks of build_mannequin(pose='demo') in demo_limbs.json."""
    stored = json.loads(mq.DEMO_LIMBS_PATH.read_text())
    assert set(stored) == set(LIMB_TAGS)
    picks = mannequin.limb_picks()
    for tag in LIMB_TAGS:
        np.testing.assert_allclose(stored[tag], picks[tag], atol=1e-4)
    assert stored == mq.demo_limb_picks(mannequin)
    loaded = mq.load_demo_limbs()
    assert all(loaded[tag].shape == (3,) for tag in LIMB_TAGS)


def test_demo_bvh_is_the_generator_output():
    """Keep the committed demo.bvh equal to demo_bvh_text() (regenerate with python -m scenes.mannequin)."""
    assert mq.DEMO_BVH_PATH.read_text() == mq.demo_bvh_text()


def test_demo_bvh_text_structure():
    """Write a CMU-style hierarchy: five End Sites, 6 root channels ZXY, 3 ZXY channels elsewhere."""
    text = mq.DEMO_BVH_PATH.read_text()
    lines = [line.strip() for line in text.splitlines()]
    assert lines[0] == "HIERARCHY" and lines[1] == "ROOT Hips"
    assert sum(line == "End Site" for line in lines) == 5
    channels = [line for line in lines if line.startswith("CHANNELS")]
    assert channels[0] == "CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation"
    assert set(channels[1:]) == {"CHANNELS 3 Zrotation Xrotation Yrotation"}
    assert text.count("{") == text.count("}")
    motion = lines.index("MOTION")
    assert lines[motion + 1] == "Frames: 48"
    rows = [line.split() for line in lines[motion + 3 :] if line]
    assert len(rows) == 48 and {len(r) for r in rows} == {6 + 3 * (len(channels) - 1)}


def test_demo_bvh_reads_as_a_tpose_human_with_motion():
    """Read demo.bvh: T-pose rest in cm (arms along +-X, feet forward +Z), 175 cm tall, 48 frames at 24 fps."""
    skeleton_io = pytest.importorskip("rigwarp.skeleton_io")
    logic = skeleton_io.read_bvh(mq.DEMO_BVH_PATH)
    assert int(logic.is_end_site.sum()) == 5
    assert logic.joint_count == 19 + 5
    world = logic.world_rest_transforms()[:, :3, 3]
    at = {name: world[i] for i, name in enumerate(logic.joint_names)}
    for side, sign in (("Left", 1.0), ("Right", -1.0)):
        arm = at[f"{side}Hand_end"] - at[f"{side}Arm"]
        np.testing.assert_allclose(arm / np.linalg.norm(arm), [sign, 0.0, 0.0], atol=1e-9)
        leg = at[f"{side}Foot"] - at[f"{side}UpLeg"]
        np.testing.assert_allclose(leg / np.linalg.norm(leg), [0.0, -1.0, 0.0], atol=1e-9)
        toe = at[f"{side}Foot_end"] - at[f"{side}Foot"]
        assert toe[2] > 2.0 * abs(toe[1]) and abs(toe[0]) < 1e-9
        assert np.sign(at[f"{side}UpLeg"][0]) == sign
    motion = logic.motion
    assert motion is not None and motion.frame_count == 48
    assert motion.frame_time == pytest.approx(1.0 / 24.0, rel=1e-5)
    root_height = motion.translations[0, 0, 1]
    height = root_height + at["Head_end"][1]
    assert 170.0 < height < 180.0  # centimetres, unlike the mannequin's metres
    soles = root_height + at["LeftFoot"][1] - 8.0
    assert abs(soles) < 2.0
    rotations = motion.rotations[:, [logic.index("RightForeArm"), logic.index("LeftUpLeg")]]
    assert np.ptp(rotations, axis=0).max() > 0.1  # the wave and the step move


def test_write_demo_files_reproduces_the_committed_files(tmp_path):
    """Regenerate demo.bvh and demo_limbs.json identical to the committed copies."""
    mq.write_demo_files(tmp_path)
    assert (tmp_path / "demo.bvh").read_text() == mq.DEMO_BVH_PATH.read_text()
    assert (tmp_path / "demo_limbs.json").read_text() == mq.DEMO_LIMBS_PATH.read_text()
