"""Posed test cases with known joints: the rigged characters of :mod:`groundtruth.characters` posed by
linear blend skinning (LBS) with their own weights.

A pose is a world *delta* rotation per joint, ``R[j]`` (3, 3), relative to the character's rest
pose: the bone from joint ``j`` to its children turns by ``R[j]``. Forward kinematics keeps the root
where it rests and places every other joint at ``p[j] = p[parent] + R[parent] @ (rest[j] - rest[parent])``;
each joint's skinning transform is ``M[j] = [R[j] | p[j] - R[j] @ rest[j]]`` and a vertex moves to
``sum_k w_k M[j_k] @ v``. Only ``M`` matters to LBS, so the characters' own joint frames (identity
for MakeHuman, the glTF frames otherwise) play no part. An optional whole-body rotation about the
rest root turns the result (lying down, upside down).

Poses:

* **Hard poses** (:data:`HARD_POSES`): built from target world directions of the major bones
  (upper arm, forearm, thigh, shin) and rotations of the spine, in the characters' shared frame
  (Y up, facing +Z, left = +X), so the same pose comes out of an A-pose (MakeHuman) and a T-pose
  (Quaternius) alike. A bone given a direction turns from where its parent carried it by the
  shortest arc, keeping the inherited twist.
* **BVH frames** (:func:`bvh_pose`): a frame of a motion file retargeted by world delta rotations:
  the target joint matched to source joint ``s`` gets ``R[j] = W_s(t) @ A[j]``, where ``W_s(t)`` is the
  source joint's world rotation at frame ``t`` (a BVH rest pose has identity rotations, so this is its
  delta from the source's rest) and ``A[j]`` the shortest arc turning the target's rest bone direction
  onto the source's (their rest poses differ: T-pose against A-pose). Joints match by name where
  both sides use CMU names (MakeHuman's CMU rig and ``cmu/01_01.bvh``), else by the major-joint tags
  (:data:`BVH_TAG_NAMES`); unmatched joints (clavicles, fingers, toes) move rigidly with their parent.
  Z-up files are turned Y up first; the root's translation is dropped (a rig does not depend on it).

Self-intersection: LBS lets body parts pass into each other (hands into hips, thighs into the belly
when crouching). The mesh's signed volume (divergence theorem) counts a region inside two parts
twice, while the voxelized solid (a union) counts it once, so ``(signed - union) / signed`` is the
overlapping share of the volume. :func:`overlap_ratio` measures it on the solid that rigwarp's own
extraction makes (the benchmark reuses that extraction), less the same ratio at rest (voxelization
error); cases above :data:`OVERLAP_LIMIT` are rejected.

Everything is deterministic; the only randomness, which BVH frames are taken, is drawn from
``numpy.random.default_rng(seed)``.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from groundtruth.characters import (
    LIMB_TAGS,
    MAJOR_JOINT_NAMES,
    Character,
    default_data_dir,
    extremities,
    limb_owner_joints,
    load_cesiumman,
    load_makehuman,
    load_quaternius,
    major_joint_table,
    major_joints,
    subtree,
)
from rigwarp.skeleton_io import read_bvh, world_transforms
from rigwarp.transforms import align_directions
from rigwarp.types import GeometricSkeleton, LogicSkeleton, Mesh

__all__ = [
    "ALL_BVH_FILES",
    "BVH_FILES",
    "BVH_TAG_NAMES",
    "CHARACTER_LOADERS",
    "HARD_POSES",
    "OVERLAP_LIMIT",
    "POSE_CLASSES",
    "PoseSpec",
    "PosedCase",
    "bvh_pose",
    "character_logic_skeleton",
    "generate_cases",
    "generate_character_cases",
    "hard_pose",
    "overlap_ratio",
    "pose_character",
    "pose_class",
    "sample_bvh_frames",
    "signed_volume",
]

OVERLAP_LIMIT = 0.02
"""Largest overlapping share of the body volume (beyond the rest pose's) a posed case may have."""

CHARACTER_LOADERS: dict[str, Callable[[Path | None], Character]] = {
    "makehuman": lambda d: load_makehuman(d),
    "makehuman-female": lambda d: load_makehuman(d, target="caucasian-female-young"),
    "makehuman-male": lambda d: load_makehuman(d, target="caucasian-male-young"),
    "quaternius": lambda d: load_quaternius(d),
    "cesiumman": lambda d: load_cesiumman(d),
}
"""Loader of each benchmark character by label."""

BVH_FILES = {"01_01": ("bvh/cmu/01_01.bvh", "Y", 10), "walk1": ("bvh/makehuman/walk1.bvh", "Z", 5)}
"""Motion files posing the characters: label -> (path under the data folder, up axis, frames taken)."""

ALL_BVH_FILES = {
    "01_01": ("bvh/cmu/01_01.bvh", "Y", 3),
    "walk1": ("bvh/makehuman/walk1.bvh", "Z", 2),
    "tpose": ("bvh/makehuman/tpose.bvh", "Z", 1),
    "mocapbank": ("bvh/misc/test_mocapbank.bvh", "Y", 3),
    "131_01": ("bvh/cmu2/cmu_131_01_scaled.bvh", "Y", 3),
    "60_10_salsa": ("bvh/cmu2/cmu_60_10_salsa_scaled.bvh", "Y", 3),
}
"""Every motion file of ``../shared/data/bvh`` with the frames the broad benchmark samples from each
(``tpose`` has one frame)."""

POSE_CLASSES = ("rest", "hard", "mocap", "self-contact")
"""Pose classes of the broad benchmark: a case whose overlap exceeds :data:`OVERLAP_LIMIT` is
``self-contact`` whatever its pose, otherwise its pose's class."""

BVH_TAG_NAMES = {
    "cmu": MAJOR_JOINT_NAMES["cmu"],  # the CMU names, as MakeHuman's CMU rig uses them
    "mocapbank": major_joint_table(
        ("Hips", "Chest", "Chest2", "Neck", "Head"),
        ("Shoulder", "Elbow", "Wrist", "Hip", "Knee", "Ankle"),
        "{side}{name}",
        ("Left", "Right"),
    ),
    "mhx": major_joint_table(
        ("Root", "Spine1", "Spine3", "Neck", "Head"),
        ("UpArm", "LoArm", "Hand", "UpLeg", "LoLeg", "Foot"),
        "{name}_{side}",
        ("L", "R"),
    ),
    "daz": major_joint_table(
        ("hip", "abdomen", "chest", "neck", "head"),
        ("Shldr", "ForeArm", "Hand", "Thigh", "Shin", "Foot"),
        "{side}{name}",
        ("l", "r"),
    ),
    "mhdefault": major_joint_table(
        ("root", "spine04", "spine02", "neck01", "head"),
        ("upperarm01", "lowerarm01", "wrist", "upperleg01", "lowerleg01", "foot"),
        "{name}.{side}",
        ("L", "R"),
    ),
}
"""Major-joint tag -> joint name in each motion file's naming (CMU, the mocapbank file and CMU 131_01,
MakeHuman MHX, the DAZ-style CMU 60_10 salsa, the MakeHuman default skeleton of ``tpose.bvh``)."""

# The CMU rig of MakeHuman spells two CMU joints differently.
_CMU_ALIASES = {"LeftHandFinger1": "LFingers", "RightHandFinger1": "RFingers"}

# Bone of each tag that a pose may point: the joint's direction is towards this tag's joint.
_NEXT_TAG = {
    "spine": "chest",
    "chest": "neck",
    "neck": "head",
    **{
        f"{s}_{a}": f"{s}_{b}"
        for s in ("left", "right")
        for a, b in (
            ("shoulder", "elbow"),
            ("elbow", "wrist"),
            ("upper_leg", "knee"),
            ("knee", "ankle"),
        )
    },
}


@dataclass(frozen=True)
class PoseSpec:
    """A pose from joint rotations, in the characters' shared frame (Y up, facing +Z, left = +X).

    Attributes:
        name: Label of the pose.
        directions: Major-joint tag -> target world direction (3,) of the bone from that joint to the
            next one (``left_shoulder``: the upper arm, ``left_knee``: the shin...). Right-side
            entries default to the left's mirrored in X.
        rotations: Tag -> (axis (3,), degrees): a world rotation added on top of the parent's (the
            spine bending or twisting); applied before ``directions`` further down the chain.
        body_rotation: Whole-body rotation as (axis, degrees) about the rest root, or ``None``.
    """

    name: str
    directions: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    rotations: dict[str, tuple[tuple[float, float, float], float]] = field(default_factory=dict)
    body_rotation: tuple[tuple[float, float, float], float] | None = None

    def resolved_directions(self) -> dict[str, np.ndarray]:
        out = {}
        for tag, d in self.directions.items():
            out[tag] = np.asarray(d, dtype=np.float64)
            if tag.startswith("left_"):
                mirrored = "right_" + tag[5:]
                if mirrored not in self.directions:
                    out[mirrored] = np.asarray(d, dtype=np.float64) * (-1.0, 1.0, 1.0)
        return out


_X, _Y, _Z = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)

