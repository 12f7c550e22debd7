"""Grid planning: the voxel grid a mesh gets, and the memory every stage will need for it.

The grid stage's ground floor: :func:`resolve_voxel_length` turns the user's relative ``voxel_size``
into an absolute edge, :func:`grid_shape` gives the padded grid around the mesh, and the estimates
(:func:`estimate_stage_bytes`, :func:`estimate_pipeline_bytes`) model the working set of every stage
(voxelize, thin, tree, skin) from the grid shape alone, so that :func:`check_pipeline_memory` and
:func:`check_voxelize_memory` can refuse a grid with a specific message, and a voxel size that fits,
before anything is allocated. Nothing here launches a kernel; :mod:`rigwarp.voxelize` and
:mod:`rigwarp.pipeline` call it.

Names: ``voxel_size`` is a fraction of the mesh's extent (the API's and CLI's size); ``voxel_length``
[mesh units] is the absolute edge (see :mod:`rigwarp.types`).
"""

from __future__ import annotations

import math
import os

import numpy as np
import warp as wp

from .device import resolve_device
from .errors import InputError
from .types import Mesh

__all__ = [
    "DEFAULT_BONE_COUNT",
    "DEFAULT_SOLID_FRACTION",
    "MEMORY_HEADROOM",
    "VOXELIZE_BYTES_PER_VOXEL",
    "available_memory_bytes",
    "check_finite_positive",
    "check_pipeline_memory",
    "check_voxelize_grid",
    "check_voxelize_memory",
    "estimate_pipeline_bytes",
    "estimate_stage_bytes",
    "grid_shape",
    "plan_grid",
    "resolve_voxel_length",
    "voxelize_device_bytes",
]

DEFAULT_BONE_COUNT = 32
"""Bones assumed by the skinning estimate when the logic skeleton is not known yet (CMU has ~30)."""

DEFAULT_SOLID_FRACTION = 0.25
"""Share of the grid's voxels assumed inside the mesh before it is voxelized (a body in its padded
bounding box fills 5-20 %; a bigger share keeps the estimate on the safe side)."""

MEMORY_HEADROOM = 0.8
"""The share of the available memory a run may plan to use (the rest for Python, USD, the mesh...)."""

VOXELIZE_BYTES_PER_VOXEL = {"crossings": 5, "winding": 9}
"""Device memory per voxel of voxelization [bytes]: uint8 occupancy + int32 crossings (+ int32
touches for the winding test). The one table both the voxelize check and the stage model read."""


# --------------------------------------------------------------------------------------------------
# The grid
# --------------------------------------------------------------------------------------------------


def resolve_voxel_length(mesh: Mesh, *, voxel_size: float = 0.0065, voxel_length: float | None = None) -> float:
    """Absolute voxel edge length [mesh units].

    Args:
        mesh: The mesh whose :attr:`~rigwarp.types.Mesh.extent` relative sizes refer to.
        voxel_size: Edge length as a fraction of the mesh's largest bounding-box edge (its "height");
            the default 0.0065 is 0.65 %.
        voxel_length [mesh units]: Absolute edge length; overrides ``voxel_size`` when given.

    Raises:
        InputError: If the size used is not a finite positive number, or the mesh has zero extent.
    """
    extent = mesh.extent if len(mesh.vertices) else 0.0
    return resolve_length(mesh.name, extent, voxel_size, voxel_length)


def resolve_length(name: str, extent: float, voxel_size: float, voxel_length: float | None) -> float:
    """:func:`resolve_voxel_length` for a mesh known by its name and extent [mesh units]."""
    if voxel_length is not None:
        check_finite_positive("voxel_length", voxel_length)
        return float(voxel_length)
    check_finite_positive("voxel_size", voxel_size)
    if voxel_size > 1.0:
        raise InputError(
            f"voxel_size is a fraction of the mesh's height and must be at most 1, got {voxel_size}; "
            "pass voxel_length for an absolute size"
        )
    if not extent > 0:
        raise InputError(f"{name}: the mesh has zero extent, so a relative voxel_size is undefined; pass voxel_length")
    return float(voxel_size) * extent


def check_finite_positive(name: str, value: float) -> None:
    """Raise :class:`InputError` naming ``name`` unless ``value`` is a finite number > 0."""
    try:
        ok = math.isfinite(float(value)) and float(value) > 0
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise InputError(f"{name} must be a finite positive number, got {value!r}")


