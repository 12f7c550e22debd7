"""Kernels of geodesic voxel binding: nearest solid voxels, wavefront distance relaxation, influence selection.

Distances are fixed-point integers (``DISTANCE_SCALE`` units per voxel edge) so every update is an
integer ``atomic_min``: the relaxation converges to the same values whatever order the threads run in,
on the CPU and on CUDA alike.

Layouts shared with ``rigwarp/skin.py``:

* ``voxel_index`` (nx, ny, nz) int32: the solid-voxel id of each voxel, -1 outside the solid.
* ``solid_ijk`` (S,) vec3i: the grid index of each solid voxel, ids in C order of the grid.
* ``distance`` (S * B,) int32: distance of solid voxel ``s`` to bone ``b`` at ``s * B + b``;
  ``DISTANCE_INFINITY`` where not reached.
* Frontier lists hold such pair ids ``s * B + b``.
"""

from __future__ import annotations

from typing import Final

import warp as wp

wp.set_module_options({"enable_backward": False})

DISTANCE_SCALE: Final = 1024
"""Fixed-point units per voxel edge."""

DISTANCE_INFINITY: Final = 0x3FFFFFFF
"""Distance of a (voxel, bone) pair not reached; adding a step to it cannot overflow int32."""

STEP_LENGTHS: Final = (1024, 1448, 1774)
"""Fixed-point length of a neighbour step changing 1, 2 or 3 coordinates: round(1024 * sqrt(n))."""

_STEP_1 = wp.constant(STEP_LENGTHS[0])
_STEP_2 = wp.constant(STEP_LENGTHS[1])
_STEP_3 = wp.constant(STEP_LENGTHS[2])
_INFINITY = wp.constant(DISTANCE_INFINITY)
_SCALE = wp.constant(DISTANCE_SCALE)


@wp.func
def voxel_id_at(voxel_index: wp.array3d[wp.int32], i: int, j: int, k: int) -> int:
    """Solid-voxel id at (i, j, k), -1 outside the grid or outside the solid."""
    if i < 0 or j < 0 or k < 0:
        return -1
    if i >= voxel_index.shape[0] or j >= voxel_index.shape[1] or k >= voxel_index.shape[2]:
        return -1
    return voxel_index[i, j, k]


@wp.func
def step_length(axes_changed: int) -> int:
    """Fixed-point length of a 26-neighbour step that changes ``axes_changed`` (1-3) coordinates."""
    if axes_changed == 1:
        return _STEP_1
    if axes_changed == 2:
        return _STEP_2
    return _STEP_3


@wp.kernel
def nearest_solid_voxel_kernel(
    points: wp.array[wp.vec3d],
    voxel_index: wp.array3d[wp.int32],
    max_radius: int,
    nearest: wp.array[wp.int32],
):
    """Find the solid voxel nearest to each point, searching cube shells around the point's voxel.

    ``points`` are in grid coordinates (voxel edges from the grid origin). A point outside the grid
    searches from the grid voxel nearest to it. Distances are integer squared distances between voxel
    indices (what a Euclidean distance transform measures), so the answer, ties included (first in
    shell and scan order), is the same on every device. Writes -1 where no solid voxel lies within
    ``max_radius`` voxels.
    """
    tid = wp.tid()
    p = points[tid]
    ci = wp.clamp(int(wp.floor(p[0])), 0, voxel_index.shape[0] - 1)
    cj = wp.clamp(int(wp.floor(p[1])), 0, voxel_index.shape[1] - 1)
    ck = wp.clamp(int(wp.floor(p[2])), 0, voxel_index.shape[2] - 1)
    best = voxel_index[ci, cj, ck]
    if best >= 0:
        nearest[tid] = best
        return
    best_d2 = wp.int32(0x7FFFFFFF)
    for r in range(1, max_radius + 1):
        # Every voxel of shell r is at least r from the centre voxel.
        if best >= 0 and best_d2 <= r * r:
            break
        for di in range(-r, r + 1):
            for dj in range(-r, r + 1):
                on_face = wp.abs(di) == r or wp.abs(dj) == r
                dk = -r
                while dk <= r:
                    s = voxel_id_at(voxel_index, ci + di, cj + dj, ck + dk)
                    if s >= 0:
                        d2 = di * di + dj * dj + dk * dk
                        if d2 < best_d2:
                            best_d2 = d2
                            best = s
                    # Inside the shell's faces only the two k-caps belong to the shell.
                    if on_face or dk == r:
                        dk += 1
                    else:
                        dk = r
    nearest[tid] = best


