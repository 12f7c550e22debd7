"""Tests of motion retargeting onto a fitted rig (rigwarp.retarget)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from rigwarp.errors import InputError
from rigwarp.fit import fit
from rigwarp.retarget import retarget_motion, source_world_transforms, world_animation
from rigwarp.types import Motion

from .test_fit import _limbs, logic_skeleton, stick_figure


def _with_motion(logic, frame_count=12, seed=0):
    rng = np.random.default_rng(seed)
    j = logic.joint_count
    rotvecs = rng.normal(scale=0.5, size=(frame_count * j, 3))
    rotations = Rotation.from_rotvec(rotvecs).as_quat().reshape(frame_count, j, 4)
    translations = np.repeat(logic.offsets[None], frame_count, axis=0)
    translations[:, 0] += np.linspace(0, 50, frame_count)[:, None] * np.array([0, 0, 1.0])
    logic.motion = Motion(frame_time=1 / 30, translations=translations, rotations=rotations)
    return logic


def _fitted(fingers=False):
    geometric, tips = stick_figure()
    logic = _with_motion(logic_skeleton(fingers=fingers))
    return fit(logic, geometric, limbs=_limbs(tips))


@pytest.mark.parametrize("fingers", [False, True])
def test_retarget_bone_directions_follow_the_source(fingers):
    """Give every bone of the rig the source's world direction in every frame (< 0.5 degree)."""
    rig = _fitted(fingers)
    animation = retarget_motion(rig)
    target = world_animation(animation, rig.parents)[:, :, :3, 3]
    source = source_world_transforms(rig)[:, :, :3, 3]
    for j, p in enumerate(rig.parents):
        if p < 0:
            continue
        a = target[:, j] - target[:, p]
        b = source[:, j] - source[:, p]
        cosine = np.einsum("fi,fi->f", a, b) / np.linalg.norm(a, axis=1) / np.linalg.norm(b, axis=1)
        assert np.degrees(np.arccos(np.clip(cosine, -1, 1))).max() < 0.5, rig.joint_names[j]


def test_retarget_keeps_the_target_bone_lengths():
    """Keep the fitted bone lengths in every frame."""
    rig = _fitted()
    animation = retarget_motion(rig)
    world = world_animation(animation, rig.parents)[:, :, :3, 3]
    for j, p in enumerate(rig.parents):
        if p >= 0:
            lengths = np.linalg.norm(world[:, j] - world[:, p], axis=1)
            assert np.allclose(lengths, np.linalg.norm(rig.positions[j] - rig.positions[p]), atol=1e-9)


def test_retarget_scales_root_translation_by_leg_ratio():
    """Move the root by the source's translation times the ratio of leg lengths."""
    rig = _fitted()
    animation = retarget_motion(rig)
    moved = animation.translations[-1, 0] - animation.translations[0, 0]
    source = rig.logic.motion.translations[-1, 0] - rig.logic.motion.translations[0, 0]
    legs = [
        ("LeftUpLeg", "LeftLeg", "LeftFoot", "LeftFoot_end"),
        ("RightUpLeg", "RightLeg", "RightFoot", "RightFoot_end"),
    ]
    names = rig.joint_names
    fitted = logic = 0.0
    rest = rig.logic.world_rest_transforms()[:, :3, 3]
    for leg in legs:
        idx = [names.index("Hips")] + [names.index(n) for n in leg]
        fitted += np.linalg.norm(np.diff(rig.positions[idx], axis=0), axis=1).sum()
        logic += np.linalg.norm(np.diff(rest[idx], axis=0), axis=1).sum()
    assert np.allclose(moved, source * fitted / logic)


def test_retarget_frame_range_and_stride():
    """Take the asked frames and divide the frame rate by the stride."""
    rig = _fitted()
    animation = retarget_motion(rig, frame_range=(2, 11), stride=3)
    assert animation.frame_count == 3
    assert np.isclose(animation.frames_per_second, 10.0)
    assert np.allclose(animation.rotations, rig.logic.motion.rotations[[2, 5, 8]])


@pytest.mark.parametrize(("kwargs", "message"), [({"stride": 0}, "stride"), ({"frame_range": (5, 99)}, "outside")])
def test_retarget_rejects_bad_ranges(kwargs, message):
    """Reject a zero stride and a frame range past the motion."""
    with pytest.raises(InputError, match=message):
        retarget_motion(_fitted(), **kwargs)


def test_retarget_without_motion_is_an_error():
    """Say so when the skeleton file has no motion."""
    geometric, tips = stick_figure()
    rig = fit(logic_skeleton(), geometric, limbs=_limbs(tips))
    with pytest.raises(InputError, match="no motion"):
        retarget_motion(rig)


# ------------------------------------------------------- Z-up BVH motion on real characters, standing


def _character_mesh(shared_data, name):
    import inspect

    from rigwarp.mesh_io import load_mesh

    relative = {
        "quaternius": "quaternius/Superhero_Male_FullBody.gltf",
        "cesiumman": "khronos/CesiumMan.glb",
        "makehuman": "makehuman/base.obj",
    }[name]
    path = shared_data / "characters" / relative
    if not path.is_file():
        pytest.skip(f"{path} not found")
    if name == "makehuman":  # only its `body` group: the helper groups fuse the legs
        if "groups" not in inspect.signature(load_mesh).parameters:
            pytest.skip("load_mesh cannot pick OBJ groups yet; base.obj as a whole has helper geometry")
        return load_mesh(path, groups=["body"])
    return load_mesh(path)


