"""Measured skin-weight quality against ground-truth characters, and the time the weights take.

For each character of ``../shared/data/characters`` (MakeHuman body with the MPFB2 CMU rig,
Quaternius Superhero Male, CesiumMan) the mesh is deformed by one motion twice, with linear blend
skinning: (a) with the character's own weights (the reference) and (b) with computed weights, and
the vertex distance between (a) and (b) is measured as a percentage of the character's height.

Skeleton. The logic skeleton is the character's own joint hierarchy, with rest offsets from its
true rest joint positions and identity rest rotations. Each leaf joint gets an End Site child, as a
BVH has, so that it drives a bone (in rigwarp a joint drives the segments to its children, while
the characters' leaves carry weight): MakeHuman's bone tail; on the glTF characters the true surface
extremity (head top, longest fingertip, toe tip) for the leaf nearest it below the head / wrist /
ankle, else half the leaf's parent bone beyond it. End sites come after the character's joints, so
joint ``j < J`` of every rig here is the character's joint ``j`` and weights compare directly.

Motion. ``MOTION_FRAMES`` frames evenly spread over CMU 01_01 (``../shared/data/bvh/cmu``). The
world rotation of each of the 17 major joints (:data:`groundtruth.characters.MAJOR_JOINT_TAGS`) and
the toes is copied onto the character's joint of the same tag, after a rest correction: the shortest
arc that turns the character's bone (joint -> next tagged joint) onto the CMU rest bone, so a T-pose
source moves an A-pose body as it moves itself (``D = S(t) C^T``). Joints without a tag (clavicles,
fingers, extra spine joints, end sites) turn with their parent. The root stays in place (a common
rigid motion changes no error). Skinning matrices ``M_j = posed_j @ inverse(bind_j)`` follow from
forward kinematics of these world rotations over the true rest offsets.

Two tables:

* ``true joints``: every method gets a rig whose bind positions are the true joints and is skinned
  with the same true skinning matrices, so only the weights differ: ours (:func:`rigwarp.skin.skin_weights`
  on the solid grid at ``VOXEL_SIZE``), nearest-bone rigid weights and Euclidean inverse-distance
  weights (power 2), all with 4 influences.
* ``end to end``: the rig rigwarp fits (:func:`rigwarp.pipeline.extract_skeleton` +
  :func:`rigwarp.fit.fit` with the end nodes nearest the true extremities as limb picks), its weights,
  animated by :func:`rigwarp.retarget.retarget_motion` of the same motion (local rotations of the
  world rotations above), compared with the reference after removing each frame's mean offset:
  retargeting puts the root at the source's height above the floor, so a fitted hip placed off the
  true one moves the whole mesh by a common translation that says nothing about the deformation
  (the unaligned mean of ours is listed beside it).

Metrics per character and method, over all frames and vertices: mean and 95th percentile of the
vertex distance, and its mean weighted by vertex area (a third of the surrounding triangles'), which
keeps densely tessellated parts (MakeHuman's face, CesiumMan's helmet) from dominating.

Timing: :func:`rigwarp.skin.skin_weights` alone on the MakeHuman body (26,756 triangles) with its
fitted rig, at voxel sizes 0.65 % and 0.4 % of its extent, warm (after one untimed call), best of
``--repeat``. Writes the ``skin_quality`` section of BENCHMARKS.md (``--no-write`` to skip).

Usage::

    python benchmarks/bench_skin.py [--device cpu|cuda] [--quick] [--repeat 3] [--no-write]

``--device cuda`` runs the weights (and the extraction) on the GPU: it is the place for the CUDA
timing rows (CUDA TIMING). ``--quick`` takes 3 frames, CesiumMan and Quaternius only and one timing
run at 0.65 %.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.sparse
import scipy.sparse.linalg
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import warp as wp

from benchmarks.report import machine_description, markdown_table, update_section
from groundtruth.characters import (
    ALL_CHARACTERS,
    Character,
    default_data_dir,
    extremities,
    load_cesiumman,
    load_makehuman,
    load_quaternius,
    major_joints,
)
from groundtruth.posing import HARD_POSES, hard_pose
from rigwarp.fit import fit
from rigwarp.pipeline import extract_skeleton
from rigwarp.retarget import retarget_motion, world_animation
from rigwarp.skeleton_io import load_skeleton, world_transforms
from rigwarp.skin import inverse_distance_weights, nearest_bone_weights, skin_weights
from rigwarp.transforms import align_directions, compose, local_from_world
from rigwarp.types import GeometricSkeleton, LogicSkeleton, Motion, Rig

VOXEL_SIZE = 0.0065
"""Voxel edge of the quality runs, as a fraction of the mesh's extent (the pipeline's default)."""
TIMING_SIZES = (0.0065, 0.004)
MOTION_FRAMES = 10
INFLUENCES = 4
CMU_BVH = Path("bvh") / "cmu" / "01_01.bvh"
METHODS = ("ours", "ours before", "bone heat", "nearest bone", "inverse distance")
"""``ours before``: :func:`rigwarp.skin.skin_weights` with its body-part limit, surface smoothing and
rigid head switched off (the method as it was before them)."""
HARD_POSE_NAMES = ("arms_overhead", "sitting", "crouching", "leg_raised", "hands_on_hips")
"""Hard poses of :data:`groundtruth.posing.HARD_POSES` added to the motion frames (the rest of them
only turn the whole body, which changes no vertex error)."""
QUALITY_CHARACTERS = (
    "makehuman",
    "quaternius",
    "cesiumman",
    "ual2-mannequin-f",
    "spacesuit",
    "witch",
    "zombie-chubby",
    "m2m-mannequin-male",
    "m2m-kenney-zombie",
)
"""Characters of the true-joints table (:data:`groundtruth.characters.ALL_CHARACTERS` labels; the
MakeHuman shape variants share the base mesh's topology and weights and are left out for time)."""
END_TO_END_CHARACTERS = ("makehuman", "quaternius", "cesiumman")

# Tag -> the tag whose joint ends its bone, for the rest correction; tags absent inherit from REST_FROM.
_NEXT_TAG = {
    "spine": "chest",
    "chest": "neck",
    "neck": "head",
    **{f"{s}_{a}": f"{s}_{b}" for s in ("left", "right") for a, b in (("shoulder", "elbow"), ("elbow", "wrist"))},
    **{f"{s}_{a}": f"{s}_{b}" for s in ("left", "right") for a, b in (("upper_leg", "knee"), ("knee", "ankle"))},
    **{f"{s}_ankle": f"{s}_toe" for s in ("left", "right")},
}
_REST_FROM = {"head": "neck", "left_wrist": "left_elbow", "right_wrist": "right_elbow"}
_LIMB_OWNER = {
    "head": "head",
    "left_hand": "left_wrist",
    "right_hand": "right_wrist",
    "left_foot": "left_ankle",
    "right_foot": "right_ankle",
}


@dataclass
class Posed:
    """A motion on a character's logic skeleton.

    Attributes:
        rotations: World rotation relative to the rest pose of every logic joint, shape (F, J, 3, 3).
        skinning: True skinning matrices ``posed @ inverse(bind)``, shape (F, J, 4, 4).
        frames: Source frame indices, shape (F,).
    """

    rotations: np.ndarray
    skinning: np.ndarray
    frames: np.ndarray


# --------------------------------------------------------------------------------------------------
# Skeleton, motion and skinning
# --------------------------------------------------------------------------------------------------


def character_logic(character: Character) -> LogicSkeleton:
    """The character's joints as a logic skeleton in mesh units, with an End Site below each leaf.

    Returns:
        Skeleton whose first ``character.joint_count`` joints are the character's, in order, with
        identity rest rotations and offsets from the true rest positions (see the module docstring).
    """
    parents = np.asarray(character.parents, dtype=np.int64)
    positions = np.asarray(character.joint_positions, dtype=np.float64)
    leaves = [j for j in range(character.joint_count) if not (parents == j).any()]
    ends = _end_site_positions(character, leaves)
    names = list(character.joint_names) + [f"{character.joint_names[j]}_end" for j in leaves]
    all_parents = np.concatenate([parents, np.asarray(leaves, dtype=np.int64)])
    world = np.concatenate([positions, ends])
    offsets = world.copy()
    offsets[all_parents >= 0] -= world[all_parents[all_parents >= 0]]
    rest = compose(np.tile(np.eye(3), (len(names), 1, 1)), offsets)
    is_end = np.zeros(len(names), dtype=bool)
    is_end[character.joint_count :] = True
    return LogicSkeleton(names, all_parents, rest, is_end, motion=None, source=character.name)


def _end_site_positions(character: Character, leaves: list[int]) -> np.ndarray:
    """End-site position [mesh units] (L, 3) of each leaf joint (see the module docstring)."""
    if character.tail_positions is not None:
        return np.asarray(character.tail_positions, dtype=np.float64)[leaves]
    positions = character.joint_positions
    parents = character.parents
    ends = np.array([positions[j] + 0.5 * (positions[j] - positions[parents[j]]) for j in leaves])
    major = major_joints(character)
    for tag, point in extremities(character).items():
        owner = major[_LIMB_OWNER[tag]]
        below = [i for i, j in enumerate(leaves) if _is_below(parents, j, owner)]
        if below:
            nearest = min(below, key=lambda i: float(np.linalg.norm(positions[leaves[i]] - point)))
            ends[nearest] = point
    return ends


def _is_below(parents: np.ndarray, joint: int, ancestor: int) -> bool:
    """Whether ``joint`` is ``ancestor`` or one of its descendants."""
    while joint >= 0:
        if joint == ancestor:
            return True
        joint = int(parents[joint])
    return False


def _tag_joints(names_of, parents: np.ndarray | None = None) -> dict[str, int]:
    """Major-joint tags plus ``*_toe`` (the ankle's first child) -> joint index, for a character or skeleton.

    ``parents`` (default: ``names_of.parents``) may be the character's logic skeleton's, whose End
    Sites stand in for a toe where the foot has no toe joint (Spacesuit, Witch, Zombie Chubby: the
    ankle is a leaf, and its End Site lies at the toe tip, see :func:`character_logic`).
    """
    tags = major_joints(names_of)
    parents = np.asarray(names_of.parents if parents is None else parents)
    for side in ("left", "right"):
        tags[f"{side}_toe"] = int(np.flatnonzero(parents == tags[f"{side}_ankle"])[0])
    return tags


def cmu_pose(character: Character, logic: LogicSkeleton, source: LogicSkeleton, frames: np.ndarray) -> Posed:
    """The source's world rotations, rest-corrected, on the character's logic skeleton (module docstring)."""
    target_tags = _tag_joints(character, logic.parents)
    source_tags = _tag_joints(source)
    source_rest = source.world_rest_transforms()[:, :3, 3]
    target_rest = logic.world_rest_transforms()[:, :3, 3]
    correction = {"hips": np.eye(3)}
    for tag, nxt in _NEXT_TAG.items():
        correction[tag] = align_directions(
            target_rest[target_tags[nxt]] - target_rest[target_tags[tag]],
            source_rest[source_tags[nxt]] - source_rest[source_tags[tag]],
        )
    for tag, other in _REST_FROM.items():
        correction[tag] = correction[other]
    tag_of = {target_tags[t]: t for t in correction}

    joint_count = logic.joint_count
    rotations = np.empty((len(frames), joint_count, 3, 3))
    for f, frame in enumerate(frames):
        source_world = world_transforms(source, int(frame))[:, :3, :3]
        for j, p in enumerate(logic.parents):
            tag = tag_of.get(j)
            if tag is not None:
                rotations[f, j] = source_world[source_tags[tag]] @ correction[tag].T
            else:
                rotations[f, j] = np.eye(3) if p < 0 else rotations[f, p]
    return Posed(rotations, skinning_from_rotations(rotations, logic), np.asarray(frames))


def skinning_from_rotations(rotations: np.ndarray, logic: LogicSkeleton) -> np.ndarray:
    """Skinning matrices (F, J, 4, 4) from world delta rotations (F, J, 3, 3) by FK over the rest offsets.

    ``posed_j = pos_p + D_p (rest_j - rest_p)`` with the root kept at rest; ``M_j = [D_j | posed_j - D_j rest_j]``.
    """
    rest = logic.world_rest_transforms()[:, :3, 3]
    posed = np.empty((len(rotations), logic.joint_count, 3))
    for j, p in enumerate(logic.parents):
        posed[:, j] = rest[j] if p < 0 else posed[:, p] + rotations[:, p] @ (rest[j] - rest[p])
    return compose(rotations, posed - np.einsum("fjab,jb->fja", rotations, rest))


def posed_motion(logic: LogicSkeleton, posed: Posed, *, ground: float, frame_time: float) -> Motion:
    """The pose as a file motion of ``logic``: local rotations, rest offsets, root height above ``ground``."""
    local = posed.rotations.copy()
    child = np.flatnonzero(logic.parents >= 0)
    local[:, child] = np.swapaxes(posed.rotations[:, logic.parents[child]], -1, -2) @ posed.rotations[:, child]
    quats = Rotation.from_matrix(local.reshape(-1, 3, 3)).as_quat().reshape(*local.shape[:2], 4)
    translations = np.tile(logic.offsets, (len(local), 1, 1))
    roots = np.flatnonzero(logic.parents < 0)
    translations[:, roots, 1] -= ground  # retargeting measures the root's height from the floor
    return Motion(frame_time=frame_time, translations=translations, rotations=quats)


def linear_blend(vertices: np.ndarray, indices: np.ndarray, weights: np.ndarray, skinning: np.ndarray) -> np.ndarray:
    """Linear blend skinning of rest vertices (V, 3) by (V, N) influences; (F, J, 4, 4) -> (F, V, 3)."""
    homogeneous = np.concatenate([vertices, np.ones((len(vertices), 1))], axis=1)
    out = np.empty((len(skinning), len(vertices), 3))
    for f, matrices in enumerate(skinning):
        blended = np.einsum("vn,vnab->vab", weights.astype(np.float64), matrices[indices])
        out[f] = np.einsum("vab,vb->va", blended[:, :3], homogeneous)
    return out


def vertex_errors(
    reference: np.ndarray, deformed: np.ndarray, height: float, *, areas: np.ndarray | None = None, align: bool = False
) -> tuple[float, float, float]:
    """Mean, 95th percentile and area-weighted mean vertex distance of two (F, V, 3) deformations [% of height].

    Args:
        areas: Surface area of each vertex (V,), for the area-weighted mean; ``None`` weighs vertices equally.
        align: First remove each frame's mean offset (a common translation, e.g. the root placement).
    """
    if align:
        deformed = deformed - (deformed - reference).mean(axis=1, keepdims=True)
    distance = np.linalg.norm(reference - deformed, axis=-1) / height * 100.0
    weights = np.ones(distance.shape[1]) if areas is None else np.asarray(areas, dtype=np.float64)
    area_mean = float((distance * weights[None]).sum() / (weights.sum() * len(distance)))
    return float(distance.mean()), float(np.percentile(distance, 95)), area_mean


def vertex_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """A third of the area of the triangles around each vertex [mesh units^2], shape (V,)."""
    corners = vertices[faces]
    area = 0.5 * np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1)
    return np.bincount(faces.reshape(-1), weights=np.repeat(area / 3.0, 3), minlength=len(vertices))


