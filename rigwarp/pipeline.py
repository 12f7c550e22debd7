"""The whole method in order: mesh -> voxels -> curve skeleton -> tree -> fitted rig -> weights -> motion."""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ._version import __version__
from .diagnose import check_usable_ends
from .extract import StageCallback, StageTimer, as_mesh, extract_skeleton, extract_skeleton_device
from .fit import LimbPick, fit
from .gltf import GLTF_SUFFIXES, write_gltf
from .retarget import retarget_motion
from .skeleton_io import load_skeleton
from .skin import SKINNING_METHOD, skin_weights
from .types import JointAnimation, LogicSkeleton, Mesh, Rig
from .usdskel import USD_SUFFIXES, write_usd
from .writing import check_output_path

__all__ = ["RigResult", "extract_skeleton", "rig", "rig_to_usd"]


def _as_logic(skeleton: LogicSkeleton | str | os.PathLike) -> LogicSkeleton:
    return skeleton if isinstance(skeleton, LogicSkeleton) else load_skeleton(skeleton)


@dataclass
class RigResult:
    """Everything :func:`rig_to_usd` made: the rig, its weights and motion, and stage times [s]."""

    mesh: Mesh
    rig: Rig
    joint_indices: np.ndarray
    joint_weights: np.ndarray
    animation: JointAnimation | None
    path: Path | None
    timings: dict[str, float] = field(default_factory=dict)


def rig(
    mesh: Mesh | str | os.PathLike,
    skeleton: LogicSkeleton | str | os.PathLike,
    *,
    limbs: Mapping[str, LimbPick] | str = "auto",
    limb_joints: Mapping[str, str] | None = None,
    joint_placement: str = "refined",
    voxel_size: float = 0.0065,
    voxel_length: float | None = None,
    max_voxels: int = 512**3,
    device=None,
) -> Rig:
    """Fit a logic skeleton into a mesh in one call (extraction then :func:`rigwarp.fit.fit`).

    Args:
        mesh: A :class:`Mesh` or a mesh file.
        skeleton: A :class:`LogicSkeleton` or a BVH / USD file.
        limbs: End-node id or point [mesh units] for head, left_hand, right_hand, left_foot,
            right_foot; ``"auto"`` (or a partial mapping) labels the missing ones automatically.
        limb_joints: Logic joint names overriding the automatic limb tags.
        joint_placement: ``"refined"`` (default) or ``"arclength"`` (the paper); see :func:`rigwarp.fit.fit`.
        voxel_size, voxel_length, max_voxels, device: As for :func:`extract_skeleton`.
    """
    mesh = as_mesh(mesh)
    geometric = extract_skeleton(
        mesh, voxel_size=voxel_size, voxel_length=voxel_length, max_voxels=max_voxels, device=device
    )
    check_usable_ends(mesh, geometric, device=device)
    return fit(_as_logic(skeleton), geometric, limbs=limbs, limb_joints=limb_joints, joint_placement=joint_placement)


# rig's keywords again, on purpose: rig_to_usd is rig plus skinning, motion and writing.
def rig_to_usd(
    mesh: Mesh | str | os.PathLike,
    skeleton: LogicSkeleton | str | os.PathLike,
    output: str | os.PathLike | None,
    *,
    limbs: Mapping[str, LimbPick] | str = "auto",
    limb_joints: Mapping[str, str] | None = None,
    joint_placement: str = "refined",
    voxel_size: float = 0.0065,
    voxel_length: float | None = None,
    max_voxels: int = 512**3,
    influences: int = 4,
    frame_range: tuple[int, int] | None = None,
    stride: int = 1,
    animate: bool = True,
    debug_layer: bool = False,
    device=None,
    on_stage: StageCallback | None = None,
) -> RigResult:
    """The whole ``rigwarp rig`` job: extract, fit, skin, retarget and write UsdSkel.

    Args:
        output: ``.usda`` / ``.usdc`` / ``.usd`` (UsdSkel) or ``.glb`` / ``.gltf`` (glTF 2.0, derived
            from the same rig, weights and motion) path, or ``None`` to skip writing.
        influences: Joints per vertex in the skin weights.
        frame_range, stride: Which source frames to retarget (see :func:`rigwarp.retarget.retarget_motion`).
        animate: Retarget and write the file's motion where it has one.
        debug_layer: Also write the geometric skeleton's inspection prims.
        Other arguments: as for :func:`rig`.
    """
    if output is not None:  # a bad output path fails before the work, not after it
        check_output_path(output, USD_SUFFIXES + GLTF_SUFFIXES, "a rigged asset")
    stages = StageTimer(on_stage)
    mesh = stages.run("load", as_mesh, mesh)
    logic = stages.run("load skeleton", _as_logic, skeleton)
    geometric, occupancy = extract_skeleton_device(mesh, voxel_size, voxel_length, "auto", max_voxels, device, on_stage)
    check_usable_ends(mesh, geometric, device=device)
    stages.timings.update({k: v for k, v in geometric.timings.items() if k in ("voxelize", "thin", "tree")})
    fitted = stages.run(
        "fit", fit, logic, geometric, limbs=limbs, limb_joints=limb_joints, joint_placement=joint_placement
    )
    indices, weights = stages.run(
        "skin",
        skin_weights,
        fitted,
        mesh,
        geometric.solid,
        influences=influences,
        occupancy_device=occupancy,
        device=device,
    )
    animation = None
    if animate and logic.motion is not None and logic.motion.frame_count > 0:
        animation = stages.run(
            "retarget", retarget_motion, fitted, frame_range=frame_range, stride=stride, up_axis=mesh.up_axis
        )
    path = None
    if output is not None:
        metadata = {
            "rigwarp:version": __version__,
            "rigwarp:skinning": SKINNING_METHOD,
            "rigwarp:voxelLength": float(geometric.voxel_length),
            "rigwarp:skeletonSource": str(logic.source),
            "rigwarp:limbNodes": {k: int(v) for k, v in fitted.limb_nodes.items()},
            "rigwarp:hipNode": int(fitted.hip_node),
        }
        if Path(output).suffix.lower() in GLTF_SUFFIXES:
            path = stages.run(
                "write",
                write_gltf,
                output,
                fitted,
                mesh,
                weights=(indices, weights),
                animation=animation,
                metadata=metadata,
            )
        else:
            path = stages.run(
                "write",
                write_usd,
                output,
                fitted,
                mesh,
                weights=(indices, weights),
                animation=animation,
                debug=debug_layer,
                metadata=metadata,
            )
    return RigResult(mesh, fitted, indices, weights, animation, path, stages.timings)