HARD_POSES: tuple[PoseSpec, ...] = (
    PoseSpec("arms_overhead", {"left_shoulder": (0.3, 1.0, 0.05), "left_elbow": (0.2, 1.0, 0.05)}),
    PoseSpec("arms_down", {"left_shoulder": (0.28, -1.0, 0.0), "left_elbow": (0.22, -1.0, 0.1)}),
    PoseSpec(
        "sitting",
        {
            "left_upper_leg": (0.12, -0.05, 1.0),
            "left_knee": (0.02, -1.0, 0.05),
            "left_shoulder": (0.45, -1.0, 0.2),
            "left_elbow": (0.1, -0.4, 1.0),
        },
    ),
    PoseSpec(
        "crouching",
        {
            "left_upper_leg": (0.35, -0.3, 1.0),
            "left_knee": (0.05, -1.0, -0.45),
            "left_shoulder": (0.3, -0.3, 1.0),
            "left_elbow": (0.15, -0.2, 1.0),
        },
        rotations={"spine": (_X, 20.0)},
    ),
    PoseSpec(
        "leg_raised",
        {
            "left_upper_leg": (0.12, 0.45, 1.0),
            "left_knee": (0.02, -1.0, 0.3),
            "right_upper_leg": (-0.08, -1.0, 0.0),
            "left_shoulder": (1.0, 0.15, 0.0),
            "left_elbow": (1.0, 0.1, 0.1),
        },
    ),
    PoseSpec("hands_on_hips", {"left_shoulder": (0.75, -0.75, -0.25), "left_elbow": (-0.55, -0.65, 0.3)}),
    PoseSpec(
        "lying_down",
        {"left_shoulder": (0.7, -1.0, 0.0), "left_upper_leg": (0.12, -1.0, 0.0)},
        body_rotation=(_X, -90.0),
    ),
    PoseSpec(
        "upside_down",
        {"left_shoulder": (1.0, -0.3, 0.0), "left_upper_leg": (0.25, -1.0, 0.05)},
        body_rotation=(_Z, 180.0),
    ),
    PoseSpec(
        "twisted_torso",
        {"left_shoulder": (0.6, -0.2, 0.8), "right_shoulder": (-0.9, -0.6, -0.2)},
        rotations={"spine": (_Y, 25.0), "chest": (_Y, 25.0)},
    ),
)
"""The fixed set of hard poses of the issue."""


