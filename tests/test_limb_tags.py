"""Tests of rigwarp.limb_tags: finding the hips, head, hands and feet of logic skeletons by name."""

from __future__ import annotations

import numpy as np
import pytest

from rigwarp.errors import InputError
from rigwarp.limb_tags import LIMBS, find_limb_joints, normalize_joint_name
from rigwarp.skeleton_io import read_bvh
from rigwarp.types import LogicSkeleton


def _skeleton(spec: list[tuple[str, str | None, tuple[float, float, float]]], end_sites=()) -> LogicSkeleton:
    """A LogicSkeleton from (name, parent name, offset) rows in parents-first order."""
    names = [name for name, _, _ in spec]
    parents = np.array([-1 if p is None else names.index(p) for _, p, _ in spec], dtype=np.int64)
    rest = np.tile(np.eye(4), (len(spec), 1, 1))
    rest[:, :3, 3] = [offset for _, _, offset in spec]
    return LogicSkeleton(
        joint_names=names,
        parents=parents,
        rest_transforms=rest,
        is_end_site=np.array([n in end_sites for n in names], dtype=bool),
        source="test",
    )


def _humanoid(hips, head, left_hand, right_hand, left_foot, right_foot, *, root=None, head_end=None):
    """A small humanoid with the given key names; fingers, thumbs and toes get neutral names."""
    head_end = head_end or f"{head}_end"
    spec = [] if root is None else [(root, None, (0.0, 0.0, 0.0))]
    spec += [
        (hips, root, (0.0, 10.0, 0.0)),
        ("spineA", hips, (0.0, 2.0, 0.0)),
        ("neckA", "spineA", (0.0, 3.0, 0.0)),
        (head, "neckA", (0.0, 1.0, 0.0)),
        (head_end, head, (0.0, 1.0, 0.0)),
    ]
    for tag, hand, foot, sx in (("a", left_hand, left_foot, 1.0), ("b", right_hand, right_foot, -1.0)):
        spec += [
            (f"arm{tag}", "spineA", (sx, 2.5, 0.0)),
            (hand, f"arm{tag}", (5 * sx, 0.0, 0.0)),
            (f"thumb{tag}", hand, (0.5 * sx, 0.0, 0.5)),
            (f"thumb{tag}_end", f"thumb{tag}", (0.3 * sx, 0.0, 0.3)),
            (f"digit{tag}1", hand, (0.5 * sx, 0.0, 0.0)),
            (f"digit{tag}2", f"digit{tag}1", (0.5 * sx, 0.0, 0.0)),
            (f"digit{tag}2_end", f"digit{tag}2", (0.4 * sx, 0.0, 0.0)),
            (f"leg{tag}", hips, (sx, -1.0, 0.0)),
            (foot, f"leg{tag}", (0.0, -8.0, 0.0)),
            (f"ball{tag}", foot, (0.0, -1.0, 1.0)),
            (f"ball{tag}_end", f"ball{tag}", (0.0, 0.0, 1.0)),
        ]
    ends = {head_end, "thumba_end", "thumbb_end", "digita2_end", "digitb2_end", "balla_end", "ballb_end"}
    return _skeleton(spec, end_sites=ends)


def _names(logic: LogicSkeleton, found) -> tuple[str, dict[str, str], dict[str, str]]:
    n = logic.joint_names
    return n[found.hips], {t: n[j] for t, j in found.joints.items()}, {t: n[j] for t, j in found.ends.items()}


