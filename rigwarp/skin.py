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

5. Body parts (``part_limit``): a first pass gives each voxel its nearest bone (its part), relaxing
   one packed (distance, bone) key per voxel rather than a distance per bone (:func:`_voxel_owners`);
   in the second a bone spreads only through its own part and its skeleton neighbours' (parent and
   child bones), so the right thigh's bone never crosses into the touching left thigh,
   nor a shoulder's into the head. The same limit holds after smoothing.
6. Rigid head (``rigid_head``, where ``rig.limb_joints`` names the head): where the solid narrows to a
   neck whose inscribed radius is at most half the head's, the head beyond it follows the head joint
   alone, blended in over one neck radius (:func:`_rigid_head_core`).
7. Smoothing (``smoothing``): one implicit heat step on the mesh surface (cotangent Laplacian)
   blurs the edges where parts meet; shares below 1e-3 of a vertex's strongest are dropped, the N
   strongest kept and renormalised.

On the ground-truth characters with their true joints (``benchmarks/bench_skin.py``) steps 5-7
lower MakeHuman's mean vertex error from 0.24 % to 0.12 % of the height (p95 1.35 % to 0.57 %) and
CesiumMan's from 0.23 % to 0.20 %; the other characters move by under 0.01 %. Smoothing widths of
1 % and 2 % of the extent were compared on MakeHuman, Quaternius and CesiumMan: 1 % gave lower means
on two of them, 2 % lower p95 on two; 2 % is the default (p95 is where the parts' seams show).

Because distances travel inside the body, a hand resting near a thigh does not pull the thigh.
A vertex that reaches no bone (its piece of solid holds none, or the grid is empty) falls back to its
Euclidean-nearest bone, weight 1.

Output convention (all three functions): ``indices`` (V, N) int32 joint indices and ``weights``
(V, N) float32, each row sorted by weight descending and summing to 1; slots beyond the bones that
reach a vertex carry weight 0 and joints not otherwise in the row (lowest index first).
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import scipy.ndimage
import scipy.sparse
import scipy.sparse.linalg
import warp as wp

from .device import resolve_device
from .errors import InputError, is_integer
from .kernels import skin as _kernels
from .types import Mesh, Rig, VoxelGrid

__all__ = [
    "DEFAULT_FALLOFF",
    "DEFAULT_SMOOTHING",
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

DEFAULT_SMOOTHING = 0.02
"""Default width of the surface smoothing of the weights, as a fraction of the mesh's extent."""

_SAMPLES_PER_VOXEL = 4  # segment samples per voxel edge when rasterizing bones
_MIN_DISTANCE_VOXELS = 1e-3  # distances are clamped to this [voxel edges] so weights stay finite
# A vertex's offset to its solid voxel's centre counts up to half a voxel diagonal: it refines the
# distance of vertices in or next to the solid, while vertices far outside it (parts lost by the
# voxelization) take their nearest solid voxel's weights instead of an ever flatter blend.
_MAX_OFFSET_VOXELS = 0.5 * math.sqrt(3.0)
_PRUNE_WEIGHT = 1e-3  # smoothed weights below this share of a vertex's strongest are dropped
# Below this share of the nearest bone's weight a bone is not spread further in the part-limited pass:
# a tenth of _PRUNE_WEIGHT, so the smoothing, which spreads weight, sees the same shares above it.
_NEGLIGIBLE_WEIGHT = 1e-4
_SOLVE_COLUMNS = 4  # right-hand sides per SuperLU solve (the smoothing's joints)
# Above this many vertices the smoothing's factor is ordered by nested dissection (_nested_dissection)
# instead of SuperLU's minimum degree, whose time blew up on large meshes: on the armadillo subdivided
# (heat system of the smoothing, 2-core CPU) MMD took 0.18 s / 1.3 s at 14.6K / 58K vertices and
# over 90 s at 233K, the dissection 0.3 s / 1.5 s and 6 s (order + factor), same solution to 4e-15.
_DISSECTION_VERTICES = 100_000
_DISSECTION_LEAF = 64  # vertices per undivided part: 256 gave 18% more fill, half the Python calls
_POINT_CHUNK = 1 << 16  # vertices per chunk in the Euclidean point-to-segment distances
# A head is a rigid knob on a stalk where the narrowest section of its chain is at most this share of
# the thickness (inscribed radius) on both sides of it (CesiumMan's helmet on its neck: 0.3). Measured
# with rigid_head on and off over all nine characters of bench_skin (true joints, mean / p95 % height):
# it helps makehuman 0.235/1.301 -> 0.115/0.565, spacesuit 0.186/0.901 -> 0.127/0.569, cesiumman and
# the witch; it leaves the other five within 0.001 % mean (the head is not a knob there, or not found).
_NECK_RATIO = 0.5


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
    part_limit: bool = True,
    smoothing: float = DEFAULT_SMOOTHING,
    rigid_head: bool = True,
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
        part_limit: Keep each bone to its own body part and its skeleton neighbours' (step 5).
        smoothing: Width of the surface smoothing as a fraction of the mesh's extent, >= 0 (0: none).
        rigid_head: Bind the head rigidly beyond a neck where the solid narrows to one (step 6).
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
    if not (isinstance(smoothing, (int, float)) and 0.0 <= smoothing < np.inf):
        raise InputError(f"smoothing must be a width >= 0 (fraction of the model's size), got {smoothing!r}")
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

    width = falloff * _extent(mesh, vertices) / voxel_length  # [voxels]
    # A bone farther than this beyond a voxel's nearest weighs under _NEGLIGIBLE_WEIGHT of it there,
    # whatever the two vertices' offsets (each at most _MAX_OFFSET_VOXELS): it need not spread on.
    excess_cutoff = math.ceil(
        (width * math.log(1.0 / _NEGLIGIBLE_WEIGHT) + 2 * _MAX_OFFSET_VOXELS) * _kernels.DISTANCE_SCALE
    )
    owner = reach = owner_distance = None
    if (part_limit or rigid_head) and bone_count > 1:
        # First pass: each voxel's nearest bone (its body part); the second keeps bones to their parts.
        owner, owner_distance = _voxel_owners(
            seed_pairs, seed_values, solid_ijk_wp, voxel_index_wp, bone_count, pair_count, device
        )
        if part_limit:
            reach = _bone_reach(rig, bone_joint)
    distance = _geodesic_distances(
        seed_pairs,
        seed_values,
        solid_ijk_wp,
        voxel_index_wp,
        bone_count,
        pair_count,
        influences,
        device,
        owner=owner if reach is not None else None,
        reach=reach,
        owner_distance=owner_distance if reach is not None else None,
        excess_cutoff=excess_cutoff,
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
    core = None
    if rigid_head and owner is not None:
        core = _rigid_head_core(
            rig, grid, vertices, vertex_voxel, voxel_index_wp, solid_ijk_wp, owner, bone_joint, device
        )
        if core is not None:
            indices, weights = _blend_rigid(indices, weights, *core, rig.joint_count)
    if smoothing > 0 and len(mesh.faces):
        allowed = None
        if reach is not None:
            # A joint may keep smoothed weight only where its bone could reach the vertex's part.
            ids = vertex_voxel.numpy()
            vertex_owner = np.where(ids >= 0, owner.numpy()[np.maximum(ids, 0)], -1)
            allowed = np.zeros((bone_count + 1, rig.joint_count), dtype=bool)
            allowed[:bone_count, bone_joint] = reach
            allowed[bone_count] = True  # a vertex without a voxel: no limit
            part = np.where(vertex_owner >= 0, vertex_owner, bone_count)
            if core is not None:
                # The rigid head's joint may weigh on every vertex of the head part, whatever bone owns it.
                table = np.concatenate([allowed, allowed])
                table[bone_count + 1 :, core[1]] = True
                allowed, part = table, np.where(core[0] > 0, part + bone_count + 1, part)
            allowed = (allowed, part)
        indices, weights = _smooth_on_surface(
            vertices,
            np.asarray(mesh.faces),
            indices,
            weights,
            rig.joint_count,
            smoothing * _extent(mesh, vertices),
            allowed=allowed,
        )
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
    *,
    owner: wp.array | None = None,
    reach: np.ndarray | None = None,
    owner_distance: wp.array | None = None,
    excess_cutoff: int = -1,
) -> wp.array:
    """Relax distances from the seeds through the solid; returns ``distance`` (S * B,) int32 on ``device``.

    ``owner`` (S,) int32 and ``reach`` (B, B) bool limit each bone to the parts it may cross
    (``relax_frontier_kernel``); ``None`` for no limit. ``owner_distance`` (S,) int32, the first
    pass's distance of each voxel to its owner, starts the limited pass where the first left off
    (``seed_owner_pairs_kernel``): only the spreading into neighbouring parts is left to relax, and
    with ``excess_cutoff`` [fixed point] only as far as a bone can still weigh.
    """
    if owner is None:
        owner = wp.zeros(len(solid_ijk_wp), dtype=wp.int32, device=device)
        reach = np.ones((bone_count, bone_count), dtype=bool)
    reach_wp = wp.array(np.ascontiguousarray(reach, dtype=np.uint8).reshape(-1), dtype=wp.uint8, device=device)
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
    if owner_distance is not None:
        next_count.fill_(count)
        wp.launch(
            _kernels.seed_owner_pairs_kernel,
            dim=len(solid_ijk_wp),
            inputs=[owner, owner_distance, solid_ijk_wp, voxel_index_wp, bone_count, reach_wp],
            outputs=[distance, stamp, frontier, next_count],
            device=device,
        )
        count = int(next_count.numpy()[0])  # (synchronization point!)
    wave = 1
    while count > 0:
        next_count.zero_()
        wp.launch(
            _kernels.relax_frontier_kernel,
            dim=count,
            inputs=[
                frontier,
                solid_ijk_wp,
                voxel_index_wp,
                bone_count,
                influences,
                wave + 1,
                owner,
                reach_wp,
                owner_distance if owner_distance is not None else owner,
                excess_cutoff if owner_distance is not None else -1,
            ],
            outputs=[distance, stamp, next_frontier, next_count],
            device=device,
        )
        count = int(next_count.numpy()[0])  # (synchronization point!)
        frontier, next_frontier = next_frontier, frontier
        wave += 1
    return distance


def _voxel_owners(
    seed_pairs: np.ndarray,
    seed_values: np.ndarray,
    solid_ijk_wp: wp.array,
    voxel_index_wp: wp.array,
    bone_count: int,
    pair_count: int,
    device,
) -> tuple[wp.array, wp.array]:
    """Nearest bone (S,) int32 of every solid voxel (lowest bone on ties; 0 where none reached), its distance (S,).

    The distance is fixed point, ``DISTANCE_INFINITY`` where no bone reached. One (distance, bone)
    key per voxel relaxed from the seeds (``relax_owner_frontier_kernel``): the same owners and
    distances as :func:`_geodesic_distances` with one influence, at a bone count'th of its memory and
    without a scan of every bone at every step.
    """
    solid_count = len(solid_ijk_wp)
    if bone_count > (1 << _kernels.OWNER_BONE_BITS) - 1:  # too many bones for the key's low bits
        return _voxel_owners_by_pairs(
            seed_pairs, seed_values, solid_ijk_wp, voxel_index_wp, bone_count, pair_count, device
        )
    unreached = (_kernels.DISTANCE_INFINITY << _kernels.OWNER_BONE_BITS) | ((1 << _kernels.OWNER_BONE_BITS) - 1)
    key = wp.full(solid_count, unreached, dtype=wp.int64, device=device)
    stamp = wp.zeros(solid_count, dtype=wp.int32, device=device)
    count = 0
    frontier = wp.empty(solid_count, dtype=wp.int32, device=device)
    next_frontier = wp.empty(solid_count, dtype=wp.int32, device=device)
    if len(seed_pairs):
        wp.launch(
            _kernels.seed_owner_keys_kernel,
            dim=len(seed_pairs),
            inputs=[
                wp.array(seed_pairs, dtype=wp.int32, device=device),
                wp.array(seed_values, dtype=wp.int32, device=device),
                bone_count,
            ],
            outputs=[key, stamp],
            device=device,
        )
        seed_voxels = np.unique(seed_pairs // bone_count).astype(np.int32)
        count = len(seed_voxels)
        wp.copy(frontier, wp.array(seed_voxels, dtype=wp.int32, device=device), count=count)
    next_count = wp.zeros(1, dtype=wp.int32, device=device)
    wave = 1
    while count > 0:
        next_count.zero_()
        wp.launch(
            _kernels.relax_owner_frontier_kernel,
            dim=count,
            inputs=[frontier, solid_ijk_wp, voxel_index_wp, wave + 1],
            outputs=[key, stamp, next_frontier, next_count],
            device=device,
        )
        count = int(next_count.numpy()[0])  # (synchronization point!)
        frontier, next_frontier = next_frontier, frontier
        wave += 1
    owner = wp.empty(solid_count, dtype=wp.int32, device=device)
    owner_distance = wp.empty(solid_count, dtype=wp.int32, device=device)
    wp.launch(
        _kernels.unpack_owner_keys_kernel, dim=solid_count, inputs=[key], outputs=[owner, owner_distance], device=device
    )
    return owner, owner_distance


def _voxel_owners_by_pairs(
    seed_pairs: np.ndarray,
    seed_values: np.ndarray,
    solid_ijk_wp: wp.array,
    voxel_index_wp: wp.array,
    bone_count: int,
    pair_count: int,
    device,
) -> tuple[wp.array, wp.array]:
    """:func:`_voxel_owners` from the (voxel, bone) relaxation with one influence (any bone count)."""
    solid_count = len(solid_ijk_wp)
    distance = _geodesic_distances(
        seed_pairs, seed_values, solid_ijk_wp, voxel_index_wp, bone_count, pair_count, 1, device
    )
    voxels = wp.array(np.arange(solid_count, dtype=np.int32), dtype=wp.int32, device=device)
    bones = wp.empty((solid_count, 1), dtype=wp.int32, device=device)
    bone_distance = wp.empty((solid_count, 1), dtype=wp.int32, device=device)
    wp.launch(
        _kernels.select_nearest_bones_kernel,
        dim=solid_count,
        inputs=[voxels, distance, bone_count, 1],
        outputs=[bones, bone_distance],
        device=device,
    )
    owner = np.maximum(bones.numpy()[:, 0], 0)
    return wp.array(owner, dtype=wp.int32, device=device), bone_distance.reshape((solid_count,))


def _bone_reach(rig: Rig, bone_joint: np.ndarray) -> np.ndarray:
    """(B, B) bool: whether bone ``a`` may cross the part of bone ``b``: ``b`` is ``a`` or next to it in the tree.

    Bones are joints that drive segments (``bone_joint``); two bones are neighbours where one's joint
    is the other's parent, or where the joint between them drives no bone (a zero-bone joint, e.g. a
    leaf's parent chain) so the nearest bone-driving ancestor stands in for the parent.
    """
    parents = np.asarray(rig.parents, dtype=np.int64)
    bone_of = np.full(rig.joint_count, -1, dtype=np.int64)
    bone_of[bone_joint] = np.arange(len(bone_joint))
    reach = np.eye(len(bone_joint), dtype=bool)
    for b, joint in enumerate(bone_joint):
        parent = parents[joint]
        while parent >= 0 and bone_of[parent] < 0:
            parent = parents[parent]
        if parent >= 0:
            reach[b, bone_of[parent]] = reach[bone_of[parent], b] = True
    return reach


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


def _cotangent_weights(
    vertices: np.ndarray, faces: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Half-edge cotangent weights and vertex masses of a triangle mesh.

    Returns ``i``, ``j`` (3F,) int64, the two ends of the edge opposite each triangle corner, ``cot``
    (3F,) float64, half the corner's cotangent clamped to [0, 5e5] (0 for degenerate triangles; an
    obtuse corner would make the off-diagonal weight positive and let diffusion go below 0), and the
    lumped ``mass`` (V,) [mesh units^2], a third of the area of the triangles around each vertex,
    floored so unused or degenerate vertices keep a solvable row.
    """
    vertex_count = len(vertices)
    corners = vertices[faces]  # (F, 3, 3)
    a = corners[:, [1, 2, 0]] - corners  # corner k -> corner k + 1
    b = corners[:, [2, 0, 1]] - corners  # corner k -> corner k + 2
    # One cross product per triangle (its three corners' are the same up to rounding): |a x b| = 2 area.
    a0, b0 = a[:, 0], b[:, 0]
    cross = np.sqrt(
        (a0[:, 1] * b0[:, 2] - a0[:, 2] * b0[:, 1]) ** 2
        + (a0[:, 2] * b0[:, 0] - a0[:, 0] * b0[:, 2]) ** 2
        + (a0[:, 0] * b0[:, 1] - a0[:, 1] * b0[:, 0]) ** 2
    )
    dots = np.einsum("fkc,fkc->fk", a, b)  # (F, 3)
    valid = cross > 1e-30
    cot = np.where(valid[:, None], np.clip(dots / np.where(valid, cross, 1.0)[:, None], 0.0, 1e6), 0.0) * 0.5
    i = faces[:, [1, 2, 0]].T.reshape(-1).astype(np.int64)
    j = faces[:, [2, 0, 1]].T.reshape(-1).astype(np.int64)
    mass = np.bincount(faces.reshape(-1), weights=np.repeat(cross / 6.0, 3), minlength=vertex_count)
    floor = 1e-6 * max(float(mass.mean()), 1e-30)
    return i, j, cot.T.reshape(-1), np.maximum(mass, floor)


def _cotangent_laplacian(vertices: np.ndarray, faces: np.ndarray) -> tuple[scipy.sparse.csc_matrix, np.ndarray]:
    """Cotangent stiffness ``L`` (V, V) (positive semi-definite, rows summing to 0) and lumped mass (V,).

    Weights and masses as :func:`_cotangent_weights` gives them.
    """
    vertex_count = len(vertices)
    i, j, cot, mass = _cotangent_weights(vertices, faces)
    rows = np.concatenate([i, j, i, j])
    cols = np.concatenate([j, i, i, j])
    values = np.concatenate([-cot, -cot, cot, cot])
    laplacian = scipy.sparse.csc_matrix((values, (rows, cols)), shape=(vertex_count, vertex_count))
    return laplacian, mass


def _heat_system(vertices: np.ndarray, faces: np.ndarray, t: float) -> tuple[scipy.sparse.csc_matrix, np.ndarray]:
    """``M + t L`` (V, V) CSC of the implicit heat step and the lumped mass ``M`` (V,), assembled at once.

    ``t`` [mesh units^2]; ``L`` and ``M`` as in :func:`_cotangent_laplacian` (one sparse conversion
    instead of building ``L`` and adding the diagonal).
    """
    vertex_count = len(vertices)
    i, j, cot, mass = _cotangent_weights(vertices, faces)
    diagonal = np.arange(vertex_count)
    rows = np.concatenate([i, j, i, j, diagonal])
    cols = np.concatenate([j, i, i, j, diagonal])
    scaled = t * cot
    values = np.concatenate([-scaled, -scaled, scaled, scaled, mass])
    return scipy.sparse.csc_matrix((values, (rows, cols)), shape=(vertex_count, vertex_count)), mass


def _nested_dissection(vertices: np.ndarray, system: scipy.sparse.spmatrix) -> np.ndarray:
    """A fill-reducing elimination order (V,) int64 of ``system`` (V, V), by geometric nested dissection.

    The vertices are split in two at the median of their box's longest axis; the vertices of the
    lower half with an edge (a nonzero of ``system``) into the upper half form the separator. Both
    halves are ordered first, the same way, and the separator last, so eliminating one half never
    fills the other: on a surface mesh of V vertices a separator has O(sqrt V) vertices and the
    Cholesky factor O(V log V) nonzeros. Parts of at most ``_DISSECTION_LEAF`` vertices keep their order.
    """
    vertex_count = len(vertices)
    adjacency = scipy.sparse.csr_matrix(system)
    indptr, neighbours = adjacency.indptr, adjacency.indices
    upper = np.zeros(vertex_count, dtype=bool)
    pieces: list[np.ndarray] = []

    def dissect(part: np.ndarray) -> None:
        if len(part) <= _DISSECTION_LEAF:
            pieces.append(part)
            return
        points = vertices[part]
        key = points[:, int(np.argmax(points.max(axis=0) - points.min(axis=0)))]
        # A split by rank (linear-time selection, deterministic), so a median shared by many vertices
        # still halves the part.
        is_lower = np.zeros(len(part), dtype=bool)
        is_lower[np.argpartition(key, len(part) // 2)[: len(part) // 2]] = True
        lower, higher = part[is_lower], part[~is_lower]
        upper[higher] = True
        starts, counts = indptr[lower], indptr[lower + 1] - indptr[lower]
        first = np.cumsum(counts) - counts
        across = upper[neighbours[np.repeat(starts - first, counts) + np.arange(int(counts.sum()))]]
        upper[higher] = False
        separating = np.zeros(len(lower), dtype=bool)
        separating[np.repeat(np.arange(len(lower)), counts)[across]] = True
        dissect(lower[~separating])
        dissect(higher)
        pieces.append(lower[separating])

    dissect(np.arange(vertex_count))
    return np.concatenate(pieces)


def _smooth_on_surface(
    vertices: np.ndarray,
    faces: np.ndarray,
    indices: np.ndarray,
    weights: np.ndarray,
    joint_count: int,
    width: float,
    *,
    allowed: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Diffuse the weights over the mesh surface for a distance ``width`` [mesh units]; keep the N strongest.

    One implicit heat step ``(M + t L) W' = M W`` with ``t = width**2 / 2`` (a Gaussian of standard
    deviation ``width`` on a flat surface), cotangent ``L`` and lumped mass ``M``: it blurs the
    hard edges where two bones' parts meet over a band of about ``width``, along the surface only (a
    hand resting on a thigh shares no edge with it, so nothing flows between them). ``L`` has
    non-negative weights and zero row sums, so the result stays >= 0 and every row still sums to 1.
    """
    vertex_count, slots = indices.shape
    positive = weights > 0  # a row names each joint once, so its positive slots fill distinct columns
    used = np.unique(indices[positive])
    column = np.full(joint_count, -1, dtype=np.int64)
    column[used] = np.arange(len(used))
    dense = np.zeros((vertex_count, len(used)))
    dense[np.nonzero(positive)[0], column[indices[positive]]] = weights[positive]
    system, mass = _heat_system(vertices, faces, 0.5 * width * width)
    right = mass[:, None] * dense
    if vertex_count < _DISSECTION_VERTICES:
        # The system is symmetric positive definite: a symmetric fill-reducing ordering keeps the factor sparse.
        order = None
        factor = scipy.sparse.linalg.splu(system, permc_spec="MMD_AT_PLUS_A", options={"SymmetricMode": True})
    else:
        order = _nested_dissection(vertices, system)
        factor = scipy.sparse.linalg.splu(
            system[order][:, order], permc_spec="NATURAL", options={"SymmetricMode": True}
        )
        right = right[order]
    # SuperLU's solve with many right-hand sides at once runs out of cache: a few columns at a time
    # is 2-3x faster on MakeHuman (32 joints), with the same result.
    smoothed = np.empty_like(right)
    for c in range(0, right.shape[1], _SOLVE_COLUMNS):
        smoothed[:, c : c + _SOLVE_COLUMNS] = factor.solve(np.ascontiguousarray(right[:, c : c + _SOLVE_COLUMNS]))
    if order is not None:
        unpermuted = np.empty_like(smoothed)
        unpermuted[order] = smoothed
        smoothed = unpermuted
    # Diffusion reaches every vertex of a connected surface, with exponentially small weights far
    # away; below _PRUNE_WEIGHT a joint moves the vertex by under a thousandth of its own motion, so
    # it is dropped rather than left as a faint pull from across the body (a head vertex on an arm).
    if allowed is not None:
        # (table (P, J) bool, part (V,)): joint j may weigh on vertex v only if table[part[v], j].
        table, part = allowed
        smoothed *= table[:, used][part]  # the (P, U) table is small: gather its rows, not (V, J)
        # Nothing allowed left (no allowed joint, or none whose weight diffused there: a loose piece,
        # an eye, on no surface shared with its own part): the vertex keeps its binding unsmoothed.
        empty = ~(smoothed > 0).any(axis=1)
        smoothed[empty] = dense[empty]
    smoothed[smoothed < _PRUNE_WEIGHT * smoothed.max(axis=1, keepdims=True)] = 0.0
    # The N strongest of each row, strongest first, ties to the lower column (a stable sort of the
    # row): only the positive entries (a few per row) are sorted, not the whole (V, U) array.
    row, col = np.nonzero(smoothed > 0)
    value = smoothed[row, col]
    order = np.lexsort((col, -value, row))
    row, col, value = row[order], col[order], value[order]
    rank = np.arange(len(row)) - np.searchsorted(row, row)  # position within its row
    kept = rank < slots
    top = np.zeros((vertex_count, slots))
    new_indices = np.full((vertex_count, slots), -1, dtype=np.int64)
    top[row[kept], rank[kept]] = value[kept]
    new_indices[row[kept], rank[kept]] = used[col[kept]]
    sums = top.sum(axis=1, keepdims=True)
    top = np.where(sums > 0, top / np.where(sums > 0, sums, 1.0), 0.0)
    return _finish_rows(new_indices, top, joint_count)


def _chain_to_leaf(rig: Rig, joint: int) -> list[int]:
    """Joints from the root down to ``joint`` and on through first children to a leaf."""
    parents = np.asarray(rig.parents, dtype=np.int64)
    chain = []
    j = joint
    while j >= 0:
        chain.append(int(j))
        j = parents[j]
    chain.reverse()
    children = np.flatnonzero(parents == chain[-1])
    while len(children):
        chain.append(int(children[0]))
        children = np.flatnonzero(parents == chain[-1])
    return chain


def _rigid_head_core(
    rig: Rig,
    grid: VoxelGrid,
    vertices: np.ndarray,
    vertex_voxel: wp.array,
    voxel_index_wp: wp.array,
    solid_ijk_wp: wp.array,
    owner: wp.array,
    bone_joint: np.ndarray,
    device,
) -> tuple[np.ndarray, int] | None:
    """The head's rigid part where the solid narrows to a neck: (vertex share in the part (V,), head joint).

    The chain from the root through the head joint (``rig.limb_joints["head"]``) to its leaf is
    sampled every half voxel, with the inscribed radius (the solid's Euclidean distance transform,
    found at the samples alone: :func:`_inscribed_radii`) at each sample. The neck is the thinnest sample whose
    radius is at most :data:`_NECK_RATIO` of the thickest on either side of it; none such, no core.
    The part is the piece of solid beyond the plane through the neck, normal to the chain, that holds
    the thickest sample beyond it, within 1.5 of that radius of the chain. A vertex's share rises from 0
    at the plane to 1 one neck radius beyond it. The head joint is the limb joint, or its nearest
    ancestor that drives a bone.
    """
    head = rig.limb_joints.get("head", -1) if rig.limb_joints else -1
    if not (is_integer(head) and 0 <= head < rig.joint_count):
        return None
    parents = np.asarray(rig.parents, dtype=np.int64)
    driver = int(head)
    while driver >= 0 and not np.any(parents == driver):
        driver = int(parents[driver])
    if driver < 0:
        return None
    chain = _chain_to_leaf(rig, int(head))
    bone_set = set(bone_joint.tolist())
    voxel_length = float(grid.voxel_length)
    origin = np.asarray(grid.origin, dtype=np.float64)
    points = (np.asarray(rig.positions, dtype=np.float64)[chain] - origin) / voxel_length  # [voxels]
    steps = np.linalg.norm(np.diff(points, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(steps)])
    if arc[-1] < 4:
        return None
    samples_arc = np.arange(0.0, arc[-1], 0.5)
    samples = np.stack([np.interp(samples_arc, arc, points[:, a]) for a in range(3)], axis=1)
    # The chain beyond the joint where the arms part from it (the neck lies above the shoulders), or
    # its upper half (hips to head top) where the rig names no hand; a box around it with a margin
    # of that length holds the head and the shoulders beside the neck.
    start = 0.5 * arc[-1]
    parting_joint = chain[0]
    hands = [rig.limb_joints.get(tag, -1) for tag in ("left_hand", "right_hand")]
    hands = [int(h) for h in hands if is_integer(h) and 0 <= h < rig.joint_count]
    if hands:
        ancestors = set(_chain_to_leaf(rig, hands[0])[: _chain_to_leaf(rig, hands[0]).index(hands[0]) + 1])
        for h in hands[1:]:
            ancestors &= set(_chain_to_leaf(rig, h)[: _chain_to_leaf(rig, h).index(h) + 1])
        parting = [k for k, j in enumerate(chain) if j in ancestors]
        if parting:
            start = arc[parting[-1]]
            parting_joint = chain[parting[-1]]
    upper = samples_arc >= start
    samples, samples_arc = samples[upper], samples_arc[upper]
    if len(samples) < 4:
        return None
    margin = arc[-1] - start + 2
    shape = np.array(grid.shape if hasattr(grid, "shape") else np.shape(grid.occupancy))
    lo = np.clip(np.floor(samples.min(axis=0) - margin).astype(int), 0, shape)
    hi = np.clip(np.ceil(samples.max(axis=0) + margin).astype(int) + 1, 0, shape)
    box = tuple(slice(int(a), int(b)) for a, b in zip(lo, hi, strict=True))
    ids_in_box = wp.clone(voxel_index_wp[box[0], box[1], box[2]]).numpy()  # (synchronization point!)
    solid = ids_in_box >= 0
    if not solid.any():
        return None
    # The inscribed radius at the samples only (not a distance transform of the whole box).
    cells = np.floor(samples).astype(int) - lo
    r = _inscribed_radii(cells + lo, voxel_index_wp, max(shape), device)
    after = np.maximum.accumulate(r[::-1])[::-1]
    # Only the head's side counts: a torso may be no thicker than its neck (CesiumMan's is flat).
    narrow = r <= _NECK_RATIO * after
    narrow &= r > 0
    if not narrow.any():
        return None
    neck = int(np.flatnonzero(narrow)[np.argmin(r[narrow])])
    neck_radius = float(r[neck])
    beyond = np.arange(neck + 1, len(samples))
    peak = int(beyond[np.argmax(r[beyond])])
    tangent = samples[min(neck + 2, len(samples) - 1)] - samples[max(neck - 2, 0)]
    tangent /= max(np.linalg.norm(tangent), 1e-12)
    # The head's own voxels: nearest to a bone of the chain beyond the arms' parting (not to a
    # shoulder the plane may graze), and within twice the head's radius of the chain.
    chain_bones = np.searchsorted(bone_joint, [j for j in chain[chain.index(parting_joint) + 1 :] if j in bone_set])
    owners = owner.numpy()[np.maximum(ids_in_box, 0)]
    own = solid & np.isin(owners, chain_bones)
    if not own.any():
        return None
    own_cells = np.argwhere(own)
    height = (own_cells + 0.5 + lo - samples[neck]) @ tangent
    polyline = np.concatenate([samples[neck : neck + 1], points[arc > samples_arc[neck]]])
    above = height > 0
    near = _point_polyline_distance(own_cells[above] + 0.5 + lo, polyline) <= 2.0 * r[peak] + 1
    candidate = np.zeros(solid.shape, dtype=bool)
    candidate[tuple(own_cells[above][near].T)] = True
    labels, _ = scipy.ndimage.label(candidate, structure=np.ones((3, 3, 3)))
    label = labels[tuple(cells[peak])]
    if label == 0:
        return None
    part = labels == label
    ids = vertex_voxel.numpy()
    vertex_ijk = _solid_voxels_of(np.maximum(ids, 0), solid_ijk_wp, device) - lo
    in_box = np.all((vertex_ijk >= 0) & (vertex_ijk < solid.shape), axis=1) & (ids >= 0)
    in_part = np.zeros(len(vertices), dtype=bool)
    in_part[in_box] = part[tuple(vertex_ijk[in_box].T)]
    vertex_height = ((vertices - origin) / voxel_length - samples[neck]) @ tangent
    share = np.where(in_part, np.clip(vertex_height / max(neck_radius, 1.0), 0.0, 1.0), 0.0)
    return share, driver


def _inscribed_radii(cells: np.ndarray, voxel_index_wp: wp.array, max_radius: int, device) -> np.ndarray:
    """Distance [voxels] (P,) float64 from grid cells (P, 3) to the nearest voxel outside the solid; 0 outside it."""
    radius = wp.empty(len(cells), dtype=wp.float64, device=device)
    clipped = np.clip(cells, -1, np.iinfo(np.int32).max).astype(np.int32)
    wp.launch(
        _kernels.inscribed_radius_kernel,
        dim=len(cells),
        inputs=[wp.array(clipped, dtype=wp.vec3i, device=device), voxel_index_wp, int(max_radius)],
        outputs=[radius],
        device=device,
    )
    return radius.numpy()


def _point_polyline_distance(points: np.ndarray, polyline: np.ndarray) -> np.ndarray:
    """Euclidean distance (P,) of points (P, 3) to a polyline (K, 3), K >= 1."""
    if len(polyline) == 1:
        return np.linalg.norm(points - polyline[0], axis=1)
    best = np.full(len(points), np.inf)
    for a, b in itertools.pairwise(polyline):
        np.minimum(best, _point_segment_distance(points, a[None], b[None])[:, 0], out=best)
    return best


def _blend_rigid(
    indices: np.ndarray, weights: np.ndarray, share: np.ndarray, joint: int, joint_count: int
) -> tuple[np.ndarray, np.ndarray]:
    """Move ``share`` (V,) of every vertex's weight onto ``joint``; rows re-sorted, N strongest kept.

    Only the rows with a positive share change (the head's, a few percent of the mesh); the others
    are returned as they are.
    """
    moved = share > 0
    if not moved.all():
        indices, weights = indices.copy(), weights.copy()
        if moved.any():
            indices[moved], weights[moved] = _blend_rigid(
                indices[moved], weights[moved], share[moved], joint, joint_count
            )
        return indices, weights
    slots = indices.shape[1]
    ext_indices = np.concatenate([indices.astype(np.int64), np.full((len(indices), 1), joint)], axis=1)
    ext_weights = np.concatenate([weights * (1.0 - share[:, None]), share[:, None]], axis=1)
    # Merge the added slot into an existing slot of the same joint.
    same = ext_indices[:, :slots] == joint
    ext_weights[:, slots] += (ext_weights[:, :slots] * same).sum(axis=1)
    ext_weights[:, :slots] = np.where(same, 0.0, ext_weights[:, :slots])
    order = np.argsort(-ext_weights, axis=1, kind="stable")[:, :slots]
    top = np.take_along_axis(ext_weights, order, axis=1)
    top_indices = np.where(top > 0, np.take_along_axis(ext_indices, order, axis=1), -1)
    top = top / np.maximum(top.sum(axis=1, keepdims=True), 1e-30)
    return _finish_rows(top_indices, top, joint_count)