def true_rig(
    logic: LogicSkeleton, geometric: GeometricSkeleton | None = None, character: Character | None = None
) -> Rig:
    """A rig bound at the logic skeleton's (true) rest joints, identity rotations.

    With ``character`` the rig's ``limb_joints`` name its head and wrist joints, as a fitted rig's do
    (the rigid head core of :func:`rigwarp.skin.skin_weights` reads them).
    """
    limb_joints = {}
    if character is not None:
        major = major_joints(character)
        limb_joints = {"head": major["head"], "left_hand": major["left_wrist"], "right_hand": major["right_wrist"]}
    bind = logic.world_rest_transforms()
    return Rig(
        joint_names=list(logic.joint_names),
        parents=logic.parents.copy(),
        bind_transforms=bind,
        rest_transforms=local_from_world(bind, logic.parents),
        logic=logic,
        geometric=geometric,
        limb_nodes={},
        limb_joints=limb_joints,
    )


def bone_heat_weights(rig: Rig, mesh, solid, *, influences: int = INFLUENCES) -> tuple[np.ndarray, np.ndarray]:
    """Bone heat weights (Baran & Popović 2007, Pinocchio's), our implementation: a peer, not rigwarp's.

    For each bone ``b`` solve ``(L + M H) w_b = M H p_b`` on the mesh (cotangent stiffness ``L``,
    lumped mass ``M``, the steady heat equation ``-Δw + H (w - p) = 0``): ``H_v = 1 / d_v**2`` with
    ``d_v`` the distance from vertex ``v`` to its nearest *visible* bone, and ``p_b(v) = 1`` where
    ``b`` is that bone (``1/k`` each for ``k`` bones within 1 % of that distance). A bone is visible
    from a vertex where the straight segment from the vertex to the bone's nearest point stays in the
    solid (eight samples from 10 % of the way on; the voxelized solid stands in for Pinocchio's ray
    test against the mesh); with none visible the nearest bone counts. The ``influences`` largest
    weights are kept and normalised.
    """
    from rigwarp.skin import _cotangent_laplacian, _finish_rows, _point_segment_distance, bone_segments

    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    starts, ends, segment_joint = bone_segments(rig)
    bone_joint = np.unique(segment_joint)
    bone_of_segment = np.searchsorted(bone_joint, segment_joint)
    per_segment = _point_segment_distance(vertices, starts, ends)  # (V, S)
    occupancy = np.asarray(solid.occupancy) != 0
    origin, length = np.asarray(solid.origin, dtype=np.float64), float(solid.voxel_length)
    visible_segment = np.zeros(per_segment.shape, dtype=bool)
    axis = ends - starts
    length2 = np.maximum(np.einsum("ij,ij->i", axis, axis), 1e-30)
    for s_id in range(len(starts)):
        t = np.clip((vertices - starts[s_id]) @ axis[s_id] / length2[s_id], 0.0, 1.0)
        nearest = starts[s_id] + t[:, None] * axis[s_id]
        ok = np.ones(len(vertices), dtype=bool)
        for u in np.linspace(0.1, 1.0, 8):
            cell = np.floor((vertices + u * (nearest - vertices) - origin) / length).astype(np.int64)
            inside = np.all((cell >= 0) & (cell < occupancy.shape), axis=1)
            hit = np.zeros(len(vertices), dtype=bool)
            hit[inside] = occupancy[tuple(cell[inside].T)]
            ok &= hit
        visible_segment[:, s_id] = ok
    per_bone = np.full((len(vertices), len(bone_joint)), np.inf)
    visible = np.zeros_like(per_bone, dtype=bool)
    for s_id, b in enumerate(bone_of_segment):
        np.minimum(per_bone[:, b], per_segment[:, s_id], out=per_bone[:, b])
        visible[:, b] |= visible_segment[:, s_id]
    seen = np.where(visible, per_bone, np.inf)
    none_seen = ~visible.any(axis=1)
    seen[none_seen] = per_bone[none_seen]
    nearest = seen.min(axis=1, keepdims=True)
    extent = float(np.max(vertices.max(axis=0) - vertices.min(axis=0)))
    nearest = np.maximum(nearest, 1e-4 * extent)
    ties = seen <= nearest * 1.01
    p = ties / ties.sum(axis=1, keepdims=True)
    heat = 1.0 / nearest[:, 0] ** 2
    laplacian, mass = _cotangent_laplacian(vertices, faces)
    system = (laplacian + scipy.sparse.diags(mass * heat)).tocsc()
    solved = scipy.sparse.linalg.splu(system).solve((mass * heat)[:, None] * p)
    solved = np.maximum(solved, 0.0)
    slots = min(influences, len(bone_joint))
    order = np.argsort(-solved, axis=1, kind="stable")[:, :slots]
    top = np.take_along_axis(solved, order, axis=1)
    indices = np.full((len(vertices), influences), -1, dtype=np.int64)
    weights = np.zeros((len(vertices), influences))
    indices[:, :slots] = np.where(top > 0, bone_joint[order], -1)
    sums = top.sum(axis=1, keepdims=True)
    weights[:, :slots] = np.where(sums > 0, top / np.where(sums > 0, sums, 1.0), 0.0)
    lost = sums[:, 0] <= 0
    indices[lost, 0] = bone_joint[np.argmin(seen[lost], axis=1)]
    weights[lost, 0] = 1.0
    return _finish_rows(indices, weights, rig.joint_count)


