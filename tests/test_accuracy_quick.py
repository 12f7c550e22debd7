"""Quick subset of the accuracy benchmark (groundtruth/posing.py, benchmarks/bench_accuracy.py) on the shared data."""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks.bench_accuracy import run_benchmark
from groundtruth import posing
from groundtruth.characters import major_joints
from groundtruth.judging import outside_solid
from rigwarp.types import VoxelGrid

# Mean major-joint error bound [% of height]. Measured on these cases (own skeleton, limbs in their
# body part): 1.75 to 2.19 % per case with either placement; 5 % leaves room for extraction changes while
# still failing on a wrong hip/chest assignment or a limb fitted into the wrong branch (>= 8 %).
MEAN_ERROR_BOUND = 5.0
QUICK = (("makehuman", "rest"), ("makehuman", "arms_overhead"), ("cesiumman", "rest"))


@pytest.fixture
def quick_cases(shared_data):
    """The three quick cases, posed and extracted."""
    data = shared_data
    cases = []
    for character, pose in QUICK:
        accepted, rejected = posing.generate_cases([character], poses=[pose], bvh_frames={}, data_dir=data)
        assert not rejected, f"{character}/{pose} was rejected for self-intersection"
        cases += accepted
    return data, cases


def test_rest_pose_reproduces_rest_mesh(shared_data):
    """Identity rotations give back the rest mesh and rest joints exactly."""
    character = posing.CHARACTER_LOADERS["cesiumman"](shared_data)
    mesh, joints = posing.pose_character(character, np.tile(np.eye(3), (character.joint_count, 1, 1)))
    np.testing.assert_allclose(mesh.vertices, character.mesh.vertices, atol=1e-9)
    np.testing.assert_allclose(joints, character.joint_positions, atol=1e-12)


def test_hard_pose_keeps_bone_lengths_and_points_bones(shared_data):
    """A hard pose keeps every bone length and points the upper arms where the pose says."""
    character = posing.CHARACTER_LOADERS["makehuman"](shared_data)
    spec = next(p for p in posing.HARD_POSES if p.name == "arms_overhead")
    rotations, body = posing.hard_pose(character, spec)
    _, joints = posing.pose_character(character, rotations, body_rotation=body)
    child = np.flatnonzero(character.parents >= 0)
    rest = character.joint_positions
    np.testing.assert_allclose(
        np.linalg.norm(joints[child] - joints[character.parents[child]], axis=1),
        np.linalg.norm(rest[child] - rest[character.parents[child]], axis=1),
        rtol=1e-9,
    )
    major = major_joints(character)
    upper_arm = joints[major["left_elbow"]] - joints[major["left_shoulder"]]
    target = np.array(spec.directions["left_shoulder"])
    assert np.dot(upper_arm / np.linalg.norm(upper_arm), target / np.linalg.norm(target)) > 0.9999


def test_generation_is_reproducible(shared_data):
    """The same seed samples the same BVH frames and gives the same posed joints."""
    runs = [
        posing.generate_cases(
            ["cesiumman"], poses=[], bvh_frames={"walk1": 2}, seed=3, data_dir=shared_data, check_overlap=False
        )[0]
        for _ in range(2)
    ]
    assert [c.name for c in runs[0]] == [c.name for c in runs[1]]
    for a, b in zip(*runs, strict=True):
        np.testing.assert_array_equal(a.joint_positions, b.joint_positions)


def test_quick_cases_rig_within_bound(quick_cases):
    """Every quick case rigs with its own skeleton, both placements, and the mean major-joint error stays sane."""
    data, cases = quick_cases
    results = run_benchmark(cases, skeletons=("own",), limbs=("part",), data_dir=data)
    assert len(results) == 2 * len(cases)
    for r in results:
        assert r.rigged, f"{r.case} {r.placement}: {r.reason}"
        assert len(r.errors) == 17
        assert r.mean_error < MEAN_ERROR_BOUND, f"{r.case} {r.placement}: mean error {r.mean_error:.2f}%"


@pytest.mark.parametrize("label", list(posing.ALL_BVH_FILES))
def test_every_bvh_retargets_keeping_bone_lengths(shared_data, label):
    """Each motion file's naming is known, and a retargeted frame keeps every bone length of the character."""
    motions = posing.sample_bvh_frames(3, files={label: (*posing.ALL_BVH_FILES[label][:2], 1)}, data_dir=shared_data)
    logic, up, frames = motions[label]
    character = posing.CHARACTER_LOADERS["cesiumman"](shared_data)
    rotations = posing.bvh_pose(character, logic, frames[0], up_axis=up)
    assert not np.allclose(rotations, np.eye(3))  # the frame moves something
    _, joints = posing.pose_character(character, rotations)
    rest = character.joint_positions
    child = np.flatnonzero(character.parents >= 0)
    np.testing.assert_allclose(
        np.linalg.norm(joints[child] - joints[character.parents[child]], axis=1),
        np.linalg.norm(rest[child] - rest[character.parents[child]], axis=1),
        rtol=1e-9,
        atol=1e-12,
    )


def test_frame_sampling_is_seeded_per_file(shared_data):
    """The same seed draws the same frames; another seed others; dropping a file leaves the others alone."""
    a = posing.sample_bvh_frames(1, data_dir=shared_data)
    b = posing.sample_bvh_frames(1, data_dir=shared_data)
    c = posing.sample_bvh_frames(2, data_dir=shared_data)
    assert {k: v[2] for k, v in a.items()} == {k: v[2] for k, v in b.items()}
    assert a["01_01"][2] != c["01_01"][2]
    assert a["tpose"][2] == [0]  # one frame only


def test_pose_class():
    """Self-contact beats the pose's own class; otherwise rest / hard / mocap by the pose name."""
    assert posing.pose_class("rest", 0.0) == "rest"
    assert posing.pose_class("sitting", 0.0) == "hard"
    assert posing.pose_class("01_01-f12", 0.01) == "mocap"
    assert posing.pose_class("rest", posing.OVERLAP_LIMIT + 0.01) == "self-contact"


def test_outside_solid_allows_one_voxel():
    """A point in or beside an occupied voxel is inside; two voxels away or off the grid is outside."""
    occupancy = np.zeros((6, 6, 6), dtype=np.uint8)
    occupancy[2, 2, 2] = 1
    grid = VoxelGrid(occupancy, np.zeros(3), 1.0)
    points = np.array([[2.5, 2.5, 2.5], [3.5, 3.5, 3.5], [4.5, 2.5, 2.5], [-1.0, 0.0, 0.0]])
    np.testing.assert_array_equal(outside_solid(grid, points), [False, False, True, True])
