"""Finding the hip, head, hand and foot joints of a logic skeleton by name.

Names are compared after normalising them: the namespace or path before the last ``:``, ``|`` or
``/`` is dropped (``mixamorig:LeftHand``), rig prefixes are dropped (``Bip01 ``, ``DEF-``,
``mixamorig_``, ``CC_Base_``), and the rest is cut into lowercase words at separators
(``_ . - space``), camel-case humps and digits: ``LeftHand`` / ``hand_l`` / ``hand.L`` /
``Hand_L`` / ``LHand`` / ``l_hand`` / ``lHand`` all become the side ``left`` and the words
``["hand"]``. A limb joint matches when its words (after dropping filler such as ``jnt``,
``joint``, ``bone``) are exactly one of the limb's words: ``head``; ``hand`` or ``wrist``;
``foot`` or ``ankle``; for the hips ``hips``, ``hip``, ``pelvis`` or ``root`` with no side. Where no
joint matches exactly, a looser pass accepts names that contain the word (``LeftHandJnt01``) but
no end-like word (``HeadTop_End``). Among several matches the one nearest the root wins, so
``LeftHand`` beats ``LeftHandIndex1``.

The hips is the deepest joint with a hip-like name that is an ancestor of all five limb joints
(``pelvis`` rather than an Unreal ``root`` at the floor, ``Root`` rather than a MakeHuman ``Hips``
that only carries the legs); without one, the root joint.

Each limb's chain ends at a leaf below its joint (the joint itself where it has no children),
the leaf that the fitting maps onto the mesh's end node:

* head: a leaf with an end-like name (``Head_end``, ``HeadTop_End``) right below the head joint
  where there is one; else a child of the head at the head bone's tail (the crown: MHX's ``__Jaw``,
  MakeHuman's ``special06``); else the head joint itself. Never an eye, the jaw or another face
  leaf: those are carried with the head, off the chain;
* hand: the tip of the middle finger where a leaf names it, else the leaf furthest from the hand;
* foot: the furthest leaf naming a toe, else the leaf furthest from the foot.
"""

from __future__ import annotations

import difflib
import re
from dataclasses import dataclass, field

import numpy as np

from .errors import InputError
from .types import LogicSkeleton

__all__ = ["LIMBS", "LimbJoints", "find_limb_joints", "normalize_joint_name"]

LIMBS = ("head", "left_hand", "right_hand", "left_foot", "right_foot")
_TAGS = ("hips", *LIMBS)

_PART_WORDS = {"head": {"head"}, "hand": {"hand", "wrist"}, "foot": {"foot", "ankle"}}
_HIP_WORDS = {"hips", "hip", "pelvis", "root"}
_FILLER_WORDS = {"jnt", "joint", "bone", "bn", "def", "deform", "drv"}
_END_WORDS = {"end", "top", "tip", "nub", "site", "null", "effector", "eff"}
_SIDES = {"left": "left", "l": "left", "lf": "left", "lft": "left", "right": "right", "r": "right", "rt": "right"}
# Case-sensitive on purpose: "mixamorigLeftHand" loses its prefix, "Default" or "organ" keep theirs.
_PREFIX = re.compile(
    r"^(?:[Bb]ip0*1|[Bb]iped0*1|DEF|def|ORG|org|[Mm]ixamorig\d*|CC_Base|cc_base)(?:[ _.\-]+|(?=[A-Z]))"
)
_WORD = re.compile(r"[A-Z]+(?=[A-Z][a-z])|[A-Z]?[a-z]+|[A-Z]+|\d+")