def method_weights(
    method: str,
    rig: Rig,
    character: Character,
    geometric: GeometricSkeleton,
    *,
    device=None,
    falloff: float | None = None,
):
    """(indices, weights) of one method for the character's mesh."""
    if method == "ours":
        kwargs = {} if falloff is None else {"falloff": falloff}
        return skin_weights(rig, character.mesh, geometric.solid, influences=INFLUENCES, device=device, **kwargs)
    if method == "ours before":
        return skin_weights(rig, character.mesh, geometric.solid, influences=INFLUENCES, device=device, **_BEFORE)
    if method == "bone heat":
        return bone_heat_weights(rig, character.mesh, geometric.solid, influences=INFLUENCES)
    if method == "nearest bone":
        return nearest_bone_weights(rig, character.mesh, influences=INFLUENCES)
    if method == "inverse distance":
        return inverse_distance_weights(rig, character.mesh, influences=INFLUENCES)
    raise ValueError(f"unknown method {method!r}")


def fit_character(character: Character, logic: LogicSkeleton, geometric: GeometricSkeleton) -> Rig:
    """rigwarp's fit of the character's own skeleton, limbs picked at the true extremities."""
    major = major_joints(character)
    names = character.joint_names
    limb_joints = {
        "hips": names[major["hips"]],
        "head": names[major["head"]],
        "left_hand": names[major["left_wrist"]],
        "right_hand": names[major["right_wrist"]],
        "left_foot": names[major["left_ankle"]],
        "right_foot": names[major["right_ankle"]],
    }
    ends = geometric.end_nodes
    # The user's pick: the end node nearest each true extremity (CesiumMan's head end lies 17 % of the
    # model size below its head top, past fit's tolerance for point picks).
    limbs = {
        tag: int(ends[np.argmin(np.linalg.norm(geometric.positions[ends] - point, axis=1))])
        for tag, point in extremities(character).items()
    }
    return fit(logic, geometric, limbs=limbs, limb_joints=limb_joints)


