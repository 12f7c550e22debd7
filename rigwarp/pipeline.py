"""The whole method in order: mesh -> voxels -> curve skeleton -> tree -> fitted rig -> weights -> motion."""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .device import resolve_device, to_host
from .diagnose import check_pipeline_memory, check_usable_ends
from .fit import LimbPick, fit
from .gltf import GLTF_SUFFIXES, write_gltf
from .mesh_io import load_mesh
from .retarget import retarget_motion
from .skeleton_io import load_skeleton
from .skin import SKINNING_METHOD, skin_weights
from .thin import thin_device
from .tree import build_skeleton_tree
from .types import GeometricSkeleton, JointAnimation, LogicSkeleton, Mesh, Rig, VoxelGrid
from .usdskel import USD_SUFFIXES, write_usd
from .voxel_lists import grid_from_voxels, object_voxels
from .voxelize import voxelize_mesh_device
from .writing import check_output_path

__all__ = ["RigResult", "extract_skeleton", "rig", "rig_to_usd"]

StageCallback = Callable[[str, float], None]


def _as_mesh(mesh: Mesh | str | os.PathLike) -> Mesh:
    return mesh if isinstance(mesh, Mesh) else load_mesh(mesh)


def _as_logic(skeleton: LogicSkeleton | str | os.PathLike) -> LogicSkeleton:
    return skeleton if isinstance(skeleton, LogicSkeleton) else load_skeleton(skeleton)


class _Stages:
    """Times each stage and reports it to an optional callback."""

    def __init__(self, on_stage: StageCallback | None):
        self.on_stage = on_stage
        self.timings: dict[str, float] = {}

    def run(self, name: str, work, *args, **kwargs):
        start = time.perf_counter()
        result = work(*args, **kwargs)
        self.timings[name] = time.perf_counter() - start
        if self.on_stage is not None:
            self.on_stage(name, self.timings[name])
        return result


def extract_skeleton(
    mesh: Mesh | str | os.PathLike,
    *,
    voxel_size: float = 0.0065,
    voxel_length: float | None = None,
    inside: str = "auto",
    max_voxels: int = 512**3,
    device=None,
    on_stage: StageCallback | None = None,
) -> GeometricSkeleton:
    """Voxelize, thin and walk a mesh into its geometric skeleton.

    Args:
        mesh: A :class:`Mesh` or a mesh file path.
        voxel_size: Voxel edge as a fraction of the model's largest extent (0.0065 = 0.65%).
        voxel_length [mesh units]: Absolute voxel edge; overrides ``voxel_size``.
        inside: Inside test, ``"auto"``, ``"crossings"`` or ``"winding"`` (see
            :func:`rigwarp.voxelize.voxelize_mesh`).
        max_voxels: Largest grid allowed, in voxels (512^3 by default, 128 MiB of occupancy; raise it for
            finer grids on machines with the memory, which is checked before anything is allocated).
        device: Warp device (``None``: Warp's default).
        on_stage: Called with (stage name, seconds) after each stage.

    Returns:
        The geometric skeleton; its ``timings`` hold ``voxelize``, ``thin`` and ``tree`` [s].
    """
    return _extract(mesh, voxel_size, voxel_length, inside, max_voxels, device, on_stage)[0]


def grids_to_host(occupancy, curve_device, origin, length) -> tuple[VoxelGrid, VoxelGrid, np.ndarray]:
    """The solid and the curve of a device-resident extraction as host grids, and the curve's voxels.

    The solid is copied (:func:`rigwarp.device.to_host`). The curve is a few thousand voxels of the
    grid, so only its voxel list (ascending linear indices) crosses to the host and the dense grid
    is rebuilt from it.
    """
    curve_voxels = object_voxels(curve_device)
    solid = VoxelGrid(to_host(occupancy), origin, length)
    curve = VoxelGrid(grid_from_voxels(curve_voxels, tuple(curve_device.shape)), np.array(origin, copy=True), length)
    return solid, curve, curve_voxels


def _extract(mesh, voxel_size, voxel_length, inside, max_voxels, device, on_stage):
    """:func:`extract_skeleton`, also returning the solid's occupancy still on the device (for skinning)."""
    mesh = _as_mesh(mesh)
    device = resolve_device(device)
    check_pipeline_memory(mesh, voxel_size=voxel_size, voxel_length=voxel_length, inside=inside, device=device)
    stages = _Stages(on_stage)
    # The occupancy stays on the device from voxelization through thinning; both grids are read back
    # once, for the host-side tree. (On CUDA the voxelize time is then partly counted in thin's.)
    occupancy, origin, length = stages.run(
        "voxelize",
        voxelize_mesh_device,
        mesh,
        voxel_size=voxel_size,
        voxel_length=voxel_length,
        inside=inside,
        max_voxels=max_voxels,
        device=device,
    )
    curve_device, _ = stages.run("thin", thin_device, occupancy, device=device)
    solid, curve, curve_voxels = grids_to_host(occupancy, curve_device, origin, length)
    # The tree's voxel lists are made on the device, from the grids still there.
    skeleton = stages.run("tree", build_skeleton_tree, curve, solid, curve_voxels=curve_voxels, solid_device=occupancy)
    skeleton.timings.update(stages.timings)
    return skeleton, occupancy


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
        joint_placement: ``"refined"`` (default), ``"arclength"`` or ``"paper"``; see :func:`rigwarp.fit.fit`.
        voxel_size, voxel_length, max_voxels, device: As for :func:`extract_skeleton`.
    """
    mesh = _as_mesh(mesh)
    geometric = extract_skeleton(
        mesh, voxel_size=voxel_size, voxel_length=voxel_length, max_voxels=max_voxels, device=device
    )
    check_usable_ends(mesh, geometric, device=device)
    return fit(_as_logic(skeleton), geometric, limbs=limbs, limb_joints=limb_joints, joint_placement=joint_placement)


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
    stages = _Stages(on_stage)
    mesh = stages.run("load", _as_mesh, mesh)
    logic = stages.run("load skeleton", _as_logic, skeleton)
    geometric, occupancy = _extract(mesh, voxel_size, voxel_length, "auto", max_voxels, device, on_stage)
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
            "rigwarp:version": _version(),
            "rigwarp:skinning": SKINNING_METHOD,
            "rigwarp:voxelSize": float(geometric.voxel_size),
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


def _version() -> str:
    from . import __version__

    return __version__