@dataclass(frozen=True)
class LimbJoints:
    """The joints of a logic skeleton that carry the limb tags.

    Attributes:
        hips: Index of the hip joint, an ancestor of every limb joint.
        joints: Tag (one of :data:`LIMBS`) -> index of the named limb joint (``Head``,
            ``LeftHand``, ``LeftFoot``...).
        ends: Tag -> index of the joint that ends the limb's chain at or below its joint (the head's
            end site or the head itself, the middle finger tip, the toe tip), mapped onto the mesh's
            end node.
    """

    hips: int
    joints: dict[str, int] = field(default_factory=dict)
    ends: dict[str, int] = field(default_factory=dict)

    def chain(self, logic: LogicSkeleton, tag: str) -> list[int]:
        """Joint indices from the hips down to the end of limb ``tag``, both included."""
        path = [self.ends[tag]]
        while path[-1] != self.hips:
            path.append(int(logic.parents[path[-1]]))
        return path[::-1]


@dataclass(frozen=True)
class _NameInfo:
    side: str | None
    words: tuple[str, ...]  # lowercase words, side and filler removed


def normalize_joint_name(name: str) -> tuple[str | None, tuple[str, ...]]:
    """Split a joint name into its side (``"left"``, ``"right"`` or ``None``) and lowercase words.

    ``"mixamorig:LeftHandIndex1"`` -> ``("left", ("hand", "index", "1"))``;
    ``"hand.L"`` -> ``("left", ("hand",))``; ``"Bip01 R Foot"`` -> ``("right", ("foot",))``.
    """
    info = _name_info(name)
    return info.side, info.words


def _name_info(name: str) -> _NameInfo:
    base = re.split(r"[:|/]", name)[-1]
    previous = None
    while previous != base:
        previous = base
        base = _PREFIX.sub("", base, count=1)
    words = [w.lower() for part in re.split(r"[ _.\-]+", base) for w in _WORD.findall(part)]
    side = None
    kept = []
    for w in words:
        if side is None and w in _SIDES:
            side = _SIDES[w]
        elif w not in _FILLER_WORDS:
            kept.append(w)
    return _NameInfo(side, tuple(kept))


def find_limb_joints(logic: LogicSkeleton, limb_joints: dict[str, str] | None = None) -> LimbJoints:
    """Find the hips, head, hands and feet of a logic skeleton, and the leaf ending each limb.

    Args:
        logic: The skeleton (parents before children).
        limb_joints: Joint names that override the search, by tag: any of ``"hips"``, ``"head"``,
            ``"left_hand"``, ``"right_hand"``, ``"left_foot"``, ``"right_foot"``.

    Returns:
        The hip joint, the five limb joints and the five chain ends (indices into ``logic``).

    Raises:
        InputError: If an override names an unknown tag or joint, some limb cannot be found by name
            (the message lists the missing tags, candidate leaves and how to name them), two limbs
            resolve to the same or nested joints, or a limb joint is not below the hips.
    """
    overrides = dict(limb_joints or {})
    unknown = sorted(set(overrides) - set(_TAGS))
    if unknown:
        raise InputError(f"unknown limb tag(s) {', '.join(map(repr, unknown))}; valid tags: {', '.join(_TAGS)}")
    names = logic.joint_names
    parents = np.asarray(logic.parents)
    depth = _depths(parents)
    infos = [_name_info(n) for n in names]

    joints: dict[str, int] = {}
    for tag in LIMBS:
        if tag in overrides:
            joints[tag] = _resolve_override(logic, tag, overrides[tag])
            continue
        found = _match_limb(tag, infos, depth, logic.is_end_site)
        if found is not None:
            joints[tag] = found
    missing = [tag for tag in LIMBS if tag not in joints]
    if missing:
        raise InputError(_missing_message(logic, missing, joints))

    limb_ids = [joints[t] for t in LIMBS]
    for a in LIMBS:
        for b in LIMBS:
            if a != b and _is_ancestor_or_self(parents, joints[a], joints[b]):
                relation = "the same joint as" if joints[a] == joints[b] else "an ancestor of"
                raise InputError(
                    f"{_where(logic)}limb joints overlap: {a} ({names[joints[a]]!r}) is {relation} {b} "
                    f"({names[joints[b]]!r}); name them with limb_joints={{...}} / --limb-joint TAG=NAME"
                )

    if "hips" in overrides:
        hips = _resolve_override(logic, "hips", overrides["hips"])
    else:
        hips = _find_hips(parents, infos, depth, limb_ids)
    for tag in LIMBS:
        if not _is_ancestor_or_self(parents, hips, joints[tag]) or hips == joints[tag]:
            raise InputError(
                f"{_where(logic)}limb joint {tag} ({names[joints[tag]]!r}) is not below the hips "
                f"({names[hips]!r}); pass limb_joints={{'hips': '...'}} / --limb-joint hips=NAME"
            )

    world = logic.world_rest_transforms()[:, :3, 3]
    children = _children_lists(parents)
    ends = {tag: _chain_end(tag, joints[tag], parents, children, infos, world) for tag in LIMBS}
    return LimbJoints(hips=int(hips), joints={t: int(j) for t, j in joints.items()}, ends=ends)