# --------------------------------------------------------------------------------------------------
# Benchmark
# --------------------------------------------------------------------------------------------------


@dataclass
class CharacterResult:
    name: str
    vertex_count: int
    frames: int
    true_joints: dict[str, tuple[float, float, float]]
    end_to_end: dict[str, tuple[float, float, float]]
    joint_error: float  # mean fitted-joint distance [% of height]
    raw_error: float  # ours end to end, mean vertex distance without removing the per-frame offset [% of height]
    hard_pose_count: int
    seconds: dict[str, float]  # weights time of each method with the true joints [s] (first call, CPU)


def evaluate(
    character: Character,
    source: LogicSkeleton,
    *,
    frame_count: int = MOTION_FRAMES,
    voxel_size: float = VOXEL_SIZE,
    methods: tuple[str, ...] = METHODS,
    end_to_end: bool = True,
    hard_poses: tuple[str, ...] = HARD_POSE_NAMES,
    device=None,
) -> CharacterResult:
    """Vertex errors of every method against the character's own skin, on the same motion.

    The true-joints table poses the character by the motion frames and the ``hard_poses``; the end
    to end table by the motion frames only (retargeting needs a motion).
    """
    logic = character_logic(character)
    frames = np.linspace(0, source.motion.frame_count - 1, frame_count).round().astype(np.int64)
    posed = cmu_pose(character, logic, source, frames)
    skinning = np.concatenate([posed.skinning, hard_pose_skinning(character, logic, hard_poses)])
    pose_count = len(skinning)
    reference = linear_blend(character.mesh.vertices, character.skin_indices, character.skin_weights, skinning)
    geometric = extract_skeleton(character.mesh, voxel_size=voxel_size, device=device)

    areas = vertex_areas(character.mesh.vertices, character.mesh.faces)
    exact = true_rig(logic, geometric, character)
    isolated, seconds = {}, {}
    for method in methods:
        start = time.perf_counter()
        indices, weights = method_weights(method, exact, character, geometric, device=device)
        seconds[method] = time.perf_counter() - start
        deformed = linear_blend(character.mesh.vertices, indices, weights, skinning)
        isolated[method] = vertex_errors(reference, deformed, character.height, areas=areas)
    reference = linear_blend(character.mesh.vertices, character.skin_indices, character.skin_weights, posed.skinning)

    fitted_errors = {}
    joint_error = raw_error = float("nan")
    if end_to_end:
        ground = float(character.mesh.bounds[0, 1])
        logic.motion = posed_motion(logic, posed, ground=ground, frame_time=source.motion.frame_time)
        fitted = fit_character(character, logic, geometric)
        animation = retarget_motion(fitted)
        world = world_animation(animation, fitted.parents)
        skinning = world @ np.linalg.inv(fitted.bind_transforms)[None]
        real = slice(0, character.joint_count)
        joint_error = float(
            np.linalg.norm(fitted.positions[real] - character.joint_positions, axis=1).mean() / character.height * 100
        )
        for method in methods:
            indices, weights = method_weights(method, fitted, character, geometric, device=device)
            deformed = linear_blend(character.mesh.vertices, indices, weights, skinning)
            fitted_errors[method] = vertex_errors(reference, deformed, character.height, areas=areas, align=True)
            if method == "ours":
                raw_error = vertex_errors(reference, deformed, character.height, areas=areas)[0]
    return CharacterResult(
        character.name,
        len(character.mesh.vertices),
        pose_count,
        isolated,
        fitted_errors,
        joint_error,
        raw_error,
        len(hard_poses),
        seconds,
    )