@pytest.mark.parametrize(
    ("relative", "hips", "joints", "ends"),
    [
        (
            "cmu/01_01.bvh",
            "Hips",
            ("Head", "LeftHand", "RightHand", "LeftFoot", "RightFoot"),
            ("Head_end", "LFingers_end", "RFingers_end", "LeftToeBase_end", "RightToeBase_end"),
        ),
        (
            "misc/test_mocapbank.bvh",
            "Hips",
            ("Head", "LeftWrist", "RightWrist", "LeftAnkle", "RightAnkle"),
            ("Head_end", "LeftWrist_end", "RightWrist_end", "LeftAnkle_end", "RightAnkle_end"),
        ),
        (
            "makehuman/walk1.bvh",
            "Root",
            ("Head", "Hand_L", "Hand_R", "Foot_L", "Foot_R"),
            ("__Jaw", "Middle3_L_end", "Middle3_R_end", "Toe_L_end", "Toe_R_end"),
        ),
        (
            "makehuman/tpose.bvh",
            "root",
            ("head", "wrist.L", "wrist.R", "foot.L", "foot.R"),
            ("special06.R", "finger3-3.L_end", "finger3-3.R_end", None, None),
        ),
    ],
)
def test_limb_joints_of_shared_bvh_files(shared_data, relative, hips, joints, ends):
    """Find the hips, the five named limb joints and their chain ends on every shared BVH file."""
    logic = read_bvh(shared_data / "bvh" / relative)
    found = find_limb_joints(logic)
    got_hips, got_joints, got_ends = _names(logic, found)
    assert got_hips == hips
    assert got_joints == dict(zip(LIMBS, joints, strict=True))
    for tag, expected in zip(LIMBS, ends, strict=True):
        end = found.ends[tag]
        if tag == "head":  # the head's end site, or (MakeHuman) the head bone's tail at the crown
            assert end == found.joints[tag] or logic.parents[end] == found.joints[tag]
        else:
            assert len(logic.children(end)) == 0, f"{tag} ends at {got_ends[tag]}, not a leaf"
        assert found.joints[tag] in found.chain(logic, tag)
        if expected is not None:
            assert got_ends[tag] == expected
    # Where several toes hang below a foot, the chain ends on one of them; every head ends above its joint.
    if relative == "makehuman/tpose.bvh":
        assert got_ends["left_foot"].startswith("toe") and got_ends["right_foot"].startswith("toe")
    world = logic.world_rest_transforms()[:, :3, 3]
    head, neck = found.joints["head"], logic.parents[found.joints["head"]]
    assert (world[found.ends["head"]] - world[head]) @ (world[head] - world[neck]) > 0


@pytest.mark.parametrize(
    ("convention", "names", "root", "expected_hips"),
    [
        ("CMU", ("Hips", "Head", "LeftHand", "RightHand", "LeftFoot", "RightFoot"), None, "Hips"),
        ("Biovision", ("Hips", "Head", "LeftWrist", "RightWrist", "LeftAnkle", "RightAnkle"), None, "Hips"),
        (
            "Mixamo",
            (
                "mixamorig:Hips",
                "mixamorig:Head",
                "mixamorig:LeftHand",
                "mixamorig:RightHand",
                "mixamorig:LeftFoot",
                "mixamorig:RightFoot",
            ),
            None,
            "mixamorig:Hips",
        ),
        ("Unreal", ("pelvis", "head", "hand_l", "hand_r", "foot_l", "foot_r"), "root", "pelvis"),
        ("MakeHuman", ("root", "head", "hand.L", "hand.R", "foot.L", "foot.R"), None, "root"),
        ("MHX", ("Root", "Head", "Hand_L", "Hand_R", "Foot_L", "Foot_R"), None, "Root"),
        (
            "3ds Max",
            ("Bip01 Pelvis", "Bip01 Head", "Bip01 L Hand", "Bip01 R Hand", "Bip01 L Foot", "Bip01 R Foot"),
            "Bip01",
            "Bip01 Pelvis",
        ),
        (
            "Rigify",
            ("DEF-pelvis", "DEF-head", "DEF-hand.L", "DEF-hand.R", "DEF-foot.L", "DEF-foot.R"),
            None,
            "DEF-pelvis",
        ),
        ("short", ("pelvis", "head", "LHand", "RHand", "LFoot", "RFoot"), None, "pelvis"),
        ("snake", ("hips", "head", "l_hand", "r_hand", "l_foot", "r_foot"), None, "hips"),
        ("camel", ("Hips", "Head", "lHand", "rHand", "lFoot", "rFoot"), None, "Hips"),
        ("SMPL-ish", ("Pelvis", "Head", "L_Wrist", "R_Wrist", "L_Ankle", "R_Ankle"), None, "Pelvis"),
        ("no hip name", ("Body", "Head", "LeftHand", "RightHand", "LeftFoot", "RightFoot"), None, "Body"),
    ],
)
def test_naming_conventions(convention, names, root, expected_hips):
    """Tag the limb joints of skeletons named after each common rig convention."""
    logic = _humanoid(*names, root=root)
    found = find_limb_joints(logic)
    hips, joints, ends = _names(logic, found)
    assert hips == expected_hips, convention
    assert joints == dict(zip(LIMBS, names[1:], strict=True)), convention
    assert ends == {
        "head": f"{names[1]}_end",
        "left_hand": "digita2_end",
        "right_hand": "digitb2_end",
        "left_foot": "balla_end",
        "right_foot": "ballb_end",
    }, convention


