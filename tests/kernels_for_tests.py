"""Kernels that only the tests launch: reference forms of the library's device functions.

They call the library's ``@wp.func`` helpers (:func:`rigwarp.kernels.thin.is_simple`,
:func:`rigwarp.kernels.voxelize.winding_inside`) directly, so a test checks exactly the code the
library's kernels run, without shipping the test kernels in the package.
"""

import numpy as np
import warp as wp

from rigwarp.device import resolve_device
from rigwarp.kernels.thin import is_simple
from rigwarp.kernels.voxelize import winding_inside

wp.set_module_options({"enable_backward": False})


@wp.kernel
def simple_test_kernel(masks: wp.array[wp.uint32], simple: wp.array[wp.uint8]):
    """Evaluate :func:`is_simple` on given neighbourhood masks."""
    tid = wp.tid()
    simple[tid] = wp.where(is_simple(masks[tid]), wp.uint8(1), wp.uint8(0))


@wp.kernel
def winding_dense_kernel(
    mesh: wp.uint64,
    origin: wp.vec3d,
    voxel_length: wp.float64,
    max_dist: float,
    occupancy: wp.array3d[wp.uint8],
):
    """Reference: mark every voxel whose centre has winding number > 0.5. Launch with ``dim=occupancy.shape``."""
    i, j, k = wp.tid()
    inside = winding_inside(mesh, origin, voxel_length, max_dist, i, j, k)
    occupancy[i, j, k] = wp.where(inside, wp.uint8(1), wp.uint8(0))


def simple_mask(configs: np.ndarray, *, device: wp.DeviceLike = None) -> np.ndarray:
    """Run the kernels' exact (26, 6)-simple-point test on neighbourhood masks.

    Args:
        configs: Neighbourhood masks, shape (N,), uint32; bit ``9 * (di + 1) + 3 * (dj + 1) + (dk + 1)``
            set where neighbour (di, dj, dk) is object; bit 13 (the point itself) is ignored.
        device: Warp device; None uses Warp's current default device.

    Returns:
        Whether the centre point is simple, shape (N,), bool.
    """
    device = resolve_device(device)
    masks = wp.array(np.ascontiguousarray(configs, dtype=np.uint32), dtype=wp.uint32, device=device)
    simple = wp.zeros(len(masks), dtype=wp.uint8, device=device)
    if len(masks):
        wp.launch(simple_test_kernel, dim=len(masks), inputs=[masks], outputs=[simple], device=device)
    return simple.numpy().astype(bool)
