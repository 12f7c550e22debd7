"""Reading logic skeletons (joint hierarchy + rest pose + motion) from BVH, USD and glTF files.

BVH (a hand-written parser, no dependency beyond numpy/scipy):

* Any number of joints and End Sites; every joint may have 0 to 6 channels, each of
  ``Xposition Yposition Zposition Xrotation Yrotation Zrotation`` at most once, in any order
  (channel names are matched case-insensitively). OFFSET values keep the file's units.
* A joint name is the rest of its ``ROOT``/``JOINT`` line, so names with spaces
  (``Bip01 L Hand``) survive. An End Site becomes a joint named ``<parent>_end`` with
  ``is_end_site`` set and no channels.
* Duplicate joint names are made unique (the second ``Spine`` becomes ``Spine_2``, and so on) with
  a warning, since the rest of rigwarp addresses joints by name. End-site names never take a name
  that a real joint has.
* A hierarchy-only file (no ``MOTION`` section), or one with ``Frames: 0``, is legal: it is a rest
  skeleton and its ``motion`` is ``None``.
* Motion: each frame's local translation is ``OFFSET + (Xposition, Yposition, Zposition)`` for the
  joints that have position channels (just the OFFSET for the others); the local rotation is the
  intrinsic product of the rotation channels in the order listed, ``R = R_c1 @ R_c2 @ R_c3``
  (degrees), i.e. scipy's ``Rotation.from_euler("ZXY", ...)`` with uppercase axes in channel order.
* Blank lines between or after frame rows are ignored, but the number of rows must equal ``Frames:``
  (fewer means a truncated file, more an ambiguous one); one ``ROOT`` per file; a UTF-8 BOM, CRLF
  line ends and a name after ``End Site`` are accepted. Any other departure from the format raises
  :class:`~rigwarp.errors.InputError` naming the file, the line and the problem.

USD: the first ``UsdSkel.Skeleton`` on the stage (or the one at ``skeleton_path``), its rest
transforms (derived from the bind transforms where absent) and the ``SkelAnimation`` bound to it
through ``skel:animationSource``, sampled at every time code of the stage's time range.

glTF / GLB: a skin's joints, its inverse bind matrices (the bind pose, which becomes the rest pose)
and a named or the first animation, sampled at a fixed rate; see :func:`read_gltf_skeleton`.

Up axis: every skeleton :func:`load_skeleton` returns is Y up. A BVH file states no up axis, so it is
detected from the body (:func:`detect_up_axis`: hips to head against the feet, over the rest pose and
the motion); a USD stage says its own (``upAxis``); glTF is Y up by definition. A Z-up skeleton is
turned to Y up on load (:func:`turn_up_axis`), rest pose and motion alike, so that fitting and
retargeting only ever see Y up; a warning names the axis where it was detected rather than given.

Transforms follow :mod:`rigwarp.types`: (4, 4) column-vector matrices, quaternions (x, y, z, w).
"""

from __future__ import annotations

import math
import os
import re
import warnings
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from .errors import InputError
from .transforms import decompose, local_from_world, quaternions, world_from_local
from .types import LogicSkeleton, Motion

__all__ = [
    "BVH_CHANNELS",
    "SKELETON_SUFFIXES",
    "UP_AXES",
    "detect_up_axis",
    "load_skeleton",
    "local_transforms",
    "read_bvh",
    "read_gltf_skeleton",
    "read_usd_skeleton",
    "turn_up_axis",
    "world_positions",
    "world_transforms",
]

BVH_CHANNELS = ("Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation")
_USD_SUFFIXES = (".usd", ".usda", ".usdc", ".usdz")
_GLTF_SUFFIXES = (".gltf", ".glb")
SKELETON_SUFFIXES = (".bvh", *_USD_SUFFIXES, *_GLTF_SUFFIXES)
UP_AXES = ("Y", "Z")

_CHANNEL_BY_KEY = {name.lower(): name for name in BVH_CHANNELS}
_KEYWORDS = {"HIERARCHY", "ROOT", "JOINT", "END", "OFFSET", "CHANNELS", "MOTION", "{", "}"}
_TOKEN = re.compile(r"[{}]|[^\s{}]+")
_FRAMES_LINE = re.compile(r"^\s*frames\s*:?\s*(.*?)\s*$", re.IGNORECASE)
_FRAME_TIME_LINE = re.compile(r"^\s*frame\s*time\s*:?\s*(.*?)\s*$", re.IGNORECASE)


def load_skeleton(
    path: str | os.PathLike,
    *,
    skeleton_path: str | None = None,
    animation: str | int | None = None,
    up_axis: str | None = None,
) -> LogicSkeleton:
    """Read a logic skeleton from a BVH, USD or glTF file, chosen by the file's suffix, Y up.

    Args:
        path: A ``.bvh``, ``.usd``, ``.usda``, ``.usdc``, ``.usdz``, ``.gltf`` or ``.glb`` file.
        skeleton_path: USD only: prim path of the ``UsdSkel.Skeleton`` to read (default: the first).
        animation: glTF only: name or index of the animation to read (default: the first).
        up_axis: ``"Y"`` or ``"Z"``: the up axis of the file's skeleton and motion, overriding what
            the file says or (BVH) what :func:`detect_up_axis` finds; ``None`` to detect.

    Returns:
        The skeleton in the file's units, turned Y up where the file was Z up (the module docstring);
        see :func:`read_bvh`, :func:`read_usd_skeleton` and :func:`read_gltf_skeleton`.

    Raises:
        InputError: If the file is missing, has an unknown suffix, cannot be read as a skeleton, or
            ``up_axis`` is not ``"Y"``, ``"Z"`` or ``None``.
    """
    path = Path(path)
    given = _check_up_axis(up_axis)
    if not path.is_file():
        raise InputError(f"{path}: no such skeleton file")
    suffix = path.suffix.lower()
    if skeleton_path is not None and suffix not in _USD_SUFFIXES:
        raise InputError(f"{path}: skeleton_path={skeleton_path!r} applies to USD files only")
    if animation is not None and suffix not in _GLTF_SUFFIXES:
        raise InputError(f"{path}: animation={animation!r} applies to glTF files only")
    if suffix == ".bvh":
        logic = read_bvh(path)
        stated = None
    elif suffix in _USD_SUFFIXES:
        logic = read_usd_skeleton(path, skeleton_path=skeleton_path)
        stated = _usd_up_axis(path)
    elif suffix in _GLTF_SUFFIXES:
        logic = read_gltf_skeleton(path, animation=animation)
        stated = "Y"  # glTF 2.0 is +Y up by definition
    else:
        raise InputError(
            f"{path}: unknown skeleton format {suffix or '(no suffix)'!r}; use one of {', '.join(SKELETON_SUFFIXES)}"
        )
    axis = given or stated
    if axis is None:
        axis = detect_up_axis(logic)
        if axis != "Y":
            warnings.warn(
                f"{path}: the skeleton's up axis was detected as {axis} (hips to head, feet below the hips); "
                f"turned to Y up. Pass skeleton_up='Y' (--skeleton-up Y) if it is Y up after all",
                stacklevel=2,
            )
    return turn_up_axis(logic, axis, "Y")


