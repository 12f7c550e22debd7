"""Measured skin-weight quality on a ground-truth character (CesiumMan, 2 frames of CMU 01_01).

Uses the machinery of ``benchmarks/bench_skin.py``: every method is bound at the character's true
joints and skinned with the same true skinning matrices, so only the weights differ.
"""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks.bench_skin import (
    CMU_BVH,
    METHODS,
    _tag_joints,
    character_logic,
    cmu_pose,
    evaluate,
    skinning_from_rotations,
)
from groundtruth.characters import load_cesiumman
from rigwarp.skeleton_io import load_skeleton, world_transforms

FRAME_COUNT = 2


@pytest.fixture(scope="module")
def cesium_inputs():
    from tests.conftest import SHARED_DATA

    needed = (SHARED_DATA / "characters" / "khronos" / "CesiumMan.glb", SHARED_DATA / CMU_BVH)
    if not all(path.is_file() for path in needed):
        pytest.skip(f"CesiumMan or CMU 01_01 not found under {SHARED_DATA}")
    return load_cesiumman(SHARED_DATA), load_skeleton(SHARED_DATA / CMU_BVH)


@pytest.fixture(scope="module")
def cesium_result(cesium_inputs):
    character, source = cesium_inputs
    return evaluate(character, source, frame_count=FRAME_COUNT, end_to_end=False, device="cpu")


def test_transferred_motion_points_each_bone_as_the_source_does(cesium_inputs):
    """Turn each corrected limb bone of the character onto the CMU bone's posed direction."""
    character, source = cesium_inputs
    logic = character_logic(character)
    frame = source.motion.frame_count // 2
    posed = cmu_pose(character, logic, source, np.array([frame]))
    rest = logic.world_rest_transforms()[:, :3, 3]
    skinning = skinning_from_rotations(posed.rotations, logic)[0]
    moved = np.einsum("jab,jb->ja", skinning[:, :3, :3], rest) + skinning[:, :3, 3]
    source_world = world_transforms(source, frame)[:, :3, 3]
    target, tags = _tag_joints(character), _tag_joints(source)
    for a, b in (("left_shoulder", "left_elbow"), ("right_elbow", "right_wrist"), ("left_knee", "left_ankle")):
        ours = moved[target[b]] - moved[target[a]]
        theirs = source_world[tags[b]] - source_world[tags[a]]
        cosine = ours @ theirs / (np.linalg.norm(ours) * np.linalg.norm(theirs))
        assert cosine > 0.999, (a, b, cosine)


def test_skin_weights_beat_inverse_distance_on_cesiumman(cesium_result):
    """Give a lower mean vertex error with geodesic weights than with Euclidean inverse-distance weights."""
    errors = cesium_result.true_joints
    assert set(errors) == set(METHODS)
    assert errors["ours"][0] < errors["inverse distance"][0]


def test_skin_weights_beat_nearest_bone_on_cesiumman(cesium_result):
    """Give a lower mean vertex error with geodesic weights than with nearest-bone rigid weights."""
    errors = cesium_result.true_joints
    assert errors["ours"][0] < errors["nearest bone"][0]


def test_cesiumman_head_moves_rigidly_with_the_cmu_skeleton(cesium_inputs):
    """Keep CesiumMan's head off the arm joints and within 0.3 % of the height of a rigid motion over CMU 01_01."""
    from benchmarks.bench_skin import cmu_head_check
    from tests.conftest import SHARED_DATA

    character, _ = cesium_inputs
    check = cmu_head_check(character, SHARED_DATA / CMU_BVH, stride=16, device="cpu")
    assert check["arm_weighted"] == 0, check
    assert check["max"] <= 0.3, check


def test_every_vertex_keeps_weight_where_its_part_gets_none_by_smoothing(tmp_path):
    """The m2m mannequin's loose pieces share no surface with their own part: they keep their binding unsmoothed."""
    import warnings

    from rigwarp.pipeline import rig_to_usd
    from tests.conftest import SHARED_DATA

    mesh_path = SHARED_DATA / "characters" / "mesh2motion" / "m2m_quaternius_mannequin_male.glb"
    bvh = SHARED_DATA / "bvh" / "misc" / "test_mocapbank.bvh"
    if not (mesh_path.is_file() and bvh.is_file()):
        pytest.skip(f"the m2m mannequin or test_mocapbank.bvh not found under {SHARED_DATA}")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # the mannequin has holes (winding test)
        # 1 % voxels, as the batch test rigs it: the coarser grid leaves pieces of the part unconnected.
        result = rig_to_usd(mesh_path, bvh, tmp_path / "mannequin.usdc", voxel_size=0.01, device="cpu")
    assert np.all(result.joint_weights.sum(axis=1) > 0.99)
