"""Warp device selection shared by every stage."""

from __future__ import annotations

import warnings

import numpy as np
import warp as wp

from .errors import InputError

__all__ = ["resolve_device", "to_host"]


def resolve_device(device: wp.DeviceLike = None, *, strict: bool = False) -> wp.Device:
    """Return the Warp device to run on.

    Args:
        device: ``None`` (Warp's current default: CUDA where present, else CPU), ``"cpu"``,
            ``"cuda"``, ``"cuda:N"`` or a :class:`warp.Device`.
        strict: With a CUDA device asked for on a machine without one, raise instead of
            falling back to the CPU with a warning.

    Raises:
        InputError: If the device name is unknown, or CUDA is asked for strictly and absent.
    """
    wp.init()
    if isinstance(device, wp.Device):
        return device
    if isinstance(device, str) and device.startswith("cuda") and not wp.is_cuda_available():
        if strict:
            raise InputError(f"device {device!r} was asked for but no CUDA device is available; use --device cpu")
        warnings.warn(f"no CUDA device is available; running on the CPU instead of {device!r}", stacklevel=2)
        return wp.get_device("cpu")
    try:
        return wp.get_device(device)
    except (RuntimeError, ValueError) as exc:
        raise InputError(f"unknown device {device!r}: use 'cpu', 'cuda' or 'cuda:N' ({exc})") from None


def to_host(array: wp.array) -> np.ndarray:
    """A Warp array's contents as a numpy array on the host.

    A CPU array is returned as a view of its memory. A CUDA array is copied into page-locked
    (pinned) host memory, which the GPU writes at full bus speed, instead of pageable memory, which
    the driver stages through a bounce buffer (a 190 MB occupancy grid is the largest thing rigwarp
    reads back). The numpy array keeps the pinned buffer alive.
    """
    if not array.device.is_cuda:
        return array.numpy()
    host = wp.empty(array.shape, dtype=array.dtype, device="cpu", pinned=True)
    wp.copy(host, array)
    wp.synchronize_stream(array.device.stream)  # (synchronization point!) the copy is asynchronous
    return host.numpy()
