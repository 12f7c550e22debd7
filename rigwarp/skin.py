"""Skin weights by geodesic voxel binding (Dionne & de Lasa, SCA 2013), and two Euclidean baselines.

Bones (:func:`bone_segments`): every joint ``j`` with a parent ``p >= 0`` gives the segment
``positions[p] -> positions[j]``, driven by joint ``p`` (in UsdSkel a joint's transform moves the
segment from it to its child). A joint with several children drives several segments, treated as one
bone (the union of its segments); a leaf joint (a BVH End Site, or any joint without children) drives
none and gets zero weight everywhere; a zero-length segment is a point.

Method of :func:`skin_weights`:

1. Each bone is rasterized into the solid grid: the voxels its segments pass through (sampled every
   quarter voxel) are seeded with the Euclidean distance from their centre to the segment. Where a
   segment leaves the solid (thin fingers lost by voxelization, a roughly placed joint), the outside
   samples seed their nearest solid voxel, if that voxel is no farther from the sample than the sample
   is (along the segment) from the solid part of the segment, plus one voxel: a wrist poking out of
   the hand seeds the hand, not a thigh the hand rests on. A segment wholly outside seeds the one solid
   voxel nearest to it.
2. Geodesic distances from every bone through solid voxels only, with 26-neighbour steps of 1,
   sqrt 2 and sqrt 3 voxels, by Bellman-Ford waves over a list of active (voxel, bone) pairs (all bones
   at once) in Warp kernels. Distances are fixed point (1/1024 voxel) and updated with integer
   ``atomic_min``, so the result does not depend on thread order and is the same on CPU and CUDA. A
   bone stops spreading where ``influences`` other bones are already strictly nearer, since it can
   then no longer be among the nearest of any voxel beyond.
3. Each vertex reads the distances of its solid voxel, or where its voxel is not solid the nearest
   solid voxel's (integer Euclidean distance between voxel indices), plus the Euclidean distance
   from the vertex to that voxel's centre, counted up to half a voxel diagonal (so a vertex far
   outside the solid, e.g. on a finger the voxelization lost, takes its nearest solid voxel's weights).
4. A falloff turns distances into weights: ``w = exp(-(d - d_min) / (falloff * extent))`` with
   ``d`` the vertex's geodesic distance to a bone, ``d_min`` its distance to its nearest bone and
   ``extent`` the mesh's largest bounding-box edge (so weights do not depend on the mesh's scale):
   the nearest bone gets 1, a bone ``falloff * extent`` farther ``1/e``. The ``influences``
   strongest bones are kept and normalised. This replaces the paper's inverse-power falloff
   ``(1 / ((1 - alpha) d + alpha d^2))^2``, which on the ground-truth characters
   (``benchmarks/bench_skin.py``) was too soft: bulky parts (head, torso) spread over several bones
   and lost to rigid nearest-bone weights. The default width, 0.5% of the height, is the one of
   0.5%, 0.75%, 1%, 1.5% and 2% that beat both baselines on every measure (mean, 95th percentile,
   area-weighted mean) on all three characters.

Because distances travel inside the body, a hand resting near a thigh does not pull the thigh.
A vertex that reaches no bone (its piece of solid holds none, or the grid is empty) falls back to its
Euclidean-nearest bone, weight 1.

Output convention (all three functions): ``indices`` (V, N) int32 joint indices and ``weights``
(V, N) float32, each row sorted by weight descending and summing to 1; slots beyond the bones that
reach a vertex carry weight 0 and joints not otherwise in the row (lowest index first).
"""

from __future__ import annotations

import math

import numpy as np
import warp as wp

from .device import resolve_device
from .errors import InputError, is_integer
from .kernels import skin as _kernels
from .types import Mesh, Rig, VoxelGrid

__all__ = [
    "DEFAULT_FALLOFF",
    "SKINNING_METHOD",
    "bone_segments",
    "inverse_distance_weights",
    "nearest_bone_weights",
    "skin_weights",
]

SKINNING_METHOD = "geodesic-voxel-binding"
"""Name of the method of :func:`skin_weights`, written into the USD metadata."""

DEFAULT_FALLOFF = 0.005
"""Default blend width of the falloff, as a fraction of the mesh's extent."""

