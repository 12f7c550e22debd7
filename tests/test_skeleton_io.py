"""Tests of rigwarp.skeleton_io: BVH and USD logic skeletons, forward kinematics."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from rigwarp.errors import InputError
from rigwarp.scenes.mannequin import DEMO_BVH_PATH as DEMO_BVH_PATH_FOR_TESTS
from rigwarp.skeleton_io import (
    BVH_CHANNELS,
    detect_up_axis,
    load_skeleton,
    read_bvh,
    read_usd_skeleton,
    turn_up_axis,
    world_positions,
    world_transforms,
)


def _write(tmp_path: Path, text: str, name: str = "skel.bvh") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def _elementary(axis: str, degrees: float) -> np.ndarray:
    """Right-handed rotation matrix about one coordinate axis, written out by hand."""
    c, s = np.cos(np.radians(degrees)), np.sin(np.radians(degrees))
    if axis == "X":
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == "Y":
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _two_joint_bvh(root_channels: list[str], child_channels: list[str], rows: np.ndarray) -> str:
    """A root with one child and an End Site, the given channels, and frame rows (F, C)."""
    frames = "\n".join(" ".join(repr(float(v)) for v in row) for row in rows)
    return (
        "HIERARCHY\n"
        "ROOT Hips\n{\n"
        "  OFFSET 1.0 2.0 3.0\n"
        f"  CHANNELS {len(root_channels)} {' '.join(root_channels)}\n"
        "  JOINT Spine\n  {\n"
        "    OFFSET 0.0 4.0 0.0\n"
        f"    CHANNELS {len(child_channels)} {' '.join(child_channels)}\n"
        "    End Site\n    {\n      OFFSET 0.0 1.5 0.0\n    }\n"
        "  }\n}\n"
        f"MOTION\nFrames: {len(rows)}\nFrame Time: 0.04\n{frames}\n"
    )


# ------------------------------------------------------------------------------------- real files


def test_read_cmu_01_01(shared_data):
    """Read the CMU file: 31 joints + 7 end sites, 2752 frames at 120 fps."""
    path = shared_data / "bvh" / "cmu" / "01_01.bvh"
    logic = load_skeleton(path)
    assert logic.joint_count == 38
    assert int(logic.is_end_site.sum()) == 7
    assert logic.motion.frame_count == 2752
    assert logic.motion.translations.shape == (2752, 38, 3)
    assert logic.motion.rotations.shape == (2752, 38, 4)
    assert 1.0 / logic.motion.frame_time == pytest.approx(120.0, rel=1e-4)
    assert logic.joint_names[0] == "Hips" and logic.parents[0] == -1
    assert np.all(logic.parents[1:] < np.arange(1, 38))
    assert "Head_end" in logic.joint_names and logic.is_end_site[logic.index("Head_end")]
    assert len(set(logic.joint_names)) == 38
    lines = path.read_text().splitlines()
    first_row = np.array(lines[lines.index("MOTION") + 3].split(), dtype=float)
    # Hips: Xposition Yposition Zposition Zrotation Yrotation Xrotation.
    assert np.allclose(logic.motion.translations[0, 0], first_row[:3])
    expected = Rotation.from_euler("ZYX", first_row[3:6], degrees=True)
    assert np.allclose(Rotation.from_quat(logic.motion.rotations[0, 0]).as_matrix(), expected.as_matrix())
    assert np.allclose(logic.offsets[logic.index("LeftUpLeg")], [1.36306, -1.79463, 0.83929])


@pytest.mark.parametrize(
    ("relative", "joint_count", "end_site_count", "frame_count", "fps"),
    [
        ("makehuman/walk1.bvh", 75 + 16, 16, 14, 24.0),
        ("makehuman/tpose.bvh", 173 + 49, 49, 1, 24.0),
        ("misc/test_mocapbank.bvh", 19 + 5, 5, 455, 30.0),
    ],
)
def test_read_shared_bvh_files(shared_data, relative, joint_count, end_site_count, frame_count, fps):
    """Read the other shared BVH files with the joint, end-site and frame counts of the manifest."""
    logic = read_bvh(shared_data / "bvh" / relative)
    assert logic.joint_count == joint_count
    assert int(logic.is_end_site.sum()) == end_site_count
    assert logic.motion.frame_count == frame_count
    assert 1.0 / logic.motion.frame_time == pytest.approx(fps, rel=1e-4)
    assert np.allclose(np.linalg.norm(logic.motion.rotations, axis=-1), 1.0)
    end_sites = logic.is_end_site
    assert np.allclose(logic.motion.rotations[:, end_sites], [0, 0, 0, 1])
    assert np.allclose(logic.motion.translations[:, end_sites], logic.offsets[end_sites])


def test_tpose_six_channel_children_add_offset(shared_data):
    """Add a non-root joint's position channels to its OFFSET (MakeHuman's 6-channel head)."""
    path = shared_data / "bvh" / "makehuman" / "tpose.bvh"
    logic = read_bvh(path)
    lines = path.read_text().splitlines()
    head_line = next(i for i, line in enumerate(lines) if line.split() == ["JOINT", "head"])
    assert lines[head_line + 3].split()[:2] == ["CHANNELS", "6"]
    # Column of head's first channel: channels of all joints listed before it.
    column = sum(int(line.split()[1]) for line in lines[:head_line] if line.split()[:1] == ["CHANNELS"])
    row = np.array(lines[lines.index("MOTION") + 3].split(), dtype=float)
    head = logic.index("head")
    assert np.allclose(logic.motion.translations[0, head], logic.offsets[head] + row[column : column + 3])


# ------------------------------------------------------------------------------ synthetic channels


@pytest.mark.parametrize("order", ["XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"])
def test_rotation_channel_orders_match_scipy_and_matrix_product(tmp_path, order):
    """Compose rotation channels intrinsically in file order: scipy uppercase from_euler and R_c1 @ R_c2 @ R_c3."""
    rng = np.random.default_rng(7)
    rows = rng.uniform(-180.0, 180.0, size=(5, 6))
    root = ["Xposition", "Yposition", "Zposition"] + [f"{a}rotation" for a in order]
    child = [f"{a}rotation" for a in order]
    text = _two_joint_bvh(root, child, np.concatenate([rows, rows[:, 3:]], axis=1))
    logic = read_bvh(_write(tmp_path, text))
    for f, row in enumerate(rows):
        got = Rotation.from_quat(logic.motion.rotations[f, 0]).as_matrix()
        by_hand = _elementary(order[0], row[3]) @ _elementary(order[1], row[4]) @ _elementary(order[2], row[5])
        assert np.allclose(got, by_hand, atol=1e-12)
        assert np.allclose(got, Rotation.from_euler(order, row[3:6], degrees=True).as_matrix(), atol=1e-12)
        assert np.allclose(logic.motion.translations[f, 0], np.array([1.0, 2.0, 3.0]) + row[:3])
        assert np.allclose(Rotation.from_quat(logic.motion.rotations[f, 1]).as_matrix(), by_hand, atol=1e-12)


def test_three_channel_root_keeps_offset(tmp_path):
    """Keep the OFFSET as the translation of a root that has rotation channels only."""
    rows = np.array([[10.0, 20.0, 30.0, 0.0, 0.0, 45.0], [0.0, 0.0, 0.0, 90.0, 0.0, 0.0]])
    text = _two_joint_bvh(["Zrotation", "Xrotation", "Yrotation"], ["Zrotation", "Xrotation", "Yrotation"], rows)
    logic = read_bvh(_write(tmp_path, text))
    assert np.allclose(logic.motion.translations[:, 0], [1.0, 2.0, 3.0])
    expected = Rotation.from_euler("ZXY", rows[0, :3], degrees=True).as_matrix()
    assert np.allclose(Rotation.from_quat(logic.motion.rotations[0, 0]).as_matrix(), expected)


def test_interleaved_six_channel_child(tmp_path):
    """Read a child with position channels interleaved with rotation channels in any order."""
    child = ["Yrotation", "Zposition", "Xrotation", "Xposition", "Zrotation", "Yposition"]
    rows = np.array([[30.0, 5.0, -20.0, 7.0, 60.0, 9.0]])
    text = _two_joint_bvh([], child, rows)
    logic = read_bvh(_write(tmp_path, text))
    assert np.allclose(logic.motion.translations[0, 1], [0.0 + 7.0, 4.0 + 9.0, 0.0 + 5.0])
    expected = Rotation.from_euler("YXZ", [30.0, -20.0, 60.0], degrees=True).as_matrix()
    assert np.allclose(Rotation.from_quat(logic.motion.rotations[0, 1]).as_matrix(), expected)
    assert np.allclose(logic.motion.rotations[0, 0], [0, 0, 0, 1])


def test_zero_channel_and_missing_channels_joints(tmp_path):
    """Accept joints with CHANNELS 0 or no CHANNELS line: identity rotation, OFFSET translation."""
    text = (
        "HIERARCHY\nROOT a\n{\n OFFSET 0 0 0\n CHANNELS 1 Yrotation\n"
        " JOINT b\n {\n  OFFSET 1 0 0\n  CHANNELS 0\n"
        "  JOINT c\n  {\n   OFFSET 0 1 0\n"
        "   JOINT d\n   {\n    OFFSET 0 0 1\n    CHANNELS 1 Xrotation\n   }\n  }\n }\n}\n"
        "MOTION\nFrames: 2\nFrame Time: 0.5\n90 10\n-90 20\n"
    )
    logic = read_bvh(_write(tmp_path, text))
    assert logic.joint_names == ["a", "b", "c", "d"]
    assert list(logic.parents) == [-1, 0, 1, 2]
    assert np.allclose(logic.motion.rotations[:, 1:3], [0, 0, 0, 1])
    assert np.allclose(logic.motion.translations[:, 2], [0, 1, 0])
    assert np.allclose(Rotation.from_quat(logic.motion.rotations[1, 3]).as_euler("XYZ", degrees=True), [20, 0, 0])
    # Frame 0: a turns +90 about Y, mapping the offsets +x -> -z and +z -> +x; b, c and d add no turn.
    assert np.allclose(world_positions(logic, 0), [[0, 0, 0], [0, 0, -1], [0, 1, -1], [1, 1, -1]])


def test_hierarchy_only_and_zero_frames_have_no_motion(tmp_path):
    """Return motion None for a BVH without MOTION and for one with Frames: 0."""
    hierarchy = "HIERARCHY\nROOT a\n{\n OFFSET 0 1 0\n CHANNELS 3 Zrotation Xrotation Yrotation\n}\n"
    assert read_bvh(_write(tmp_path, hierarchy, "rest.bvh")).motion is None
    empty = read_bvh(_write(tmp_path, hierarchy + "MOTION\nFrames: 0\nFrame Time: 0.1\n", "empty.bvh"))
    assert empty.motion is None and empty.joint_count == 1


def test_end_site_and_duplicate_names_made_unique(tmp_path):
    """Name End Sites <parent>_end without taking real joint names, and rename duplicate joints with a warning."""
    text = (
        "HIERARCHY\nROOT Hand\n{\n OFFSET 0 0 0\n CHANNELS 0\n"
        " End Site\n {\n  OFFSET 1 0 0\n }\n End Site\n {\n  OFFSET 0 1 0\n }\n"
        " JOINT Hand_end\n {\n  OFFSET 0 0 1\n }\n JOINT Hand\n {\n  OFFSET 0 0 2\n }\n}\n"
    )
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        logic = read_bvh(_write(tmp_path, text))
    assert logic.joint_names == ["Hand", "Hand_end_2", "Hand_end_3", "Hand_end", "Hand_2"]
    assert list(logic.is_end_site) == [False, True, True, False, False]
    assert any("duplicate joint name 'Hand'" in str(w.message) for w in caught)


def test_joint_names_with_spaces_and_trailing_blank_lines(tmp_path):
    """Keep a joint name with spaces (3ds Max 'Bip01 L Hand'); accept a BOM, CRLF, a named End Site, blank tails."""
    text = "\ufeffHIERARCHY\nROOT Bip01 Pelvis\n{\n OFFSET 0 0 0\n CHANNELS 1 Xposition\n"
    text += " JOINT Bip01 L Hand {\n  OFFSET 1 0 0\n  End Site Nub\n  {\n   OFFSET 0 1 0\n  }\n }\n}\n"
    text += "MOTION\nFrames: 2\nFrame Time: 0.1\n1\n2\n\n\n   \n"
    path = tmp_path / "max.bvh"
    path.write_bytes(text.replace("\n", "\r\n").encode("utf-8"))
    logic = read_bvh(path)
    assert logic.joint_names == ["Bip01 Pelvis", "Bip01 L Hand", "Bip01 L Hand_end"]
    assert np.allclose(logic.motion.translations[:, 0, 0], [1.0, 2.0])


_GOOD_HEAD = "HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 0\n  CHANNELS 3 Zrotation Xrotation Yrotation\n"
_GOOD_TAIL = (
    "  JOINT Spine\n  {\n    OFFSET 0 1 0\n    CHANNELS 1 Xrotation\n  }\n}\nMOTION\nFrames: 2\nFrame Time: 0.1\n"
)


@pytest.mark.parametrize(
    ("text", "line", "fragment"),
    [
        ("", 1, "empty file"),
        ("ROOT Hips\n{\n}\n", 1, "expected 'HIERARCHY'"),
        ("HIERARCHY\nJOINT Hips\n{\n}\n", 2, "expected 'ROOT"),
        ("HIERARCHY\n", 1, "expected 'ROOT"),
        (
            _GOOD_HEAD + "  JOINT Spine\n  {\n    OFFSET 0 1 0\n}\nMOTION\nFrames: 0\nFrame Time: 0.1\n",
            10,
            "unbalanced braces",
        ),
        (_GOOD_HEAD + "}\n}\n", 7, "without a matching '{'"),
        (_GOOD_HEAD + "  JOINT Spine\n    OFFSET 0 1 0\n  }\n}\n", 7, "expected '{'"),
        (_GOOD_HEAD.replace("Xrotation", "Xrot"), 5, "unknown channel name 'Xrot'"),
        (_GOOD_HEAD.replace("CHANNELS 3", "CHANNELS 4") + "}\n", 5, "channel count mismatch"),
        (_GOOD_HEAD.replace("CHANNELS 3", "CHANNELS 2") + "}\n", 5, "channel count mismatch"),
        (_GOOD_HEAD.replace("Yrotation", "Zrotation") + "}\n", 5, "listed twice"),
        (_GOOD_HEAD.replace("OFFSET 0 0 0", "OFFSET 0 0") + "}\n", 4, "needs 3 numbers"),
        (_GOOD_HEAD.replace("OFFSET 0 0 0", "OFFSET 0 zero 0") + "}\n", 4, "'zero' is not a finite number"),
        (_GOOD_HEAD + "}\nFrames: 1\n", 7, "expected 'MOTION'"),
        (_GOOD_HEAD + "}\nROOT Other\n{\n OFFSET 0 0 0\n}\n", 7, "second ROOT"),
        (_GOOD_TAIL.join([_GOOD_HEAD, "1 2 3 4\n"]), 13, "'Frames: 2' but the file has 1 data rows"),
        (_GOOD_TAIL.join([_GOOD_HEAD, "1 2 3 4\n1 2 3 4\n1 2 3 4\n"]), 13, "has 3 data rows"),
        (_GOOD_TAIL.join([_GOOD_HEAD, "1 2 3 4\n1 2 3\n"]), 16, "frame 1 has 3 values, expected 4"),
        (_GOOD_TAIL.join([_GOOD_HEAD, "1 2 3 4\n1 2 x3 4\n"]), 16, "'x3' is not a finite number"),
        (_GOOD_TAIL.join([_GOOD_HEAD, "1 2 3 4\n1 2 nan 4\n"]), 16, "'nan' is not a finite number"),
        (
            _GOOD_HEAD + "  JOINT Spine\n  {\n    OFFSET 0 1 0\n    CHANNELS 1 Xrotation\n  }\n}\nMOTION\n",
            12,
            "'Frames:'",
        ),
        (_GOOD_HEAD + "  JOINT Spine\n  {\n    OFFSET 0 1 0\n    CHA", 9, "unexpected 'CHA'"),
        (_GOOD_HEAD + "  JOINT Spine\n  {\n    OFFSET 0 1 0\n", 8, "is the file truncated?"),
        (_GOOD_TAIL.join([_GOOD_HEAD, "1 2 3 4\n1 2"]), 16, "frame 1 has 2 values"),
        (
            _GOOD_TAIL.replace("Frame Time: 0.1", "Frame Time: 0").join([_GOOD_HEAD, "1 2 3 4\n1 2 3 4\n"]),
            14,
            "positive",
        ),
        (_GOOD_TAIL.replace("Frames: 2", "Frames: two").join([_GOOD_HEAD, "1 2 3 4\n"]), 13, "non-negative integer"),
        (
            _GOOD_HEAD + "  End Site\n  {\n    OFFSET 0 1 0\n    CHANNELS 1 Xrotation\n  }\n}\n",
            9,
            "cannot have CHANNELS",
        ),
        (_GOOD_HEAD + "  JOINT Spine\n  {\n    CHANNELS 1 Xrotation\n  }\n}\n", 9, "has no OFFSET"),
    ],
)
def test_malformed_bvh_names_file_and_line(tmp_path, text, line, fragment):
    """Reject each malformed BVH with an InputError naming the file, the line and the problem."""
    path = _write(tmp_path, text)
    with pytest.raises(InputError) as info:
        read_bvh(path)
    message = str(info.value)
    assert f"{path}:{line}:" in message, message
    assert fragment in message, message


def test_load_skeleton_rejects_missing_and_unknown_files(tmp_path):
    """Raise InputError for a missing file, an unknown suffix, and skeleton_path on a BVH."""
    with pytest.raises(InputError, match="no such skeleton file"):
        load_skeleton(tmp_path / "absent.bvh")
    with pytest.raises(InputError, match=r"unknown skeleton format '\.fbx'"):
        load_skeleton(_write(tmp_path, "x", "rig.fbx"))
    bvh = _write(tmp_path, "HIERARCHY\nROOT a\n{\n OFFSET 0 0 0\n}\n")
    with pytest.raises(InputError, match="USD files only"):
        load_skeleton(bvh, skeleton_path="/Skel")
    assert load_skeleton(bvh).joint_names == ["a"]


# -------------------------------------------------------------------------------------------- FK


def test_world_positions_two_joint_chain_by_hand(tmp_path):
    """Compute rest and animated world positions of a 2-joint chain as worked out by hand."""
    text = (
        "HIERARCHY\nROOT root\n{\n OFFSET 1 0 0\n"
        " CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n"
        " JOINT tip\n {\n  OFFSET 0 2 0\n  CHANNELS 3 Zrotation Xrotation Yrotation\n }\n}\n"
        "MOTION\nFrames: 2\nFrame Time: 0.1\n0 0 0 0 0 0 0 0 0\n0 5 0 90 0 0 0 0 90\n"
    )
    logic = read_bvh(_write(tmp_path, text))
    assert np.allclose(world_positions(logic), [[1, 0, 0], [1, 2, 0]])
    assert np.allclose(world_positions(logic, 0), [[1, 0, 0], [1, 2, 0]])
    # Frame 1: root at (1, 5, 0) turned +90 about Z, so the child's +y offset points along -x.
    assert np.allclose(world_positions(logic, 1), [[1, 5, 0], [-1, 5, 0]])
    world = world_transforms(logic, 1)
    assert np.allclose(world[1, :3, :3], _elementary("Z", 90) @ _elementary("Y", 90))
    assert np.allclose(world_positions(logic, -1), world_positions(logic, 1))


def test_world_positions_rejects_bad_frames(tmp_path):
    """Raise InputError for a frame out of range or a frame of a skeleton without motion."""
    rest = read_bvh(_write(tmp_path, "HIERARCHY\nROOT a\n{\n OFFSET 0 0 0\n}\n"))
    with pytest.raises(InputError, match="no motion"):
        world_positions(rest, 0)
    animated = read_bvh(_write(tmp_path, _two_joint_bvh(["Xrotation"], [], np.zeros((3, 1))), "anim.bvh"))
    with pytest.raises(InputError, match="out of range"):
        world_positions(animated, 3)


# ------------------------------------------------------------------------------------------- USD


def _usd_stage(path: Path, *, with_rest: bool = True, with_bind: bool = True, with_anim: bool = True):
    """A 3-joint UsdSkel stage (rotated rest pose) with a 3-frame SkelAnimation; returns the Gf data written."""
    from pxr import Gf, Usd, UsdSkel, Vt

    stage = Usd.Stage.CreateNew(str(path))
    stage.SetStartTimeCode(1)
    stage.SetEndTimeCode(3)
    stage.SetTimeCodesPerSecond(30)
    joints = ["hips", "hips/spine", "hips/spine/head"]
    skel = UsdSkel.Skeleton.Define(stage, "/Character/Skel")
    skel.CreateJointsAttr(joints)
    rest = []
    for axis, angle, offset in [
        ((0, 1, 0), 30.0, (0, 10, 0)),
        ((1, 0, 0), -20.0, (0, 3, 0)),
        ((0, 0, 1), 45.0, (0, 2, 1)),
    ]:
        m = Gf.Matrix4d(1.0)
        m.SetTransform(Gf.Rotation(Gf.Vec3d(*axis), angle), Gf.Vec3d(*offset))
        rest.append(m)
    world = [rest[0], rest[1] * rest[0], rest[2] * rest[1] * rest[0]]  # row-vector: local * parent world
    if with_rest:
        skel.CreateRestTransformsAttr(Vt.Matrix4dArray(rest))
    if with_bind:
        skel.CreateBindTransformsAttr(Vt.Matrix4dArray(world))
    frames = []
    if with_anim:
        anim = UsdSkel.Animation.Define(stage, "/Character/Skel/Anim")
        anim.CreateJointsAttr(joints)
        for t in (1, 2, 3):
            translations = [Gf.Vec3f(t, 10, 0), Gf.Vec3f(0, 3, 0), Gf.Vec3f(0, 2, 1)]
            rotations = [Gf.Quatf(1), Gf.Quatf(float(np.cos(0.1 * t)), 0, 0, float(np.sin(0.1 * t))), Gf.Quatf(1)]
            anim.CreateTranslationsAttr().Set(Vt.Vec3fArray(translations), t)
            anim.CreateRotationsAttr().Set(Vt.QuatfArray(rotations), t)
            anim.CreateScalesAttr().Set(Vt.Vec3hArray([Gf.Vec3h(1, 1, 1)] * 3), t)
            frames.append((translations, rotations))
        UsdSkel.BindingAPI.Apply(skel.GetPrim()).CreateAnimationSourceRel().SetTargets([anim.GetPrim().GetPath()])
    stage.GetRootLayer().Save()
    return rest, world, frames


def test_read_usd_skeleton_round_trip(tmp_path):
    """Read a UsdSkel Skeleton and SkelAnimation written with pxr: names, parents, rest (transposed) and motion."""
    from pxr import Gf

    path = tmp_path / "skel.usda"
    rest, world, frames = _usd_stage(path)
    logic = load_skeleton(path)
    assert logic.joint_names == ["hips", "spine", "head"]
    assert list(logic.parents) == [-1, 0, 1]
    assert not logic.is_end_site.any()
    point = Gf.Vec3d(0.3, -1.2, 2.5)
    for j in range(3):
        expected = np.array(rest[j].Transform(point))
        assert np.allclose(logic.rest_transforms[j] @ [*point, 1.0], [*expected, 1.0])
        assert np.allclose(logic.world_rest_transforms()[j] @ [*point, 1.0], [*world[j].Transform(point), 1.0])
    motion = logic.motion
    assert motion.frame_count == 3
    assert motion.frame_time == pytest.approx(1 / 30)
    for f, (translations, rotations) in enumerate(frames):
        assert np.allclose(motion.translations[f], np.array(translations, dtype=float))
        quats = np.array([[*q.GetImaginary(), q.GetReal()] for q in rotations])
        assert np.allclose(
            Rotation.from_quat(motion.rotations[f]).as_matrix(), Rotation.from_quat(quats).as_matrix(), atol=1e-6
        )
    # FK at frame 2 (time code 3): spine turned 0.3 rad about Z under the translated root.
    head_world = np.array([3, 10, 0]) + np.array([0, 3, 0]) + Rotation.from_rotvec([0, 0, 0.6]).apply([0, 2, 1])
    assert np.allclose(world_positions(logic, 2)[2], head_world, atol=1e-5)


def test_read_usd_skeleton_derives_rest_from_bind_and_selects_path(tmp_path):
    """Derive local rest from bindTransforms, pick a skeleton by path, accept a stage without animation."""
    path = tmp_path / "bind_only.usda"
    _usd_stage(path, with_rest=False, with_anim=False)
    reference = tmp_path / "full.usda"
    _usd_stage(reference, with_anim=False)
    logic = read_usd_skeleton(path, skeleton_path="/Character/Skel")
    assert np.allclose(logic.rest_transforms, read_usd_skeleton(reference).rest_transforms)
    assert logic.motion is None
    with pytest.raises(InputError, match=r"no UsdSkel\.Skeleton at '/Nope'.*Character/Skel"):
        read_usd_skeleton(path, skeleton_path="/Nope")


def test_read_usd_skeleton_errors(tmp_path):
    """Raise InputError for a stage without a Skeleton and for a Skeleton without usable transforms."""
    from pxr import Usd, UsdGeom

    empty = tmp_path / "empty.usda"
    stage = Usd.Stage.CreateNew(str(empty))
    UsdGeom.Xform.Define(stage, "/World")
    stage.GetRootLayer().Save()
    with pytest.raises(InputError, match=r"no UsdSkel\.Skeleton"):
        load_skeleton(empty)
    bare = tmp_path / "bare.usda"
    _usd_stage(bare, with_rest=False, with_bind=False, with_anim=False)
    with pytest.raises(InputError, match="neither restTransforms nor bindTransforms"):
        load_skeleton(bare)
    broken = _write(tmp_path, "#usda 1.0\n(\n this is not usd\n", "broken.usda")
    with pytest.raises(InputError, match="cannot open the USD stage"):
        load_skeleton(broken)


# ------------------------------------------------------------------------------------ round trip


@st.composite
def _bvh_skeletons(draw):
    """A random valid hierarchy in file (pre-)order with channels, End Sites and motion rows."""
    joint_count = draw(st.integers(1, 7))
    parents, is_end, stack = [-1], [False], [0]
    for j in range(1, joint_count):
        level = draw(st.integers(0, len(stack) - 1))
        parents.append(stack[level])
        end = draw(st.booleans()) and j > 1
        is_end.append(end)
        stack = stack[: level + 1] + ([] if end else [j])
    finite = st.floats(-100.0, 100.0, allow_nan=False, allow_infinity=False)
    offsets = [[draw(finite) for _ in range(3)] for _ in range(joint_count)]
    channels = [
        [] if end else list(draw(st.permutations(BVH_CHANNELS)))[: draw(st.sampled_from([0, 1, 3, 6]))]
        for end in is_end
    ]
    frame_count = draw(st.integers(1, 3))
    width = sum(len(c) for c in channels)
    angles = st.floats(-360.0, 360.0, allow_nan=False, allow_infinity=False)
    rows = [[draw(angles) for _ in range(width)] for _ in range(frame_count)]
    return parents, is_end, offsets, channels, rows


def _bvh_text(parents, is_end, offsets, channels, rows) -> str:
    lines = ["HIERARCHY"]
    open_depths: list[int] = []

    def close_to(depth):
        while open_depths and open_depths[-1] >= depth:
            lines.append("  " * open_depths.pop() + "}")

    depth_of = []
    for j, p in enumerate(parents):
        depth = 0 if p < 0 else depth_of[p] + 1
        depth_of.append(depth)
        close_to(depth)
        pad = "  " * depth
        lines.append(
            pad + ("ROOT" if p < 0 else "End Site" if is_end[j] else "JOINT") + ("" if is_end[j] else f" j{j}")
        )
        lines.append(pad + "{")
        lines.append(pad + "  OFFSET " + " ".join(repr(v) for v in offsets[j]))
        if not is_end[j] and (channels[j] or j % 2):
            lines.append(pad + f"  CHANNELS {len(channels[j])} " + " ".join(channels[j]))
        open_depths.append(depth)
    close_to(0)
    lines += ["MOTION", f"Frames: {len(rows)}", "Frame Time: 0.0333333"]
    lines += [" ".join(repr(v) for v in row) for row in rows]
    return "\n".join(lines) + "\n"


@settings(max_examples=40, derandomize=True, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(skeleton=_bvh_skeletons())
def test_random_hierarchies_round_trip(tmp_path, skeleton):
    """Read back random valid hierarchies written as BVH text with the same parents, offsets and motion."""
    parents, is_end, offsets, channels, rows = skeleton
    logic = read_bvh(_write(tmp_path, _bvh_text(*skeleton)))
    assert list(logic.parents) == parents
    assert list(logic.is_end_site) == is_end
    assert np.array_equal(logic.offsets, np.array(offsets))
    values = np.array(rows).reshape(len(rows), -1)
    column = 0
    for j, names in enumerate(channels):
        translation = np.tile(offsets[j], (len(rows), 1))
        axes, angle_columns = "", []
        for name in names:
            if name.endswith("position"):
                translation[:, "XYZ".index(name[0])] += values[:, column]
            else:
                axes += name[0]
                angle_columns.append(column)
            column += 1
        assert np.allclose(logic.motion.translations[:, j], translation)
        got = Rotation.from_quat(logic.motion.rotations[:, j]).as_matrix()
        if axes:
            expected = Rotation.from_euler(axes, values[:, angle_columns], degrees=True).as_matrix()
        else:
            expected = np.tile(np.eye(3), (len(rows), 1, 1))
        assert np.allclose(got, expected, atol=1e-9)


# ------------------------------------------------------------------------------------ glTF skeletons


def _gltf_character(shared_data, name):
    characters = pytest.importorskip("groundtruth.characters")
    path = (
        shared_data
        / "characters"
        / {"cesiumman": "khronos/CesiumMan.glb", "quaternius": "quaternius/Superhero_Male_FullBody.gltf"}[name]
    )
    if not path.is_file():
        pytest.skip(f"{path} not found")
    loader = {"cesiumman": characters.load_cesiumman, "quaternius": characters.load_quaternius}[name]
    return path, loader(shared_data)


@pytest.mark.parametrize("name, joint_count", [("cesiumman", 19), ("quaternius", 65)])
def test_gltf_skin_is_a_skeleton(shared_data, name, joint_count):
    """A glTF skin's joints, parents and bind pose (the skin's joint world positions) become the logic skeleton."""
    path, character = _gltf_character(shared_data, name)
    logic = load_skeleton(path)
    assert logic.joint_count == joint_count
    assert logic.joint_names == character.joint_names
    np.testing.assert_array_equal(logic.parents, character.parents)
    # The benchmark's independent reader composes node transforms; ours inverts the inverse bind matrices.
    np.testing.assert_allclose(world_positions(logic), character.joint_positions, atol=1e-5)
    assert not logic.is_end_site.any()


def test_gltf_animation_frames(shared_data):
    """CesiumMan's walk (keys every 1/24 s from 1/24 to 2 s) is 48 evenly spaced frames, standing Y up."""
    path, _ = _gltf_character(shared_data, "cesiumman")
    logic = load_skeleton(path)
    assert logic.motion is not None
    assert logic.motion.frame_count == 48
    assert logic.motion.frame_time == pytest.approx(1 / 24, rel=1e-4)
    rest = np.ptp(world_positions(logic)[:, 1])
    heights = [np.ptp(world_positions(logic, f)[:, 1]) for f in range(logic.motion.frame_count)]
    assert 0.9 * rest < min(heights) and max(heights) < 1.1 * rest
    moved = np.abs(logic.motion.rotations - logic.motion.rotations[:1]).max()
    assert moved > 0.05  # it walks: the joints turn over the frames
    # Named animations are looked up; a wrong name lists the animations.
    with pytest.raises(InputError, match="no animation named 'run'"):
        load_skeleton(path, animation="run")
    assert load_skeleton(path, animation=0).motion.frame_count == 48


