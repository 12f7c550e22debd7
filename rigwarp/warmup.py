"""Compiling (or loading from Warp's kernel cache) every rigwarp kernel module up front.

Warp compiles a kernel module the first time it runs on a device and caches the binary; the first
run after an install therefore spends several seconds compiling. :func:`load_kernels` does that
work at a moment of the caller's choosing (``rigwarp warmup``, or the CLI's first stage, announced
before it starts) instead of silently inside the first thinning pass.
"""

from __future__ import annotations

import importlib
import time

import warp as wp

from .device import resolve_device

__all__ = ["KERNEL_MODULES", "load_kernels"]

KERNEL_MODULES = (
    "rigwarp.kernels.mesh_topology",
    "rigwarp.kernels.voxelize",
    "rigwarp.kernels.thin",
    "rigwarp.kernels.voxel_lists",
    "rigwarp.kernels.distance",
    "rigwarp.kernels.skin",
)
CUDA_ONLY_MODULES = ("rigwarp.kernels.mesh_topology", "rigwarp.kernels.voxel_lists", "rigwarp.kernels.distance")
"""Modules only CUDA runs use (on the CPU, numpy does their job faster than one Warp thread)."""


def load_kernels(device: wp.DeviceLike = None) -> dict[str, float]:
    """Compile or load every kernel module on ``device``.

    Returns:
        Seconds [s] each module took (compiling on a cold cache, milliseconds once cached).
    """
    device = resolve_device(device)
    seconds = {}
    for name in KERNEL_MODULES:
        if name in CUDA_ONLY_MODULES and not device.is_cuda:
            continue
        module = importlib.import_module(name)
        start = time.perf_counter()
        wp.load_module(module, device=device)
        seconds[name.rsplit(".", 1)[-1]] = time.perf_counter() - start
    return seconds
