"""Curve thinning of voxel grids: reduce a solid to a one-voxel-wide curve skeleton.

Algorithm: the 8-subfield parallel curve-thinning scheme of Nemeth, Kardos & Palagyi ("Topology
preserving 3D thinning algorithms using four and eight subfields", ICIAR 2010) for (26, 6)
pictures (objects 26-connected, background 6-connected, see :mod:`rigwarp.types`).

The grid is split into 8 subfields by voxel parity, subfield ``4 * (i & 1) + 2 * (j & 1) + (k & 1)``.
One iteration visits the subfields in order 0..7; in the pass of subfield ``s`` every voxel ``p``
of ``s`` is deleted, all at once, when

* ``p`` is a border point (a 6-neighbour is background) in the image at the start of the
  iteration,
* ``p`` is not a curve end point (exactly one object voxel among its 26 neighbours) in the image
  at the start of the iteration: the iteration-level end-point checking that the paper proposes
  (a voxel that only becomes an end point during an iteration can still be deleted in it; the
  constraint is refreshed at the start of every iteration), and
* ``p`` is (26, 6)-simple in the current image, i.e. after the earlier passes of this iteration.

Thinning stops after an iteration that deletes nothing. Taking border status at the start of the
iteration peels one layer per iteration (like the fire front of the prairie-fire analogy), so the
curve stays centred; it changes no topological guarantee, since simplicity in the current image
implies being a border point in it.

Two voxels of one subfield are never 26-adjacent, so no candidate's neighbourhood contains
another candidate of the same pass: deleting in place during a pass is safe and independent of
the order in which voxels are visited, which also makes CPU and CUDA results identical.

Implementation: a dense uint8 occupancy (padded by one background layer) stays on the device for
neighbourhood reads, while the kernels work on per-subfield lists of candidate voxels (border
points with at least two object neighbours); the lists are rebuilt on the device after every
iteration from the surviving candidates and the voxels that deletions just exposed (compaction on
the device). :func:`thin_device` keeps input and output on the device; on the CPU the host reads a
small status array per iteration (free there), on CUDA the loop runs as one captured graph
(``wp.capture_while``) or reads the status every few iterations.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import warp as wp

from .device import resolve_device
from .errors import InputError, is_integer
from .kernels import thin as kernels
from .types import VoxelGrid

__all__ = ["ThinStats", "thin_device", "thin_voxels", "thin_voxels_with_stats"]

_SUBFIELD_COUNT = kernels.SUBFIELD_COUNT
# Resident threads per streaming multiprocessor on recent NVIDIA GPUs (sm_80 to sm_90): a launch of
# this many per SM fills the device once, and more would only queue blocks that find nothing to do.
_THREADS_PER_MULTIPROCESSOR = 2048


@dataclass(frozen=True)
class ThinStats:
    """What one thinning run did.

    Attributes:
        iterations: Iterations run, the last (which deleted nothing) included; at most
            ``max_iterations`` where that was given.
        deleted_count: Object voxels deleted in all.
        seconds [s]: Wall time of the run, transfers included.
    """

    iterations: int
    deleted_count: int
    seconds: float


def thin_voxels(grid: VoxelGrid, *, max_iterations: int | None = None, device: wp.DeviceLike = None) -> VoxelGrid:
    """Thin a voxel grid to a one-voxel-wide curve skeleton, keeping its topology.

    See the module docstring for the algorithm. Every 26-component of the object and every
    6-component of the background survives (no component vanishes or splits, no cavity or
    tunnel opens or closes); the curve's end points are kept, so a limb thins to a line that
    reaches close to its tip.

    Args:
        grid: Solid voxels; occupancy of shape (nx, ny, nz), any non-zero value is object.
            Voxels outside the grid count as background.
        max_iterations: Stop after this many iterations (>= 0) even if not yet thin; None runs
            to the fixed point.
        device: Warp device; None uses Warp's current default device.

    Returns:
        The curve voxels, a subset of the input: occupancy (nx, ny, nz) uint8 (1 = curve), with the
        same origin and voxel size.

    Raises:
        InputError: If the occupancy is not 3-D, the grid is too large for int32 indices, or
            max_iterations is negative or not an integer.
    """
    curve, _ = thin_voxels_with_stats(grid, max_iterations=max_iterations, device=device)
    return curve


def thin_voxels_with_stats(
    grid: VoxelGrid, *, max_iterations: int | None = None, device: wp.DeviceLike = None
) -> tuple[VoxelGrid, ThinStats]:
    """Like :func:`thin_voxels`, and also return what the run did.

    Returns:
        The curve voxels (as :func:`thin_voxels`) and the run's :class:`ThinStats`.
    """
    start_time = time.perf_counter()
    occupancy = _validated_occupancy(grid)
    limit = _validated_limit(max_iterations)
    device = resolve_device(device)
    origin = np.array(grid.origin, dtype=np.float64, copy=True)
    if occupancy.size == 0 or limit == 0 or not occupancy.any():
        return VoxelGrid(occupancy.copy(), origin, grid.voxel_length), ThinStats(0, 0, time.perf_counter() - start_time)
    curve, stats = thin_device(wp.array(occupancy, dtype=wp.uint8, device=device), max_iterations=limit, device=device)
    curve_occupancy = curve.numpy()
    return VoxelGrid(curve_occupancy, origin, grid.voxel_length), ThinStats(
        stats.iterations, stats.deleted_count, time.perf_counter() - start_time
    )


def thin_device(
    occupancy: wp.array,
    *,
    max_iterations: int | None = None,
    check_every: int = 8,
    loop: str = "auto",
    max_threads: int | None = None,
    device: wp.DeviceLike = None,
) -> tuple[wp.array, ThinStats]:
    """Thin an occupancy that lives on the device, leaving the curve there (see :func:`thin_voxels`).

    Nothing but a few status integers crosses to the host: the per-subfield voxel counts once (to
    size the candidate lists) and the loop status. How often the status is read depends on the
    device:

    * CPU: every iteration, which costs nothing there (host and device memory are one) and lets
      each launch cover exactly the live candidates (Warp's CPU backend runs threads one by one).
    * CUDA with conditional graph nodes (CUDA 12.4+): never during the loop. Two iterations are
      captured once as the body of a ``wp.capture_while`` graph loop whose condition the
      iteration's last kernel clears; launches cover each list's capacity and threads past the
      live count return at once.
    * Other CUDA: the same launches from the host, with the status read every ``check_every``
      iterations.

    The kernels and their order are the same on every path (a launch larger than the live count
    only adds threads that do nothing, and an iteration after the last is skipped by the device's
    own stop flag), so the curve and the counts are identical on all of them.

    Args:
        occupancy: Shape (nx, ny, nz), uint8 (non-zero = object), on ``device`` or copied there.
        max_iterations: As for :func:`thin_voxels`.
        check_every: Iterations between status reads on the host-driven bounded path, >= 1.
        loop: How the iterations are driven: ``"auto"`` (``"exact"`` on the CPU; ``"graph"`` on
            CUDA where conditional graph nodes exist, else ``"bounded"``), ``"exact"`` (one status
            read per iteration, launches sized to the live lists), ``"bounded"`` (capacity-sized
            launches, status read every ``check_every`` iterations; any device) or ``"graph"``
            (CUDA only).
        max_threads: Most threads per launch of the ``"bounded"`` and ``"graph"`` loops, whose launches
            are recorded for each list's capacity (every object voxel of a subfield) while few entries
            are live late in the loop; the kernels walk their lists grid-stride, so idle threads are not
            launched at all. None: 2048 per multiprocessor on CUDA (the device full once), the capacity
            on the CPU. Any value gives the same curve.
        device: Warp device; None uses ``occupancy``'s device.

    Returns:
        The curve, shape (nx, ny, nz), uint8 (1 = curve) on ``device``, and the run's :class:`ThinStats`.

    Raises:
        InputError: If ``occupancy`` is not a 3-D uint8 Warp array, the grid is too large for int32
            indices, ``max_iterations``, ``check_every`` or ``loop`` is invalid, or ``"graph"`` is
            asked of a device without conditional graph nodes.
    """
    start_time = time.perf_counter()
    if not isinstance(occupancy, wp.array) or occupancy.ndim != 3 or occupancy.dtype != wp.uint8:
        raise InputError(f"thin_device needs a 3-D uint8 Warp array, got {_describe(occupancy)}")
    limit = _validated_limit(max_iterations)
    if not is_integer(check_every) or check_every < 1:
        raise InputError(f"check_every must be an integer >= 1 (iterations between status reads), got {check_every!r}")
    if max_threads is not None and (not is_integer(max_threads) or max_threads < 1):
        raise InputError(f"max_threads must be an integer >= 1 or None, got {max_threads!r}")
    device = resolve_device(device if device is not None else occupancy.device)
    mode = _loop_mode(loop, device)
    nx, ny, nz = (int(n) for n in occupancy.shape)
    padded_shape = (nx + 2, ny + 2, nz + 2)
    if int(np.prod(np.asarray(padded_shape, dtype=np.int64))) >= 2**31:
        raise InputError(f"grid {tuple(occupancy.shape)} is too large for int32 voxel indices; use a larger voxel size")
    if occupancy.device != device:
        occupancy = occupancy.to(device)
    if not occupancy.is_contiguous:
        occupancy = wp.clone(occupancy)
    curve = wp.zeros(occupancy.shape, dtype=wp.uint8, device=device)
    if occupancy.size == 0 or limit == 0:
        wp.copy(curve, occupancy)
        return curve, ThinStats(0, 0, time.perf_counter() - start_time)

    stride_i = (ny + 2) * (nz + 2)
    stride_j = nz + 2
    cells = wp.zeros(int(np.prod(padded_shape)), dtype=wp.uint8, device=device)
    capacities_wp = wp.zeros(_SUBFIELD_COUNT, dtype=wp.int32, device=device)
    wp.launch(
        kernels.pad_occupancy_kernel,
        dim=(nx, ny),
        inputs=[occupancy, stride_i, stride_j],
        outputs=[cells, capacities_wp],
        device=device,
    )
    # Every list entry is a distinct object voxel of its subfield, so these counts bound each segment.
    capacities = capacities_wp.numpy().astype(np.int64)  # (synchronization point!) sizes the lists
    total = int(capacities.sum())
    if total == 0:
        return curve, ThinStats(0, 0, time.perf_counter() - start_time)
    starts = np.concatenate([[0], np.cumsum(capacities)[:-1]]).astype(np.int32)
    segment_starts = wp.array(starts, dtype=wp.int32, device=device)
    lists = [wp.empty(total, dtype=wp.int32, device=device) for _ in range(2)]
    # Two status arrays, swapped every iteration: entries 0..7 hold the candidate count of each
    # subfield segment of the matching list, entry 8 the deletions of the iteration that built it.
    statuses = [wp.zeros(_SUBFIELD_COUNT + 1, dtype=wp.int32, device=device) for _ in range(2)]
    control = wp.array(
        np.array([1, 0, 0, -1 if limit is None else limit], dtype=np.int32), dtype=wp.int32, device=device
    )
    wp.launch(
        kernels.seed_candidates_kernel,
        dim=(nx, ny),
        inputs=[cells, nz, stride_i, stride_j, segment_starts],
        outputs=[lists[0], statuses[0]],
        device=device,
    )
    if max_threads is None and device.is_cuda:
        max_threads = _THREADS_PER_MULTIPROCESSOR * int(device.sm_count)
    loop_runner = _ThinLoop(
        cells, lists, statuses, control, segment_starts, starts, capacities, stride_i, stride_j, max_threads, device
    )
    if mode == "graph":
        loop_runner.run_graph()
    elif mode == "bounded":
        loop_runner.run_bounded(int(check_every))
    else:
        loop_runner.run_exact()
    wp.launch(
        kernels.unpad_occupancy_kernel, dim=(nx, ny), inputs=[cells, stride_i, stride_j], outputs=[curve], device=device
    )
    status = control.numpy()  # (synchronization point!) once at the end
    stats = ThinStats(
        int(status[kernels.CONTROL_ITERATIONS]), int(status[kernels.CONTROL_DELETED]), time.perf_counter() - start_time
    )
    return curve, stats


class _ThinLoop:
    """The thinning iterations over device buffers, driven in one of three ways (see :func:`thin_device`)."""

    def __init__(
        self,
        cells,
        lists,
        statuses,
        control,
        segment_starts,
        starts,
        capacities,
        stride_i,
        stride_j,
        thread_limit,
        device,
    ):
        self.cells, self.lists, self.statuses, self.control = cells, lists, statuses, control
        self.segment_starts, self.starts, self.capacities = segment_starts, starts, capacities
        self.stride_i, self.stride_j, self.thread_limit, self.device = stride_i, stride_j, thread_limit, device

    def _launch_iteration(self, parity: int, thread_limit: int | None, record: bool = False):
        """Launch (or record) one iteration reading list ``parity``.

        The kernels walk their lists grid-stride. ``thread_limit`` None: each launch covers its list's
        capacity with one entry per thread (the exact loop then shrinks it to the live count). An
        integer: each launch has at most that many threads, each taking every ``n``-th entry, so a
        launch recorded for the capacity costs no more than the live entries need.
        """
        device, cells, control = self.device, self.cells, self.control
        current, following = self.statuses[parity], self.statuses[1 - parity]

        def threads(capacity: int) -> int:
            return max(capacity if thread_limit is None else min(capacity, thread_limit), 1)

        commands = [
            wp.launch(
                kernels.begin_iteration_kernel,
                dim=_SUBFIELD_COUNT + 1,
                inputs=[control],
                outputs=[following],
                device=device,
                record_cmd=record,
            )
        ]
        for subfield in range(_SUBFIELD_COUNT):
            if self.capacities[subfield] or record:
                count = threads(int(self.capacities[subfield]))
                commands.append(
                    wp.launch(
                        kernels.delete_simple_kernel,
                        dim=count,
                        inputs=[
                            self.lists[parity],
                            current,
                            subfield,
                            int(self.starts[subfield]),
                            count,
                            self.stride_i,
                            self.stride_j,
                            control,
                        ],
                        outputs=[cells, following],
                        device=device,
                        record_cmd=record,
                    )
                )
        count = threads(int(np.sum(self.capacities)))
        commands.append(
            wp.launch(
                kernels.gather_candidates_kernel,
                dim=count,
                inputs=[
                    cells,
                    self.lists[parity],
                    current,
                    self.segment_starts,
                    self.stride_i,
                    self.stride_j,
                    control,
                    count,
                ],
                outputs=[self.lists[1 - parity], following],
                device=device,
                record_cmd=record,
            )
        )
        commands.append(
            wp.launch(
                kernels.reset_deleted_kernel,
                dim=count,
                inputs=[self.lists[parity], current, self.segment_starts, control, count],
                outputs=[cells],
                device=device,
                record_cmd=record,
            )
        )
        commands.append(
            wp.launch(
                kernels.end_iteration_kernel,
                dim=1,
                inputs=[following],
                outputs=[control],
                device=device,
                record_cmd=record,
            )
        )
        return commands

    def run_exact(self) -> None:
        """One status read per iteration; every launch covers exactly the live candidates (CPU)."""
        # Recorded once per list parity and re-sized every iteration (cheaper than wp.launch).
        recorded = [self._launch_iteration(parity, None, record=True) for parity in range(2)]
        parity = 0
        while True:
            # .numpy() of a CPU array aliases its memory, and the status arrays are zeroed again: copy.
            counts = self.statuses[parity].numpy()[:_SUBFIELD_COUNT].copy()  # (synchronization point!)
            begin, *deletes, gather, reset, end = recorded[parity]
            begin.launch()
            for subfield, command in enumerate(deletes):
                if counts[subfield]:
                    command.set_dim(int(counts[subfield]))
                    command.launch()
            candidate_count = int(counts.sum())
            if candidate_count:
                for command in (gather, reset):
                    command.set_dim(candidate_count)
                    command.launch()
            end.launch()
            parity = 1 - parity
            if self.control.numpy()[kernels.CONTROL_ACTIVE] == 0:  # (synchronization point!) same read as above
                return

    def run_bounded(self, check_every: int) -> None:
        """Capacity-sized launches from the host, the status read every ``check_every`` iterations (CUDA)."""
        parity = 0
        while True:
            for _ in range(check_every):
                self._launch_iteration(parity, self.thread_limit)
                parity = 1 - parity
            if self.control.numpy()[kernels.CONTROL_ACTIVE] == 0:  # (synchronization point!) every check_every
                return

    def run_graph(self) -> None:
        """The whole loop as one CUDA graph: ``wp.capture_while`` over two captured iterations (CUDA 12.4+)."""

        def body():
            self._launch_iteration(0, self.thread_limit)
            self._launch_iteration(1, self.thread_limit)

        with wp.ScopedCapture(device=self.device) as capture:
            wp.capture_while(self.control, body)
        wp.capture_launch(capture.graph)


_LOOP_MODES = ("auto", "exact", "bounded", "graph")


def _loop_mode(loop: str, device: wp.Device) -> str:
    if loop not in _LOOP_MODES:
        raise InputError(f"loop must be one of {list(_LOOP_MODES)}, got {loop!r}")
    if loop == "auto":
        if not device.is_cuda:
            return "exact"
        return "graph" if _graph_loop_supported(device) else "bounded"
    if loop == "graph" and not _graph_loop_supported(device):
        raise InputError(
            f"loop='graph' needs a CUDA device with conditional graph nodes (CUDA 12.4+), got {device}; use 'bounded'"
        )
    return loop


def _graph_loop_supported(device: wp.Device) -> bool:
    try:
        return bool(device.is_cuda and wp.is_conditional_graph_supported() and not device.is_capturing)
    except Exception:  # an older driver or toolkit: fall back to the host-driven loop
        return False


def _validated_limit(max_iterations: int | None) -> int | None:
    if max_iterations is not None and (not is_integer(max_iterations) or max_iterations < 0):
        raise InputError(f"max_iterations must be a non-negative integer or None, got {max_iterations!r}")
    return None if max_iterations is None else int(max_iterations)


def _describe(value) -> str:
    if isinstance(value, wp.array):
        return f"a {value.ndim}-D {wp.types.type_repr(value.dtype)} array of shape {tuple(value.shape)}"
    return type(value).__name__


def _validated_occupancy(grid: VoxelGrid) -> np.ndarray:
    """The grid's occupancy as a C-contiguous uint8 0/1 array of shape (nx, ny, nz)."""
    if not isinstance(grid, VoxelGrid):
        raise InputError(f"thin_voxels needs a VoxelGrid, got {type(grid).__name__}")
    occupancy = np.asarray(grid.occupancy)
    if occupancy.ndim != 3:
        raise InputError(f"occupancy must be a 3-D array (nx, ny, nz), got shape {occupancy.shape}")
    padded_size = int(np.prod(np.asarray(occupancy.shape, dtype=np.int64) + 2))
    if padded_size >= 2**31:
        raise InputError(f"grid {occupancy.shape} is too large for int32 voxel indices; use a larger voxel size")
    return np.ascontiguousarray(occupancy != 0, dtype=np.uint8)
