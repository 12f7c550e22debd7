"""Ground-truth character loaders (groundtruth/characters.py) on the shared third-party data."""

from __future__ import annotations

import numpy as np
import pytest

from groundtruth import characters as ch
from rigwarp.mesh_topology import boundary_edge_count

# Expected values from ../shared/data/MANIFEST.md: (loader, kwargs, joint count, height [mesh units] or None).
CASES = {
    "makehuman": (ch.load_makehuman, {}, 31, 16.66),
    "makehuman-female": (ch.load_makehuman, {"target": "caucasian-female-young"}, 31, 16.05),
    "makehuman-male": (ch.load_makehuman, {"target": "caucasian-male-young"}, 31, 17.48),
    "quaternius": (ch.load_quaternius, {}, 65, None),
    "cesiumman": (ch.load_cesiumman, {}, 19, None),
}
TRIANGLE_COUNTS = {"makehuman": 26_756, "quaternius": 12_566, "cesiumman": 4_672}

_cache: dict[str, ch.Character] = {}


@pytest.fixture(params=list(CASES))
def case(request, shared_data):
    """(case name, loaded character), each loaded once per session."""
    name = request.param
    if name not in _cache:
        loader, kwargs, _, _ = CASES[name]
        _cache[name] = loader(shared_data, **kwargs)
    return name, _cache[name]