@dataclass
class PosedCase:
    """A character in one pose with the true world position of every joint.

    Attributes:
        name: ``"<character>/<pose>"``, e.g. ``"makehuman/arms_overhead"``, ``"cesiumman/01_01-f1234"``.
        character: The character in its rest pose (joints, weights, rest height).
        pose: Label of the pose (``"rest"``, a :data:`HARD_POSES` name or ``"<bvh>-f<frame>"``).
        mesh: The posed body mesh [mesh units] (the character's faces).
        joint_positions [mesh units]: True posed world position of every character joint, shape (J, 3).
        rotations: World delta rotation of every joint, shape (J, 3, 3).
        extremities [mesh units]: The five limb tips of :func:`groundtruth.characters.extremities`,
            moved with the mesh: tag -> point (3,).
        overlap: Overlapping share of the volume beyond the rest pose's (see :func:`overlap_ratio`),
            ``nan`` until measured.
        geometric: rigwarp's geometric skeleton of ``mesh`` where :func:`generate_cases` measured the
            overlap (kept so the benchmark does not extract twice), else ``None``.
    """

    name: str
    character: Character
    pose: str
    mesh: Mesh
    joint_positions: np.ndarray
    rotations: np.ndarray
    extremities: dict[str, np.ndarray]
    overlap: float = float("nan")
    geometric: GeometricSkeleton | None = None

    @property
    def height(self) -> float:
        """The character's standing (rest) height [mesh units], the unit errors are given in."""
        return self.character.height