def _check_up_axis(up_axis: str | None) -> str | None:
    if up_axis is None:
        return None
    axis = str(up_axis).upper()
    if axis not in UP_AXES:
        raise InputError(f"the skeleton's up axis must be 'Y', 'Z' or None (detect), got {up_axis!r}")
    return axis


def _usd_up_axis(path: Path) -> str:
    from pxr import UsdGeom

    from .mesh_io import open_usd_stage

    axis = str(UsdGeom.GetStageUpAxis(open_usd_stage(path))).upper()
    if axis not in UP_AXES:
        raise InputError(f"{path}: the stage's upAxis is {axis!r}; USD allows 'Y' or 'Z'")
    return axis


# -------------------------------------------------------------------------------------------- up axis

# Z up -> Y up: a -90 degree turn about X, (x, y, z) -> (x, z, -y). It keeps X (the usual left-right
# axis) and sends a Z-up file's -Y front (MakeHuman's, Blender's) to +Z, the front of a Y-up asset.
_Z_TO_Y = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


def turn_up_axis(logic: LogicSkeleton, source: str, target: str) -> LogicSkeleton:
    """The skeleton and its motion turned from ``source`` up to ``target`` up (``"Y"`` or ``"Z"``).

    Every local transform ``L`` becomes ``C @ L @ inv(C)``, ``C`` the turn (Z->Y: (x, y, z) ->
    (x, z, -y)). World transforms then become ``C @ W @ inv(C)``: positions turn with ``C`` while each
    joint's rest frame stays aligned with the world axes as it was (a BVH rest pose keeps its identity
    rotations), and the motion's local rotations keep their meaning about the turned axes.

    Args:
        logic: The skeleton (unchanged).
        source, target: Up axes, ``"Y"`` or ``"Z"``.

    Returns:
        ``logic`` itself where the axes agree, else a new skeleton.
    """
    source, target = _check_up_axis(source), _check_up_axis(target)
    if source is None or target is None:
        raise InputError(f"turn_up_axis needs two up axes 'Y' or 'Z', got {source!r} and {target!r}")
    if source == target:
        return logic
    turn = _Z_TO_Y if source == "Z" else _Z_TO_Y.T
    rest = logic.rest_transforms.copy()
    rest[:, :3, :3] = turn @ rest[:, :3, :3] @ turn.T
    rest[:, :3, 3] = rest[:, :3, 3] @ turn.T
    motion = logic.motion
    if motion is not None:
        turn_quat = Rotation.from_matrix(turn)
        flat = Rotation.from_quat(motion.rotations.reshape(-1, 4))
        rotations = (turn_quat * flat * turn_quat.inv()).as_quat().reshape(motion.rotations.shape)
        motion = Motion(frame_time=motion.frame_time, translations=motion.translations @ turn.T, rotations=rotations)
    return LogicSkeleton(
        joint_names=list(logic.joint_names),
        parents=logic.parents.copy(),
        rest_transforms=rest,
        is_end_site=logic.is_end_site.copy(),
        motion=motion,
        source=logic.source,
    )


_HEAD_NAME = re.compile(r"head", re.IGNORECASE)
_FOOT_NAME = re.compile(r"foot|ankle|toe", re.IGNORECASE)
# Frames of a long motion looked at to find its up axis: enough to average a gait cycle's sway out.
_UP_SAMPLE_FRAMES = 64


def detect_up_axis(logic: LogicSkeleton) -> str:
    """Which axis, Y or Z, the skeleton stands along, from its rest pose and its motion.

    The body's up direction is taken from the head over the feet: the first joint whose name holds
    ``head`` minus the mean of those naming a foot, ankle or toe (without such names: the axis of Y
    and Z along which the leaves, head and feet among them, spread most). It is measured in the rest
    pose and in up to 64 frames spread over the motion,
    each made a unit vector, and summed: a motion whose rest pose is lying but which plays standing
    (or the other way round) is read by its frames, as its frames are what plays. The larger of the
    sum's Y and Z parts names the axis; a body standing on its head along an axis still names that
    axis (the turn keeps the sign, as the file meant it).

    Args:
        logic: The skeleton (its motion, where it has one, is looked at too).

    Returns:
        ``"Y"`` or ``"Z"``; ``"Y"`` where nothing tells (fewer than two joints).
    """
    if logic.joint_count < 2:
        return "Y"
    names = logic.joint_names
    real = ~np.asarray(logic.is_end_site, dtype=bool)
    heads = [j for j, n in enumerate(names) if real[j] and _HEAD_NAME.search(n)]
    feet = [j for j, n in enumerate(names) if _FOOT_NAME.search(n)]
    poses = [world_positions(logic)]
    if logic.motion is not None and logic.motion.frame_count:
        count = logic.motion.frame_count
        frames = np.unique(np.linspace(0, count - 1, min(count, _UP_SAMPLE_FRAMES)).round().astype(int))
        world = world_from_local(_motion_locals(logic, frames), logic.parents)
        poses.extend(world[:, :, :3, 3])
    total = np.zeros(3)
    for points in poses:
        if heads and feet:
            up = points[heads[0]] - points[feet].mean(axis=0)
        else:
            leaves = np.setdiff1d(np.arange(logic.joint_count), logic.parents[logic.parents >= 0])
            spread = np.ptp(points[leaves], axis=0)
            axis = 1 if spread[1] >= spread[2] else 2
            up = np.zeros(3)
            up[axis] = np.ptp(points[leaves, axis])
        norm = np.linalg.norm(up)
        if norm > 0:
            total += up / norm
    return "Z" if abs(total[2]) > abs(total[1]) else "Y"


def _motion_locals(logic: LogicSkeleton, frames: np.ndarray) -> np.ndarray:
    """Local transforms (F, J, 4, 4) of the motion at ``frames``."""
    motion = logic.motion
    rotations = Rotation.from_quat(motion.rotations[frames].reshape(-1, 4)).as_matrix()
    local = np.tile(np.eye(4), (len(frames), logic.joint_count, 1, 1))
    local[:, :, :3, :3] = rotations.reshape(len(frames), logic.joint_count, 3, 3)
    local[:, :, :3, 3] = motion.translations[frames]
    return local


# --------------------------------------------------------------------------------------------- BVH


class _BvhJoint:
    """A joint while the hierarchy is being parsed."""

    __slots__ = ("channels", "channels_line", "is_end_site", "line", "name", "offset", "parent")

    def __init__(self, name: str, parent: int, line: int, is_end_site: bool):
        self.name = name
        self.parent = parent
        self.line = line
        self.is_end_site = is_end_site
        self.offset: np.ndarray | None = None
        self.channels: list[str] = []
        self.channels_line = 0


class _Tokens:
    """The hierarchy's tokens with their 1-based line numbers, read front to back."""

    def __init__(self, path: Path, lines: list[str], line_count: int, end_line: int):
        self.path = path
        self.items: list[tuple[str, int]] = []
        for number, line in enumerate(lines[:line_count], start=1):
            self.items.extend((token, number) for token in _TOKEN.findall(line))
        self.pos = 0
        # The line reported when the tokens run out (the MOTION line, or the file's last line).
        self.end_line = max(end_line, 1)

    def error(self, line: int, problem: str) -> InputError:
        return InputError(f"{self.path}:{line}: {problem}")

    def peek(self) -> tuple[str | None, int]:
        if self.pos < len(self.items):
            return self.items[self.pos]
        return None, self.end_line

    def take(self) -> tuple[str | None, int]:
        item = self.peek()
        self.pos += 1
        return item


