"""Tests of the automatic limb labels (rigwarp.auto_limbs)."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp
import warp.geometry
from scipy.spatial.transform import Rotation

from groundtruth.characters import default_data_dir
from rigwarp.auto_limbs import (
    DEFAULT_THRESHOLD,
    NOT_HUMAN_ENERGY,
    LimbLabelError,
    NotHumanError,
    auto_limbs,
    format_limbs_line,
    low_confidence_message,
    propose_limbs,
)
from rigwarp.errors import InputError, SkeletonError
from rigwarp.fit import fit
from rigwarp.limb_tags import LIMBS
from rigwarp.pipeline import extract_labelled, extract_skeleton
from rigwarp.types import Mesh
from scenes.mannequin import build_mannequin, load_demo_limbs


@pytest.fixture(scope="module")
def mannequin():
    return build_mannequin(pose="demo")


@pytest.fixture(scope="module")
def mannequin_skeleton(mannequin):
    return extract_skeleton(mannequin.mesh, device="cpu")


def _nearest_ends(geometric, points: dict[str, np.ndarray]) -> dict[str, int]:
    ends = geometric.end_nodes
    return {t: int(ends[np.argmin(np.linalg.norm(geometric.positions[ends] - p, axis=1))]) for t, p in points.items()}


def _turn(mesh: Mesh, points: dict[str, np.ndarray], matrix: np.ndarray):
    centre = mesh.vertices.mean(axis=0)
    moved = Mesh((mesh.vertices - centre) @ matrix.T + centre, mesh.faces, name=mesh.name)
    return moved, {t: (np.asarray(p) - centre) @ matrix.T + centre for t, p in points.items()}


def _mirror(mesh: Mesh, points: dict[str, np.ndarray]):
    flip = np.array([-1.0, 1.0, 1.0])
    return Mesh(mesh.vertices * flip, mesh.faces[:, ::-1].copy(), name=mesh.name), {
        t: np.asarray(p) * flip for t, p in points.items()
    }


def test_demo_mannequin_labelled_like_the_demo_picks(mannequin_skeleton):
    """Label the demo mannequin's five limbs as the bundled picks do, confidently."""
    proposal = propose_limbs(mannequin_skeleton)
    truth = _nearest_ends(mannequin_skeleton, load_demo_limbs())
    assert proposal.labels == truth
    assert proposal.confident()
    assert proposal.front_cue in ("feet", "face", "knees")
    assert proposal.front @ np.array([0.0, 0.0, 1.0]) > 0.9  # the mannequin faces +Z
    assert proposal.up @ np.array([0.0, 1.0, 0.0]) > 0.9


@pytest.mark.parametrize(
    "turn",
    [
        Rotation.from_euler("x", -90, degrees=True),  # lying on the back
        Rotation.from_euler("z", 90, degrees=True),  # lying on the side
        Rotation.from_euler("x", 180, degrees=True),  # upside down
        Rotation.random(random_state=np.random.default_rng(3).integers(1 << 31)),
    ],
    ids=["lying_back", "lying_side", "upside_down", "random"],
)
def test_turned_mannequin_keeps_its_labels(mannequin, turn):
    """Give the same labels for the mannequin turned whole (lying, upside down, a seeded rotation)."""
    mesh, points = _turn(mannequin.mesh, load_demo_limbs(), turn.as_matrix())
    geometric = extract_skeleton(mesh, device="cpu")
    proposal = propose_limbs(geometric)
    assert proposal.labels == _nearest_ends(geometric, points)
    assert proposal.front @ (turn.as_matrix() @ np.array([0.0, 0.0, 1.0])) > 0.8


def test_mirrored_mannequin_swaps_left_and_right(mannequin):
    """Swap left and right for a mirrored mannequin (its true left is the original's right)."""
    mesh, points = _mirror(mannequin.mesh, load_demo_limbs())
    geometric = extract_skeleton(mesh, device="cpu")
    proposal = propose_limbs(geometric)
    truth = _nearest_ends(geometric, points)
    assert proposal.labels["left_hand"] == truth["right_hand"]
    assert proposal.labels["right_hand"] == truth["left_hand"]
    assert proposal.labels["left_foot"] == truth["right_foot"]
    assert proposal.labels["right_foot"] == truth["left_foot"]


def test_fixed_labels_are_kept(mannequin_skeleton):
    """Keep user-fixed labels (even a deliberately swapped hand) and infer the rest around them."""
    truth = _nearest_ends(mannequin_skeleton, load_demo_limbs())
    proposal = propose_limbs(mannequin_skeleton, fixed={"left_hand": truth["right_hand"]})
    assert proposal.labels["left_hand"] == truth["right_hand"]
    assert proposal.labels["right_hand"] == truth["left_hand"]
    assert proposal.confidence["left_hand"] == 1.0
    assert proposal.labels["head"] == truth["head"]
    point = mannequin_skeleton.positions[truth["head"]] + 0.01
    assert propose_limbs(mannequin_skeleton, fixed={"head": point}).labels["head"] == truth["head"]