@wp.kernel
def inscribed_radius_kernel(
    cells: wp.array[wp.vec3i],
    voxel_index: wp.array3d[wp.int32],
    max_radius: int,
    radius: wp.array[wp.float64],
):
    """Distance [voxels] from each cell to the nearest voxel outside the solid, between voxel centres.

    What a Euclidean distance transform of the solid gives at the cell (0 outside the solid), found by
    searching cube shells around it as :func:`nearest_solid_voxel_kernel` does, so only the cells asked
    for cost anything. Cells outside the grid count as outside the solid; ``max_radius`` if none is
    nearer.
    """
    tid = wp.tid()
    c = cells[tid]
    if voxel_id_at(voxel_index, c[0], c[1], c[2]) < 0:
        radius[tid] = wp.float64(0.0)
        return
    best_d2 = max_radius * max_radius
    for r in range(1, max_radius + 1):
        if best_d2 <= r * r:
            break
        for di in range(-r, r + 1):
            for dj in range(-r, r + 1):
                on_face = wp.abs(di) == r or wp.abs(dj) == r
                dk = -r
                while dk <= r:
                    if voxel_id_at(voxel_index, c[0] + di, c[1] + dj, c[2] + dk) < 0:
                        best_d2 = wp.min(best_d2, di * di + dj * dj + dk * dk)
                    if on_face or dk == r:
                        dk += 1
                    else:
                        dk = r
    radius[tid] = wp.sqrt(wp.float64(best_d2))


@wp.kernel
def relax_frontier_kernel(
    frontier: wp.array[wp.int32],
    solid_ijk: wp.array[wp.vec3i],
    voxel_index: wp.array3d[wp.int32],
    bone_count: int,
    influences: int,
    next_stamp: int,
    owner: wp.array[wp.int32],
    reach: wp.array[wp.uint8],
    owner_distance: wp.array[wp.int32],
    excess_cutoff: int,
    distance: wp.array[wp.int32],
    stamp: wp.array[wp.int32],
    next_frontier: wp.array[wp.int32],
    next_count: wp.array[wp.int32],
):
    """Relax the 26 neighbours of every (voxel, bone) pair on the frontier (one Bellman-Ford wave).

    A lowered neighbour pair joins ``next_frontier`` once: ``stamp`` holds the wave a pair was last
    queued for, raised with ``atomic_max``. A pair whose voxel already has ``influences`` other bones
    strictly nearer is not propagated: every voxel reached through it has those bones strictly nearer
    too (triangle inequality), so the bone cannot be among that voxel's ``influences`` nearest. The
    distances of the bones that are among a voxel's nearest stay exact, whatever the thread order.

    Body parts: bone ``b`` enters voxel ``t`` only where ``reach[b * bone_count + owner[t]]`` is
    non-zero, ``owner`` (S,) being each voxel's nearest bone (a first, unrestricted pass) and
    ``reach`` (B * B,) which owners' voxels each bone may cross (itself and its neighbours in the
    skeleton): a bone spreads through its own part and its neighbours', never across a touching
    part of another limb. An all-ones ``reach`` with ``owner`` all 0 restricts nothing.

    Excess: with ``excess_cutoff >= 0`` a pair farther than ``excess_cutoff`` beyond its voxel's
    nearest bone (``owner_distance`` (S,), exact from the first pass) is not propagated either: such
    a bone weighs next to nothing there (the caller derives the cutoff from the falloff), and so it
    spreads a few voxels into a neighbouring part instead of through all of it. The pairs within
    the cutoff keep the distances the rule lets them reach, whatever the thread order.
    """
    tid = wp.tid()
    pair = frontier[tid]
    s = pair // bone_count
    b = pair - s * bone_count
    d = distance[pair]
    if excess_cutoff >= 0:
        if d - owner_distance[s] > excess_cutoff:
            return
    row = s * bone_count
    nearer = wp.int32(0)
    for c in range(bone_count):
        if c != b and distance[row + c] < d:
            nearer += 1
            if nearer >= influences:
                return
    ijk = solid_ijk[s]
    for di in range(-1, 2):
        for dj in range(-1, 2):
            for dk in range(-1, 2):
                t = voxel_id_at(voxel_index, ijk[0] + di, ijk[1] + dj, ijk[2] + dk)
                if t >= 0 and t != s:
                    if reach[b * bone_count + owner[t]] == wp.uint8(0):
                        continue
                    candidate = d + step_length(wp.abs(di) + wp.abs(dj) + wp.abs(dk))
                    target = t * bone_count + b
                    if candidate < wp.atomic_min(distance, target, candidate):
                        if wp.atomic_max(stamp, target, next_stamp) < next_stamp:
                            slot = wp.atomic_add(next_count, 0, 1)
                            next_frontier[slot] = target


