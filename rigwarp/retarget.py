"""Retargeting the logic skeleton's motion onto a fitted rig.

The rig's bind pose is the mesh's own (arbitrary) pose; the motion was recorded relative to the
logic skeleton's rest pose (often a T-pose). :func:`rigwarp.fit.fit` gives every joint the bind
rotation ``B[j] = G[j] @ R_rest_world[j]``, where ``G[j]`` is the constant rest-pose correction that
turns the logic rest pose into the mesh's pose. Playing the source's world rotations ``S[j](t)``
directly on the target (target world rotation = ``S[j](t)``) then undoes that correction at the
source's rest frame and follows the source exactly afterwards: the skinning transform
``S[j](t) @ inv(B[j])`` equals ``inv(G[j])`` at the source rest pose, i.e. the mesh is brought from
its pose into the logic rest pose first, then moved as the source moves.

Bone lengths are the target's: each child's local translation is the source's local translation
direction scaled to the fitted bone length, so that every bone's world direction equals the
source's in every frame, also below joints with several children (hips, chest) whose fitted
children are not a rigid rotation of the rest ones. The root translation is the source's scaled by
the ratio of leg lengths (the ratio of hip heights in a standing pose), horizontally anchored at
the rig's hip and vertically at the mesh's ground (its lowest point along the up axis). The source's
root height is measured from the source's own ground, the lowest any of its joints comes in the
frames retargeted (MakeHuman's ``tpose.bvh`` has its feet 8 units below the origin, a CMU file at 0).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from .errors import InputError
from .transforms import compose, world_from_local
from .types import JointAnimation, Rig

__all__ = ["retarget_motion", "source_world_transforms", "world_animation"]


def source_world_transforms(rig: Rig, frames: np.ndarray | None = None) -> np.ndarray:
    """World transforms of the logic skeleton's motion [file units], shape (F, J, 4, 4)."""
    motion = rig.logic.motion
    if motion is None:
        raise InputError(f"{rig.logic.source}: the skeleton file has no motion to retarget")
    index = np.arange(motion.frame_count) if frames is None else np.asarray(frames)
    rotations = Rotation.from_quat(motion.rotations[index].reshape(-1, 4)).as_matrix()
    local = compose(rotations.reshape(len(index), -1, 3, 3), motion.translations[index])
    return world_from_local(local, rig.logic.parents)