def test_normalize_joint_name_table():
    """Split names of every convention into the same side and words."""
    for name in (
        "LeftHand",
        "hand_l",
        "hand.L",
        "Hand_L",
        "LHand",
        "l_hand",
        "lHand",
        "mixamorig:LeftHand",
        "Bip01 L Hand",
        "DEF-hand.L",
        "CC_Base_L_Hand",
        "mixamorig1:LeftHand",
        "hand_l_jnt",
    ):
        assert normalize_joint_name(name) == ("left", ("hand",)), name
    assert normalize_joint_name("L_Wrist") == ("left", ("wrist",))
    assert normalize_joint_name("RightHandIndex1") == ("right", ("hand", "index", "1"))
    assert normalize_joint_name("HeadTop_End") == (None, ("head", "top", "end"))
    assert normalize_joint_name("Default") == (None, ("default",))


def test_prefers_ancestor_hand_and_head_top_end():
    """Pick LeftHand over LeftHandIndex1, Head over HeadTop_End, and end the head chain at HeadTop_End."""
    logic = _humanoid("Hips", "Head", "LeftHand", "RightHand", "LeftFoot", "RightFoot", head_end="HeadTop_End")
    # Mixamo-style fingers named after the hand, below it.
    spec = list(
        zip(
            logic.joint_names,
            [None if p < 0 else logic.joint_names[p] for p in logic.parents],
            [tuple(o) for o in logic.offsets],
            strict=True,
        )
    )
    spec += [
        ("LeftHandMiddle1", "LeftHand", (0.4, 0.0, 0.1)),
        ("LeftHandMiddle2", "LeftHandMiddle1", (0.4, 0.0, 0.0)),
        ("LeftEye", "Head", (0.3, 0.5, 0.5)),
        ("LeftEye_end", "LeftEye", (0.0, 0.0, 0.2)),
    ]
    ends = set(np.array(logic.joint_names)[logic.is_end_site]) | {"LeftEye_end"}
    logic = _skeleton(spec, end_sites=ends)
    found = find_limb_joints(logic)
    _, joints, got_ends = _names(logic, found)
    assert joints["left_hand"] == "LeftHand" and joints["head"] == "Head"
    assert got_ends["head"] == "HeadTop_End"
    # A leaf naming the middle finger wins over a longer unnamed finger.
    assert got_ends["left_hand"] == "LeftHandMiddle2"
    assert found.chain(logic, "left_hand")[-3:] == [
        logic.index(n) for n in ("LeftHand", "LeftHandMiddle1", "LeftHandMiddle2")
    ]
    assert found.chain(logic, "head")[0] == found.hips


def test_hand_end_is_furthest_leaf_without_finger_names():
    """End a hand chain at the leaf furthest from the hand when no leaf names the middle finger."""
    logic = _humanoid("Hips", "Head", "LeftHand", "RightHand", "LeftFoot", "RightFoot")
    found = find_limb_joints(logic)
    thumb, digit = logic.index("thumba_end"), logic.index("digita2_end")
    world = logic.world_rest_transforms()[:, :3, 3]
    hand = found.joints["left_hand"]
    assert np.linalg.norm(world[digit] - world[hand]) > np.linalg.norm(world[thumb] - world[hand])
    assert found.ends["left_hand"] == digit


def test_overrides_replace_search():
    """Use limb_joints overrides (case-insensitive names, hips too) where names are unconventional."""
    logic = _humanoid("Body", "Skull", "PawA", "PawB", "HoofA", "HoofB")
    with pytest.raises(InputError) as info:
        find_limb_joints(logic)
    message = str(info.value)
    for tag in ("head", "left_hand", "right_hand", "left_foot", "right_foot"):
        assert tag in message
    assert "limb_joints={'head': 'JOINT_NAME'}" in message and "--limb-joint head=JOINT_NAME" in message
    assert "Candidate end joints:" in message and "Skull" in message and "digita2" in message
    overrides = {
        "head": "Skull",
        "left_hand": "pawa",
        "right_hand": "PawB",
        "left_foot": "HoofA",
        "right_foot": "HoofB",
        "hips": "spineA",
    }
    with pytest.raises(InputError, match="not below the hips"):
        find_limb_joints(logic, overrides)
    overrides["hips"] = "Body"
    hips, joints, ends = _names(logic, find_limb_joints(logic, overrides))
    assert hips == "Body" and joints["left_hand"] == "PawA" and ends["left_foot"] == "balla_end"


def test_partial_overrides_and_missing_message_lists_only_missing():
    """Combine found names with overrides, and list only the still-missing tags in the error."""
    logic = _humanoid("Hips", "Head", "LeftHand", "RightHand", "HoofA", "HoofB")
    with pytest.raises(InputError) as info:
        find_limb_joints(logic, {"left_foot": "HoofA"})
    message = str(info.value)
    assert "could not find joints for right_foot by name" in message
    assert "left_hand=LeftHand" in message
    found = find_limb_joints(logic, {"left_foot": "HoofA", "right_foot": "HoofB"})
    assert found.joints["right_foot"] == logic.index("HoofB")