def test_gltf_without_animation_has_no_motion(shared_data):
    path, _ = _gltf_character(shared_data, "quaternius")
    assert load_skeleton(path).motion is None


@pytest.mark.parametrize(
    "payload, problem",
    [
        (b"not json", "cannot read the glTF skeleton"),
        (b'{"asset": {"version": "2.0"}, "nodes": [{"name": "a"}]}', "has no skin"),
        (b'{"asset": {"version": "2.0"}, "nodes": [{"name": "a"}], "skins": [{"joints": [4]}]}', "out of range"),
        (
            b'{"asset": {"version": "2.0"}, "nodes": [{"name": "a"}],'
            b' "buffers": [{"uri": "gone.bin", "byteLength": 64}],'
            b' "bufferViews": [{"buffer": 0, "byteLength": 64}],'
            b' "accessors": [{"bufferView": 0, "componentType": 5126, "count": 1, "type": "MAT4"}],'
            b' "skins": [{"joints": [0], "inverseBindMatrices": 0}]}',
            "gone.bin' is missing",
        ),
    ],
)
def test_bad_gltf_skeleton_one_line_error(tmp_path, payload, problem):
    """A broken glTF skeleton is one InputError line naming the file, never a traceback."""
    path = tmp_path / "bad.gltf"
    path.write_bytes(payload)
    with pytest.raises(InputError, match=problem) as info:
        load_skeleton(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)