# --------------------------------------------------------------------------------------------------
# Posing
# --------------------------------------------------------------------------------------------------


def pose_character(
    character: Character,
    rotations: np.ndarray,
    *,
    body_rotation: np.ndarray | None = None,
    name: str = "posed",
) -> tuple[Mesh, np.ndarray]:
    """Pose a character by world delta rotations with linear blend skinning.

    Args:
        character: The rest character.
        rotations: World delta rotation of each joint, shape (J, 3, 3) (see the module docstring).
        body_rotation: Optional whole-body rotation (3, 3) about the rest root.
        name: Name of the returned mesh.

    Returns:
        The posed mesh and the posed world joint positions [mesh units], shape (J, 3).

    Raises:
        ValueError: If ``rotations`` is not (J, 3, 3).
    """
    rotations = np.asarray(rotations, dtype=np.float64)
    if rotations.shape != (character.joint_count, 3, 3):
        raise ValueError(f"rotations must have shape ({character.joint_count}, 3, 3), got {rotations.shape}")
    rest = character.joint_positions
    parents = character.parents
    positions = rest.copy()
    for j, p in enumerate(parents):
        if p >= 0:
            positions[j] = positions[p] + rotations[p] @ (rest[j] - rest[p])
    if body_rotation is not None:
        root = rest[int(np.flatnonzero(parents < 0)[0])]
        rotations = np.asarray(body_rotation) @ rotations
        positions = (positions - root) @ np.asarray(body_rotation).T + root
    translations = positions - np.einsum("jab,jb->ja", rotations, rest)
    vertices = character.mesh.vertices
    idx, w = character.skin_indices, character.skin_weights
    # Blend the matrices per vertex (V, 3, 3) and (V, 3), then apply once.
    blended_r = np.einsum("vk,vkab->vab", w, rotations[idx])
    blended_t = np.einsum("vk,vka->va", w, translations[idx])
    posed = np.einsum("vab,vb->va", blended_r, vertices) + blended_t
    mesh = Mesh(posed, character.mesh.faces, name=name, up_axis="Y", meters_per_unit=character.mesh.meters_per_unit)
    return mesh, positions


def _tag_directions(character: Character) -> dict[str, np.ndarray]:
    """Rest direction (unit, (3,)) of each pointable bone of the character, by tag."""
    major = major_joints(character)
    p = character.joint_positions
    out = {}
    for tag, nxt in _NEXT_TAG.items():
        d = p[major[nxt]] - p[major[tag]]
        out[tag] = d / np.linalg.norm(d)
    return out