def test_bad_overrides_are_rejected():
    """Reject unknown tags (listing the valid ones), unknown joints (listing close names) and overlapping limbs."""
    logic = _humanoid("Hips", "Head", "LeftHand", "RightHand", "LeftFoot", "RightFoot")
    with pytest.raises(InputError, match=r"unknown limb tag.*'tail'.*valid tags: hips, head, left_hand"):
        find_limb_joints(logic, {"tail": "Head"})
    with pytest.raises(InputError, match=r"the skeleton has no joint 'LeftHnd'.*close names: LeftHand"):
        find_limb_joints(logic, {"left_hand": "LeftHnd"})
    with pytest.raises(InputError, match=r"limb joints overlap: left_hand .* the same joint as right_hand"):
        find_limb_joints(logic, {"right_hand": "LeftHand"})
    with pytest.raises(InputError, match=r"limb joints overlap: left_hand .* an ancestor of"):
        find_limb_joints(logic, {"right_hand": "digita1"})


# ------------------------------------------------------------------ MakeHuman's head and its face


def _makehuman(shared_data, name):
    import warnings

    from rigwarp.skeleton_io import load_skeleton

    path = shared_data / "bvh" / "makehuman" / f"{name}.bvh"
    if not path.is_file():
        pytest.skip(f"{path} not found")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the Z-up warning is tested in test_skeleton_io
        return load_skeleton(path)


_FACE_WORDS = {"eye", "jaw", "tongue", "oculi", "oris", "levator", "risorius", "orbicularis", "temporalis"}


@pytest.mark.parametrize("name, head, end", [("walk1", "Head", "__Jaw"), ("tpose", "head", "special06.R")])
def test_head_chain_ends_at_the_head_not_the_face(shared_data, name, head, end):
    """The head chain ends at the head bone's tail (the crown), not at an eye or the jaw below it; the
    face joints are off the chain, hanging from the head, and the end is above every face joint."""
    logic = _makehuman(shared_data, name)
    tags = find_limb_joints(logic)
    assert logic.joint_names[tags.joints["head"]] == head
    assert logic.joint_names[tags.ends["head"]] == end
    chain = tags.chain(logic, "head")
    assert not logic.is_end_site[chain].any() and not logic.children(chain[-1]).size == 0
    world = logic.world_rest_transforms()[:, :3, 3]
    face = [
        j for j, n in enumerate(logic.joint_names) if _FACE_WORDS & set(normalize_joint_name(n)[1]) and j not in chain
    ]
    assert face and world[tags.ends["head"], 1] >= world[face, 1].max() - 1e-9
    head_index = tags.joints["head"]
    for j in face:  # every face joint hangs below the head joint
        k = j
        while k >= 0 and k != head_index:
            k = int(logic.parents[k])
        assert k == head_index


def test_limb_joint_head_override_takes_effect(shared_data):
    """--limb-joint head=Neck moves the head chain's end to the neck's tail; a misspelt name lists close ones."""
    logic = _makehuman(shared_data, "walk1")
    named = find_limb_joints(logic, {"head": "Head"})
    assert logic.joint_names[named.ends["head"]] == "__Jaw"
    neck = find_limb_joints(logic, {"head": "Neck"})
    assert logic.joint_names[neck.joints["head"]] == "Neck"
    assert neck.ends["head"] != named.ends["head"]
    assert logic.joint_names[neck.ends["head"]] in ("Neck", "Head")  # the neck ends where the head starts
    with pytest.raises(InputError, match="limb joint head=Haed: the skeleton has no joint 'Haed'; close names: Head"):
        find_limb_joints(logic, {"head": "Haed"})


def test_head_without_end_site_or_tail_ends_at_the_head():
    """A head with only eye leaves (in front, barely above it) ends its chain at the head joint itself."""
    names = ["Hips", "Spine", "Neck", "Head", "LeftEye", "RightEye", "LeftHand", "RightHand", "LeftFoot", "RightFoot"]
    parents = np.array([-1, 0, 1, 2, 3, 3, 1, 1, 0, 0])
    offsets = np.array(
        [
            [0, 10, 0],
            [0, 3, 0],
            [0, 3, 0],
            [0, 1, 0],
            [0.3, 0.4, 1],
            [-0.3, 0.4, 1],
            [5, 2, 0],
            [-5, 2, 0],
            [1, -10, 0],
            [-1, -10, 0],
        ],
        dtype=float,
    )
    rest = np.tile(np.eye(4), (len(names), 1, 1))
    rest[:, :3, 3] = offsets
    logic = LogicSkeleton(names, parents, rest, np.zeros(len(names), dtype=bool))
    tags = find_limb_joints(logic)
    assert names[tags.ends["head"]] == "Head"