def _where(logic: LogicSkeleton) -> str:
    return f"{logic.source}: " if logic.source else ""


def _depths(parents: np.ndarray) -> np.ndarray:
    depth = np.zeros(len(parents), dtype=np.int64)
    for j, p in enumerate(parents):
        depth[j] = 0 if p < 0 else depth[p] + 1
    return depth


def _children_lists(parents: np.ndarray) -> list[list[int]]:
    children: list[list[int]] = [[] for _ in parents]
    for j, p in enumerate(parents):
        if p >= 0:
            children[p].append(j)
    return children


def _is_ancestor_or_self(parents: np.ndarray, ancestor: int, joint: int) -> bool:
    while joint >= 0:
        if joint == ancestor:
            return True
        joint = int(parents[joint])
    return False


def _match_limb(tag: str, infos: list[_NameInfo], depth: np.ndarray, is_end_site: np.ndarray) -> int | None:
    """Joint for a limb tag by name: exact word match first, then names containing the word."""
    side, _, part = tag.rpartition("_")
    side = side or None
    words = _PART_WORDS[part]
    exact, loose = [], []
    for j, info in enumerate(infos):
        if info.side != side or is_end_site[j]:
            continue
        if len(info.words) == 1 and info.words[0] in words:
            exact.append(j)
        elif words & set(info.words) and not _END_WORDS & set(info.words):
            loose.append(j)
    for candidates in (exact, loose):
        if candidates:
            # Nearest the root: LeftHand rather than LeftHandIndex1, Head rather than a Head helper below it.
            return min(candidates, key=lambda j: (depth[j], j))
    return None


def _find_hips(parents: np.ndarray, infos: list[_NameInfo], depth: np.ndarray, limb_ids: list[int]) -> int:
    """Deepest hip-like name that is an ancestor of every limb joint; else the root."""
    common = None
    for j in limb_ids:
        chain = set()
        k = int(parents[j])
        while k >= 0:
            chain.add(k)
            k = int(parents[k])
        common = chain if common is None else common & chain
    named = [
        j
        for j in common or ()
        if infos[j].side is None and len(infos[j].words) == 1 and infos[j].words[0] in _HIP_WORDS
    ]
    if named:
        return max(named, key=lambda j: depth[j])
    return int(np.flatnonzero(parents < 0)[0])