_SAMPLES_PER_VOXEL = 4  # segment samples per voxel edge when rasterizing bones
_MIN_DISTANCE_VOXELS = 1e-3  # distances are clamped to this [voxel edges] so weights stay finite
# A vertex's offset to its solid voxel's centre counts up to half a voxel diagonal: it refines the
# distance of vertices in or next to the solid, while vertices far outside it (parts lost by the
# voxelization) take their nearest solid voxel's weights instead of an ever flatter blend.
_MAX_OFFSET_VOXELS = 0.5 * math.sqrt(3.0)
_POINT_CHUNK = 1 << 16  # vertices per chunk in the Euclidean point-to-segment distances


def bone_segments(rig: Rig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The rig's bone segments and the joint that drives each.

    Every joint ``j`` with a parent ``p >= 0`` gives one segment from ``positions[p]`` to
    ``positions[j]``, driven by ``p``; segments are ordered by ``j``. Leaf joints drive none.

    Args:
        rig: Rig in its bind pose (``rig.positions``, ``rig.parents``).

    Returns:
        ``starts`` [mesh units] (B, 3) float64, ``ends`` [mesh units] (B, 3) float64 and ``joint``
        (B,) int64, the driving joint of each segment.
    """
    positions = np.asarray(rig.positions, dtype=np.float64)
    parents = np.asarray(rig.parents, dtype=np.int64)
    children = np.flatnonzero(parents >= 0)
    joint = parents[children]
    return positions[joint].copy(), positions[children].copy(), joint


def skin_weights(
    rig: Rig,
    mesh: Mesh,
    grid: VoxelGrid,
    *,
    influences: int = 4,
    falloff: float = DEFAULT_FALLOFF,
    occupancy_device: wp.array | None = None,
    device: wp.DeviceLike = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Skin weights from geodesic distances to the bones through the solid voxels (see the module doc).

    Args:
        rig: Rig fitted into ``mesh`` (bind pose, mesh units).
        mesh: The mesh to skin.
        grid: Solid voxelization of ``mesh`` (occupancy 1 inside), in the same mesh coordinates.
        influences: Joints per vertex N, >= 1.
        falloff: Blend width as a fraction of the mesh's extent, > 0: a bone that is ``falloff * extent``
            farther than the nearest one weighs ``1/e`` of it before normalising.
        occupancy_device: The same solid already on the device (e.g. from
            :func:`rigwarp.voxelize.voxelize_mesh_device`), shape ``grid.shape``, uint8; when given,
            ``grid.occupancy`` is not read (only its shape, origin and voxel size) and nothing of
            grid size is uploaded.
        device: Warp device; ``None`` uses ``occupancy_device``'s device, else Warp's current default.

    Returns:
        ``indices`` (V, N) int32 joint indices and ``weights`` (V, N) float32, rows sorted by weight
        descending, summing to 1.

    Raises:
        InputError: If ``influences``, ``falloff``, the rig or the grid is invalid, or the grid
            times the bone count is too large to index.
    """
    _check_influences(influences)
    if not (isinstance(falloff, (int, float)) and 0.0 < falloff < np.inf):
        raise InputError(f"falloff must be a positive blend width (fraction of the model's size), got {falloff!r}")
    vertices = _check_inputs(rig, mesh)
    shape = _check_grid(grid, occupancy_device)
    vertex_count = len(vertices)
    if vertex_count == 0:
        return np.zeros((0, influences), np.int32), np.zeros((0, influences), np.float32)
    starts, ends, segment_joint = bone_segments(rig)
    bone_joint = np.unique(segment_joint)
    bone_count = len(bone_joint)
    if bone_count == 0 or 0 in shape:
        return nearest_bone_weights(rig, mesh, influences=influences)
    device = resolve_device(device if device is not None or occupancy_device is None else occupancy_device.device)
    if occupancy_device is None:
        occupancy_device = wp.array(np.ascontiguousarray(grid.occupancy, dtype=np.uint8), dtype=wp.uint8, device=device)
    voxel_index_wp, solid_ijk_wp = _index_solid(occupancy_device.to(device), device)
    solid_count = len(solid_ijk_wp)
    if solid_count == 0:
        return nearest_bone_weights(rig, mesh, influences=influences)

    voxel_length = float(grid.voxel_length)
    origin = np.asarray(grid.origin, dtype=np.float64)
    pair_count = solid_count * bone_count
    if pair_count >= 2**31 - 1:
        raise InputError(
            f"{solid_count} solid voxels x {bone_count} bones is too many to bind at once; use a larger voxel size"
        )
    max_radius = max(shape)

    # Everything geometric below is in grid coordinates [voxel edges from the grid origin].
    seg_starts = (starts - origin) / voxel_length
    seg_ends = (ends - origin) / voxel_length
    bone_of_segment = np.searchsorted(bone_joint, segment_joint)
    seed_pairs, seed_values = _rasterize_bones(
        seg_starts, seg_ends, bone_of_segment, bone_count, shape, voxel_index_wp, solid_ijk_wp, max_radius, device
    )

    distance = _geodesic_distances(
        seed_pairs, seed_values, solid_ijk_wp, voxel_index_wp, bone_count, pair_count, influences, device
    )

    grid_vertices = wp.array((vertices - origin) / voxel_length, dtype=wp.vec3d, device=device)
    vertex_voxel = _nearest_solid_voxels_wp(grid_vertices, voxel_index_wp, max_radius, device)
    bones = wp.empty((vertex_count, influences), dtype=wp.int32, device=device)
    bone_distance = wp.empty((vertex_count, influences), dtype=wp.int32, device=device)
    wp.launch(
        _kernels.select_nearest_bones_kernel,
        dim=vertex_count,
        inputs=[vertex_voxel, distance, bone_count, influences],
        outputs=[bones, bone_distance],
        device=device,
    )
    indices_wp = wp.empty((vertex_count, influences), dtype=wp.int32, device=device)
    weights_wp = wp.empty((vertex_count, influences), dtype=wp.float32, device=device)
    width = falloff * _extent(mesh, vertices) / voxel_length  # [voxels]
    wp.launch(
        _kernels.blend_weights_kernel,
        dim=vertex_count,
        inputs=[
            grid_vertices,
            vertex_voxel,
            solid_ijk_wp,
            bones,
            bone_distance,
            wp.array(bone_joint.astype(np.int32), dtype=wp.int32, device=device),
            wp.float64(width),
            wp.float64(_MAX_OFFSET_VOXELS),
            int(rig.joint_count),
        ],
        outputs=[indices_wp, weights_wp],
        device=device,
    )
    indices, weights = indices_wp.numpy(), weights_wp.numpy()
    lost = weights[:, 0] == 0  # no bone reached: the nearest bone, where there is one, weighs >= 1/N
    if lost.any():
        fallback_indices, fallback_weights = _ranked_euclidean(vertices[lost], rig, influences, power=None)
        indices[lost], weights[lost] = fallback_indices, fallback_weights
    return indices, weights


def nearest_bone_weights(rig: Rig, mesh: Mesh, *, influences: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """Rigid baseline: each vertex wholly to the joint of its Euclidean-nearest bone.

    Args:
        rig: Rig fitted into ``mesh``.
        mesh: The mesh to skin.
        influences: Columns N of the result, >= 1; columns after the first name the next-nearest
            joints with weight 0.

    Returns:
        ``indices`` (V, N) int32 and ``weights`` (V, N) float32 (one-hot rows).

    Raises:
        InputError: If ``influences`` or the rig is invalid.
    """
    _check_influences(influences)
    vertices = _check_inputs(rig, mesh)
    return _ranked_euclidean(vertices, rig, influences, power=None)


def inverse_distance_weights(
    rig: Rig, mesh: Mesh, *, influences: int = 4, power: float = 2.0
) -> tuple[np.ndarray, np.ndarray]:
    """Euclidean baseline: ``w = 1 / distance**power`` to each bone, strongest N kept and normalised.

    Distances go straight through space (not through the body), so a bone close across a gap pulls.

    Args:
        rig: Rig fitted into ``mesh``.
        mesh: The mesh to skin.
        influences: Joints per vertex N, >= 1.
        power: Exponent of the inverse distance, > 0 (2 matches the geodesic falloff at ``falloff=0``).

    Returns:
        ``indices`` (V, N) int32 and ``weights`` (V, N) float32.

    Raises:
        InputError: If ``influences``, ``power`` or the rig is invalid.
    """
    _check_influences(influences)
    if not (isinstance(power, (int, float)) and math.isfinite(power) and power > 0):
        raise InputError(f"power must be a positive number, got {power!r}")
    vertices = _check_inputs(rig, mesh)
    return _ranked_euclidean(vertices, rig, influences, power=float(power))


# -- helpers ---------------------------------------------------------------------------------------


def _check_influences(influences: int) -> None:
    if not is_integer(influences) or influences < 1:
        raise InputError(f"influences must be an integer >= 1, got {influences!r}")


def _check_inputs(rig: Rig, mesh: Mesh) -> np.ndarray:
    """Validate the rig against the mesh; return the vertices (V, 3) float64."""
    if rig.joint_count == 0:
        raise InputError("the rig has no joints; fit a skeleton before skinning")
    parents = np.asarray(rig.parents)
    if parents.shape != (rig.joint_count,) or np.any(parents >= np.arange(rig.joint_count)) or np.any(parents < -1):
        raise InputError("rig.parents must list each joint's parent before it (root -1), one per joint")
    if not np.all(np.isfinite(rig.positions)):
        raise InputError("the rig has non-finite joint positions; refit the skeleton")
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    if vertices.ndim != 2 or vertices.shape[1] != 3:
        raise InputError(f"mesh vertices must have shape (V, 3), got {vertices.shape}")
    return vertices


def _check_grid(grid: VoxelGrid, occupancy_device: wp.array | None) -> tuple[int, int, int]:
    """Validate the grid (and the device copy of its occupancy); return its shape (nx, ny, nz)."""
    shape = tuple(int(n) for n in np.shape(grid.occupancy))
    if len(shape) != 3:
        raise InputError(f"grid occupancy must be 3-D (nx, ny, nz), got shape {shape}")
    if not (np.isfinite(grid.voxel_length) and grid.voxel_length > 0):
        raise InputError(f"grid voxel_length must be positive, got {grid.voxel_length}")
    if occupancy_device is not None and (
        not isinstance(occupancy_device, wp.array)
        or occupancy_device.dtype != wp.uint8
        or tuple(occupancy_device.shape) != shape
    ):
        got = (
            tuple(occupancy_device.shape) if isinstance(occupancy_device, wp.array) else type(occupancy_device).__name__
        )
        raise InputError(f"occupancy_device must be a uint8 Warp array of the grid's shape {shape}, got {got}")
    return shape


def _index_solid(occupancy: wp.array, device) -> tuple[wp.array, wp.array]:
    """``voxel_index`` (nx, ny, nz) int32 and ``solid_ijk`` (S,) vec3i of a device occupancy, built on the device.

    Solid ids follow C order of the grid (an exclusive prefix sum), as ``numpy.argwhere`` would.
    """
    if not occupancy.is_contiguous:
        occupancy = wp.clone(occupancy)
    nx, ny, nz = (int(n) for n in occupancy.shape)
    flags = wp.empty(nx * ny * nz, dtype=wp.int32, device=device)
    wp.launch(_kernels.solid_flags_kernel, dim=(nx, ny), inputs=[occupancy], outputs=[flags], device=device)
    ids = wp.empty_like(flags)
    wp.utils.array_scan(flags, ids, inclusive=False)
    tail = np.concatenate([ids[-1:].numpy(), flags[-1:].numpy()])  # (synchronization point!) sizes solid_ijk
    solid_count = int(tail.sum())
    del flags
    voxel_index = ids.reshape((nx, ny, nz))
    solid_ijk = wp.empty(solid_count, dtype=wp.vec3i, device=device)
    wp.launch(
        _kernels.index_solid_kernel,
        dim=(nx, ny),
        inputs=[occupancy, ids],
        outputs=[voxel_index, solid_ijk],
        device=device,
    )
    return voxel_index, solid_ijk


def _voxel_ids_at(cells: np.ndarray, voxel_index_wp: wp.array, device) -> np.ndarray:
    """Solid-voxel id of each grid cell (P, 3) int; -1 outside the grid or the solid."""
    if len(cells) == 0:
        return np.zeros(0, dtype=np.int64)
    clipped = np.clip(cells, -1, np.iinfo(np.int32).max).astype(np.int32)
    ids = wp.empty(len(cells), dtype=wp.int32, device=device)
    wp.launch(
        _kernels.voxel_ids_at_kernel,
        dim=len(cells),
        inputs=[wp.array(clipped, dtype=wp.vec3i, device=device), voxel_index_wp],
        outputs=[ids],
        device=device,
    )
    return ids.numpy().astype(np.int64)


def _solid_voxels_of(ids: np.ndarray, solid_ijk_wp: wp.array, device) -> np.ndarray:
    """Grid indices (N, 3) int32 of solid-voxel ids (N,), gathered on the device (the list stays there)."""
    if len(ids) == 0:
        return np.zeros((0, 3), dtype=np.int32)
    ijk = wp.empty(len(ids), dtype=wp.vec3i, device=device)
    wp.launch(
        _kernels.solid_voxels_of_kernel,
        dim=len(ids),
        inputs=[wp.array(np.asarray(ids, dtype=np.int32), dtype=wp.int32, device=device), solid_ijk_wp],
        outputs=[ijk],
        device=device,
    )
    return ijk.numpy().reshape(-1, 3)


def _extent(mesh: Mesh, vertices: np.ndarray) -> float:
    """The mesh's extent [mesh units] (largest bounding-box edge of its used vertices); 1 if degenerate."""
    extent = mesh.extent if len(mesh.faces) else _extent_of(vertices)
    return extent if extent > 0 else 1.0


def _point_segment_distance(points: np.ndarray, starts: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """Euclidean distance of each point (P, 3) to each segment (S, 3)->(S, 3); shape (P, S)."""
    axis = ends - starts
    length2 = np.einsum("ij,ij->i", axis, axis)
    rel = points[:, None, :] - starts[None, :, :]
    t = np.einsum("psk,sk->ps", rel, axis) / np.where(length2 > 0, length2, 1.0)
    t = np.clip(np.where(length2 > 0, t, 0.0), 0.0, 1.0)
    return np.linalg.norm(rel - t[..., None] * axis[None], axis=2)


def _nearest_solid_voxels(points: np.ndarray, voxel_index_wp: wp.array, max_radius: int, device) -> np.ndarray:
    """Solid-voxel id nearest to each point (P, 3) in grid coordinates; int32 (P,), -1 if none."""
    if len(points) == 0:
        return np.zeros(0, dtype=np.int32)
    points_wp = wp.array(np.asarray(points, dtype=np.float64), dtype=wp.vec3d, device=device)
    return _nearest_solid_voxels_wp(points_wp, voxel_index_wp, max_radius, device).numpy()


def _nearest_solid_voxels_wp(points: wp.array, voxel_index_wp: wp.array, max_radius: int, device) -> wp.array:
    """:func:`_nearest_solid_voxels` of device points (P,) vec3d, left on the device."""
    nearest = wp.empty(len(points), dtype=wp.int32, device=device)
    wp.launch(
        _kernels.nearest_solid_voxel_kernel,
        dim=len(points),
        inputs=[points, voxel_index_wp, max_radius],
        outputs=[nearest],
        device=device,
    )
    return nearest


def _rasterize_bones(
    seg_starts: np.ndarray,
    seg_ends: np.ndarray,
    bone_of_segment: np.ndarray,
    bone_count: int,
    shape: tuple[int, int, int],
    voxel_index_wp: wp.array,
    solid_ijk_wp: wp.array,
    max_radius: int,
    device,
) -> tuple[np.ndarray, np.ndarray]:
    """Seed (voxel, bone) pairs of every segment (grid coordinates); returns unique pair ids and fixed-point values."""
    sampled = []
    for a, b in zip(seg_starts, seg_ends, strict=True):
        length = float(np.linalg.norm(b - a))
        sample_count = max(1, math.ceil(length * _SAMPLES_PER_VOXEL)) + 1
        t = np.linspace(0.0, 1.0, sample_count)
        sampled.append((t * length, a[None] + t[:, None] * (b - a)[None]))
    # One lookup on the device for the samples of every segment.
    all_cells = np.floor(np.concatenate([samples for _, samples in sampled])).astype(np.int64)
    all_ids = _voxel_ids_at(all_cells, voxel_index_wp, device)
    bounds = np.cumsum([0] + [len(samples) for _, samples in sampled])
    voxel_list, segment_list = [], []
    outside_points, outside_info = [], []  # info: (segment, reach [voxels])
    for segment, (arc, samples) in enumerate(sampled):
        ids = all_ids[bounds[segment] : bounds[segment + 1]]
        sample_count = len(samples)
        inside = ids >= 0
        if inside.any():
            voxel_list.append(ids[inside])
            segment_list.append(np.full(int(inside.sum()), segment))
            inside_arc = arc[inside]
            nearest_inside = np.abs(arc[:, None] - inside_arc[None]).min(axis=1)
            reach = np.where(inside, 0.0, nearest_inside + 1.0)
        else:
            reach = np.full(sample_count, np.inf)
        if not inside.all():
            outside_points.append(samples[~inside])
            outside_info.append(np.stack([np.full(int((~inside).sum()), segment), reach[~inside]], axis=1))
    voxel_ids = np.concatenate(voxel_list) if voxel_list else np.zeros(0, np.int64)
    segments = np.concatenate(segment_list).astype(np.int64) if segment_list else np.zeros(0, np.int64)
    if outside_points:
        points = np.concatenate(outside_points)
        info = np.concatenate(outside_info)
        nearest = _nearest_solid_voxels(points, voxel_index_wp, max_radius, device)
        found = nearest >= 0
        points, info, nearest = points[found], info[found], nearest[found].astype(np.int64)
        gap = np.linalg.norm(points - (_solid_voxels_of(nearest, solid_ijk_wp, device) + 0.5), axis=1)
        seg_of = info[:, 0].astype(np.int64)
        reach = info[:, 1]
        keep = gap <= reach
        wholly_outside = np.isinf(reach)
        if wholly_outside.any():
            # One voxel per wholly-outside segment: the nearest to it (first sample on ties).
            order = np.lexsort((gap, seg_of))
            first = order[np.r_[True, np.diff(seg_of[order]) != 0]]
            keep[wholly_outside] = False
            keep[first[wholly_outside[first]]] = True
        voxel_ids = np.concatenate([voxel_ids, nearest[keep]])
        segments = np.concatenate([segments, seg_of[keep]])
    if len(voxel_ids) == 0:
        return np.zeros(0, np.int32), np.zeros(0, np.int32)
    centres = _solid_voxels_of(voxel_ids, solid_ijk_wp, device) + 0.5
    # Distance of each seed voxel's centre to its segment, rounded to fixed point on the host (float64).
    a, b = seg_starts[segments], seg_ends[segments]
    axis = b - a
    length2 = np.einsum("ij,ij->i", axis, axis)
    t = np.einsum("ij,ij->i", centres - a, axis) / np.where(length2 > 0, length2, 1.0)
    t = np.clip(np.where(length2 > 0, t, 0.0), 0.0, 1.0)
    gaps = np.linalg.norm(centres - (a + t[:, None] * axis), axis=1)
    values = np.rint(gaps * _kernels.DISTANCE_SCALE).astype(np.int64)
    pairs = voxel_ids * bone_count + bone_of_segment[segments]
    order = np.lexsort((values, pairs))
    pairs, values = pairs[order], values[order]
    first = np.r_[True, np.diff(pairs) != 0]
    return pairs[first].astype(np.int32), values[first].astype(np.int32)


def _geodesic_distances(
    seed_pairs: np.ndarray,
    seed_values: np.ndarray,
    solid_ijk_wp: wp.array,
    voxel_index_wp: wp.array,
    bone_count: int,
    pair_count: int,
    influences: int,
    device,
) -> wp.array:
    """Relax distances from the seeds through the solid; returns ``distance`` (S * B,) int32 on ``device``."""
    distance = wp.full(pair_count, _kernels.DISTANCE_INFINITY, dtype=wp.int32, device=device)
    stamp = wp.zeros(pair_count, dtype=wp.int32, device=device)
    frontier = wp.empty(pair_count, dtype=wp.int32, device=device)
    next_frontier = wp.empty(pair_count, dtype=wp.int32, device=device)
    if len(seed_pairs):
        seeds = wp.array(seed_pairs, dtype=wp.int32, device=device)
        wp.launch(
            _kernels.seed_distances_kernel,
            dim=len(seed_pairs),
            inputs=[seeds, wp.array(seed_values, dtype=wp.int32, device=device)],
            outputs=[distance, stamp],
            device=device,
        )
        wp.copy(frontier, seeds)
    next_count = wp.zeros(1, dtype=wp.int32, device=device)
    count = len(seed_pairs)
    wave = 1
    while count > 0:
        next_count.zero_()
        wp.launch(
            _kernels.relax_frontier_kernel,
            dim=count,
            inputs=[frontier, solid_ijk_wp, voxel_index_wp, bone_count, influences, wave + 1],
            outputs=[distance, stamp, next_frontier, next_count],
            device=device,
        )
        count = int(next_count.numpy()[0])  # (synchronization point!)
        frontier, next_frontier = next_frontier, frontier
        wave += 1
    return distance


def _finish_rows(indices: np.ndarray, weights: np.ndarray, joint_count: int) -> tuple[np.ndarray, np.ndarray]:
    """Fill slots marked -1 with joints not in the row (lowest first, weight 0); cast to int32/float32."""
    indices = indices.astype(np.int64)
    weights = np.where(indices >= 0, weights, 0.0)
    missing = (indices < 0).any(axis=1)
    if missing.any():
        rows = indices[missing]
        # A row holds at most N - 1 joints, so its lowest unused joints lie below 2N.
        candidates = np.arange(min(joint_count, 2 * rows.shape[1]))
        free = ~(rows[:, :, None] == candidates[None, None, :]).any(axis=1)
        free_in_order = np.argsort(~free, axis=1, kind="stable")  # free candidates first, ascending
        holes = rows < 0
        hole_rank = np.cumsum(holes, axis=1) - 1
        available = free.sum(axis=1, keepdims=True)
        picked = np.take_along_axis(free_in_order, np.minimum(hole_rank, free_in_order.shape[1] - 1), axis=1)
        rows[holes] = np.where(hole_rank < available, picked, 0)[holes]
        indices[missing] = rows
    weights = weights.astype(np.float32)
    sums = weights.sum(axis=1, keepdims=True, dtype=np.float32)
    weights = np.where(sums > 0, weights / np.where(sums > 0, sums, 1), weights)
    return indices.astype(np.int32), weights.astype(np.float32)


def _ranked_euclidean(
    vertices: np.ndarray, rig: Rig, influences: int, *, power: float | None
) -> tuple[np.ndarray, np.ndarray]:
    """Rank bones by Euclidean distance; one-hot weights (``power`` None) or ``1 / d**power``."""
    starts, ends, segment_joint = bone_segments(rig)
    bone_joint = np.unique(segment_joint)
    vertex_count = len(vertices)
    if len(bone_joint) == 0:
        # A rig without bones (a single joint): everything follows the root.
        indices = np.full((vertex_count, influences), -1, dtype=np.int64)
        indices[:, 0] = 0
        weights = np.zeros((vertex_count, influences))
        weights[:, 0] = 1.0
        return _finish_rows(indices, weights, rig.joint_count)
    slots = min(influences, len(bone_joint))
    indices = np.full((vertex_count, influences), -1, dtype=np.int64)
    distances = np.full((vertex_count, influences), np.inf)
    bone_of_segment = np.searchsorted(bone_joint, segment_joint)
    for lo in range(0, vertex_count, _POINT_CHUNK):
        chunk = vertices[lo : lo + _POINT_CHUNK]
        per_segment = _point_segment_distance(chunk, starts, ends)
        per_bone = np.full((len(chunk), len(bone_joint)), np.inf)
        for s, bone in enumerate(bone_of_segment):
            np.minimum(per_bone[:, bone], per_segment[:, s], out=per_bone[:, bone])
        order = np.argsort(per_bone, axis=1, kind="stable")[:, :slots]
        indices[lo : lo + len(chunk), :slots] = bone_joint[order]
        distances[lo : lo + len(chunk), :slots] = np.take_along_axis(per_bone, order, axis=1)
    if power is None:
        weights = np.zeros((vertex_count, influences))
        weights[:, 0] = 1.0
    else:
        floor = 1e-9 * _extent_of(vertices)
        with np.errstate(divide="ignore"):
            raw = np.where(indices >= 0, 1.0 / np.maximum(distances, floor) ** power, 0.0)
        weights = raw / raw.sum(axis=1, keepdims=True)
    return _finish_rows(indices, weights, rig.joint_count)


def _extent_of(vertices: np.ndarray) -> float:
    """Largest bounding-box edge [mesh units] of ``vertices`` (V, 3); 1 if there is none."""
    if len(vertices) == 0:
        return 1.0
    extent = float(np.max(vertices.max(axis=0) - vertices.min(axis=0)))
    return extent if extent > 0 else 1.0