def read_bvh(path: str | os.PathLike) -> LogicSkeleton:
    """Read a BVH file's hierarchy and motion.

    Args:
        path: The ``.bvh`` file (ASCII/UTF-8 text).

    Returns:
        A skeleton whose joints are in file order (parents before children), End Sites included as
        ``<parent>_end`` joints. ``rest_transforms`` [file units] translate by each OFFSET with
        identity rotation. ``motion`` holds translations (F, J, 3) [file units] and rotations
        (F, J, 4) (x, y, z, w) per frame, End Sites at their offset with identity rotation, and
        the file's ``Frame Time`` [s]; it is ``None`` for a file without frames.

    Raises:
        InputError: With the file and line number, if the file is missing, HIERARCHY or ROOT is
            missing, braces are unbalanced, a channel name is unknown or repeated, a CHANNELS count
            disagrees with the names listed, OFFSET is malformed, the file is truncated, the frame
            count disagrees with the data rows, a row has the wrong number of values, or a value is
            not a finite number.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such BVH file")
    try:
        text = path.read_text(encoding="utf-8-sig", errors="replace")
    except OSError as exc:
        raise InputError(f"{path}: cannot read the file ({exc})") from None
    lines = text.splitlines()
    motion_index = next(
        (i for i, line in enumerate(lines) if line.split()[:1] and line.split()[0].upper() == "MOTION"), None
    )
    if motion_index is None:
        tokens = _Tokens(path, lines, len(lines), len(lines))
    else:
        tokens = _Tokens(path, lines, motion_index, motion_index + 1)
    joints = _parse_hierarchy(tokens, has_motion=motion_index is not None)

    names = _unique_joint_names(path, joints)
    parents = np.array([j.parent for j in joints], dtype=np.int64)
    offsets = np.array([j.offset for j in joints], dtype=np.float64).reshape(-1, 3)
    rest = np.tile(np.eye(4), (len(joints), 1, 1))
    rest[:, :3, 3] = offsets
    is_end_site = np.array([j.is_end_site for j in joints], dtype=bool)

    motion = None
    if motion_index is not None:
        motion = _parse_motion(path, lines, motion_index, joints, offsets)
    return LogicSkeleton(
        joint_names=names,
        parents=parents,
        rest_transforms=rest,
        is_end_site=is_end_site,
        motion=motion,
        source=str(path),
    )


def _parse_hierarchy(tokens: _Tokens, *, has_motion: bool) -> list[_BvhJoint]:
    """Parse ``HIERARCHY ROOT name { ... }`` into joints in file order."""
    token, line = tokens.take()
    if token is None:
        raise tokens.error(line, "empty file: expected 'HIERARCHY' (is this a BVH file?)")
    if token.upper() != "HIERARCHY":
        raise tokens.error(line, f"expected 'HIERARCHY' at the start of a BVH file, found {token!r}")
    token, line = tokens.peek()
    if token is None or token.upper() != "ROOT":
        found = "the end of the hierarchy" if token is None else repr(token)
        raise tokens.error(line, f"expected 'ROOT <name>' after HIERARCHY, found {found}")
    tokens.take()

    joints: list[_BvhJoint] = []
    open_stack: list[int] = []  # indices of joints whose '{' is not closed yet
    _open_joint(tokens, joints, open_stack, keyword_line=line, parent=-1, is_end_site=False)
    while open_stack:
        token, line = tokens.take()
        current = joints[open_stack[-1]]
        if token is None:
            where = "'MOTION'" if has_motion else "the end of the file"
            raise tokens.error(
                line,
                f"unbalanced braces: reached {where} inside {_describe(current)} opened at line {current.line} "
                f"({len(open_stack)} '}}' missing; is the file truncated?)",
            )
        keyword = token.upper()
        if keyword == "OFFSET":
            if current.offset is not None:
                raise tokens.error(line, f"second OFFSET in {_describe(current)}")
            current.offset = _read_offset(tokens, line, current)
        elif keyword == "CHANNELS":
            if current.is_end_site:
                raise tokens.error(line, f"an End Site (under {joints[current.parent].name!r}) cannot have CHANNELS")
            if current.channels_line:
                raise tokens.error(line, f"second CHANNELS in {_describe(current)}")
            current.channels = _read_channels(tokens, line, current)
            current.channels_line = line
        elif keyword in ("JOINT", "END"):
            if current.is_end_site:
                raise tokens.error(
                    line, f"an End Site (under {joints[current.parent].name!r}) cannot have children; '}}' missing?"
                )
            if keyword == "END":
                site, site_line = tokens.take()
                if site is None or site.upper() != "SITE" or site_line != line:
                    raise tokens.error(line, f"expected 'End Site', found 'End {site or ''}'")
                while tokens.peek()[1] == line and tokens.peek()[0] not in (None, "{"):
                    tokens.take()  # some exporters name their End Sites; the name is not used
            _open_joint(
                tokens, joints, open_stack, keyword_line=line, parent=open_stack[-1], is_end_site=keyword == "END"
            )
        elif token == "}":
            if current.offset is None:
                raise tokens.error(line, f"{_describe(current)} (line {current.line}) has no OFFSET")
            open_stack.pop()
        elif keyword == "ROOT":
            raise tokens.error(line, f"'ROOT' inside {_describe(current)}: a '}}' is missing before it")
        else:
            raise tokens.error(
                line,
                f"unexpected {token!r} in {_describe(current)}; expected OFFSET, CHANNELS, JOINT, End Site or '}}'",
            )

    token, line = tokens.peek()
    if token == "}":
        raise tokens.error(line, "unbalanced braces: '}' without a matching '{'")
    if token is not None and token.upper() == "ROOT":
        raise tokens.error(line, "a second ROOT: rigwarp reads BVH files with one skeleton; split the file")
    if token is not None:
        raise tokens.error(line, f"expected 'MOTION' after the hierarchy, found {token!r}")
    return joints


def _describe(joint: _BvhJoint) -> str:
    return "an End Site" if joint.is_end_site else f"joint {joint.name!r}"


def _open_joint(
    tokens: _Tokens,
    joints: list[_BvhJoint],
    open_stack: list[int],
    *,
    keyword_line: int,
    parent: int,
    is_end_site: bool,
) -> None:
    """Read a joint's name (rest of the keyword's line; none for End Site) and its '{'."""
    name_parts = []
    while not is_end_site:
        token, line = tokens.peek()
        if token is None or line != keyword_line or token == "{":
            break
        name_parts.append(token)
        tokens.take()
    name = " ".join(name_parts)
    if not is_end_site and not name:
        raise tokens.error(keyword_line, "a ROOT or JOINT without a name")
    token, line = tokens.take()
    if token != "{":
        what = "End Site" if is_end_site else f"joint {name!r}"
        found = "the end of the hierarchy" if token is None else repr(token)
        raise tokens.error(line, f"unbalanced braces: expected '{{' after {what}, found {found}")
    joints.append(_BvhJoint(name, parent, keyword_line, is_end_site))
    open_stack.append(len(joints) - 1)


def _read_offset(tokens: _Tokens, line: int, joint: _BvhJoint) -> np.ndarray:
    values = []
    for _ in range(3):
        token, token_line = tokens.peek()
        if token is None or token.upper() in _KEYWORDS:
            raise tokens.error(line, f"OFFSET of {_describe(joint)} needs 3 numbers, found {len(values)}")
        tokens.take()
        value = _to_float(token)
        if value is None:
            raise tokens.error(token_line, f"OFFSET of {_describe(joint)}: {token!r} is not a finite number")
        values.append(value)
    token, token_line = tokens.peek()
    if token is not None and token.upper() not in _KEYWORDS and _to_float(token) is not None:
        raise tokens.error(token_line, f"OFFSET of {_describe(joint)} has more than 3 numbers")
    return np.array(values, dtype=np.float64)


def _read_channels(tokens: _Tokens, line: int, joint: _BvhJoint) -> list[str]:
    token, token_line = tokens.take()
    try:
        count = int(token) if token is not None else -1
    except ValueError:
        count = -1
    if count < 0 or count > len(BVH_CHANNELS):
        raise tokens.error(
            token_line, f"CHANNELS of {_describe(joint)} must start with a count from 0 to 6, found {token!r}"
        )
    channels: list[str] = []
    while True:
        token, token_line = tokens.peek()
        if token is None or token.upper() in _KEYWORDS:
            break
        name = _CHANNEL_BY_KEY.get(token.lower())
        if name is None:
            if len(channels) >= count:
                break  # let the caller report the stray token in context
            raise tokens.error(
                token_line,
                f"unknown channel name {token!r} in CHANNELS of {_describe(joint)}; "
                f"valid names: {', '.join(BVH_CHANNELS)}",
            )
        if name in channels:
            raise tokens.error(token_line, f"channel {name} listed twice in CHANNELS of {_describe(joint)}")
        channels.append(name)
        tokens.take()
    if len(channels) != count:
        raise tokens.error(
            line,
            f"channel count mismatch: CHANNELS of {_describe(joint)} says {count} but lists {len(channels)} "
            f"({' '.join(channels) or 'none'})",
        )
    return channels


def _to_float(token: str) -> float | None:
    try:
        value = float(token)
    except ValueError:
        return None
    return value if math.isfinite(value) else None


def _unique_joint_names(path: Path, joints: list[_BvhJoint]) -> list[str]:
    """Final names: duplicates of real joints get ``_2``, ``_3``...; End Sites ``<parent>_end``."""
    names: list[str | None] = [None] * len(joints)
    taken: set[str] = set()
    for i, joint in enumerate(joints):
        if joint.is_end_site:
            continue
        name = _free_name(joint.name, taken)
        if name != joint.name:
            warnings.warn(f"{path}:{joint.line}: duplicate joint name {joint.name!r} renamed to {name!r}", stacklevel=3)
        names[i] = name
        taken.add(name)
    reserved = set(taken)
    for i, joint in enumerate(joints):
        if joint.is_end_site:
            name = _free_name(f"{names[joint.parent]}_end", taken | reserved)
            names[i] = name
            taken.add(name)
    return [str(n) for n in names]


def _free_name(name: str, taken: set[str]) -> str:
    if name not in taken:
        return name
    k = 2
    while f"{name}_{k}" in taken:
        k += 1
    return f"{name}_{k}"


def _parse_motion(
    path: Path, lines: list[str], motion_index: int, joints: list[_BvhJoint], offsets: np.ndarray
) -> Motion | None:
    """Parse ``MOTION / Frames: N / Frame Time: t / rows``; ``None`` for zero frames."""
    motion_tokens = lines[motion_index].split()
    if len(motion_tokens) > 1:
        raise InputError(f"{path}:{motion_index + 1}: unexpected {motion_tokens[1]!r} after 'MOTION'")
    cursor = motion_index + 1

    def header(pattern: re.Pattern, label: str) -> tuple[str, int]:
        nonlocal cursor
        while cursor < len(lines) and not lines[cursor].strip():
            cursor += 1
        if cursor >= len(lines):
            raise InputError(
                f"{path}:{len(lines)}: file ended before the '{label}' line of the MOTION section (truncated?)"
            )
        match = pattern.match(lines[cursor])
        if match is None:
            raise InputError(
                f"{path}:{cursor + 1}: expected '{label} ...' in the MOTION section, found {lines[cursor].strip()!r}"
            )
        cursor += 1
        return match.group(1), cursor

    frames_text, frames_line = header(_FRAMES_LINE, "Frames:")
    try:
        frame_count = int(frames_text)
    except ValueError:
        frame_count = -1
    if frame_count < 0:
        raise InputError(f"{path}:{frames_line}: 'Frames:' needs a non-negative integer, found {frames_text!r}")
    time_text, time_line = header(_FRAME_TIME_LINE, "Frame Time:")
    frame_time = _to_float(time_text)
    if frame_time is None or frame_time <= 0:
        raise InputError(f"{path}:{time_line}: 'Frame Time:' needs a positive number of seconds, found {time_text!r}")

    row_lines: list[int] = []
    rows: list[list[str]] = []
    for number, line in enumerate(lines[cursor:], start=cursor + 1):
        values = line.split()
        if values:
            row_lines.append(number)
            rows.append(values)
    channel_count = sum(len(j.channels) for j in joints)
    if channel_count == 0 and not rows:
        rows = [[] for _ in range(frame_count)]  # frames of a skeleton without channels are blank lines
        row_lines = [0] * frame_count
    if len(rows) != frame_count:
        fewer = len(rows) < frame_count
        raise InputError(
            f"{path}:{frames_line}: 'Frames: {frame_count}' but the file has {len(rows)} data rows"
            + (" (truncated?)" if fewer else "; fix the Frames line or remove the extra rows")
        )
    if frame_count == 0:
        return None

    counts = np.fromiter(map(len, rows), dtype=np.int64, count=len(rows))
    bad_rows = np.flatnonzero(counts != channel_count)
    if bad_rows.size:
        r = int(bad_rows[0])
        raise InputError(
            f"{path}:{row_lines[r]}: frame {r} has {counts[r]} values, expected {channel_count} "
            f"(the number of channels in the hierarchy)"
        )
    try:
        data = np.array(rows, dtype=np.float64).reshape(frame_count, channel_count)
    except ValueError:
        data = None
    if data is None or not np.all(np.isfinite(data)):
        for r, values in enumerate(rows):
            for token in values:
                if _to_float(token) is None:
                    raise InputError(f"{path}:{row_lines[r]}: frame {r}: {token!r} is not a finite number")
        raise InputError(f"{path}: the MOTION data could not be read as numbers")  # pragma: no cover
    translations, rotations = _channels_to_transforms(data, joints, offsets)
    return Motion(frame_time=float(frame_time), translations=translations, rotations=rotations)


def _channels_to_transforms(
    data: np.ndarray, joints: list[_BvhJoint], offsets: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Turn channel values (F, C) into local translations (F, J, 3) and quaternions (F, J, 4)."""
    frame_count = data.shape[0]
    joint_count = len(joints)
    translations = np.broadcast_to(offsets, (frame_count, joint_count, 3)).copy()
    rotations = np.zeros((frame_count, joint_count, 4))
    rotations[..., 3] = 1.0
    by_order: dict[str, tuple[list[int], list[list[int]]]] = {}
    column = 0
    for j, joint in enumerate(joints):
        rotation_axes, rotation_columns = "", []
        for name in joint.channels:
            axis = "XYZ".index(name[0])
            if name.endswith("position"):
                translations[:, j, axis] += data[:, column]
            else:
                rotation_axes += name[0]
                rotation_columns.append(column)
            column += 1
        if rotation_axes:
            group = by_order.setdefault(rotation_axes, ([], []))
            group[0].append(j)
            group[1].append(rotation_columns)
    for axes, (joint_ids, columns) in by_order.items():
        half_angles = np.radians(data[:, np.array(columns)]) * 0.5  # (F, Jg, k), in channel order
        # Intrinsic product R = R_c1 @ R_c2 @ R_c3 (BVH's convention; scipy from_euler with uppercase
        # axes), composed as quaternions because from_euler is ~20x slower on long files.
        quats = None
        for k, axis in enumerate(axes):
            axis_quats = np.zeros((*half_angles.shape[:2], 4))
            axis_quats[..., "XYZ".index(axis)] = np.sin(half_angles[..., k])
            axis_quats[..., 3] = np.cos(half_angles[..., k])
            quats = axis_quats if quats is None else _quat_multiply(quats, axis_quats)
        rotations[:, joint_ids] = quats
    return translations, rotations