@wp.kernel
def select_nearest_bones_kernel(
    vertex_voxel: wp.array[wp.int32],
    distance: wp.array[wp.int32],
    bone_count: int,
    influences: int,
    bones: wp.array2d[wp.int32],
    bone_distance: wp.array2d[wp.int32],
):
    """Pick the ``influences`` nearest bones of each vertex's voxel, nearest first, ties by lower bone id.

    Unreached slots (or a vertex without a voxel, id -1) get bone -1 and ``DISTANCE_INFINITY``.
    """
    tid = wp.tid()
    s = vertex_voxel[tid]
    last_d = wp.int32(-1)
    last_b = wp.int32(-1)
    for slot in range(influences):
        best_d = wp.int32(_INFINITY)
        best_b = wp.int32(-1)
        if s >= 0:
            for c in range(bone_count):
                dc = distance[s * bone_count + c]
                # Strictly after the previous pick in (distance, bone) order.
                after = dc > last_d or (dc == last_d and c > last_b)
                if after and dc < best_d:
                    best_d = dc
                    best_b = c
        bones[tid, slot] = best_b
        bone_distance[tid, slot] = best_d
        last_d = best_d
        last_b = best_b
        if best_b < 0:
            last_d = _INFINITY


@wp.kernel
def solid_flags_kernel(occupancy: wp.array3d[wp.uint8], flags: wp.array[wp.int32]):
    """Write 1 for every solid voxel (non-zero occupancy), 0 elsewhere, in C order of the grid.

    Launch with ``dim=(nx, ny)``; each thread walks one k column.
    """
    i, j = wp.tid()
    nz = occupancy.shape[2]
    column = (i * occupancy.shape[1] + j) * nz
    for k in range(nz):
        flags[column + k] = wp.where(occupancy[i, j, k] != wp.uint8(0), 1, 0)


@wp.kernel
def index_solid_kernel(
    occupancy: wp.array3d[wp.uint8],
    ids: wp.array[wp.int32],
    voxel_index: wp.array3d[wp.int32],
    solid_ijk: wp.array[wp.vec3i],
):
    """Turn exclusive prefix sums of the solid flags into the ``voxel_index`` / ``solid_ijk`` layouts.

    ``ids`` holds, in C order, the number of solid voxels before each voxel, so solid voxels get
    consecutive ids in C order of the grid (the order of ``numpy.argwhere``) whatever the thread
    order. ``voxel_index`` may be ``ids`` itself viewed as (nx, ny, nz): each thread reads an entry
    before writing it. Launch with ``dim=(nx, ny)``.
    """
    i, j = wp.tid()
    nz = occupancy.shape[2]
    column = (i * occupancy.shape[1] + j) * nz
    for k in range(nz):
        s = ids[column + k]
        if occupancy[i, j, k] != wp.uint8(0):
            solid_ijk[s] = wp.vec3i(i, j, k)
            voxel_index[i, j, k] = s
        else:
            voxel_index[i, j, k] = -1


@wp.kernel
def voxel_ids_at_kernel(cells: wp.array[wp.vec3i], voxel_index: wp.array3d[wp.int32], ids: wp.array[wp.int32]):
    """Solid-voxel id of each grid cell (i, j, k), -1 outside the grid or the solid."""
    tid = wp.tid()
    c = cells[tid]
    ids[tid] = voxel_id_at(voxel_index, c[0], c[1], c[2])


@wp.kernel
def solid_voxels_of_kernel(ids: wp.array[wp.int32], solid_ijk: wp.array[wp.vec3i], ijk: wp.array[wp.vec3i]):
    """Grid index (i, j, k) of each solid-voxel id (a gather, so the whole list need not leave the device)."""
    tid = wp.tid()
    ijk[tid] = solid_ijk[ids[tid]]


@wp.kernel
def seed_distances_kernel(
    pairs: wp.array[wp.int32],
    values: wp.array[wp.int32],
    distance: wp.array[wp.int32],
    stamp: wp.array[wp.int32],
):
    """Write the seed distance of each (distinct) seed pair and mark it queued for wave 1."""
    tid = wp.tid()
    pair = pairs[tid]
    distance[pair] = values[tid]
    stamp[pair] = 1