def grid_shape(bounds: np.ndarray, length: float, padding: int) -> tuple[tuple[int, int, int], np.ndarray]:
    """Shape and origin of the padded grid around ``bounds``.

    Args:
        bounds [mesh units]: Shape (2, 3): minimum and maximum corner.
        length [mesh units]: Voxel edge length.
        padding [voxels]: Empty layers outside the box on every side.

    Returns:
        ``(nx, ny, nz)`` and the origin (corner of voxel 0) [mesh units], shape (3,), float64. The
        box is centred in the grid; every voxel centre outside the box lies in the padding, so at
        least ``padding`` layers on every side are empty.
    """
    lo, hi = np.asarray(bounds, dtype=np.float64)
    span = hi - lo
    inner = np.maximum(np.ceil(span / length).astype(np.int64), 1)
    shape = inner + 2 * padding
    origin = lo - (inner * length - span) / 2 - padding * length
    return (int(shape[0]), int(shape[1]), int(shape[2])), origin


def plan_grid(
    mesh: Mesh, *, voxel_size: float = 0.0065, voxel_length: float | None = None, padding: int = 1
) -> tuple[tuple[int, int, int], float]:
    """The grid shape and voxel edge [mesh units] that :func:`~rigwarp.voxelize.voxelize_mesh` would use.

    Raises:
        InputError: As :func:`resolve_voxel_length` does for a bad size.
    """
    length = resolve_voxel_length(mesh, voxel_size=voxel_size, voxel_length=voxel_length)
    shape, _ = grid_shape(mesh.bounds, length, padding)
    return shape, length


# --------------------------------------------------------------------------------------------------
# Memory
# --------------------------------------------------------------------------------------------------


def voxelize_device_bytes(shape: tuple[int, int, int], *, winding: bool) -> int:
    """Peak device memory [bytes] of voxelizing a grid of ``shape`` (mesh buffers excluded)."""
    per_voxel = VOXELIZE_BYTES_PER_VOXEL["winding" if winding else "crossings"]
    return int(np.prod(shape, dtype=np.int64)) * per_voxel


def estimate_stage_bytes(
    shape: tuple[int, int, int],
    *,
    solid_count: int | None = None,
    bone_count: int = DEFAULT_BONE_COUNT,
    inside: str = "crossings",
) -> dict[str, tuple[int, int]]:
    """Peak memory of every pipeline stage [bytes], split into host and device.

    The model counts the arrays each stage allocates (see the stage modules): voxelize keeps an
    int32 crossing count per voxel (and an int32 touch count for the winding test) plus the uint8
    result; thin a padded uint8 copy and two int32 candidate lists of the solid voxels; tree four
    boolean grids around the distance query on the host and, for a solid on CUDA, the uint16 line
    gaps of the distance kernels (:mod:`rigwarp.distance`) beside the solid on the device; skin an
    int32 voxel index grid, the solid voxels' coordinates and, per (solid voxel, bone) pair, int32
    distances, stamps and two frontiers. The
    solid grid (uint8) is held from voxelize to the end. Mesh, rig and USD buffers are not counted.

    Args:
        shape: Grid shape (nx, ny, nz) [voxels].
        solid_count: Voxels inside the mesh; ``None`` assumes :data:`DEFAULT_SOLID_FRACTION` of the grid.
        bone_count: Bones the skin weights are computed for.
        inside: ``"crossings"``, ``"winding"`` or ``"auto"`` (counted as winding, the larger).

    Returns:
        Stage name (``voxelize``, ``thin``, ``tree``, ``skin``) -> ``(host_bytes, device_bytes)``.
        On a CPU device both live in main memory and add up.

    Raises:
        InputError: If ``shape`` is not three non-negative integers or a count is negative.
    """
    dims = _check_shape(shape)
    voxels = int(np.prod(dims, dtype=np.int64))
    padded = int(np.prod([d + 2 for d in dims], dtype=np.int64)) if voxels else 0
    solid = math.ceil(DEFAULT_SOLID_FRACTION * voxels) if solid_count is None else int(solid_count)
    if solid < 0 or bone_count < 0:
        raise InputError(f"solid_count and bone_count must be >= 0, got {solid_count} and {bone_count}")
    voxelize = voxelize_device_bytes(dims, winding=str(inside) in ("winding", "auto"))
    pairs = solid * int(bone_count)
    held = voxels  # the solid grid, uint8, from voxelize on
    return {
        "voxelize": (voxels, voxelize + voxels),
        "thin": (held + padded + voxels, padded + 2 * 4 * solid),
        "tree": (held + voxels + 4 * padded, held + 2 * voxels),
        "skin": (held + 4 * voxels + 12 * solid + 8 * pairs, 4 * voxels + 12 * solid + 16 * pairs),
    }