def test_fixed_labels_are_validated(mannequin_skeleton):
    """Reject unknown tags, non-end nodes and one end for two tags with InputError."""
    ends = mannequin_skeleton.end_nodes
    flow = int(np.flatnonzero(mannequin_skeleton.kinds == 2)[0])
    with pytest.raises(InputError, match="unknown limb"):
        propose_limbs(mannequin_skeleton, fixed={"tail": int(ends[0])})
    with pytest.raises(InputError, match="not an end node"):
        propose_limbs(mannequin_skeleton, fixed={"head": flow})
    with pytest.raises(InputError, match="both got end node"):
        propose_limbs(mannequin_skeleton, fixed={"head": int(ends[0]), "left_foot": int(ends[0])})


def test_auto_limbs_returns_confident_labels(mannequin_skeleton):
    """Return the proposal's labels from auto_limbs when every label is confident."""
    assert auto_limbs(mannequin_skeleton) == propose_limbs(mannequin_skeleton).labels
    with pytest.raises(InputError, match="threshold"):
        auto_limbs(mannequin_skeleton, threshold=1.5)


def _capsule(points: np.ndarray, start: np.ndarray, end: np.ndarray, radius: float) -> np.ndarray:
    """Signed distance [units] of ``points`` (..., 3) to the capsule from ``start`` to ``end``."""
    axis = end - start
    t = np.clip((points - start) @ axis / (axis @ axis), 0.0, 1.0)
    return np.linalg.norm(points - start - t[..., None] * axis, axis=-1) - radius


def _star_mesh(arm_count: int = 5, prongs: int = 0) -> Mesh:
    """A ball with ``arm_count`` equal capsules spread evenly in the XY plane (no body to read); the
    first two arms end in ``prongs`` short fingers each."""
    spacing = 0.02
    axis = np.arange(-0.8, 0.8 + spacing, spacing)
    x, y, z = np.meshgrid(axis, axis, axis, indexing="ij")
    points = np.stack([x, y, z], axis=-1)
    field = np.linalg.norm(points, axis=-1) - 0.15
    origin = np.zeros(3)
    for k in range(arm_count):
        angle = 2 * np.pi * k / arm_count + 0.3
        tip = 0.6 * np.array([np.cos(angle), np.sin(angle), 0.0])
        field = np.minimum(field, _capsule(points, origin, tip, 0.06))
        for j in range(prongs if k < 2 else 0):
            spread = angle + 0.9 * (j - (prongs - 1) / 2)
            finger = tip + 0.12 * np.array([np.cos(spread), np.sin(spread), 0.0])
            field = np.minimum(field, _capsule(points, tip, finger, 0.03))
    wp.init()
    cpu = wp.get_device("cpu")
    with wp.ScopedDevice(cpu):
        lower, upper = wp.vec3(*(float(axis[0]),) * 3), wp.vec3(*(float(axis[-1]),) * 3)
        verts, faces = wp.geometry.IsoSurfaceMarchingCubes.extract(
            wp.array(field.astype(np.float32), dtype=wp.float32, device=cpu), 0.0, lower=lower, upper=upper
        )
    vertices = verts.numpy().astype(np.float64)
    faces = faces.numpy().astype(np.int64).reshape(-1, 3)
    a, b, c = (vertices[faces[:, i]] for i in range(3))
    if np.einsum("ij,ij->i", a, np.cross(b, c)).sum() < 0:
        faces = faces[:, ::-1].copy()
    return Mesh(vertices, faces, name="star")


def test_symmetric_star_is_not_a_human():
    """Raise NotHumanError with the proposal and no --limbs line for a star of five equal capsules."""
    geometric = extract_skeleton(_star_mesh(), device="cpu")
    assert len(geometric.end_nodes) == 5
    with pytest.raises(NotHumanError) as caught:
        auto_limbs(geometric)
    proposal = caught.value.proposal
    assert not proposal.confident(DEFAULT_THRESHOLD)
    assert not proposal.looks_human and proposal.body_energy > NOT_HUMAN_ENERGY
    assert set(proposal.labels.values()) == set(geometric.end_nodes.tolist())
    message = str(caught.value)
    assert message.startswith("the mesh does not look like a human (biped)")
    assert format_limbs_line(proposal.labels) not in message  # nothing to paste: the labels are no body
    assert isinstance(caught.value, LimbLabelError) and isinstance(caught.value, SkeletonError)