def hard_pose(character: Character, spec: PoseSpec) -> tuple[np.ndarray, np.ndarray | None]:
    """World delta rotations (J, 3, 3) of a :class:`PoseSpec`, and its whole-body rotation (3, 3) or None."""
    major = major_joints(character)
    joint_of = {j: tag for tag, j in major.items()}
    rest_dirs = _tag_directions(character)
    targets = spec.resolved_directions()
    rotations = np.tile(np.eye(3), (character.joint_count, 1, 1))
    for j, p in enumerate(character.parents):
        inherited = rotations[p] if p >= 0 else np.eye(3)
        tag = joint_of.get(j)
        if tag in spec.rotations:
            axis, degrees = spec.rotations[tag]
            inherited = Rotation.from_rotvec(np.radians(degrees) * np.asarray(axis)).as_matrix() @ inherited
        if tag in targets:
            carried = inherited @ rest_dirs[tag]
            inherited = align_directions(targets[tag], carried) @ inherited
        rotations[j] = inherited
    body = None
    if spec.body_rotation is not None:
        axis, degrees = spec.body_rotation
        body = Rotation.from_rotvec(np.radians(degrees) * np.asarray(axis)).as_matrix()
    return rotations, body


def _naming_of(logic: LogicSkeleton) -> str:
    for naming, table in BVH_TAG_NAMES.items():
        if all(name in logic.joint_names for name in table.values()):
            return naming
    raise ValueError(f"{logic.source}: joint names match no known motion naming ({', '.join(BVH_TAG_NAMES)})")


def _main_direction(positions: np.ndarray, parents: np.ndarray, joint: int, eps: float) -> np.ndarray | None:
    """Unit direction from ``joint`` to the mean of its nearest descendants that lie off it, or None."""
    frontier = list(np.flatnonzero(parents == joint))
    while frontier:
        off = [c for c in frontier if np.linalg.norm(positions[c] - positions[joint]) > eps]
        if off:
            d = positions[off].mean(axis=0) - positions[joint]
            n = np.linalg.norm(d)
            return d / n if n > eps else None
        frontier = [int(g) for c in frontier for g in np.flatnonzero(parents == c)]
    return None


def _joint_matches(character: Character, logic: LogicSkeleton) -> dict[int, int]:
    """Character joint -> motion-file joint, by CMU name where both use it, else by major-joint tag."""
    naming = _naming_of(logic)
    if naming == "cmu":
        names = {n: i for i, n in enumerate(logic.joint_names)}
        by_name = {
            j: names[_CMU_ALIASES.get(n, n)]
            for j, n in enumerate(character.joint_names)
            if _CMU_ALIASES.get(n, n) in names
        }
        if len(by_name) >= 0.8 * character.joint_count:
            return by_name
    table = BVH_TAG_NAMES[naming]
    return {j: logic.index(table[tag]) for tag, j in major_joints(character).items()}


def bvh_pose(character: Character, logic: LogicSkeleton, frame: int, *, up_axis: str = "Y") -> np.ndarray:
    """World delta rotations (J, 3, 3) that retarget one motion frame onto the character.

    Args:
        character: The rest character.
        logic: A motion file's skeleton (rest rotations identity, as BVH has them).
        frame: The motion frame.
        up_axis: The file's up axis, ``"Y"`` or ``"Z"`` (then turned Y up, facing kept +Z).

    Raises:
        ValueError: If the file's joint names are of no known naming.
    """
    # Z-up files (MakeHuman MHX) face -Y; -90 degrees about X makes them Y up, facing +Z.
    convert = np.eye(3) if up_axis.upper() == "Y" else Rotation.from_rotvec([-np.pi / 2, 0, 0]).as_matrix()
    world = world_transforms(logic, frame)[:, :3, :3]
    source_world = convert @ world @ convert.T
    source_rest = logic.world_rest_transforms()[:, :3, 3] @ convert.T
    scale = float(np.ptp(source_rest, axis=0).max())
    matches = _joint_matches(character, logic)
    rest = character.joint_positions
    rotations = np.tile(np.eye(3), (character.joint_count, 1, 1))
    for j, p in enumerate(character.parents):
        s = matches.get(j)
        if s is None:
            rotations[j] = rotations[p] if p >= 0 else np.eye(3)
            continue
        align = np.eye(3)
        if p >= 0:
            target_dir = _main_direction(rest, character.parents, j, 1e-6 * character.height)
            source_dir = _main_direction(source_rest, logic.parents, s, 1e-6 * scale)
            if target_dir is not None and source_dir is not None:
                align = align_directions(source_dir, target_dir)
        rotations[j] = source_world[s] @ align
    return rotations