def dual_quaternion_blend(
    vertices: np.ndarray, indices: np.ndarray, weights: np.ndarray, skinning: np.ndarray
) -> np.ndarray:
    """Dual-quaternion skinning (Kavan et al. 2007) of rest vertices (V, 3); (F, J, 4, 4) rigid -> (F, V, 3).

    Each skinning matrix becomes a unit dual quaternion; a vertex blends its joints' ones by weight,
    each turned into the hemisphere of its strongest joint's (q and -q are the same rotation),
    normalises the blend and applies it: a rigid motion per vertex, so a twist turns the skin
    about the bone instead of pulling it towards the axis as linear blending does.
    """
    from rigwarp.transforms import quaternions

    out = np.empty((len(skinning), len(vertices), 3))
    for f, matrices in enumerate(skinning):
        real = quaternions(matrices[:, :3, :3])  # (J, 4) x, y, z, w
        t = matrices[:, :3, 3]
        # Dual part 0.5 * (t, 0) * real (Hamilton product, scalar last).
        tq = np.concatenate([t, np.zeros((len(t), 1))], axis=1)
        dual = 0.5 * _quaternion_product(tq, real)
        qr, qd = real[indices], dual[indices]  # (V, N, 4)
        sign = np.sign(np.einsum("vnk,vk->vn", qr, qr[:, 0]))
        sign[sign == 0] = 1.0
        w = weights.astype(np.float64) * sign
        br = np.einsum("vn,vnk->vk", w, qr)
        bd = np.einsum("vn,vnk->vk", w, qd)
        norm = np.linalg.norm(br, axis=1, keepdims=True)
        br, bd = br / norm, bd / norm
        conjugate = br * np.array([-1.0, -1.0, -1.0, 1.0])
        translation = 2.0 * _quaternion_product(bd, conjugate)[:, :3]
        rotation = Rotation.from_quat(br).as_matrix()
        out[f] = np.einsum("vab,vb->va", rotation, vertices) + translation
    return out