@wp.kernel
def seed_owner_pairs_kernel(
    owner: wp.array[wp.int32],
    owner_distance: wp.array[wp.int32],
    solid_ijk: wp.array[wp.vec3i],
    voxel_index: wp.array3d[wp.int32],
    bone_count: int,
    reach: wp.array[wp.uint8],
    distance: wp.array[wp.int32],
    stamp: wp.array[wp.int32],
    frontier: wp.array[wp.int32],
    count: wp.array[wp.int32],
):
    """Start the part-limited relaxation from the first pass: each voxel's distance to its own bone.

    ``owner_distance`` (S,) is the first pass's distance of voxel ``s`` to its nearest bone
    ``owner[s]``; the shortest path to it runs through voxels of that bone's own part (any voxel on
    it that another bone owned would make that bone nearer at ``s`` too), so the part-limited pass
    would find the same value: it is written as final. Only voxels with a neighbour of another part
    that the bone may enter can lower anything, so only their pairs join the frontier (once:
    ``stamp`` marks wave 1, as the seeds' do). Launch with ``dim=S`` after ``seed_distances_kernel``.
    """
    s = wp.tid()
    b = owner[s]
    d = owner_distance[s]
    if d >= _INFINITY:
        return
    pair = s * bone_count + b
    wp.atomic_min(distance, pair, d)
    ijk = solid_ijk[s]
    for di in range(-1, 2):
        for dj in range(-1, 2):
            for dk in range(-1, 2):
                t = voxel_id_at(voxel_index, ijk[0] + di, ijk[1] + dj, ijk[2] + dk)
                if t >= 0 and owner[t] != b:
                    if reach[b * bone_count + owner[t]] != wp.uint8(0):
                        if wp.atomic_max(stamp, pair, 1) < 1:
                            frontier[wp.atomic_add(count, 0, 1)] = pair
                        return


@wp.func
def _falloff(distance: wp.int32, offset: wp.float64, nearest: wp.float64, width: wp.float64) -> wp.float64:
    """Unnormalised weight of a bone at fixed-point ``distance`` from the voxel; ``offset`` [voxels] from its centre."""
    return wp.exp(-(wp.float64(distance) / wp.float64(_SCALE) + offset - nearest) / width)


@wp.kernel
def blend_weights_kernel(
    points: wp.array[wp.vec3d],
    vertex_voxel: wp.array[wp.int32],
    solid_ijk: wp.array[wp.vec3i],
    bones: wp.array2d[wp.int32],
    bone_distance: wp.array2d[wp.int32],
    bone_joint: wp.array[wp.int32],
    width: wp.float64,
    max_offset: wp.float64,
    joint_count: int,
    indices: wp.array2d[wp.int32],
    weights: wp.array2d[wp.float32],
):
    """Weights and joint indices of one vertex from its nearest bones (:func:`select_nearest_bones_kernel`).

    A bone's total distance is its geodesic distance from the vertex's voxel plus the vertex's
    offset from that voxel's centre (capped at ``max_offset``) [voxels]; it weighs
    ``exp(-(total - nearest total) / width)``, normalised in float64, rounded to float32 and
    normalised again so the float32 row sums to 1. Unreached slots take the lowest joints not yet
    in the row (joint 0 where none is left) with weight 0, so a vertex that reached no bone has an
    all-zero row (the caller falls back for those). Launch with ``dim=len(points)``; ``points`` are
    in grid coordinates [voxel edges from the grid origin].
    """
    v = wp.tid()
    slots = bones.shape[1]
    ijk = solid_ijk[wp.max(vertex_voxel[v], 0)]
    centre = wp.vec3d(
        wp.float64(ijk[0]) + wp.float64(0.5), wp.float64(ijk[1]) + wp.float64(0.5), wp.float64(ijk[2]) + wp.float64(0.5)
    )
    offset = wp.min(wp.length(points[v] - centre), max_offset)
    nearest = wp.float64(bone_distance[v, 0]) / wp.float64(_SCALE) + offset
    raw_sum = wp.float64(0.0)
    for s in range(slots):
        if bones[v, s] >= 0:
            raw_sum += _falloff(bone_distance[v, s], offset, nearest, width)
    raw_sum = wp.max(raw_sum, wp.float64(2.2250738585072014e-308))  # float64's smallest normal
    # Float32 weights and joints first, then the float32 renormalisation over the written row.
    sum32 = wp.float32(0.0)
    next_joint = int(0)  # noqa: RUF046 (Warp: a mutable int, not a constant)
    for s in range(slots):
        b = bones[v, s]
        weight = wp.float32(0.0)
        if b >= 0:
            indices[v, s] = bone_joint[b]
            weight = wp.float32(_falloff(bone_distance[v, s], offset, nearest, width) / raw_sum)
        else:
            found = int(-1)  # noqa: RUF046
            while next_joint < joint_count and found < 0:
                taken = int(0)  # noqa: RUF046
                for t in range(slots):
                    if bones[v, t] >= 0:
                        if bone_joint[bones[v, t]] == next_joint:
                            taken = 1
                if taken == 0:
                    found = next_joint
                next_joint += 1
            indices[v, s] = wp.max(found, 0)
        weights[v, s] = weight
        sum32 += weight
    if sum32 > wp.float32(0.0):
        for s in range(slots):
            weights[v, s] = weights[v, s] / sum32