def estimate_pipeline_bytes(
    shape: tuple[int, int, int],
    *,
    solid_count: int | None = None,
    bone_count: int = DEFAULT_BONE_COUNT,
    inside: str = "crossings",
    device: wp.DeviceLike = "cpu",
) -> int:
    """Peak working set [bytes] of a whole rigging run on a grid of ``shape``.

    Args:
        shape, solid_count, bone_count, inside: As for :func:`estimate_stage_bytes`.
        device: Where the kernels run: on the CPU host and device bytes add up; on CUDA the
            larger of the host and device peaks is returned (they are separate memories; see
            :func:`estimate_stage_bytes` for both).

    Returns:
        The largest stage's bytes.
    """
    stages = estimate_stage_bytes(shape, solid_count=solid_count, bone_count=bone_count, inside=inside)
    if _is_cpu(device):
        return max(host + dev for host, dev in stages.values())
    return max(max(host, dev) for host, dev in stages.values())


def available_memory_bytes(device: wp.DeviceLike = "cpu") -> int | None:
    """Memory free for a new run [bytes]: ``MemAvailable`` for the CPU, the device's free memory for CUDA.

    Returns ``None`` where it cannot be told (then nothing is refused).
    """
    if not _is_cpu(device):
        try:
            return int(resolve_device(device).free_memory)
        except Exception:  # an odd driver must not stop a run that may well fit
            return None
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, OSError, ValueError):
        return None


def check_pipeline_memory(
    mesh: Mesh,
    *,
    voxel_size: float = 0.0065,
    voxel_length: float | None = None,
    bone_count: int = DEFAULT_BONE_COUNT,
    inside: str = "auto",
    device: wp.DeviceLike = None,
    available: int | None = None,
) -> int:
    """Refuse, before allocating anything, a run whose working set would not fit in memory.

    Args:
        mesh: The mesh to be rigged.
        voxel_size, voxel_length: As for :func:`~rigwarp.voxelize.voxelize_mesh`.
        bone_count, inside: As for :func:`estimate_stage_bytes`.
        device: Warp device the run will use.
        available [bytes]: Free memory; ``None`` asks :func:`available_memory_bytes`.

    Returns:
        The estimated peak [bytes].

    Raises:
        InputError: If the estimate exceeds :data:`MEMORY_HEADROOM` of the free memory; the
            message gives both sizes and a ``--voxel-size`` that fits.
    """
    device = resolve_device(device)
    shape, length = plan_grid(mesh, voxel_size=voxel_size, voxel_length=voxel_length)
    need = estimate_pipeline_bytes(shape, bone_count=bone_count, inside=inside, device=device)
    free = available_memory_bytes(device) if available is None else int(available)
    if free is None or need <= MEMORY_HEADROOM * free:
        return need
    budget = MEMORY_HEADROOM * free
    fit = length * (need / budget) ** (1.0 / 3.0)
    for _ in range(200):
        fit_shape, _ = plan_grid(mesh, voxel_length=fit)
        if estimate_pipeline_bytes(fit_shape, bone_count=bone_count, inside=inside, device=device) <= budget:
            break
        fit *= 1.02
    extent = mesh.extent
    raise InputError(
        f"{mesh.name}: a voxel of {length:.4g} mesh units gives a {shape[0]}x{shape[1]}x{shape[2]} grid whose "
        f"rigging needs about {need / 2**30:.2f} GiB, but only {free / 2**30:.2f} GiB is free on {device.alias}; "
        f"use --voxel-size {math.ceil(fit / extent * 1e5) / 1e5:.5g} or larger (or free memory)"
    )