def _quaternion_product(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of quaternions (..., 4), scalar last."""
    av, aw = a[..., :3], a[..., 3:]
    bv, bw = b[..., :3], b[..., 3:]
    return np.concatenate(
        [aw * bv + bw * av + np.cross(av, bv), aw * bw - np.sum(av * bv, axis=-1, keepdims=True)], axis=-1
    )


def twist_tube(length: float = 8.0, radius: float = 1.0, *, rings: int = 81, sides: int = 32):
    """A closed tube along z (flat caps), ``rings`` rings from ``-length/2`` to ``length/2``: (vertices, faces)."""
    z = np.linspace(-0.5 * length, 0.5 * length, rings)
    angle = np.linspace(0.0, 2.0 * np.pi, sides, endpoint=False)
    ring = np.stack([radius * np.cos(angle), radius * np.sin(angle)], axis=1)
    vertices = np.concatenate(
        [np.column_stack([np.tile(ring, (rings, 1)), np.repeat(z, sides)]), [[0.0, 0.0, z[0]], [0.0, 0.0, z[-1]]]]
    )
    faces = []
    for r in range(rings - 1):
        for k in range(sides):
            a, b = r * sides + k, r * sides + (k + 1) % sides
            faces += [[a, b, b + sides], [a, b + sides, a + sides]]
    bottom, top = rings * sides, rings * sides + 1
    for k in range(sides):
        faces.append([bottom, (k + 1) % sides, k])
        top_ring = (rings - 1) * sides
        faces.append([top, top_ring + k, top_ring + (k + 1) % sides])
    return vertices, np.asarray(faces, dtype=np.int64)


def twist_collapse(angles_degrees=(90.0, 120.0, 150.0), *, voxel_length: float = 0.1, device=None) -> list[dict]:
    """Candy wrapper of linear blend vs dual-quaternion skinning: a tube twisted at its middle joint.

    The tube (length 8, radius 1) is bound by :func:`skin_weights` to a two-bone chain along its
    axis; the second bone turns about the axis by each angle. Measured per angle and method: the
    volume of the slab within one radius of the joint (rest = 1) and the smallest distance of a
    vertex of that slab from the axis (rest = the radius; linear blending pulls it in).
    """
    from rigwarp.mesh_io import as_mesh
    from rigwarp.voxelize import voxelize_mesh

    vertices, faces = twist_tube()
    mesh = as_mesh(vertices, faces)
    positions = np.array([[0.0, 0.0, -4.0], [0.0, 0.0, 0.0], [0.0, 0.0, 4.0]])
    parents = np.array([-1, 0, 1])
    bind = np.tile(np.eye(4), (3, 1, 1))
    bind[:, :3, 3] = positions
    rest = local_from_world(bind, parents)
    names = ["upper", "lower", "end"]
    logic = LogicSkeleton(names, parents, rest, np.array([False, False, True]), source="twist")
    rig = Rig(
        joint_names=names,
        parents=parents,
        bind_transforms=bind,
        rest_transforms=rest,
        logic=logic,
        geometric=None,
        limb_nodes={},
        limb_joints={},
    )
    grid = voxelize_mesh(mesh, voxel_length=voxel_length, device=device)
    indices, weights = skin_weights(rig, mesh, grid, influences=INFLUENCES, device=device)
    slab = np.flatnonzero(np.abs(vertices[:, 2]) <= 1.0)
    slab_faces = faces[np.all(np.isin(faces, slab), axis=1)]
    rows = []
    for degrees in angles_degrees:
        turn = np.eye(4)
        turn[:3, :3] = Rotation.from_euler("z", degrees, degrees=True).as_matrix()
        skinning = np.stack([np.eye(4), turn, turn])[None]  # about the joint at the origin
        for method, deform in (("linear blend", linear_blend), ("dual quaternion", dual_quaternion_blend)):
            moved = deform(vertices, indices, weights, skinning)[0]
            rows.append(
                {
                    "angle": degrees,
                    "method": method,
                    "volume": _slab_volume(moved, slab_faces) / _slab_volume(vertices, slab_faces),
                    "min_radius": float(np.linalg.norm(moved[slab, :2], axis=1).min()),
                }
            )
    return rows


def _slab_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Volume between a tube's open slab of faces and its axis: the signed cone volumes to the slab's
    axis points at each triangle's height (closes the slab's ends without caps) [units^3]."""
    a, b, c = vertices[faces[:, 0]], vertices[faces[:, 1]], vertices[faces[:, 2]]
    centre = np.zeros_like(a)
    centre[:, 2] = (a[:, 2] + b[:, 2] + c[:, 2]) / 3.0
    return float(abs(np.einsum("ij,ij->i", a - centre, np.cross(b - centre, c - centre)).sum()) / 6.0)


def hard_pose_skinning(character: Character, logic: LogicSkeleton, names: tuple[str, ...]) -> np.ndarray:
    """True skinning matrices (P, J, 4, 4) of the named hard poses (end sites turn with their parent)."""
    specs = {spec.name: spec for spec in HARD_POSES}
    out = []
    for name in names:
        rotations, _ = hard_pose(character, specs[name])  # a whole-body turn changes no vertex error
        full = np.empty((logic.joint_count, 3, 3))
        full[: character.joint_count] = rotations
        for j in range(character.joint_count, logic.joint_count):
            full[j] = full[logic.parents[j]]
        out.append(skinning_from_rotations(full[None], logic)[0])
    return np.asarray(out).reshape(-1, logic.joint_count, 4, 4)


_BEFORE = {"part_limit": False, "smoothing": 0.0, "rigid_head": False}


def time_skin_weights(character: Character, *, voxel_size: float, repeat: int, device=None) -> dict[str, float]:
    """Warm best-of-``repeat`` times [s] of :func:`skin_weights` (and of ``ours before``) with the fitted rig."""
    logic = character_logic(character)
    geometric = extract_skeleton(character.mesh, voxel_size=voxel_size, device=device)
    rig = fit_character(character, logic, geometric)
    times = {}
    for key, options in (("seconds", {}), ("before", _BEFORE)):
        skin_weights(rig, character.mesh, geometric.solid, influences=INFLUENCES, device=device, **options)  # warm
        best = float("inf")
        for _ in range(repeat):
            wp.synchronize_device(device)
            start = time.perf_counter()
            skin_weights(rig, character.mesh, geometric.solid, influences=INFLUENCES, device=device, **options)
            wp.synchronize_device(device)
            best = min(best, time.perf_counter() - start)
        times[key] = best
    return {
        **times,
        "solid_voxels": float(geometric.solid.voxel_count),
        "grid": "x".join(str(n) for n in geometric.solid.shape),
    }


def rigid_deviation(vertices: np.ndarray, indices: np.ndarray, weights: np.ndarray, skinning: np.ndarray) -> np.ndarray:
    """Distance [mesh units] (F, V) of each skinned vertex from the best rigid motion of the set, per frame.

    The rigid motion is the least-squares one (Kabsch) from the rest ``vertices`` (V, 3) onto the
    linear-blend-skinned ones; a part that moves rigidly gives 0.
    """
    homogeneous = np.concatenate([vertices, np.ones((len(vertices), 1))], axis=1)
    rest = vertices - vertices.mean(axis=0)
    out = np.empty((len(skinning), len(vertices)))
    for f, matrices in enumerate(skinning):
        blended = np.einsum("vn,vnab->vab", weights.astype(np.float64), matrices[indices])
        moved = np.einsum("vab,vb->va", blended[:, :3], homogeneous)
        moved -= moved.mean(axis=0)
        u, _, vt = np.linalg.svd(rest.T @ moved)
        flip = np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))])
        rotation = (u @ flip @ vt).T
        out[f] = np.linalg.norm(moved - rest @ rotation.T, axis=1)
    return out