def test_truncated_glb_is_an_input_error(shared_data, tmp_path):
    path, _ = _gltf_character(shared_data, "cesiumman")
    cut = tmp_path / "cut.glb"
    cut.write_bytes(path.read_bytes()[:5000])
    with pytest.raises(InputError, match=r"cut\.glb"):
        load_skeleton(cut)


# ------------------------------------------------------------------------------------------- up axis


def _makehuman_bvh(shared_data, name):
    path = shared_data / "bvh" / "makehuman" / f"{name}.bvh"
    if not path.is_file():
        pytest.skip(f"{path} not found")
    return path


@pytest.mark.parametrize("name", ["walk1", "tpose"])
def test_z_up_bvh_detected_and_turned(shared_data, name):
    """MakeHuman's Z-up BVH files are detected (with a warning naming Z) and come out standing along +Y."""
    path = _makehuman_bvh(shared_data, name)
    raw = read_bvh(path)
    assert detect_up_axis(raw) == "Z"
    with pytest.warns(UserWarning, match="up axis was detected as Z"):
        logic = load_skeleton(path)
    for frame in (None, *range(logic.motion.frame_count)):
        points = world_positions(logic, frame)
        head = points[next(j for j, n in enumerate(logic.joint_names) if n.lower() == "head")]
        feet = points[[j for j, n in enumerate(logic.joint_names) if n.lower().startswith("foot")]].mean(axis=0)
        up = (head - feet) / np.linalg.norm(head - feet)
        assert up[1] > 0.95  # hips to head along +Y
        # Turned, not reshaped: the same distances between joints as in the file.
        raw_points = world_positions(raw, frame)
        np.testing.assert_allclose(
            np.linalg.norm(points - points[0], axis=1), np.linalg.norm(raw_points - raw_points[0], axis=1), atol=1e-9
        )
    # Z up -> Y up keeps the file's -Y front as +Z, a Y-up asset's front.
    eyes = [j for j, n in enumerate(logic.joint_names) if n.lower().startswith("eye")]
    head = next(j for j, n in enumerate(logic.joint_names) if n.lower() == "head")
    assert (world_positions(logic)[eyes, 2] > world_positions(logic)[head, 2]).all()