def _forward(rig) -> np.ndarray:
    """The character's front from its fitted feet (foot joint -> toe end), horizontal, unit."""
    direction = np.zeros(3)
    for tag in ("left_foot", "right_foot"):
        end = rig.limb_joints[tag]
        direction += rig.positions[end] - rig.positions[rig.parents[rig.parents[end]]]
    direction[1] = 0.0
    return direction / np.linalg.norm(direction)


@pytest.mark.parametrize("character", ["quaternius", "cesiumman", "makehuman"])
@pytest.mark.parametrize("motion", ["walk1", "tpose"])
def test_z_up_bvh_animates_standing(shared_data, character, motion):
    """MakeHuman's Z-up walk1/tpose play upright on Y-up characters: at every frame the posed joints'
    height is within 10% of the bind pose's, the feet stay below the hips, and the face and chest's end
    bones (eyes, breasts) point to the character's front, not behind its back."""
    import warnings

    from rigwarp.pipeline import rig_to_usd

    bvh = shared_data / "bvh" / "makehuman" / f"{motion}.bvh"
    if not bvh.is_file():
        pytest.skip(f"{bvh} not found")
    mesh = _character_mesh(shared_data, character)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = rig_to_usd(mesh, bvh, None)
    assert any("up axis was detected as Z" in str(w.message) for w in caught)
    rig = result.rig
    posed = world_animation(result.animation, rig.parents)[:, :, :3, 3]
    rest_height = np.ptp(rig.positions[:, 1])
    ratio = np.ptp(posed[:, :, 1], axis=1) / rest_height
    assert ratio.min() > 0.9 and ratio.max() < 1.1, (ratio.min(), ratio.max())
    hips = rig.limb_joints["hips"]
    for tag in ("left_foot", "right_foot"):
        assert (posed[:, rig.limb_joints[tag], 1] < posed[:, hips, 1]).all()
    front = _forward(rig)
    names = rig.joint_names
    pairs = [(n, names[rig.parents[names.index(n)]]) for n in names if n.lower().rstrip("_end") in ("eye_l", "eye.l")]
    pairs += [(n, names[rig.parents[names.index(n)]]) for n in ("breast.L_end", "breast.R_end") if n in names]
    assert pairs
    for end, start in pairs:
        ahead = (posed[:, names.index(end)] - posed[:, names.index(start)]) @ front
        assert (ahead > 0).all(), f"{end} behind {start} in frames {np.flatnonzero(ahead <= 0)}"


def test_gltf_skin_rigs_another_mesh(shared_data, tmp_path):
    """CesiumMan's skin and walk, as the skeleton, rig the demo mannequin and play its 48 frames standing."""
    from pxr import Usd, UsdSkel

    from rigwarp.pipeline import rig_to_usd
    from rigwarp.scenes.mannequin import build_mannequin, load_demo_limbs

    path = shared_data / "characters" / "khronos" / "CesiumMan.glb"
    if not path.is_file():
        pytest.skip(f"{path} not found")
    mannequin = build_mannequin(pose="demo")
    limbs = {tag: tuple(float(c) for c in point) for tag, point in load_demo_limbs().items()}
    # CesiumMan's joints are named by number (Skeleton_arm_joint_L__2_): its limbs are named here.
    limb_joints = {
        "head": "Skeleton_neck_joint_2",
        "left_hand": "Skeleton_arm_joint_L__2_",
        "right_hand": "Skeleton_arm_joint_R__3_",
        "left_foot": "leg_joint_L_5",
        "right_foot": "leg_joint_R_5",
    }
    out = tmp_path / "mannequin_cesium.usda"
    result = rig_to_usd(mannequin.mesh, path, out, limbs=limbs, limb_joints=limb_joints)
    assert result.rig.joint_count == 19
    assert result.animation is not None and result.animation.frame_count == 48
    assert result.animation.frames_per_second == pytest.approx(24.0, rel=1e-3)
    posed = world_animation(result.animation, result.rig.parents)[:, :, :3, 3]
    ratio = np.ptp(posed[:, :, 1], axis=1) / np.ptp(result.rig.positions[:, 1])
    assert ratio.min() > 0.9 and ratio.max() < 1.1, (ratio.min(), ratio.max())
    assert np.ptp(posed[:, result.rig.limb_joints["left_foot"], 2]) > 0.05 * np.ptp(result.rig.positions[:, 1])
    stage = Usd.Stage.Open(str(out))
    animation = next(UsdSkel.Animation(p) for p in stage.Traverse() if p.IsA(UsdSkel.Animation))
    assert len(animation.GetRotationsAttr().GetTimeSamples()) == 48


def test_reversed_frame_range_says_so():
    """Refuse a reversed --frames range as reversed, not as outside the motion."""
    from rigwarp.errors import InputError
    from rigwarp.pipeline import rig_to_usd
    from rigwarp.scenes.mannequin import DEMO_BVH_PATH, build_mannequin, load_demo_limbs

    mannequin = build_mannequin(pose="demo")
    limbs = {tag: tuple(float(c) for c in point) for tag, point in load_demo_limbs().items()}
    with pytest.raises(InputError, match=r"frame range 10:5 is empty or reversed"):
        rig_to_usd(mannequin.mesh, DEMO_BVH_PATH, None, limbs=limbs, frame_range=(10, 5))