def test_unsure_labels_name_the_two_likeliest_labellings():
    """Say which two labellings are close when a human body's labels are unsure."""
    geometric = extract_skeleton(_star_mesh(), device="cpu")
    proposal = propose_limbs(geometric)
    assert proposal.alternative is not None and proposal.alternative != proposal.labels
    assert sorted(proposal.alternative.values()) == sorted(proposal.labels.values())
    message = low_confidence_message(geometric, proposal, DEFAULT_THRESHOLD)
    assert "the two likeliest labellings are" in message
    assert " ".join(f"{t}={proposal.alternative[t]}" for t in LIMBS) in message


def test_too_few_ends_raise_skeleton_error():
    """Raise SkeletonError for a skeleton with fewer than five end nodes (a star of three)."""
    geometric = extract_skeleton(_star_mesh(3), device="cpu")
    with pytest.raises(SkeletonError, match="five"):
        propose_limbs(geometric)


def test_ends_of_too_few_limbs_raise_skeleton_error():
    """Raise SkeletonError saying so where five ends or more form fewer than five limbs (fingers)."""
    geometric = extract_skeleton(_star_mesh(3, prongs=2), device="cpu")
    assert len(geometric.end_nodes) >= len(LIMBS)
    with pytest.raises(SkeletonError, match=r"form only 3 separate limb\(s\).*--voxel-size"):
        propose_limbs(geometric)
    # rig and inspect try the finer grids, then stop with the same reason
    with pytest.raises(SkeletonError, match=r"separate limb"):
        extract_labelled(_star_mesh(3, prongs=2), None, device="cpu")


def test_characters_in_rest_and_posed(shared_data):
    """Label every limb of the three characters right, in rest pose and a few posed/turned cases."""
    from benchmarks.bench_auto_limbs import build_cases, evaluate_case

    cases = [c for c in build_cases(shared_data, quick=True) if not c.name.startswith("mannequin")]
    cases += [c for c in build_cases(shared_data, posing=False) if c.name in ("makehuman/arms_overhead/lying_side",
                                                                   "quaternius/leg_raised/random0")]  # fmt: skip
    assert len(cases) >= 6
    for case in cases:
        result = evaluate_case(case)
        assert result["all_right"], case.name
        assert not result["wrong_confident"], case.name


def test_shared_meshes_keep_tail_and_pedestal_out(shared_data):
    """Leave the armadillo's tail unlabelled, and stop on the statue without a confident pedestal label."""
    from rigwarp.mesh_io import load_mesh

    armadillo = shared_data / "meshes" / "armadillo_odedstein.obj"
    statue = shared_data / "meshes" / "DancingGirl_statue.ply"
    if not armadillo.is_file() or not statue.is_file():
        pytest.skip("shared meshes absent")
    geometric = extract_skeleton(load_mesh(armadillo), device="cpu")
    proposal = propose_limbs(geometric)
    ends = geometric.end_nodes
    tail = int(ends[np.argmin(geometric.positions[ends, 2])])  # it faces +Z: the tail tip is hindmost
    assert tail not in proposal.labels.values()
    assert proposal.labels["left_hand"] != proposal.labels["right_hand"]
    assert geometric.positions[proposal.labels["left_hand"], 0] > 0  # its left is +X
    assert geometric.positions[proposal.labels["left_foot"], 0] > 0

    geometric = extract_skeleton(load_mesh(statue), device="cpu")
    proposal = propose_limbs(geometric)
    pedestal_top = geometric.positions[:, 1].min() + 0.05 * np.ptp(geometric.positions[:, 1])
    on_pedestal = [t for t, n in proposal.labels.items() if geometric.positions[n, 1] < pedestal_top]
    assert all(proposal.confidence[t] < DEFAULT_THRESHOLD for t in on_pedestal)
    assert not proposal.confident()


def test_proposal_is_deterministic(mannequin_skeleton):
    """Give identical labels and confidences on two runs over the same skeleton."""
    first, second = propose_limbs(mannequin_skeleton), propose_limbs(mannequin_skeleton)
    assert first.labels == second.labels
    assert first.confidence == second.confidence


def _posed(shared_data, character: str, pose: str):
    from groundtruth.posing import generate_cases

    accepted, rejected = generate_cases([character], poses=[pose], bvh_frames={}, data_dir=shared_data)
    return (accepted + rejected)[0]