def cmu_head_check(character: Character, bvh: Path, *, stride: int = 8, device=None, **options) -> dict[str, float]:
    """The head of ``character`` rigged by rigwarp with a CMU skeleton and moved by its motion.

    Rigs with :func:`rigwarp.pipeline.rig` (automatic limbs), weights by :func:`skin_weights` with
    ``options``, motion by :func:`retarget_motion` (every ``stride``-th frame). Head vertices are those
    the character's own skin gives at least 0.5 (``head``) or 0.9 (``rigid``) of the head joint.

    Returns:
        ``arm_weighted``: head vertices with any weight on a joint of either arm (the subtree that
        parts from the head chain towards each hand); ``max`` / ``mean``: deviation of the ``rigid``
        head vertices from their best rigid motion over the frames [% of height]; ``head_max``: the
        same over the ``head`` vertices (the neck's lower rim included).
    """
    from rigwarp.pipeline import rig as rig_mesh

    fitted = rig_mesh(character.mesh, bvh, device=device)
    indices, weights = skin_weights(
        fitted, character.mesh, fitted.geometric.solid, influences=INFLUENCES, device=device, **options
    )
    parents = fitted.parents

    def ancestors(joint: int) -> list[int]:
        out = []
        while joint >= 0:
            out.append(int(joint))
            joint = parents[joint]
        return out

    head_chain = ancestors(fitted.limb_joints["head"])
    arms: set[int] = set()
    for tag in ("left_hand", "right_hand"):
        chain = ancestors(fitted.limb_joints[tag])
        parting = next(k for k, j in enumerate(chain) if j in head_chain)
        arm_root = chain[parting - 1]
        arms |= {j for j in range(fitted.joint_count) if arm_root in ancestors(j)}
    true_head = character.dense_weights()[:, major_joints(character)["head"]]
    head = np.flatnonzero(true_head >= 0.5)
    rigid = np.flatnonzero(true_head >= 0.9)
    arm_weight = np.where(np.isin(indices, sorted(arms)), weights, 0.0).sum(axis=1)
    animation = retarget_motion(fitted, stride=stride, up_axis=character.mesh.up_axis)
    skinning = world_animation(animation, parents) @ np.linalg.inv(fitted.bind_transforms)[None]
    vertices = character.mesh.vertices
    rigid_dev = rigid_deviation(vertices[rigid], indices[rigid], weights[rigid], skinning) / character.height * 100
    head_dev = rigid_deviation(vertices[head], indices[head], weights[head], skinning) / character.height * 100
    return {
        "arm_weighted": int((arm_weight[head] > 0).sum()),
        "head_vertices": len(head),
        "rigid_vertices": len(rigid),
        "max": float(rigid_dev.max()),
        "mean": float(rigid_dev.mean()),
        "head_max": float(head_dev.max()),
        "head_mean": float(head_dev.mean()),
    }