def test_skeleton_up_overrides_detection(shared_data):
    """skeleton_up='Z' turns without a warning; 'Y' keeps the file as it is; other values are an error."""
    path = _makehuman_bvh(shared_data, "walk1")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        turned = load_skeleton(path, up_axis="z")
        kept = load_skeleton(path, up_axis="Y")
    np.testing.assert_allclose(kept.rest_transforms, read_bvh(path).rest_transforms)
    np.testing.assert_allclose(world_positions(turned)[:, 1], world_positions(kept)[:, 2], atol=1e-9)
    with pytest.raises(InputError, match="up axis must be 'Y', 'Z' or None"):
        load_skeleton(path, up_axis="X")


def test_y_up_files_are_not_turned(shared_data):
    """The Y-up BVH files (CMU, the demo) are detected Y up and loaded without a warning."""
    from rigwarp.scenes.mannequin import DEMO_BVH_PATH

    paths = [DEMO_BVH_PATH, *sorted((shared_data / "bvh").glob("cmu*/*.bvh"))]
    for path in paths:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            logic = load_skeleton(path)
        np.testing.assert_array_equal(logic.rest_transforms, read_bvh(path).rest_transforms)


def test_turn_up_axis_round_trip():
    """Y -> Z -> Y gives the skeleton back; world positions turn as (x, y, z) -> (x, -z, y) going to Z up."""
    logic = read_bvh(DEMO_BVH_PATH_FOR_TESTS)
    there = turn_up_axis(logic, "Y", "Z")
    back = turn_up_axis(there, "Z", "Y")
    np.testing.assert_allclose(back.rest_transforms, logic.rest_transforms, atol=1e-12)
    np.testing.assert_allclose(back.motion.translations, logic.motion.translations, atol=1e-9)
    frame = logic.motion.frame_count // 2
    a, b = world_positions(logic, frame), world_positions(there, frame)
    np.testing.assert_allclose(b, np.stack([a[:, 0], -a[:, 2], a[:, 1]], axis=1), atol=1e-9)
    assert turn_up_axis(logic, "Y", "Y") is logic