# --------------------------------------------------------------------------------------------------
# Self-intersection
# --------------------------------------------------------------------------------------------------


def signed_volume(mesh: Mesh) -> float:
    """Signed volume [mesh units^3] of a closed mesh (counter-clockwise outward: positive); overlaps count twice."""
    v = mesh.vertices[mesh.faces]
    return float(np.einsum("fi,fi->f", v[:, 0], np.cross(v[:, 1], v[:, 2])).sum() / 6.0)


def _raw_overlap(mesh: Mesh, geometric: GeometricSkeleton) -> float:
    volume = signed_volume(mesh)
    union = geometric.solid.voxel_count * geometric.voxel_length**3
    return (volume - union) / volume


def overlap_ratio(mesh: Mesh, geometric: GeometricSkeleton, rest_ratio: float = 0.0) -> float:
    """Overlapping share of the body volume: ``(signed volume - voxel union) / signed volume - rest_ratio``.

    Args:
        mesh: The posed mesh.
        geometric: Its geometric skeleton (only its solid grid is used).
        rest_ratio: The same ratio measured on the rest mesh (the voxelization error to remove).
    """
    return _raw_overlap(mesh, geometric) - rest_ratio


# --------------------------------------------------------------------------------------------------
# Case generation
# --------------------------------------------------------------------------------------------------


def _posed_extremities(character: Character, mesh: Mesh) -> dict[str, np.ndarray]:
    tips = extremities(character)
    rest = character.mesh.vertices
    return {tag: mesh.vertices[int(np.argmin(np.linalg.norm(rest - tips[tag], axis=1)))].copy() for tag in LIMB_TAGS}


def _make_case(character: Character, pose: str, rotations: np.ndarray, body: np.ndarray | None) -> PosedCase:
    name = f"{character_label(character)}/{pose}"
    mesh, joints = pose_character(character, rotations, body_rotation=body, name=name.replace("/", "_"))
    rotations = rotations if body is None else body @ rotations
    return PosedCase(name, character, pose, mesh, joints, rotations, _posed_extremities(character, mesh))


def character_label(character: Character) -> str:
    """Short label of a character: its :data:`CHARACTER_LOADERS` key where one matches its name."""
    return {
        "makehuman-caucasian-female-young": "makehuman-female",
        "makehuman-caucasian-male-young": "makehuman-male",
    }.get(character.name, character.name)