def _quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of (x, y, z, w) quaternions, broadcast over leading axes: the rotation a then-in-frame b."""
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )


# --------------------------------------------------------------------------------------------- USD


def read_usd_skeleton(path: str | os.PathLike, *, skeleton_path: str | None = None) -> LogicSkeleton:
    """Read a ``UsdSkel.Skeleton`` and the animation bound to it.

    Joint names are the last element of each joint path token (made unique with ``_2``... where
    two paths end alike); parents come from the path tokens (``UsdSkel.Topology``). Rest transforms
    are the skeleton's ``restTransforms``, or where those are absent the local transforms derived
    from ``bindTransforms`` (``inv(parent world) @ world``). Motion is sampled through
    ``UsdSkel.Cache``/``SkeletonQuery`` at every integer time code of the stage's start/end range
    (the animation's own time samples where the stage declares no range); joint scales are dropped.

    Args:
        path: A ``.usd``, ``.usda``, ``.usdc`` or ``.usdz`` file.
        skeleton_path: Prim path of the skeleton; default: the first Skeleton found on the stage.

    Returns:
        The skeleton in stage units, transforms in column-vector convention, no End Sites, and
        ``motion`` with ``frame_time = 1 / timeCodesPerSecond`` (``None`` where no animation is bound).

    Raises:
        InputError: If the stage cannot be opened, has no (such) Skeleton, the joints are invalid,
            or neither rest nor bind transforms match the joints.
    """
    from pxr import Tf  # USD is imported only where a USD file is read

    from .mesh_io import _usd_error_text, open_usd_stage

    path = Path(path)
    stage = open_usd_stage(path)
    try:
        return _read_usd_skeleton(path, stage, skeleton_path)
    except Tf.ErrorException as exc:  # a corrupt value in a crate file fails only when it is read
        raise InputError(f"{path}: cannot read the USD skeleton: {_usd_error_text(exc)}") from None


def _read_usd_skeleton(path: Path, stage, skeleton_path: str | None) -> LogicSkeleton:
    from pxr import Sdf, Usd, UsdSkel, Vt

    skeletons = [p for p in stage.Traverse() if p.IsA(UsdSkel.Skeleton)]
    if skeleton_path is not None:
        prim = stage.GetPrimAtPath(Sdf.Path(skeleton_path)) if Sdf.Path.IsValidPathString(skeleton_path) else None
        if not prim or not prim.IsA(UsdSkel.Skeleton):
            listed = ", ".join(str(p.GetPath()) for p in skeletons) or "none"
            raise InputError(f"{path}: no UsdSkel.Skeleton at {skeleton_path!r}; skeletons on the stage: {listed}")
    elif skeletons:
        prim = skeletons[0]
    else:
        raise InputError(f"{path}: the stage has no UsdSkel.Skeleton prim")
    skel = UsdSkel.Skeleton(prim)
    where = f"{path}: skeleton {prim.GetPath()}"

    joint_tokens = _usd_typed(skel.GetJointsAttr(), Vt.TokenArray, where) or []
    if not joint_tokens:
        raise InputError(f"{where} has no joints")
    topology = UsdSkel.Topology(joint_tokens)
    valid, reason = topology.Validate()
    if not valid:
        raise InputError(f"{where}: invalid joint paths ({reason})")
    parents = np.array(topology.GetParentIndices(), dtype=np.int64)
    if np.any(parents >= np.arange(len(parents))):
        raise InputError(f"{where}: joints must list parents before children")
    taken: set[str] = set()
    names = []
    for token in joint_tokens:
        name = _free_name(Sdf.Path(str(token)).name, taken)
        taken.add(name)
        names.append(name)

    joint_count = len(joint_tokens)
    rest_attr = _usd_typed(skel.GetRestTransformsAttr(), Vt.Matrix4dArray, where)
    if rest_attr is not None and len(rest_attr) == joint_count:
        rest = _gf_to_column(rest_attr)
    else:
        bind_attr = _usd_typed(skel.GetBindTransformsAttr(), Vt.Matrix4dArray, where)
        if bind_attr is None or len(bind_attr) != joint_count:
            raise InputError(
                f"{where}: neither restTransforms nor bindTransforms has one matrix per joint ({joint_count})"
            )
        bind = _gf_to_column(bind_attr)
        if not (np.abs(np.linalg.det(bind)) > 1e-12).all():  # the whole 4x4: its last row may be anything
            raise InputError(f"{where}: a bind transform is singular (or not finite); no rest pose follows from it")
        rest = local_from_world(bind, parents)
    if not np.isfinite(rest).all():
        raise InputError(f"{where}: a rest or bind transform is not finite")

    motion = None
    skel_query = UsdSkel.Cache().GetSkelQuery(skel)
    anim_query = skel_query.GetAnimQuery() if skel_query else None
    if anim_query:
        if stage.HasAuthoredTimeCodeRange():
            start, end = stage.GetStartTimeCode(), stage.GetEndTimeCode()
            if not (math.isfinite(start) and math.isfinite(end) and end - start < _USD_MAX_FRAMES):
                raise InputError(
                    f"{path}: the stage's time codes {start:g}..{end:g} are not finite or span more than "
                    f"{_USD_MAX_FRAMES} frames (taken for a broken range)"
                )
            times = [Usd.TimeCode(float(t)) for t in range(math.floor(start), math.floor(end) + 1)]
            times = times or [Usd.TimeCode(start)]  # an end before the start: the one time code given
        else:
            samples = list(anim_query.GetJointTransformTimeSamples())
            times = [Usd.TimeCode(float(t)) for t in samples] or [Usd.TimeCode.Default()]
        locals_ = np.stack([_gf_to_column(skel_query.ComputeJointLocalTransforms(t)) for t in times])
        if locals_.shape[1] != joint_count or not np.isfinite(locals_).all():
            raise InputError(f"{where}: the bound animation gives non-finite or missing joint transforms")
        translations, linear, _ = decompose(locals_)  # the scale is dropped
        determinants = np.linalg.det(linear)
        if not (determinants > 1e-9).all():  # a zero or mirroring scale leaves no rotation to read
            frame, joint = np.argwhere(~(determinants > 1e-9))[0]
            raise InputError(
                f"{where}: joint {names[joint]!r} has a zero or mirroring scale at time {times[frame].GetValue():g}; "
                "rigwarp reads rotations and cannot take one from it"
            )
        rotations = quaternions(linear)
        motion = Motion(
            frame_time=1.0 / float(stage.GetTimeCodesPerSecond()), translations=translations, rotations=rotations
        )
    return LogicSkeleton(
        joint_names=names,
        parents=parents,
        rest_transforms=rest,
        is_end_site=np.zeros(joint_count, dtype=bool),
        motion=motion,
        source=str(path),
    )


# The most frames read from a stage's time range: 9.6 hours at 30 per second, as glTF's bound below; a
# larger range is a broken endTimeCode (1e30), whose per-frame sampling would never end.
_USD_MAX_FRAMES = 1_000_000


def _usd_typed(attribute, kind, where: str):
    """An attribute's default value, ``None`` where unauthored; an InputError where it is not a ``kind``
    (a layer may give the attribute another type name, even an unknown one)."""
    value = attribute.Get()
    if value is not None and not isinstance(value, kind):
        raise InputError(f"{where}: {attribute.GetName()} has type {attribute.GetTypeName()}, not {kind.__name__}")
    return value


def _gf_to_column(matrices) -> np.ndarray:
    """Gf row-vector matrices (a VtMatrix4dArray) -> (J, 4, 4) float64 column-vector matrices."""
    return np.array(matrices, dtype=np.float64).reshape(-1, 4, 4).transpose(0, 2, 1).copy()


# -------------------------------------------------------------------------------------------- glTF

# Keyframes of a glTF animation are resampled at the rate of its shortest key interval, at most this
# many per second (the Motion's frames are evenly spaced; 120 covers motion capture rates).
_GLTF_MAX_RATE = 120.0
# 2.3 hours at that rate. A longer span is a broken time accessor (keys of 1e30 s): its frames x joints
# x 7 float64 arrays would exhaust the memory before anything could be said about them.
_GLTF_MAX_FRAMES = 1_000_000
_GLTF_COMPONENTS = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
_GLTF_WIDTHS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}


def read_gltf_skeleton(path: str | os.PathLike, *, animation: str | int | None = None) -> LogicSkeleton:
    """Read a glTF / GLB file's first skin as a logic skeleton, with one of its animations.

    Joints are the skin's ``joints`` (node names, made unique with ``_2``...), reordered parents
    before children where the file lists them otherwise; a joint's parent is its nearest ancestor node
    that is a joint of the skin. The rest pose is the bind pose: joint ``j``'s world rest transform is
    ``P @ inv(inverseBindMatrices[j])`` (identity matrices where the skin has none), ``P`` the world
    transform of the nodes above the skeleton (CesiumMan's Z-up -> Y-up root matrix), so that rest
    positions are the skin's joint world positions in the scene. Motion: the animation's translation
    and rotation channels on the joints, sampled every ``1/rate`` s from its first to its last key
    (``rate`` the inverse of the shortest key interval, at most 120 per second), LINEAR and STEP as
    the spec says, CUBICSPLINE through its key values (tangents dropped); joints and paths without a
    channel keep the node's own translation and rotation. Scales are dropped.

    Args:
        path: A ``.gltf`` (buffers beside it or embedded as data URIs) or ``.glb`` file.
        animation: Name or index of the animation; ``None``: the first, where there is one.

    Returns:
        The skeleton in the file's units (Y up), no End Sites, ``motion`` ``None`` where the file has
        no animation moving the skin's joints.

    Raises:
        InputError: Naming the file, if it cannot be parsed, has no skin, a joint or accessor index
            is out of range, a buffer is missing or too short, the inverse bind matrices do not match
            the joints, or the animation asked for does not exist.
    """
    from .mesh_io import _Unexpected

    path = Path(path)
    try:
        return _read_gltf_skeleton(path, animation)
    except InputError as exc:
        if str(path) in str(exc):
            raise
        raise InputError(f"{path}: {exc}") from None  # helpers below the reader do not know the file
    except _Unexpected:
        raise InputError(f"{path}: not a glTF file (no JSON object, or a GLB without a JSON chunk)") from None
    except (
        KeyError,
        IndexError,
        TypeError,
        ValueError,
        AttributeError,
        OSError,
        OverflowError,
        RecursionError,
        MemoryError,
    ) as exc:
        # Malformed JSON and bad indices raise plain Python errors; the user gets one line naming the file.
        detail = " ".join(f"{type(exc).__name__}: {exc}".split())[:300]
        raise InputError(f"{path}: cannot read the glTF skeleton ({detail})") from None


def _read_gltf_skeleton(path: Path, animation: str | int | None) -> LogicSkeleton:
    from .mesh_io import _gltf_json

    if not path.is_file():
        raise InputError(f"{path}: no such glTF file")
    # The plain JSON reader the mesh reader uses: pygltflib's typed load takes 50 ms for a small file
    # and ~35 s for a large animation library (dataclass decoding), and fails on bad GLB chunks with
    # struct errors; attribute access and defaults (None for absent keys) are the same.
    gltf, blob = _gltf_json(path)
    buffers = _GltfBuffers(path, gltf, blob)
    if not gltf.skins:
        raise InputError(f"{path}: the file has no skin (a glTF skeleton is the joints of a skin)")
    skin = gltf.skins[0]
    nodes = gltf.nodes
    joint_nodes = [int(n) for n in skin.joints or []]
    if not joint_nodes:
        raise InputError(f"{path}: skin 0 has no joints")
    if any(not 0 <= n < len(nodes) for n in joint_nodes) or len(set(joint_nodes)) != len(joint_nodes):
        raise InputError(f"{path}: skin 0 lists a joint node that is out of range or repeated")
    node_parent = {int(c): i for i, node in enumerate(nodes) for c in (node.children or [])}
    if any(not 0 <= c < len(nodes) for c in node_parent):
        raise InputError(f"{path}: a node lists a child that is out of range")
    joint_nodes, parents, order = _gltf_joint_hierarchy(path, joint_nodes, node_parent)
    local_nodes = np.array([_gltf_node_matrix(node) for node in nodes])
    above = _gltf_above_roots(path, joint_nodes, parents, node_parent, local_nodes)
    joint_count = len(joint_nodes)
    inverse_bind = _gltf_inverse_bind(path, buffers, skin, joint_count, order)
    bind = np.linalg.inv(inverse_bind)
    roots = np.flatnonzero(parents < 0)
    root_of = np.empty(joint_count, dtype=np.int64)
    for j in range(joint_count):
        root_of[j] = j if parents[j] < 0 else root_of[parents[j]]
    bind = np.array([above[int(root_of[j])] for j in range(joint_count)]) @ bind
    translations, linear, _ = decompose(bind)
    rest = local_from_world(_rigid(linear, translations), parents)

    names, taken = [], set()
    for k, n in enumerate(joint_nodes):
        name = _free_name(str(nodes[n].name or f"joint{k}"), taken)
        taken.add(name)
        names.append(name)
    motion = _gltf_motion(path, gltf, buffers, animation, joint_nodes, parents, local_nodes, above, roots)
    return LogicSkeleton(
        joint_names=names,
        parents=parents,
        rest_transforms=rest,
        is_end_site=np.zeros(joint_count, dtype=bool),
        motion=motion,
        source=str(path),
    )


def _gltf_joint_hierarchy(
    path: Path, joint_nodes: list[int], node_parent: dict[int, int]
) -> tuple[list[int], np.ndarray, list[int]]:
    """Skin joints parents first: their node ids, parents (J,) (root -1) and the order taken from the skin's list."""
    is_joint = {n: k for k, n in enumerate(joint_nodes)}

    def joint_parent(node: int) -> int:
        seen = set()
        node = node_parent.get(node, -1)
        while node >= 0 and node not in is_joint:
            if node in seen:
                raise InputError(f"{path}: the node hierarchy has a cycle")
            seen.add(node)
            node = node_parent.get(node, -1)
        return node

    parent_node = [joint_parent(n) for n in joint_nodes]
    order = _parents_first([is_joint.get(p, -1) for p in parent_node])
    joint_nodes = [joint_nodes[k] for k in order]
    is_joint = {n: k for k, n in enumerate(joint_nodes)}
    parents = np.array([is_joint[p] if p >= 0 else -1 for p in (parent_node[k] for k in order)], dtype=np.int64)
    return joint_nodes, parents, order


def _gltf_above_roots(
    path: Path, joint_nodes: list[int], parents: np.ndarray, node_parent: dict[int, int], local_nodes: np.ndarray
) -> dict[int, np.ndarray]:
    """Root joint -> world transform (4,4) of the nodes above it (identity where it has none)."""
    above = {}  # world transform of the nodes above each root joint

    def world_of(node: int) -> np.ndarray:
        world, seen = np.eye(4), set()
        while node >= 0:
            if node in seen:
                raise InputError(f"{path}: the node hierarchy has a cycle")
            seen.add(node)
            world = local_nodes[node] @ world
            node = node_parent.get(node, -1)
        return world

    for k in np.flatnonzero(parents < 0):
        above[int(k)] = world_of(node_parent.get(joint_nodes[k], -1))
    return above


def _gltf_inverse_bind(path: Path, buffers: _GltfBuffers, skin, joint_count: int, order: list[int]) -> np.ndarray:
    """The skin's inverse bind matrices (J,4,4), column-vector form, in ``order``; identity where the skin has none."""
    if skin.inverseBindMatrices is not None:
        inverse_bind = buffers.accessor(skin.inverseBindMatrices).astype(np.float64)
        if inverse_bind.shape != (joint_count, 16):
            raise InputError(
                f"{path}: skin 0's inverseBindMatrices hold {inverse_bind.shape[0]} MAT4, expected {joint_count}"
            )
        inverse_bind = inverse_bind.reshape(-1, 4, 4).transpose(0, 2, 1)[order]  # glTF stores column-major
    else:
        inverse_bind = np.tile(np.eye(4), (joint_count, 1, 1))
    if not np.all(np.isfinite(inverse_bind)) or np.any(np.abs(np.linalg.det(inverse_bind[:, :3, :3])) < 1e-12):
        raise InputError(f"{path}: skin 0 has a singular or non-finite inverse bind matrix")
    return inverse_bind


def _parents_first(parents: list[int]) -> list[int]:
    """An order of the indices 0..J-1 with each parent before its children (stable by depth, then index)."""
    depth = [0] * len(parents)
    for j in range(len(parents)):
        k, d = j, 0
        while parents[k] >= 0:
            k, d = parents[k], d + 1
            if d > len(parents):
                raise InputError("the skin's joints form a cycle")
        depth[j] = d
    if all(parents[j] < j for j in range(len(parents))):
        return list(range(len(parents)))  # already parents first: keep the file's order
    return sorted(range(len(parents)), key=lambda j: (depth[j], j))


def _rigid(rotations: np.ndarray, translations: np.ndarray) -> np.ndarray:
    out = np.tile(np.eye(4), (len(rotations), 1, 1))
    out[:, :3, :3] = rotations
    out[:, :3, 3] = translations
    return out


def _gltf_node_matrix(node) -> np.ndarray:
    """A node's local transform (4, 4), column vectors, from ``matrix`` or its TRS."""
    if node.matrix is not None:
        matrix = np.asarray(node.matrix, dtype=np.float64)
        if matrix.shape != (16,):
            raise ValueError(f"node {node.name!r}: matrix needs 16 numbers, got {matrix.size}")
        return matrix.reshape(4, 4).T  # column-major in the file
    local = np.eye(4)
    rotation = np.asarray(node.rotation if node.rotation is not None else [0, 0, 0, 1], dtype=np.float64)
    norm = np.linalg.norm(rotation)
    local[:3, :3] = Rotation.from_quat(rotation / norm if norm > 0 else [0, 0, 0, 1]).as_matrix()
    local[:3, :3] *= np.asarray(node.scale if node.scale is not None else [1, 1, 1], dtype=np.float64)
    local[:3, 3] = node.translation if node.translation is not None else [0, 0, 0]
    return local


class _GltfBuffers:
    """The file's buffers (GLB chunk, files beside it, data URIs), read when an accessor needs them."""

    def __init__(self, path: Path, gltf, blob: bytes | None):
        self.path, self.gltf, self.blob, self.data = path, gltf, blob, {}

    def buffer(self, index: int) -> bytes:
        if index not in self.data:
            spec = self.gltf.buffers[index]
            if spec.uri is None:
                blob = self.blob
                if blob is None:
                    raise InputError(f"{self.path}: buffer {index} has no uri and the file no binary chunk")
                self.data[index] = bytes(blob)
            elif spec.uri.startswith("data:"):
                import base64

                self.data[index] = base64.b64decode(spec.uri.split(",", 1)[1])
            else:
                from urllib.parse import unquote

                file = self.path.parent / unquote(spec.uri)
                if not file.is_file():
                    raise InputError(f"{self.path}: buffer file {spec.uri!r} is missing (looked for {file})")
                self.data[index] = file.read_bytes()
        return self.data[index]

    def accessor(self, index: int) -> np.ndarray:
        """Accessor ``index`` as (count, components) in its stored dtype; normalised integers as floats."""
        spec = self.gltf.accessors[index]
        dtype = np.dtype(_GLTF_COMPONENTS[spec.componentType]).newbyteorder("<")
        width = _GLTF_WIDTHS[spec.type]
        count = int(spec.count)
        if spec.sparse is not None or spec.bufferView is None:
            raise InputError(f"{self.path}: accessor {index} is sparse or has no bufferView; not supported here")
        view = self.gltf.bufferViews[spec.bufferView]
        data = self.buffer(view.buffer)
        element = dtype.itemsize * width
        stride = view.byteStride or element
        start = (view.byteOffset or 0) + (spec.byteOffset or 0)
        end = start + stride * (count - 1) + element if count else start
        if count < 0 or start < 0 or end > len(data) or end > (view.byteOffset or 0) + view.byteLength:
            raise InputError(f"{self.path}: accessor {index} reaches past the end of its buffer (truncated file?)")
        raw = np.frombuffer(data, dtype=np.uint8, count=end - start, offset=start)
        rows = np.lib.stride_tricks.as_strided(raw, shape=(count, element), strides=(stride, 1))
        values = np.ascontiguousarray(rows).view(dtype).reshape(count, width)
        if spec.normalized and np.issubdtype(dtype, np.integer):
            return np.maximum(values.astype(np.float64) / np.iinfo(dtype).max, -1.0)
        return values


def _gltf_motion(path, gltf, buffers, animation, joint_nodes, parents, local_nodes, above, roots) -> Motion | None:
    """The chosen animation's joint channels, resampled evenly; ``None`` where none moves a joint."""
    animations = gltf.animations or []
    if animation is None:
        if not animations:
            return None
        chosen = animations[0]
    elif isinstance(animation, int) and not isinstance(animation, bool):
        if not 0 <= animation < len(animations):
            raise InputError(f"{path}: animation {animation} asked for, the file has {len(animations)}")
        chosen = animations[animation]
    else:
        found = [a for a in animations if a.name == str(animation)]
        if not found:
            listed = ", ".join(repr(a.name) for a in animations) or "none"
            raise InputError(f"{path}: no animation named {animation!r}; animations: {listed}")
        chosen = found[0]
    is_joint = {n: k for k, n in enumerate(joint_nodes)}
    tracks = []  # (joint, path, times, values, interpolation)
    for channel in chosen.channels or []:
        node, what = channel.target.node, channel.target.path
        if node not in is_joint or what not in ("translation", "rotation"):
            continue  # scale, morph weights and nodes outside the skin do not move the logic skeleton
        sampler = chosen.samplers[channel.sampler]
        times = buffers.accessor(sampler.input).astype(np.float64).reshape(-1)
        values = buffers.accessor(sampler.output).astype(np.float64)
        interpolation = (sampler.interpolation or "LINEAR").upper()
        if interpolation == "CUBICSPLINE":
            values = values[1::3]  # (in-tangent, value, out-tangent) per key
        if len(times) == 0 or len(values) != len(times) or not np.all(np.isfinite(times)):
            raise InputError(f"{path}: animation channel on node {node} ({what}) has mismatched keys and values")
        if np.any(np.diff(times) < 0):
            raise InputError(f"{path}: animation channel on node {node} ({what}) has keys out of time order")
        tracks.append((is_joint[node], what, times, values, interpolation))
    if not tracks:
        return None
    all_times = np.unique(np.concatenate([t[2] for t in tracks]))
    start, end = float(all_times[0]), float(all_times[-1])
    steps = np.diff(all_times)
    step = float(steps[steps > 1e-6].min()) if np.any(steps > 1e-6) else 1.0 / 30.0
    step = max(step, 1.0 / _GLTF_MAX_RATE)
    frame_count = round((end - start) / step) + 1
    if frame_count > _GLTF_MAX_FRAMES:
        raise InputError(
            f"{path}: the animation's keys span {end - start:g} s, {frame_count} frames at {1 / step:g} per second; "
            f"more than {_GLTF_MAX_FRAMES} is taken for a broken time accessor"
        )
    times = start + step * np.arange(frame_count)

    joint_count = len(joint_nodes)
    translations = np.broadcast_to(local_nodes[joint_nodes][:, :3, 3], (frame_count, joint_count, 3)).copy()
    base = local_nodes[joint_nodes][:, :3, :3]
    base = base / np.linalg.norm(base, axis=1, keepdims=True)
    rotations = np.broadcast_to(Rotation.from_matrix(base).as_quat(), (frame_count, joint_count, 4)).copy()
    for joint, what, key_times, values, interpolation in tracks:
        if what == "translation":
            translations[:, joint] = _sample_linear(key_times, values[:, :3], times, interpolation == "STEP")
        else:
            rotations[:, joint] = _sample_quaternions(key_times, values[:, :4], times, interpolation == "STEP")
    for r in roots:  # the nodes above the skeleton (an up-axis matrix) are part of the roots' motion
        local = np.tile(np.eye(4), (frame_count, 1, 1))
        local[:, :3, :3] = Rotation.from_quat(rotations[:, r]).as_matrix()
        local[:, :3, 3] = translations[:, r]
        world = above[int(r)] @ local
        moved, linear, _ = decompose(world)
        translations[:, r] = moved
        rotations[:, r] = quaternions(linear)
    return Motion(frame_time=step, translations=translations, rotations=rotations)


def _sample_linear(key_times: np.ndarray, values: np.ndarray, times: np.ndarray, step: bool) -> np.ndarray:
    if step:
        index = np.clip(np.searchsorted(key_times, times, side="right") - 1, 0, len(key_times) - 1)
        return values[index]
    return np.stack([np.interp(times, key_times, values[:, c]) for c in range(values.shape[1])], axis=1)


def _sample_quaternions(key_times: np.ndarray, values: np.ndarray, times: np.ndarray, step: bool) -> np.ndarray:
    norms = np.linalg.norm(values, axis=1, keepdims=True)
    if np.any(norms < 1e-12):
        raise InputError("an animation rotation key is a zero quaternion")
    values = values / norms
    if step or len(key_times) == 1:
        return _sample_linear(key_times, values, times, True)
    from scipy.spatial.transform import Slerp

    clipped = np.clip(times, key_times[0], key_times[-1])
    keep = np.concatenate([[True], np.diff(key_times) > 0])  # Slerp needs increasing times
    return Slerp(key_times[keep], Rotation.from_quat(values[keep]))(clipped).as_quat()


# ------------------------------------------------------------------------------ forward kinematics


def local_transforms(logic: LogicSkeleton, frame: int | None = None) -> np.ndarray:
    """Local transform of every joint relative to its parent, shape (J, 4, 4), column-vector.

    Args:
        logic: The skeleton.
        frame: A motion frame index (negative counts from the end), or ``None`` for the rest pose.

    Raises:
        InputError: If a frame is asked for and the skeleton has no motion, or it is out of range.
    """
    if frame is None:
        return logic.rest_transforms.copy()
    motion = logic.motion
    if motion is None:
        raise InputError(f"{logic.source or 'skeleton'}: frame {frame} asked for but the skeleton has no motion")
    if not -motion.frame_count <= frame < motion.frame_count:
        raise InputError(f"frame {frame} is out of range: the motion has {motion.frame_count} frames")
    local = np.tile(np.eye(4), (logic.joint_count, 1, 1))
    local[:, :3, :3] = Rotation.from_quat(motion.rotations[frame]).as_matrix()
    local[:, :3, 3] = motion.translations[frame]
    return local


def world_transforms(logic: LogicSkeleton, frame: int | None = None) -> np.ndarray:
    """World transform of every joint (forward kinematics), shape (J, 4, 4), column-vector.

    ``world[j] = world[parent[j]] @ local[j]``, the root's world transform being its local one.

    Args:
        logic: The skeleton (parents before children).
        frame: A motion frame index, or ``None`` for the rest pose.
    """
    return world_from_local(local_transforms(logic, frame), logic.parents)


def world_positions(logic: LogicSkeleton, frame: int | None = None) -> np.ndarray:
    """World position [file units] of every joint, shape (J, 3), in the rest pose or a motion frame.

    Args:
        logic: The skeleton.
        frame: A motion frame index, or ``None`` for the rest pose.

    Raises:
        InputError: If a frame is asked for and the skeleton has no motion, or it is out of range.
    """
    return world_transforms(logic, frame)[:, :3, 3].copy()