def check_voxelize_grid(
    name: str,
    extent: float,
    shape: tuple[int, int, int],
    bounds: np.ndarray,
    length: float,
    padding: int,
    max_voxels: int,
    *,
    winding: bool,
) -> None:
    """Refuse a grid of more than ``max_voxels`` voxels, naming a voxel size that fits.

    Args:
        name: The mesh's name, for the message.
        extent [mesh units]: The mesh's largest bounding-box edge (relative sizes refer to it).
        shape, bounds, length, padding: The planned grid (see :func:`grid_shape`).
        max_voxels: Largest grid allowed.
        winding: Whether the winding test (more bytes per voxel) will run, for the message's size.

    Raises:
        InputError: If the grid is too large.
    """
    count = int(np.prod(shape, dtype=np.int64))
    if count <= max_voxels:
        return
    fit = length * (count / max_voxels) ** (1.0 / 3.0)
    while int(np.prod(grid_shape(bounds, fit, padding)[0], dtype=np.int64)) > max_voxels:
        fit *= 1.01
    gib = voxelize_device_bytes(shape, winding=winding) / 2**30
    raise InputError(
        f"{name}: a voxel of {length:.6g} mesh units gives a {shape[0]}x{shape[1]}x{shape[2]} grid "
        f"({count:,} voxels, about {gib:.1f} GiB of device memory), more than max_voxels={max_voxels:,}; "
        f"use voxel_size >= {math.ceil(fit / extent * 1e6) / 1e6:.6g} (of the mesh's height {extent:.6g}) "
        f"or voxel_length >= {_round_up(fit):.6g}, or raise max_voxels"
    )


# The same planned-grid arguments as check_voxelize_grid (a parameter list, not repeated maths).
def check_voxelize_memory(
    name: str,
    extent: float,
    shape: tuple[int, int, int],
    bounds: np.ndarray,
    length: float,
    padding: int,
    device: wp.Device,
    *,
    winding: bool,
) -> None:
    """Refuse a grid whose voxelize buffers (:func:`voxelize_device_bytes` + the host result) exceed the free memory.

    Args: as for :func:`check_voxelize_grid`; ``device`` is where the kernels will run.

    Raises:
        InputError: If the buffers exceed :data:`MEMORY_HEADROOM` of the free memory; the message
            names a voxel size that fits.
    """
    free = available_memory_bytes(device)
    if free is None:
        return

    def need(grid: tuple[int, int, int]) -> int:
        device_bytes = voxelize_device_bytes(grid, winding=winding)
        host_bytes = int(np.prod(grid, dtype=np.int64))  # the uint8 occupancy read back
        return device_bytes + host_bytes if device.is_cpu else device_bytes

    budget = MEMORY_HEADROOM * free  # the rest for the mesh buffers, Python and whatever else runs
    if need(shape) <= budget:
        return
    fit = length * (need(shape) / budget) ** (1.0 / 3.0)
    while need(grid_shape(bounds, fit, padding)[0]) > budget:
        fit *= 1.01
    raise InputError(
        f"{name}: a voxel of {length:.6g} mesh units gives a {shape[0]}x{shape[1]}x{shape[2]} grid needing about "
        f"{need(shape) / 2**30:.2f} GiB, but only {free / 2**30:.2f} GiB is free on {device.alias}; "
        f"use voxel_size >= {math.ceil(fit / extent * 1e6) / 1e6:.6g} or voxel_length >= {_round_up(fit):.6g}"
    )


def _round_up(value: float, digits: int = 6) -> float:
    """``value`` rounded up to ``digits`` significant digits, so a suggested size is never too small."""
    scale = 10.0 ** (digits - 1 - math.floor(math.log10(value)))
    return math.ceil(value * scale) / scale


def _check_shape(shape) -> tuple[int, int, int]:
    try:
        dims = tuple(int(d) for d in shape)
    except (TypeError, ValueError):
        raise InputError(f"shape must be three non-negative integers (nx, ny, nz), got {shape!r}") from None
    if len(dims) != 3 or min(dims) < 0:
        raise InputError(f"shape must be three non-negative integers (nx, ny, nz), got {shape!r}")
    return dims


def _is_cpu(device: wp.DeviceLike) -> bool:
    if isinstance(device, wp.Device):
        return device.is_cpu
    return (device is None and not wp.is_cuda_available()) or str(device).startswith("cpu")