OWNER_BONE_BITS: Final = 16
"""Low bits of an owner key holding the bone id: ``key = distance << OWNER_BONE_BITS | bone``."""

_BONE_BITS = wp.constant(OWNER_BONE_BITS)
_BONE_MASK = wp.constant((1 << OWNER_BONE_BITS) - 1)


@wp.kernel
def seed_owner_keys_kernel(
    pairs: wp.array[wp.int32],
    values: wp.array[wp.int32],
    bone_count: int,
    key: wp.array[wp.int64],
    stamp: wp.array[wp.int32],
):
    """Lower each seed voxel's owner key to ``(seed distance, bone)`` and mark the voxel queued for wave 1."""
    tid = wp.tid()
    pair = pairs[tid]
    s = pair // bone_count
    b = pair - s * bone_count
    wp.atomic_min(key, s, (wp.int64(values[tid]) << wp.int64(_BONE_BITS)) | wp.int64(b))
    stamp[s] = 1


@wp.kernel
def relax_owner_frontier_kernel(
    frontier: wp.array[wp.int32],
    solid_ijk: wp.array[wp.vec3i],
    voxel_index: wp.array3d[wp.int32],
    next_stamp: int,
    key: wp.array[wp.int64],
    stamp: wp.array[wp.int32],
    next_frontier: wp.array[wp.int32],
    next_count: wp.array[wp.int32],
):
    """One Bellman-Ford wave of the nearest-bone pass: relax the 26 neighbours of every frontier voxel.

    A voxel's ``key`` packs its distance to its nearest bone (high bits) and that bone (low
    :data:`OWNER_BONE_BITS` bits), so one integer ``atomic_min`` keeps the nearest bone, the lower
    id on ties: adding a step to the distance keeps the order of keys, so the relaxation converges
    to the least (distance, bone) over all paths, whatever the thread order. That is each voxel's
    nearest bone and exact distance, as the (voxel, bone) relaxation with one influence gives them,
    with one entry per voxel instead of one per bone. A lowered voxel joins ``next_frontier`` once
    (``stamp``, as in :func:`relax_frontier_kernel`).
    """
    tid = wp.tid()
    s = frontier[tid]
    k = key[s]
    d = k >> wp.int64(_BONE_BITS)
    b = k & wp.int64(_BONE_MASK)
    ijk = solid_ijk[s]
    for di in range(-1, 2):
        for dj in range(-1, 2):
            for dk in range(-1, 2):
                t = voxel_id_at(voxel_index, ijk[0] + di, ijk[1] + dj, ijk[2] + dk)
                if t >= 0 and t != s:
                    step = wp.int64(step_length(wp.abs(di) + wp.abs(dj) + wp.abs(dk)))
                    candidate = ((d + step) << wp.int64(_BONE_BITS)) | b
                    if candidate < wp.atomic_min(key, t, candidate):
                        if wp.atomic_max(stamp, t, next_stamp) < next_stamp:
                            slot = wp.atomic_add(next_count, 0, 1)
                            next_frontier[slot] = t


@wp.kernel
def unpack_owner_keys_kernel(key: wp.array[wp.int64], owner: wp.array[wp.int32], owner_distance: wp.array[wp.int32]):
    """Split owner keys into the nearest bone (0 where none reached) and its distance (``DISTANCE_INFINITY``)."""
    s = wp.tid()
    d = key[s] >> wp.int64(_BONE_BITS)
    if d >= wp.int64(_INFINITY):
        owner[s] = 0
        owner_distance[s] = _INFINITY
    else:
        owner[s] = wp.int32(key[s] & wp.int64(_BONE_MASK))
        owner_distance[s] = wp.int32(d)
