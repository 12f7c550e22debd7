"""Reading logic skeletons (joint hierarchy + rest pose + motion) from BVH and USD files.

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
    "load_skeleton",
    "local_transforms",
    "read_bvh",
    "read_usd_skeleton",
    "world_positions",
    "world_transforms",
]

BVH_CHANNELS = ("Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation")
_USD_SUFFIXES = (".usd", ".usda", ".usdc", ".usdz")
SKELETON_SUFFIXES = (".bvh", *_USD_SUFFIXES)

_CHANNEL_BY_KEY = {name.lower(): name for name in BVH_CHANNELS}
_KEYWORDS = {"HIERARCHY", "ROOT", "JOINT", "END", "OFFSET", "CHANNELS", "MOTION", "{", "}"}
_TOKEN = re.compile(r"[{}]|[^\s{}]+")
_FRAMES_LINE = re.compile(r"^\s*frames\s*:?\s*(.*?)\s*$", re.IGNORECASE)
_FRAME_TIME_LINE = re.compile(r"^\s*frame\s*time\s*:?\s*(.*?)\s*$", re.IGNORECASE)


def load_skeleton(path: str | os.PathLike, *, skeleton_path: str | None = None) -> LogicSkeleton:
    """Read a logic skeleton from a BVH or USD file, chosen by the file's suffix.

    Args:
        path: A ``.bvh``, ``.usd``, ``.usda``, ``.usdc`` or ``.usdz`` file.
        skeleton_path: USD only: prim path of the ``UsdSkel.Skeleton`` to read (default: the first).

    Returns:
        The skeleton in the file's units; see :func:`read_bvh` and :func:`read_usd_skeleton`.

    Raises:
        InputError: If the file is missing, has an unknown suffix, or cannot be read as a skeleton.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such skeleton file")
    suffix = path.suffix.lower()
    if suffix == ".bvh":
        if skeleton_path is not None:
            raise InputError(f"{path}: skeleton_path={skeleton_path!r} applies to USD files only, not BVH")
        return read_bvh(path)
    if suffix in _USD_SUFFIXES:
        return read_usd_skeleton(path, skeleton_path=skeleton_path)
    raise InputError(
        f"{path}: unknown skeleton format {suffix or '(no suffix)'!r}; use one of {', '.join(SKELETON_SUFFIXES)}"
    )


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
    from pxr import Sdf, Usd, UsdSkel  # USD is imported only where a USD file is read

    from .mesh_io import open_usd_stage

    path = Path(path)
    stage = open_usd_stage(path)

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

    joint_tokens = list(skel.GetJointsAttr().Get() or [])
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
    rest_attr = skel.GetRestTransformsAttr().Get()
    if rest_attr is not None and len(rest_attr) == joint_count:
        rest = _gf_to_column(rest_attr)
    else:
        bind_attr = skel.GetBindTransformsAttr().Get()
        if bind_attr is None or len(bind_attr) != joint_count:
            raise InputError(
                f"{where}: neither restTransforms nor bindTransforms has one matrix per joint ({joint_count})"
            )
        rest = local_from_world(_gf_to_column(bind_attr), parents)

    motion = None
    skel_query = UsdSkel.Cache().GetSkelQuery(skel)
    anim_query = skel_query.GetAnimQuery() if skel_query else None
    if anim_query:
        if stage.HasAuthoredTimeCodeRange():
            start, end = stage.GetStartTimeCode(), stage.GetEndTimeCode()
            times = [Usd.TimeCode(float(t)) for t in range(math.floor(start), math.floor(end) + 1)]
        else:
            samples = list(anim_query.GetJointTransformTimeSamples())
            times = [Usd.TimeCode(float(t)) for t in samples] or [Usd.TimeCode.Default()]
        locals_ = np.stack([_gf_to_column(skel_query.ComputeJointLocalTransforms(t)) for t in times])
        translations, linear, _ = decompose(locals_)  # the scale is dropped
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


def _gf_to_column(matrices) -> np.ndarray:
    """Gf row-vector matrices (a VtMatrix4dArray) -> (J, 4, 4) float64 column-vector matrices."""
    return np.array(matrices, dtype=np.float64).reshape(-1, 4, 4).transpose(0, 2, 1).copy()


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
