"""Mesh -> geometric skeleton: voxelize, thin and walk the curve into a tree (the first half of the method).

:func:`extract_skeleton` is what :mod:`rigwarp.pipeline` runs first and what
:mod:`rigwarp.diagnose` re-runs at smaller voxel sizes; it sits below both so data flows one way.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable

import numpy as np
import warp as wp

from .device import resolve_device, to_host
from .memory import check_pipeline_memory
from .mesh_io import load_mesh
from .thin import thin_device
from .tree import build_skeleton_tree
from .types import GeometricSkeleton, Mesh, VoxelGrid
from .voxel_lists import grid_from_voxels, object_voxels
from .voxelize import voxelize_mesh_device

__all__ = [
    "StageCallback",
    "StageStartCallback",
    "StageTimer",
    "as_mesh",
    "extract_skeleton",
    "extract_skeleton_device",
    "grids_to_host",
]

StageCallback = Callable[[str, float], None]
"""Called with (stage name, seconds) after each stage."""
StageStartCallback = Callable[[str], None]
"""Called with the stage name as each stage starts (for progress on long stages)."""


def as_mesh(mesh: Mesh | str | os.PathLike) -> Mesh:
    """``mesh`` itself, or the mesh loaded from that file (:func:`rigwarp.mesh_io.load_mesh`)."""
    return mesh if isinstance(mesh, Mesh) else load_mesh(mesh)


class StageTimer:
    """Times each stage and reports its start and end to optional callbacks."""

    def __init__(self, on_stage: StageCallback | None, on_start: StageStartCallback | None = None):
        self.on_stage = on_stage
        self.on_start = on_start
        self.timings: dict[str, float] = {}

    def run(self, name: str, work, *args, **kwargs):
        if self.on_start is not None:
            self.on_start(name)
        start = time.perf_counter()
        result = work(*args, **kwargs)
        self.timings[name] = time.perf_counter() - start
        if self.on_stage is not None:
            self.on_stage(name, self.timings[name])
        return result


# rigwarp.pipeline.extract_labelled mirrors these keywords and passes them on (a parameter list, not logic).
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
    return extract_skeleton_device(mesh, voxel_size, voxel_length, inside, max_voxels, device, on_stage)[0]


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


def extract_skeleton_device(
    mesh, voxel_size, voxel_length, inside, max_voxels, device, on_stage, on_stage_start=None
) -> tuple[GeometricSkeleton, wp.array]:
    """:func:`extract_skeleton`, also returning the solid's occupancy still on the device (for skinning).

    ``on_stage_start``, where given, is called with each stage's name as it starts.

    Returns:
        The skeleton and the solid's occupancy, a Warp array of shape (nx, ny, nz), uint8, on ``device``.
    """
    mesh = as_mesh(mesh)
    device = resolve_device(device)
    check_pipeline_memory(mesh, voxel_size=voxel_size, voxel_length=voxel_length, inside=inside, device=device)
    stages = StageTimer(on_stage, on_stage_start)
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