def test_head_split_into_face_stubs_is_labelled_inside_the_head(shared_data):
    """Label a head whose skeleton ends in face stubs at one of them, not at the neck (MakeHuman male)."""
    from benchmarks.bench_auto_limbs import end_body_parts
    from rigwarp.skeleton_io import load_skeleton
    from scenes.mannequin import DEMO_BVH_PATH

    case = _posed(shared_data, "makehuman-male", "rest")
    proposal = propose_limbs(case.geometric, logic=load_skeleton(DEMO_BVH_PATH))
    parts = end_body_parts(case.character, case.mesh, case.geometric)
    assert all(parts[proposal.labels[tag]] == tag for tag in LIMBS)
    assert proposal.confident()


def test_hand_resting_on_the_hip_is_not_confident(shared_data):
    """Lower the confidence of a hand whose end touches the body (Quaternius, hands on hips) below the threshold."""
    from rigwarp.skeleton_io import load_skeleton
    from scenes.mannequin import DEMO_BVH_PATH

    case = _posed(shared_data, "quaternius", "hands_on_hips")
    proposal = propose_limbs(case.geometric, logic=load_skeleton(DEMO_BVH_PATH))
    assert not proposal.confident()
    assert proposal.least_confident().endswith("hand")


def test_unnamed_logic_skeleton_falls_back_to_human_proportions(mannequin_skeleton):
    """Use human proportions where the logic skeleton's limbs cannot be found by name, and the names where given."""
    import dataclasses

    from rigwarp.skeleton_io import load_skeleton
    from scenes.mannequin import DEMO_BVH_PATH

    logic = load_skeleton(DEMO_BVH_PATH)
    renamed = dataclasses.replace(logic, joint_names=[f"j{i}" for i in range(logic.joint_count)])
    fallback = propose_limbs(mannequin_skeleton, logic=renamed)
    assert fallback.labels == propose_limbs(mannequin_skeleton).labels
    assert fallback.fit_energy == propose_limbs(mannequin_skeleton).fit_energy
    names = {"hips": "Hips", "head": "Head", "left_hand": "LeftHand", "right_hand": "RightHand"}
    names |= {"left_foot": "LeftFoot", "right_foot": "RightFoot"}
    index = {n: f"j{logic.index(n)}" for n in names.values()}
    named = propose_limbs(mannequin_skeleton, logic=renamed, limb_joints={t: index[n] for t, n in names.items()})
    assert named.fit_energy == propose_limbs(mannequin_skeleton, logic=logic).fit_energy


def test_fox_is_not_a_human_and_picked_limbs_still_rig_with_a_warning():
    """Refuse the Fox as no biped in rig's automatic path; rig it with a warning when all five are picked."""
    path = default_data_dir() / "characters" / "nonhuman" / "Fox.glb"
    if not path.is_file():
        pytest.skip("../shared/data is absent")
    from rigwarp.mesh_io import load_mesh
    from rigwarp.pipeline import rig
    from scenes.mannequin import DEMO_BVH_PATH

    mesh = load_mesh(path)
    with pytest.raises(NotHumanError, match="does not look like a human"):
        rig(mesh, DEMO_BVH_PATH)
    proposal = propose_limbs(extract_skeleton(mesh, device="cpu"))
    with pytest.warns(UserWarning, match="do not form a human body"):
        fitted = rig(mesh, DEMO_BVH_PATH, limbs=proposal.labels)
    assert fitted.limb_nodes == proposal.labels


def test_surface_lengths_label_a_leg_raised_against_the_belly(shared_data):
    """Measure the chains along the surface where the tree takes a contact's shortcut: MakeHuman's
    heavy male with a leg raised against the belly is unsure by the tree and right along the skin."""
    from benchmarks.bench_auto_limbs import end_body_parts
    from groundtruth.characters import ALL_CHARACTERS
    from groundtruth.posing import character_logic_skeleton, generate_character_cases
    from rigwarp.surface_distance import SurfaceDistance

    character = ALL_CHARACTERS["makehuman-male-heavy"](shared_data)
    (case,) = generate_character_cases(character, {}, poses=["leg_raised"], label="makehuman-male-heavy")
    case.geometric = extract_skeleton(case.mesh)
    logic = character_logic_skeleton(character)
    parts = end_body_parts(character, case.mesh, case.geometric)
    by_tree = propose_limbs(case.geometric, logic=logic)
    by_surface = propose_limbs(case.geometric, logic=logic, surface=SurfaceDistance(case.mesh))
    assert not by_tree.confident()
    assert by_surface.confident()
    assert all(parts[by_surface.labels[tag]] == tag for tag in LIMBS)
    # fit's own automatic labels measure along the surface where it is given the mesh.
    rig = fit(logic, case.geometric, limbs="auto", mesh=case.mesh, hands=False)
    assert rig.limb_nodes == by_surface.labels
    with pytest.raises(LimbLabelError):
        fit(logic, case.geometric, limbs="auto")