def generate_cases(
    characters: Iterable[str] | None = None,
    *,
    poses: Sequence[str] | None = None,
    bvh_frames: dict[str, int] | None = None,
    seed: int = 0,
    data_dir: str | os.PathLike | None = None,
    check_overlap: bool = True,
    overlap_limit: float = OVERLAP_LIMIT,
    extract: Callable[[Mesh], GeometricSkeleton] | None = None,
) -> tuple[list[PosedCase], list[PosedCase]]:
    """Pose the benchmark characters: the rest pose, the hard poses and sampled BVH frames.

    Args:
        characters: Labels of :data:`CHARACTER_LOADERS` (default: all).
        poses: Which of ``"rest"`` and the :data:`HARD_POSES` names to make (default: all).
        bvh_frames: Frames to sample per :data:`BVH_FILES` label (default: the table's counts; 0 or a
            missing label skips a file).
        seed: Seed of the frame sampling.
        data_dir: The shared data folder (default :func:`groundtruth.characters.default_data_dir`).
        check_overlap: Measure each case's self-intersection (this extracts its geometric skeleton,
            kept in the case) and reject those above ``overlap_limit``.
        overlap_limit: Largest accepted :func:`overlap_ratio`.
        extract: Mesh -> geometric skeleton (default :func:`rigwarp.pipeline.extract_skeleton`).

    Returns:
        (accepted cases, rejected cases), each in generation order.

    Raises:
        FileNotFoundError: If the data is absent.
        ValueError: If a character label or pose name is unknown.
    """
    data = Path(data_dir) if data_dir is not None else default_data_dir()
    labels = list(CHARACTER_LOADERS) if characters is None else list(characters)
    unknown = [c for c in labels if c not in CHARACTER_LOADERS]
    if unknown:
        raise ValueError(f"unknown character(s) {unknown}; use {', '.join(CHARACTER_LOADERS)}")
    specs = {spec.name: spec for spec in HARD_POSES}
    pose_names = ["rest", *specs] if poses is None else list(poses)
    bad = [p for p in pose_names if p != "rest" and p not in specs]
    if bad:
        raise ValueError(f"unknown pose(s) {bad}; use rest, {', '.join(specs)}")
    frames_wanted = {k: v[2] for k, v in BVH_FILES.items()} if bvh_frames is None else dict(bvh_frames)
    rng = np.random.default_rng(seed)
    motions = {}
    for label, (rel, up, _) in BVH_FILES.items():
        count = int(frames_wanted.get(label, 0))
        if count <= 0:
            continue
        logic = read_bvh(data / rel)
        # Long takes skip their first second (often a calibration T-pose); sample without replacement.
        first = round(1.0 / logic.motion.frame_time)
        first = first if logic.motion.frame_count > first + 4 * count else 0
        frames = np.sort(rng.choice(np.arange(first, logic.motion.frame_count), size=count, replace=False))
        motions[label] = (logic, up, [int(f) for f in frames])
    if extract is None:
        from rigwarp.pipeline import extract_skeleton as extract

    accepted, rejected = [], []
    for label in labels:
        character = CHARACTER_LOADERS[label](data if data_dir is not None else None)
        cases = []
        for pose in pose_names:
            if pose == "rest":
                cases.append(_make_case(character, "rest", np.tile(np.eye(3), (character.joint_count, 1, 1)), None))
            else:
                rotations, body = hard_pose(character, specs[pose])
                cases.append(_make_case(character, pose, rotations, body))
        for motion_label, (logic, up, frames) in motions.items():
            for f in frames:
                cases.append(
                    _make_case(character, f"{motion_label}-f{f}", bvh_pose(character, logic, f, up_axis=up), None)
                )
        if not check_overlap:
            accepted.extend(cases)
            continue
        rest_ratio = _raw_overlap(character.mesh, extract(character.mesh))
        for case in cases:
            case.geometric = extract(case.mesh)
            case.overlap = overlap_ratio(case.mesh, case.geometric, rest_ratio)
            (accepted if case.overlap <= overlap_limit else rejected).append(case)
    return accepted, rejected