def _chain_end(
    tag: str,
    joint: int,
    parents: np.ndarray,
    children: list[list[int]],
    infos: list[_NameInfo],
    world: np.ndarray,
) -> int:
    """The joint that ends the limb's chain: a leaf below ``joint`` (the head: see :func:`_head_tail`)."""
    leaves = []
    stack = [joint]
    while stack:
        k = stack.pop()
        if children[k]:
            stack.extend(children[k])
        else:
            leaves.append(k)
    if leaves == [joint]:
        return joint
    leaves.sort()
    distance = np.linalg.norm(world[leaves] - world[joint], axis=1)
    part = tag.rpartition("_")[2]
    if part == "head":
        # The head's own end site (Head_end, HeadTop_End) where it has one; else its bone's tail or the head.
        # Its other leaves are the face (eyes, jaw, tongue, MakeHuman's facial joints): ending the chain
        # at one of them bends the neck-to-crown line through the face and leaves the rest behind the
        # neck; as joints off the chain they are carried rigidly with the head instead.
        endlike = [i for i, k in enumerate(leaves) if _END_WORDS & set(infos[k].words) and parents[k] == joint]
        if endlike:
            return leaves[max(endlike, key=lambda i: (distance[i], -i))]
        return _head_tail(joint, parents, children, world)
    preferred = {"hand": {"middle", "mid"}, "foot": {"toe", "toes"}}[part]
    named = [i for i, k in enumerate(leaves) if preferred & set(infos[k].words)]
    pool = named or range(len(leaves))
    return leaves[max(pool, key=lambda i: (distance[i], -i))]


def _head_tail(joint: int, parents: np.ndarray, children: list[list[int]], world: np.ndarray) -> int:
    """Where a head without an end site ends: a joint below it at the head bone's tail, else the head joint.

    Some exporters hang the face from joints placed where the head bone ends, at the crown (MHX's
    ``__Jaw`` / ``__Eye_L``, MakeHuman's ``special06``, a ``head_leaf`` end): such a joint, at least as far
    above the head joint along the neck -> head direction as the head is above the neck and within half that
    height of the line, is the chain's end, so that the face below it is carried inside the head.
    Without one the chain ends at the head joint (the face's leaves never end it).
    """
    parent = int(parents[joint])
    if parent < 0:
        return joint
    up = world[joint] - world[parent]
    neck = float(np.linalg.norm(up))
    if neck <= 0:
        return joint
    up /= neck
    level = list(children[joint])
    while level:  # the nearest generation holding a crown joint (it may hang off a head helper, head_leaf)
        best, best_height = joint, 0.0
        for child in sorted(level):
            offset = world[child] - world[joint]
            height = float(offset @ up)
            aside = float(np.linalg.norm(offset - height * up))
            if height >= neck and aside <= 0.5 * height and height > best_height:
                best, best_height = child, height
        if best != joint:
            return best
        # Down only through links with one child (head -> head_leaf -> its end), not through a joint
        # that branches (a neck named as the head has the head with its face below it).
        level = [children[k][0] for k in level if len(children[k]) == 1]
    return joint


def _resolve_override(logic: LogicSkeleton, tag: str, name: str) -> int:
    names = logic.joint_names
    if name in names:
        return names.index(name)
    folded = [j for j, n in enumerate(names) if n.lower() == str(name).lower()]
    if len(folded) == 1:
        return folded[0]
    close = difflib.get_close_matches(str(name), names, n=5, cutoff=0.5)
    hint = f"; close names: {', '.join(close)}" if close else f"; joints: {', '.join(names[:40])}"
    raise InputError(f"{_where(logic)}limb joint {tag}={name}: the skeleton has no joint {name!r}{hint}")


def _missing_message(logic: LogicSkeleton, missing: list[str], found: dict[str, int]) -> str:
    names = logic.joint_names
    parents = np.asarray(logic.parents)
    has_child = np.zeros(len(names), dtype=bool)
    has_child[parents[parents >= 0]] = True
    # Leaves, and the joints holding only End Sites, are what the user most likely wants to name.
    candidates = [
        names[j]
        for j in range(len(names))
        if not logic.is_end_site[j] and (not has_child[j] or all(logic.is_end_site[c] for c in logic.children(j)))
    ]
    found_text = ", ".join(f"{t}={names[j]}" for t, j in found.items()) or "none"
    example = missing[0]
    return (
        f"{_where(logic)}could not find joints for {', '.join(missing)} by name (found: {found_text}). "
        f"Candidate end joints: {', '.join(candidates[:30]) or 'none'}. "
        f"Name them with limb_joints={{'{example}': 'JOINT_NAME'}} or on the command line "
        f"--limb-joint {example}=JOINT_NAME"
    )