def _winding_numbers(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Generalised winding number of each point (1 inside a closed outward mesh, 0 outside)."""
    a, b, c = (vertices[faces[:, i]][None] - points[:, None] for i in range(3))
    la, lb, lc = (np.linalg.norm(x, axis=2) for x in (a, b, c))
    det = np.einsum("pfi,pfi->pf", a, np.cross(b, c))
    dots = np.einsum("pfi,pfi->pf", a, b) * lc + np.einsum("pfi,pfi->pf", b, c) * la
    dots += np.einsum("pfi,pfi->pf", c, a) * lb
    return (2.0 * np.arctan2(det, la * lb * lc + dots)).sum(axis=1) / (4.0 * np.pi)


def test_character_mesh_is_closed_with_manifest_size(case):
    """Load a closed, outward body with the MANIFEST's triangle count and height."""
    name, character = case
    _, _, _, height = CASES[name]
    mesh = character.mesh
    assert boundary_edge_count(mesh.faces) == 0
    assert len(mesh.faces) == TRIANGLE_COUNTS[name.split("-")[0]]
    lo, hi = mesh.bounds
    assert character.height == pytest.approx(hi[1] - lo[1])
    if height is not None:
        assert character.height == pytest.approx(height, abs=0.01)
    else:  # metres: a human between 1.4 and 2.0 m, standing on y ~ 0
        assert 1.4 < character.height < 2.0 and abs(lo[1]) < 0.05
    assert np.argmax(hi - lo) in (0, 1)  # Y up (T-pose arm spans may be as wide as the height)
    assert hi[1] - lo[1] > 2.0 * (hi[2] - lo[2])
    outside = hi + 0.1 * (hi - lo)  # outward orientation: +1 around an inner point, 0 outside
    probes = np.array([character.joint_positions[ch.major_joints(character)["chest"]], outside])
    np.testing.assert_allclose(_winding_numbers(probes, mesh.vertices, mesh.faces), [1.0, 0.0], atol=1e-6)


def test_character_joint_tree(case):
    """Give the MANIFEST's joint count, one root, parents before children and unique names."""
    name, character = case
    assert character.joint_count == CASES[name][2]
    assert len(set(character.joint_names)) == character.joint_count
    assert character.parents.shape == (character.joint_count,)
    assert character.parents[0] == -1 and np.count_nonzero(character.parents < 0) == 1
    assert (character.parents < np.arange(character.joint_count)).all()
    assert character.joint_positions.shape == (character.joint_count, 3)
    bind = character.bind_transforms
    assert bind.shape == (character.joint_count, 4, 4)
    np.testing.assert_allclose(bind[:, :3, 3], character.joint_positions)
    rotations = bind[:, :3, :3]
    identities = np.broadcast_to(np.eye(3), rotations.shape)
    np.testing.assert_allclose(rotations @ rotations.transpose(0, 2, 1), identities, atol=1e-4)


def test_character_skin_weights_are_normalised(case):
    """Give every vertex non-negative weights on valid joints that sum to 1."""
    _, character = case
    vertex_count = len(character.mesh.vertices)
    assert character.skin_indices.shape == character.skin_weights.shape
    assert character.skin_indices.shape[0] == vertex_count
    assert (character.skin_weights >= 0).all()
    np.testing.assert_allclose(character.skin_weights.sum(axis=1), 1.0, atol=1e-9)
    used = character.skin_weights > 0
    assert (character.skin_indices[used] >= 0).all() and (character.skin_indices[used] < character.joint_count).all()
    np.testing.assert_allclose(character.dense_weights().sum(axis=1), 1.0, atol=1e-9)


def test_major_joints_are_inside_the_body(case):
    """Place every major joint inside the closed body mesh (winding number 1)."""
    _, character = case
    major = ch.major_joints(character)
    assert set(major) == set(ch.MAJOR_JOINT_TAGS)
    points = character.joint_positions[list(major.values())]
    lo, hi = character.mesh.bounds
    assert ((points > lo) & (points < hi)).all()
    winding = _winding_numbers(points, character.mesh.vertices, character.mesh.faces)
    np.testing.assert_allclose(winding, 1.0, atol=1e-6)


def test_major_joints_are_anatomically_plausible(case):
    """Put hips near half height, the head near the top, left joints at +X and right ones at -X."""
    _, character = case
    major = {tag: character.joint_positions[j] for tag, j in ch.major_joints(character).items()}
    lo = character.mesh.bounds[0]
    relative_height = {tag: (p[1] - lo[1]) / character.height for tag, p in major.items()}
    assert 0.4 < relative_height["hips"] < 0.6
    assert relative_height["head"] > 0.75
    assert relative_height["head"] > relative_height["neck"] > relative_height["chest"] > relative_height["hips"]
    assert relative_height["left_knee"] < relative_height["left_upper_leg"]
    assert relative_height["left_ankle"] < 0.1
    centre = major["hips"][0]
    for part in ("shoulder", "elbow", "wrist", "upper_leg", "knee", "ankle"):
        assert major[f"left_{part}"][0] > centre > major[f"right_{part}"][0]
        mirrored = major[f"right_{part}"] * [-1, 1, 1] + [2 * centre, 0, 0]
        assert np.linalg.norm(mirrored - major[f"left_{part}"]) < 0.03 * character.height  # left/right symmetric


def test_quaternius_is_in_t_pose(shared_data):
    """Put Quaternius' hands at the ends of horizontal arms and its body mesh inside the full mesh's bounds."""
    character = ch.load_quaternius(shared_data)
    major = {tag: character.joint_positions[j] for tag, j in ch.major_joints(character).items()}
    for side in ("left", "right"):
        arm = major[f"{side}_wrist"] - major[f"{side}_shoulder"]
        assert abs(arm[1]) < 0.05 * np.linalg.norm(arm)
        assert np.linalg.norm(arm) > 0.25 * character.height
    tips = ch.extremities(character)
    lo, hi = character.mesh.bounds
    assert tips["left_hand"][0] == pytest.approx(hi[0], abs=0.02)
    assert tips["right_hand"][0] == pytest.approx(lo[0], abs=0.02)
    assert character.full_mesh is not None and len(character.full_mesh.faces) > len(character.mesh.faces)
    full_lo, full_hi = character.full_mesh.bounds
    assert (full_lo <= lo + 1e-9).all() and (full_hi >= hi - 1e-9).all()


def test_cesiumman_is_y_up(shared_data):
    """Turn CesiumMan's Z-up file Y up: the head above the hips, the feet forward along +Z."""
    character = ch.load_cesiumman(shared_data)
    major = {tag: character.joint_positions[j] for tag, j in ch.major_joints(character).items()}
    assert major["head"][1] - major["hips"][1] > 0.3
    tips = ch.extremities(character)
    for side in ("left", "right"):
        assert tips[f"{side}_foot"][2] > major[f"{side}_ankle"][2] + 0.05
    leaves = np.setdiff1d(np.arange(character.joint_count), character.parents)
    assert len(leaves) == 5


@pytest.mark.parametrize("method", ["surface", "joint"])
def test_extremities_are_the_limb_ends(case, method):
    """Return five extremity points: the head highest, hands beyond the wrists, toes ahead of the ankles."""
    _, character = case
    tips = ch.extremities(character, method=method)
    assert set(tips) == set(ch.LIMB_TAGS)
    major = {tag: character.joint_positions[j] for tag, j in ch.major_joints(character).items()}
    scale = character.height
    assert tips["head"][1] > major["head"][1] - 1e-9
    for side in ("left", "right"):
        # CesiumMan's hand leaf is its wrist joint, so "joint" tips may sit at the wrist.
        assert (
            np.linalg.norm(tips[f"{side}_hand"] - major[f"{side}_elbow"])
            >= np.linalg.norm(major[f"{side}_wrist"] - major[f"{side}_elbow"]) - 1e-9
        )
        assert tips[f"{side}_foot"][2] > major[f"{side}_ankle"][2]
        assert tips[f"{side}_foot"][1] < major[f"{side}_ankle"][1]
    assert tips["left_hand"][0] > 0.1 * scale > -0.1 * scale > tips["right_hand"][0]
    if method == "surface":
        lo, hi = character.mesh.bounds
        assert tips["head"][1] == pytest.approx(hi[1], abs=0.01 * scale)
        vertex_set = {tuple(v) for v in character.mesh.vertices}
        assert all(tuple(p) in vertex_set for p in tips.values())
        assert min(tips["left_foot"][1], tips["right_foot"][1]) < lo[1] + 0.03 * scale


def test_makehuman_targets_move_the_joints(shared_data):
    """Apply a macro target to the mesh and the joint cubes alike: joints move, stay inside, topology kept."""
    base = ch.load_makehuman(shared_data)
    female = ch.load_makehuman(shared_data, target="caucasian-female-young")
    np.testing.assert_array_equal(female.mesh.faces, base.mesh.faces)
    assert np.abs(female.joint_positions - base.joint_positions).max() > 0.2  # decimetres
    major = female.joint_positions[list(ch.major_joints(female).values())]
    winding = _winding_numbers(major, female.mesh.vertices, female.mesh.faces)
    np.testing.assert_allclose(winding, 1.0, atol=1e-6)
    assert female.tail_positions is not None and female.tail_positions.shape == (31, 3)


def test_loaders_raise_file_not_found_without_data(tmp_path):
    """Raise FileNotFoundError naming the folder where the shared data is absent."""
    for loader in (ch.load_makehuman, ch.load_quaternius, ch.load_cesiumman):
        with pytest.raises(FileNotFoundError, match="characters"):
            loader(tmp_path)
    (tmp_path / "characters" / "makehuman").mkdir(parents=True)
    with pytest.raises(FileNotFoundError, match=r"base\.obj"):
        ch.load_makehuman(tmp_path)


def test_load_makehuman_rejects_unknown_target(shared_data):
    """Raise ValueError listing the known targets for an unknown one."""
    with pytest.raises(ValueError, match="caucasian-female-young"):
        ch.load_makehuman(shared_data, target="elvish")


def test_linear_blend_skinning_with_bind_pose_is_identity(case):
    """Pose the mesh with its own weights at the bind pose, then with a joint turned, moving only its vertices."""
    _, character = case
    weights = character.dense_weights()
    bind = character.bind_transforms
    inverse_bind = np.linalg.inv(bind)
    wrist = ch.major_joints(character)["left_wrist"]
    posed = bind.copy()
    turn = np.eye(4)
    turn[:3, :3] = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
    pivot = np.eye(4)
    pivot[:3, 3] = bind[wrist, :3, 3]
    subtree = [wrist] + [j for j in range(wrist + 1, character.joint_count) if _descends(character.parents, j, wrist)]
    posed[subtree] = pivot @ turn @ np.linalg.inv(pivot) @ bind[subtree]
    for world, expect_moved in ((bind, False), (posed, True)):
        skinning = np.einsum("vj,jab->vab", weights, world @ inverse_bind)
        homogeneous = np.c_[character.mesh.vertices, np.ones(len(character.mesh.vertices))]
        moved = np.linalg.norm(np.einsum("vab,vb->va", skinning, homogeneous)[:, :3] - character.mesh.vertices, axis=1)
        if not expect_moved:
            assert moved.max() < 1e-6 * character.height
        else:
            influenced = weights[:, subtree].sum(axis=1) > 0
            assert moved[influenced].max() > 0.02 * character.height
            assert moved[~influenced].max() < 1e-6 * character.height


def _descends(parents: np.ndarray, joint: int, ancestor: int) -> bool:
    while joint >= 0:
        if joint == ancestor:
            return True
        joint = int(parents[joint])
    return False


@pytest.fixture(params=list(ch.ALL_CHARACTERS))
def shipped(request, shared_data):
    """(label, character) for every rigged human of the shared data, as it ships."""
    return request.param, ch.ALL_CHARACTERS[request.param](shared_data)


def test_every_shipped_character_loads_with_its_truth(shipped):
    """Every character: weighted joints inside the rest bbox, weights normalised, all major tags, limb tips."""
    label, character = shipped
    assert character.height > 0
    lo, hi = character.mesh.bounds
    weighted = np.unique(character.skin_indices[character.skin_weights > 0])
    margin = 0.02 * character.height  # a joint sits inside its limb; leaf/root helpers carry no weight
    points = character.joint_positions[weighted]
    assert ((points > lo - margin) & (points < hi + margin)).all(), label
    np.testing.assert_allclose(character.skin_weights.sum(axis=1), 1.0, atol=1e-9)
    assert (character.parents < np.arange(character.joint_count)).all()
    major = ch.major_joints(character)
    assert set(major) == set(ch.MAJOR_JOINT_TAGS) and len(set(major.values())) == len(major)
    relative = {t: (character.joint_positions[j][1] - lo[1]) / character.height for t, j in major.items()}
    assert relative["head"] > relative["chest"] > relative["hips"] > relative["left_knee"] > relative["left_ankle"]
    assert character.joint_positions[major["left_wrist"]][0] > character.joint_positions[major["right_wrist"]][0]
    owners = ch.limb_owner_joints(character)
    assert set(owners) == set(ch.LIMB_TAGS)
    tips = ch.extremities(character)
    assert tips["head"][1] > character.joint_positions[major["head"]][1]
    assert tips["left_hand"][0] > character.joint_positions[major["left_wrist"]][0]
    assert tips["left_foot"][1] < relative["left_knee"] * character.height + lo[1]


def test_makehuman_target_combinations_change_the_body(shared_data):
    """A universal weight target changes the body but not the height; the height target at 0.5 makes it taller."""
    male = ch.ALL_CHARACTERS["makehuman-male"](shared_data)
    heavy = ch.ALL_CHARACTERS["makehuman-male-heavy"](shared_data)
    assert np.abs(heavy.mesh.vertices - male.mesh.vertices).max() > 0.1
    assert heavy.height == pytest.approx(male.height, rel=0.02)
    asian = ch.ALL_CHARACTERS["makehuman-asian-male"](shared_data)
    tall = ch.ALL_CHARACTERS["makehuman-tall"](shared_data)
    assert tall.height > 1.1 * asian.height