def character_logic_skeleton(character: Character) -> LogicSkeleton:
    """The character's own joints as a logic skeleton in its rest pose, plus an end site per limb tip.

    Joints keep the character's names, order and parents (so rig joint ``j`` is character joint
    ``j``); rest transforms translate by the rest offsets (identity rotations). Each limb gets an
    End Site ``<joint>_end`` at its true tip (:func:`groundtruth.characters.extremities`), below the
    joint nearest that tip in its limb (the head, middle finger, toe joint), so the chain ends where
    the mesh's end node is rather than a hand or a head short of it.
    """
    rest = character.joint_positions
    parents = list(character.parents)
    names = list(character.joint_names)
    positions = list(rest)
    tips = extremities(character)
    owners = limb_owner_joints(character)
    for tag in LIMB_TAGS:
        below = subtree(character.parents, owners[tag])
        parent = int(below[np.argmin(np.linalg.norm(rest[below] - tips[tag], axis=1))])
        names.append(f"{names[parent]}_end")
        parents.append(parent)
        positions.append(tips[tag])
    positions = np.asarray(positions)
    parents = np.asarray(parents, dtype=np.int64)
    local = np.tile(np.eye(4), (len(names), 1, 1))
    local[:, :3, 3] = positions - np.where(parents[:, None] >= 0, positions[np.maximum(parents, 0)], 0.0)
    is_end = np.zeros(len(names), dtype=bool)
    is_end[character.joint_count :] = True
    return LogicSkeleton(names, parents, local, is_end, None, source=f"{character.name} (own rig)")


def pose_class(pose: str, overlap: float, *, overlap_limit: float = OVERLAP_LIMIT) -> str:
    """The :data:`POSE_CLASSES` entry of a case: ``self-contact`` above the overlap limit, else by its pose."""
    if overlap > overlap_limit:
        return "self-contact"
    if pose == "rest":
        return "rest"
    return "hard" if pose in {spec.name for spec in HARD_POSES} else "mocap"


def sample_bvh_frames(
    seed: int,
    *,
    files: dict[str, tuple[str, str, int]] | None = None,
    data_dir: str | os.PathLike | None = None,
) -> dict[str, tuple[LogicSkeleton, str, list[int]]]:
    """Frames drawn from each motion file: label -> (its skeleton, up axis, sorted frames).

    Each file draws from its own generator seeded by ``(seed, its position in files)`` so adding a
    file or a character leaves the others' frames alone. Long takes skip their first second (often
    a calibration T-pose); frames are drawn without replacement.
    """
    data = Path(data_dir) if data_dir is not None else default_data_dir()
    out = {}
    for index, (label, (rel, up, count)) in enumerate((files or ALL_BVH_FILES).items()):
        if count <= 0:
            continue
        logic = read_bvh(data / rel)
        frame_count = logic.motion.frame_count
        first = round(1.0 / logic.motion.frame_time)
        first = first if frame_count > first + 4 * count else 0
        rng = np.random.default_rng([seed, index])
        frames = np.sort(rng.choice(np.arange(first, frame_count), size=min(count, frame_count - first), replace=False))
        out[label] = (logic, up, [int(f) for f in frames])
    return out


def generate_character_cases(
    character: Character,
    motions: dict[str, tuple[LogicSkeleton, str, list[int]]],
    *,
    poses: Sequence[str] | None = None,
    label: str | None = None,
) -> list[PosedCase]:
    """One character in the rest pose, the hard poses and the given motion frames, none rejected.

    Args:
        character: The rest character.
        motions: From :func:`sample_bvh_frames`.
        poses: Which of ``"rest"`` and the :data:`HARD_POSES` names (default: all).
        label: Character label used in case names (default :func:`character_label`).

    Returns:
        The cases in order (overlap not measured: the caller extracts each mesh and calls
        :func:`overlap_ratio` and :func:`pose_class`).
    """
    specs = {spec.name: spec for spec in HARD_POSES}
    pose_names = ["rest", *specs] if poses is None else list(poses)
    cases = []
    for pose in pose_names:
        if pose == "rest":
            cases.append(_make_case(character, "rest", np.tile(np.eye(3), (character.joint_count, 1, 1)), None))
        else:
            rotations, body = hard_pose(character, specs[pose])
            cases.append(_make_case(character, pose, rotations, body))
    for motion_label, (logic, up, frames) in motions.items():
        for f in frames:
            cases.append(_make_case(character, f"{motion_label}-f{f}", bvh_pose(character, logic, f, up_axis=up), None))
    if label is not None:
        for case in cases:
            case.name = f"{label}/{case.pose}"
    return cases