def _table(results: list[CharacterResult], which: str) -> str:
    """One row per character: ``mean / p95`` [% of height] of every method (and the weights times)."""
    header = ["character", "vertices", "poses"] + [f"{method} mean / p95 %" for method in METHODS]
    if which == "true_joints":
        header += ["ours s", "bone heat s"]
    else:
        header += ["ours mean, unaligned %", "joint error %"]
    rows = []
    for r in results:
        errors = getattr(r, which)
        if not errors:
            continue
        row = [r.name, r.vertex_count, r.frames if which == "true_joints" else r.frames - r.hard_pose_count]
        for method in METHODS:
            mean, p95, _ = errors.get(method, (float("nan"),) * 3)
            row.append(f"{mean:.3f} / {p95:.3f}")
        if which == "true_joints":
            row += [round(r.seconds.get("ours", float("nan")), 2), round(r.seconds.get("bone heat", float("nan")), 2)]
        else:
            row += [round(r.raw_error, 3), round(r.joint_error, 3)]
        rows.append(row)
    return markdown_table(header, rows)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cpu", help="Warp device, e.g. cpu or cuda (default: %(default)s)")
    parser.add_argument("--quick", action="store_true", help="CesiumMan + Quaternius, 3 frames, 2 hard poses")
    parser.add_argument("--repeat", type=int, default=3, help="timed skin_weights runs (default: %(default)s)")
    parser.add_argument("--data-dir", type=Path, default=None, help="shared data folder (default: ../shared/data)")
    parser.add_argument("--no-write", action="store_true", help="print only; leave BENCHMARKS.md alone")
    args = parser.parse_args(argv)

    wp.config.quiet = True
    wp.init()
    device = wp.get_device(args.device)  # CUDA TIMING: run with --device cuda on a GPU machine
    data_dir = default_data_dir() if args.data_dir is None else args.data_dir
    source = load_skeleton(data_dir / CMU_BVH)
    labels = ("cesiumman", "quaternius") if args.quick else QUALITY_CHARACTERS
    frame_count = 3 if args.quick else MOTION_FRAMES
    poses = HARD_POSE_NAMES[:2] if args.quick else HARD_POSE_NAMES

    results = []
    for label in labels:
        character = load_quaternius(data_dir) if label == "quaternius" else ALL_CHARACTERS[label](data_dir)
        start = time.perf_counter()
        try:
            result = evaluate(
                character,
                source,
                frame_count=frame_count,
                end_to_end=label in END_TO_END_CHARACTERS,
                hard_poses=poses,
                device=device,
            )
        except (KeyError, IndexError, ValueError) as error:  # a rig the motion transfer cannot map
            print(f"{label}: skipped ({type(error).__name__}: {error})")
            continue
        results.append(result)
        print(f"{label}: {time.perf_counter() - start:.1f} s")
        for table in ("true_joints", "end_to_end"):
            for method, (mean, p95, area) in getattr(result, table).items():
                print(f"  {table:11s} {method:17s} mean {mean:.3f}%  p95 {p95:.3f}%  area mean {area:.3f}%")

    makehuman = load_makehuman(data_dir)
    sizes = TIMING_SIZES[:1] if args.quick else TIMING_SIZES
    repeat = 1 if args.quick else args.repeat
    timings = []
    for size in sizes:
        timing = time_skin_weights(makehuman, voxel_size=size, repeat=repeat, device=device)
        timings.append(
            [
                f"{size * 100:.2f} %",
                timing["grid"],
                int(timing["solid_voxels"]),
                device.alias,
                round(timing["seconds"], 3),
                round(timing["before"], 3),
            ]
        )
        print(
            f"skin_weights at {size * 100:.2f}% on {device.alias}: {timing['seconds']:.3f} s "
            f"(grid {timing['grid']}, {int(timing['solid_voxels'])} solid voxels)"
        )

    cesiumman = load_cesiumman(data_dir)
    head = {
        label: cmu_head_check(cesiumman, data_dir / CMU_BVH, stride=8, device=device, **options)
        for label, options in (("ours", {}), ("ours before", _BEFORE))
    }
    head_rows = [
        [label, h["arm_weighted"], h["head_vertices"], round(h["max"], 3), round(h["mean"], 4), round(h["head_max"], 3)]
        for label, h in head.items()
    ]
    print(head)
    twist = twist_collapse(device=device)
    twist_rows = [[r["angle"], r["method"], round(r["volume"], 3), round(r["min_radius"], 3)] for r in twist]
    print(twist_rows)
    text = "\n\n".join(
        [
            f"Machine: {machine_description(device.alias)}.",
            "Vertex distance between the character's own skinning and each method's, over "
            f"{frame_count} frames of CMU 01_01 (rest-corrected world rotations of the major joints) and the "
            f"hard poses {', '.join(poses)} (true joints only), "
            f"as % of the character's height; voxel size {VOXEL_SIZE * 100:.2f} %, {INFLUENCES} influences. "
            "Generated by `python benchmarks/bench_skin.py`" + (" --quick" if args.quick else "") + ".",
            "**True joints** (every method bound at the true joints, same true skinning matrices: only the "
            "weights differ):",
            _table(results, "true_joints"),
            "**End to end** (rigwarp's fitted joints and weights, retargeted motion, against the reference):",
            _table(results, "end_to_end"),
            "**CesiumMan's head** (rigged by `rigwarp.pipeline.rig` with the CMU 01_01 skeleton, automatic limbs, "
            "every 8th frame of the clip; head vertices: the character's own head weight >= 0.5, rigid ones >= 0.9; "
            "deviation from the best rigid motion of the rigid head vertices, % of the height):",
            markdown_table(
                ["weights", "head vertices on an arm joint", "head vertices", "max %", "mean %", "max % (>= 0.5)"],
                head_rows,
            ),
            "**Twist** (`twist_collapse`: a tube of radius 1 and length 8 bound by `skin_weights` to a two-bone "
            "chain, the second bone turned about the axis; within one radius of the joint: volume, rest = 1, and "
            "the smallest distance of a vertex from the axis, rest = 1; dual quaternion is our own numpy "
            "`dual_quaternion_blend`, what `--skinning dqs` asks UsdSkel for; glTF has only linear blending):",
            markdown_table(["twist degrees", "skinning", "volume", "min radius"], twist_rows),
            f"**skin_weights time** (MakeHuman body, 26,756 triangles, fitted rig, warm, best of {repeat}):",
            markdown_table(["voxel size", "grid", "solid voxels", "device", "seconds", "ours before s"], timings),
        ]
    )
    print(text)
    if not args.no_write:
        update_section("skin_quality" if device.is_cpu else f"skin_quality_{device.alias.split(':')[0]}", text)


if __name__ == "__main__":
    main()