def retarget_motion(
    rig: Rig,
    *,
    frame_range: tuple[int, int] | None = None,
    stride: int = 1,
    up_axis: str = "Y",
    ground: float | None = None,
) -> JointAnimation:
    """Retarget the logic skeleton's motion onto the rig (see the module docstring).

    Args:
        rig: A fitted rig whose logic skeleton carries a motion.
        frame_range: ``(first, stop)`` source frames, stop exclusive; ``None`` for all.
        stride: Take every ``stride``-th source frame.
        up_axis: ``"Y"`` or ``"Z"``: the axis the source's root height is measured along.
        ground [mesh units]: Height of the target's ground along ``up_axis``; ``None`` takes the
            lowest vertex of the geometric skeleton's solid grid.

    Returns:
        Local joint transforms per frame for every rig joint, at the source's frame rate divided by
        ``stride``; time code ``f`` is output frame ``f``, starting at 0.

    Raises:
        InputError: If there is no motion, or the frame range or stride is invalid.
    """
    motion = rig.logic.motion
    if motion is None or motion.frame_count == 0:
        raise InputError(f"{rig.logic.source}: the skeleton file has no motion to retarget")
    if stride < 1:
        raise InputError(f"stride must be >= 1, got {stride}")
    first, stop = (0, motion.frame_count) if frame_range is None else frame_range
    if first >= stop:
        raise InputError(f"frame range {first}:{stop} is empty or reversed; give FIRST:STOP with FIRST < STOP")
    if not 0 <= first < stop <= motion.frame_count:
        raise InputError(
            f"frame range {first}:{stop} is outside the motion's frames 0:{motion.frame_count} (stop exclusive)"
        )
    frames = np.arange(first, stop, stride)
    parents = rig.parents
    up = {"Y": 1, "Z": 2}.get(str(up_axis).upper())
    if up is None:
        raise InputError(f"up_axis must be 'Y' or 'Z', got {up_axis!r}")

    rotations = motion.rotations[frames]  # (F, J, 4): local rotations, the source's own
    source_translations = motion.translations[frames]
    bind_local = rig.rest_transforms[:, :3, 3]
    bone_length = np.linalg.norm(bind_local, axis=1)
    length = np.linalg.norm(source_translations, axis=2, keepdims=True)
    safe = np.where(length > 1e-12, length, 1.0)
    translations = np.where(length > 1e-12, source_translations / safe * bone_length[None, :, None], bind_local)

    roots = np.flatnonzero(parents < 0)
    scale = _leg_scale(rig)
    if ground is None:
        solid = rig.geometric.solid if rig.geometric is not None else None
        if solid is not None and solid.voxel_count:
            # The lowest solid layer along the up axis, without listing every voxel of a fine grid.
            layers = np.asarray(solid.occupancy).any(axis=tuple(a for a in range(3) if a != up))
            ground = float(solid.origin[up]) + float(np.argmax(layers)) * solid.voxel_length
        else:
            ground = float(rig.positions[:, up].min())
    source_ground = float(source_world_transforms(rig, frames)[:, :, up, 3].min())
    for r in roots:
        source = motion.translations[frames, r]
        anchored = rig.bind_transforms[r, :3, 3] + scale * (source - motion.translations[first, r])
        anchored[:, up] = ground + scale * (source[:, up] - source_ground)
        translations[:, r] = anchored
    return JointAnimation(
        translations=translations,
        rotations=np.asarray(rotations, dtype=np.float64),
        scales=np.ones_like(translations),
        frames_per_second=_file_rate(motion.frame_time) / stride,
        start_frame=0,
    )


def _file_rate(frame_time: float) -> float:
    """Frames per second of a file's frame time, a whole rate where the file rounded one.

    BVH stores ``Frame Time: 0.008333`` for 120 fps, whose inverse is 120.0048; written as
    USD's timeCodesPerSecond that is a rate no tool plays at. A rate within 5e-4 (relative) of a
    whole number is taken as that number: six printed decimals err by at most 1.2e-4 at 240 fps,
    while NTSC's 29.97 / 23.976 (1e-3 off 30 / 24) stay as they are.
    """
    rate = 1.0 / frame_time
    whole = round(rate)
    return float(whole) if whole > 0 and abs(rate - whole) <= 5e-4 * whole else rate


def _leg_scale(rig: Rig) -> float:
    """Mesh units per file unit from the fitted and logic leg lengths (hips down to each foot end)."""
    hips = rig.limb_joints.get("hips", int(np.flatnonzero(rig.parents < 0)[0]))
    rest = rig.logic.world_rest_transforms()[:, :3, 3]
    fitted, logic = 0.0, 0.0
    for tag in ("left_foot", "right_foot"):
        j = rig.limb_joints[tag]
        while j != hips and j >= 0:
            p = int(rig.parents[j])
            fitted += float(np.linalg.norm(rig.positions[j] - rig.positions[p]))
            logic += float(np.linalg.norm(rest[j] - rest[p]))
            j = p
    return fitted / logic if logic > 0 else 1.0


def world_animation(animation: JointAnimation, parents: np.ndarray) -> np.ndarray:
    """World transforms of an animation, shape (F, J, 4, 4), by forward kinematics."""
    rotations = Rotation.from_quat(animation.rotations.reshape(-1, 4)).as_matrix()
    local = compose(rotations.reshape(*animation.rotations.shape[:2], 3, 3), animation.translations)
    return world_from_local(local, parents)
