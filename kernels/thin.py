"""Warp kernels for curve thinning by 8-subfield deletion (Nemeth, Kardos & Palagyi, 2010).

Occupancy layout: a flat uint8 array over the grid padded by one background layer on every
side, C order, so voxel (i, j, k) of the padded grid sits at ``(i * ny_pad + j) * nz_pad + k``
(``stride_i = ny_pad * nz_pad``, ``stride_j = nz_pad``). Every neighbour read of a non-padding
voxel therefore stays in bounds. Cell values:

* ``OBJECT`` (1): object voxel;
* ``BACKGROUND`` (0): background;
* ``DELETED`` (2): deleted during the current iteration; reads as background everywhere, and is
  turned into ``BACKGROUND`` by :func:`reset_deleted_kernel` at the end of the iteration. It lets
  :func:`gather_candidates_kernel` tell voxels that became border points in this iteration from
  those that already were.

Neighbourhood masks: the 3x3x3 neighbourhood of a voxel is a 27-bit ``uint32`` with bit
``9 * (di + 1) + 3 * (dj + 1) + (dk + 1)`` set where voxel ``(i + di, j + dj, k + dk)`` is an object
voxel; bit 13 is the voxel itself. Connected components inside the mask are found by bit-parallel
flood fill: a 26-dilation of a bit set is three separable 1-D dilations (shifts by 1, 3 and 9 with
wrap-around masks), a 6-dilation the union of the six face shifts.

Work lists: candidate voxels are kept as padded linear indices (int32) in one buffer split into
8 segments, one per subfield; segment ``s`` starts at ``segment_starts[s]`` and is sized for every
object voxel of subfield ``s``, so appends (``wp.atomic_add`` on a per-segment counter) never
overflow. The order of entries inside a segment can differ between CPU and CUDA, but no result
depends on it (see :func:`delete_simple_kernel`).

Loop control: every per-iteration kernel also reads a small ``control`` array (see the
``CONTROL_*`` indices) and returns at once when thinning has stopped, and bounds its work by the
live counts held on the device, so an iteration can be launched with fixed sizes and without the
host looking at the counts: the host may read the status every few iterations, or the iterations
may run as a captured CUDA graph loop (``wp.capture_while``) with no host read at all. The list
kernels walk their entries grid-stride (thread ``t`` of ``thread_count`` takes entries ``t``,
``t + thread_count``, ...), so those fixed sizes can fit the device instead of the lists'
capacity (every object voxel), which late iterations would otherwise spend on idle threads.
"""

from typing import Final

import warp as wp

wp.set_module_options({"enable_backward": False})

BACKGROUND = wp.constant(wp.uint8(0))
OBJECT = wp.constant(wp.uint8(1))
DELETED = wp.constant(wp.uint8(2))

SUBFIELD_COUNT: Final = 8

# Loop control, an int32 array of CONTROL_SIZE entries on the device: whether thinning goes on
# (the condition of a captured while loop), iterations run, voxels deleted, iteration limit (-1: none).
CONTROL_ACTIVE: Final = 0
CONTROL_ITERATIONS: Final = 1
CONTROL_DELETED: Final = 2
CONTROL_LIMIT: Final = 3
CONTROL_SIZE: Final = 4


def _bits(predicate) -> int:
    """27-bit mask of the neighbourhood positions (a, b, c) in {0, 1, 2}^3 where predicate holds."""
    mask = 0
    for a in range(3):
        for b in range(3):
            for c in range(3):
                if predicate(a, b, c):
                    mask |= 1 << (9 * a + 3 * b + c)
    return mask


FULL_MASK = wp.constant(wp.uint32(_bits(lambda a, b, c: True)))
CENTER_BIT = wp.constant(wp.uint32(1 << 13))
# Results of a shift that wrapped across a row (k) or a slab (j) edge are cleared with these.
NOT_K0 = wp.constant(wp.uint32(_bits(lambda a, b, c: c != 0)))
NOT_K2 = wp.constant(wp.uint32(_bits(lambda a, b, c: c != 2)))
NOT_J0 = wp.constant(wp.uint32(_bits(lambda a, b, c: b != 0)))
NOT_J2 = wp.constant(wp.uint32(_bits(lambda a, b, c: b != 2)))
# N18(p) \ {p}: no corner (all three offsets non-zero) and not the centre.
N18_STAR = wp.constant(wp.uint32(_bits(lambda a, b, c: 0 < (a != 1) + (b != 1) + (c != 1) < 3)))
# The six face neighbours of p.
N6_STAR = wp.constant(wp.uint32(_bits(lambda a, b, c: (a != 1) + (b != 1) + (c != 1) == 1)))

# Face directions in a fixed order (this order decides which deleted voxel enqueues a voxel
# that became a border point), with the subfield bit that a step along each flips.
FACE_OFFSETS: Final = ((-1, 0, 0), (1, 0, 0), (0, -1, 0), (0, 1, 0), (0, 0, -1), (0, 0, 1))
FACE_SUBFIELD_FLIP: Final = (4, 4, 2, 2, 1, 1)


@wp.func
def linear_offset(di: int, dj: int, dk: int, stride_i: int, stride_j: int) -> int:
    """Offset of neighbour (di, dj, dk) in the flat padded occupancy."""
    return di * stride_i + dj * stride_j + dk


@wp.func
def neighborhood_mask(occupancy: wp.array[wp.uint8], index: int, stride_i: int, stride_j: int) -> wp.uint32:
    """27-bit mask of the object voxels in the 3x3x3 neighbourhood of ``index`` (centre included)."""
    mask = wp.uint32(0)
    for a in range(3):
        for b in range(3):
            for c in range(3):
                value = occupancy[index + linear_offset(a - 1, b - 1, c - 1, stride_i, stride_j)]
                # Branch-free: OBJECT (1) sets the bit, BACKGROUND (0) and DELETED (2) do not.
                mask = mask | (wp.uint32(value & OBJECT) << wp.uint32(9 * a + 3 * b + c))
    return mask


@wp.func
def bit_count(x: wp.uint32) -> int:
    """Number of set bits of x (SWAR popcount)."""
    x = x - ((x >> wp.uint32(1)) & wp.uint32(0x55555555))
    x = (x & wp.uint32(0x33333333)) + ((x >> wp.uint32(2)) & wp.uint32(0x33333333))
    x = (x + (x >> wp.uint32(4))) & wp.uint32(0x0F0F0F0F)
    return int((x * wp.uint32(0x01010101)) >> wp.uint32(24))


@wp.func
def lowest_bit(x: wp.uint32) -> wp.uint32:
    """The lowest set bit of x alone (0 for x == 0)."""
    return x & (~x + wp.uint32(1))


@wp.func
def dilate26(s: wp.uint32) -> wp.uint32:
    """26-dilation of a bit set inside the 3x3x3 cube (the cube is a sum of three axis segments)."""
    s = s | ((s << wp.uint32(1)) & NOT_K0) | ((s >> wp.uint32(1)) & NOT_K2)
    s = s | ((s << wp.uint32(3)) & NOT_J0) | ((s >> wp.uint32(3)) & NOT_J2)
    s = s | ((s << wp.uint32(9)) & FULL_MASK) | (s >> wp.uint32(9))
    return s


# dilate6 mirrors dilate26's three shift lines on purpose, but each line shifts the *original* set
# (the union of the six face shifts), where dilate26 shifts the set grown so far (their composition).
@wp.func
def dilate6(s: wp.uint32) -> wp.uint32:
    """6-dilation of a bit set inside the 3x3x3 cube."""
    grown = s | ((s << wp.uint32(1)) & NOT_K0) | ((s >> wp.uint32(1)) & NOT_K2)
    grown = grown | ((s << wp.uint32(3)) & NOT_J0) | ((s >> wp.uint32(3)) & NOT_J2)
    grown = grown | ((s << wp.uint32(9)) & FULL_MASK) | (s >> wp.uint32(9))
    return grown


@wp.func
def is_simple(mask: wp.uint32) -> bool:
    """Whether the centre of a 27-bit neighbourhood mask is a (26, 6)-simple point.

    Exact test by topological numbers (Bertrand & Malandain 1994): T26 = 1 (the object voxels of
    N26(p) \\ {p} form one 26-component) and T6 = 1 (exactly one 6-component of the background in
    N18(p) \\ {p} contains a 6-neighbour of p). The centre bit is ignored: p is taken as object.
    """
    objects = mask & FULL_MASK & ~CENTER_BIT
    if objects == wp.uint32(0):
        return False
    background = ~mask & N18_STAR
    face_background = background & N6_STAR
    if face_background == wp.uint32(0):
        return False
    # T6: flood the background from one face neighbour; it must reach every background face neighbour.
    component = lowest_bit(face_background)
    for _step in range(32):
        grown = dilate6(component) & background
        if grown == component:
            break
        component = grown
    if (component & face_background) != face_background:
        return False
    # T26: flood the objects from one voxel; it must reach all of them.
    component = lowest_bit(objects)
    for _step in range(32):
        grown = dilate26(component) & objects
        if grown == component:
            break
        component = grown
    return component == objects


@wp.func
def subfield_of(i: int, j: int, k: int) -> int:
    """Subfield 4 * (i & 1) + 2 * (j & 1) + (k & 1) of unpadded voxel (i, j, k)."""
    return 4 * (i & 1) + 2 * (j & 1) + (k & 1)


@wp.kernel
def seed_candidates_kernel(
    occupancy: wp.array[wp.uint8],
    nz: int,
    stride_i: int,
    stride_j: int,
    segment_starts: wp.array[wp.int32],
    candidates: wp.array[wp.int32],
    candidate_counts: wp.array[wp.int32],
):
    """List the border points with at least two object neighbours, per subfield.

    Launch over the unpadded (nx, ny); each thread walks one k column (cheap per voxel on the
    one-threaded CPU backend; adjacent threads read adjacent columns on CUDA). A voxel with fewer
    than two object 26-neighbours is an end point or isolated and stays so (neighbours are only
    ever removed), so it can never be deleted and never enters a list.
    """
    i, j = wp.tid()
    column = (i + 1) * stride_i + (j + 1) * stride_j + 1
    for k in range(nz):
        index = column + k
        if occupancy[index] == OBJECT:
            mask = neighborhood_mask(occupancy, index, stride_i, stride_j)
            if (~mask & N6_STAR) != wp.uint32(0) and bit_count(mask & ~CENTER_BIT) >= 2:
                subfield = subfield_of(i, j, k)
                slot = wp.atomic_add(candidate_counts, subfield, 1)
                candidates[segment_starts[subfield] + slot] = index


@wp.kernel
def delete_simple_kernel(
    candidates: wp.array[wp.int32],
    counts: wp.array[wp.int32],
    subfield: int,
    segment_start: int,
    thread_count: int,
    stride_i: int,
    stride_j: int,
    control: wp.array[wp.int32],
    occupancy: wp.array[wp.uint8],
    status: wp.array[wp.int32],
):
    """Delete the simple points among one subfield's candidates, in place.

    Two voxels of one subfield differ by an even amount along every axis and by at least 2
    along one, so they are never 26-adjacent: no candidate's 3x3x3 neighbourhood holds another
    voxel of its subfield, the neighbourhoods read here do not change during the launch, and
    deleting in place gives the same result in any thread order (CPU and CUDA agree bit for bit).
    Deleting such a set of simple points preserves topology, as deleting them one by one would.
    Deleted voxels become ``DELETED``; ``status[8]`` counts them.

    Grid-stride: thread ``t`` of a launch of ``thread_count`` threads takes entries ``t``,
    ``t + thread_count``, ... below ``counts[subfield]``, so a launch can be recorded once (e.g. in
    a CUDA graph) with a size that fits the device rather than the list's capacity, and threads
    past the live count cost nothing. Every thread returns at once when ``control[CONTROL_ACTIVE]`` is 0.
    """
    tid = wp.tid()
    if control[CONTROL_ACTIVE] == 0:
        return
    deleted = int(0)  # noqa: RUF046 (Warp needs a typed declaration for a loop-mutated local)
    for entry in range(tid, counts[subfield], thread_count):
        index = candidates[segment_start + entry]
        if is_simple(neighborhood_mask(occupancy, index, stride_i, stride_j)):
            occupancy[index] = DELETED
            deleted += 1
    # One atomic per thread rather than per deletion: all threads count into one status entry.
    if deleted > 0:
        wp.atomic_add(status, SUBFIELD_COUNT, deleted)


@wp.func
def append_if_deletable_later(
    occupancy: wp.array[wp.uint8],
    index: int,
    subfield: int,
    stride_i: int,
    stride_j: int,
    segment_starts: wp.array[wp.int32],
    candidates: wp.array[wp.int32],
    status: wp.array[wp.int32],
):
    """Append a border voxel to its subfield's list unless it is an end point or isolated."""
    mask = neighborhood_mask(occupancy, index, stride_i, stride_j)
    if bit_count(mask & ~CENTER_BIT) >= 2:
        slot = wp.atomic_add(status, subfield, 1)
        candidates[segment_starts[subfield] + slot] = index


@wp.func
def total_count(counts: wp.array[wp.int32]) -> int:
    """Entries in the eight segments together."""
    total = int(0)  # noqa: RUF046 (Warp needs a typed declaration for a loop-mutated local)
    for s in range(SUBFIELD_COUNT):
        total += counts[s]
    return total


@wp.func
def locate_in_segments(tid: int, counts: wp.array[wp.int32], segment_starts: wp.array[wp.int32]) -> wp.vec2i:
    """(list position, subfield) of entry ``tid`` of the eight segments taken back to back."""
    subfield = int(0)  # noqa: RUF046 (Warp needs a typed declaration for a loop-mutated local)
    local = tid
    while local >= counts[subfield]:
        local -= counts[subfield]
        subfield += 1
    return wp.vec2i(segment_starts[subfield] + local, subfield)


@wp.func
def gather_entry(
    occupancy: wp.array[wp.uint8],
    index: int,
    subfield: int,
    stride_i: int,
    stride_j: int,
    segment_starts: wp.array[wp.int32],
    next_candidates: wp.array[wp.int32],
    status: wp.array[wp.int32],
):
    """What list entry ``index`` (of ``subfield``) adds to the next lists; see :func:`gather_candidates_kernel`."""
    value = occupancy[index]
    if value == OBJECT:
        append_if_deletable_later(
            occupancy, index, subfield, stride_i, stride_j, segment_starts, next_candidates, status
        )
        return
    if value != DELETED:
        return
    for d in range(wp.static(len(FACE_OFFSETS))):
        neighbor = index + linear_offset(
            wp.static(FACE_OFFSETS[d][0]),
            wp.static(FACE_OFFSETS[d][1]),
            wp.static(FACE_OFFSETS[d][2]),
            stride_i,
            stride_j,
        )
        if occupancy[neighbor] == OBJECT:
            owner = int(-1)  # noqa: RUF046 (typed declaration for Warp)
            was_border = bool(False)
            for e in range(wp.static(len(FACE_OFFSETS))):
                beside = neighbor + linear_offset(
                    wp.static(FACE_OFFSETS[e][0]),
                    wp.static(FACE_OFFSETS[e][1]),
                    wp.static(FACE_OFFSETS[e][2]),
                    stride_i,
                    stride_j,
                )
                around = occupancy[beside]
                if around == BACKGROUND:
                    was_border = True
                elif around == DELETED and owner < 0:
                    owner = beside
            if not was_border and owner == index:
                append_if_deletable_later(
                    occupancy,
                    neighbor,
                    subfield ^ wp.static(FACE_SUBFIELD_FLIP[d]),
                    stride_i,
                    stride_j,
                    segment_starts,
                    next_candidates,
                    status,
                )


@wp.kernel
def gather_candidates_kernel(
    occupancy: wp.array[wp.uint8],
    candidates: wp.array[wp.int32],
    counts: wp.array[wp.int32],
    segment_starts: wp.array[wp.int32],
    stride_i: int,
    stride_j: int,
    control: wp.array[wp.int32],
    thread_count: int,
    next_candidates: wp.array[wp.int32],
    status: wp.array[wp.int32],
):
    """Build the next iteration's candidate lists from this iteration's.

    Covers the ``sum(counts[0:8])`` entries of all segments back to back, grid-stride like
    :func:`delete_simple_kernel`. Run after all eight deletion passes of the iteration, so the
    image read here (``OBJECT`` cells) is the image at the start of the next iteration; end points
    are judged in it (iteration-level end-point checking). The next lists hold every border point
    with at least two object neighbours:

    * a surviving candidate is still a border point (deletions only add background);
    * a voxel that just became a border point has a ``DELETED`` face neighbour and no
      ``BACKGROUND`` one; of its ``DELETED`` face neighbours, the first in
      :data:`FACE_OFFSETS` order enqueues it, so it is listed exactly once without atomics on
      the grid.

    Every thread returns at once when ``control[CONTROL_ACTIVE]`` is 0.
    """
    tid = wp.tid()
    if control[CONTROL_ACTIVE] == 0:
        return
    for entry in range(tid, total_count(counts), thread_count):
        located = locate_in_segments(entry, counts, segment_starts)
        gather_entry(
            occupancy, candidates[located[0]], located[1], stride_i, stride_j, segment_starts, next_candidates, status
        )


@wp.kernel
def reset_deleted_kernel(
    candidates: wp.array[wp.int32],
    counts: wp.array[wp.int32],
    segment_starts: wp.array[wp.int32],
    control: wp.array[wp.int32],
    thread_count: int,
    occupancy: wp.array[wp.uint8],
):
    """Turn the voxels deleted in this iteration into plain background; run after the gather.

    Covers the same entries as :func:`gather_candidates_kernel`, grid-stride the same way.
    """
    tid = wp.tid()
    if control[CONTROL_ACTIVE] == 0:
        return
    for entry in range(tid, total_count(counts), thread_count):
        index = candidates[locate_in_segments(entry, counts, segment_starts)[0]]
        if occupancy[index] == DELETED:
            occupancy[index] = BACKGROUND


@wp.kernel
def begin_iteration_kernel(control: wp.array[wp.int32], next_status: wp.array[wp.int32]):
    """Clear the status the iteration fills (counts of the next lists, deletions). Launch with ``dim=9``."""
    tid = wp.tid()
    if control[CONTROL_ACTIVE] != 0:
        next_status[tid] = 0


@wp.kernel
def end_iteration_kernel(next_status: wp.array[wp.int32], control: wp.array[wp.int32]):
    """Count the iteration; stop after one that deleted nothing or at the iteration limit. Launch with ``dim=1``.

    An iteration without candidates deletes nothing, so it also ends the loop.
    """
    if control[CONTROL_ACTIVE] == 0:
        return
    deleted = next_status[SUBFIELD_COUNT]
    iterations = control[CONTROL_ITERATIONS] + 1
    control[CONTROL_ITERATIONS] = iterations
    control[CONTROL_DELETED] = control[CONTROL_DELETED] + deleted
    limit = control[CONTROL_LIMIT]
    if deleted == 0 or (limit >= 0 and iterations >= limit):
        control[CONTROL_ACTIVE] = 0


@wp.kernel
def pad_occupancy_kernel(
    occupancy: wp.array3d[wp.uint8],
    stride_i: int,
    stride_j: int,
    cells: wp.array[wp.uint8],
    capacities: wp.array[wp.int32],
):
    """Copy a (nx, ny, nz) occupancy (non-zero = object) into the zeroed padded cells; count each subfield's voxels.

    Launch with ``dim=(nx, ny)``; each thread walks one k column and adds its two subfields' counts
    with one atomic each (integer sums: the same in any order).
    """
    i, j = wp.tid()
    column = (i + 1) * stride_i + (j + 1) * stride_j + 1
    even = int(0)  # noqa: RUF046 (Warp needs a typed declaration for a loop-mutated local)
    odd = int(0)  # noqa: RUF046
    for k in range(occupancy.shape[2]):
        if occupancy[i, j, k] != wp.uint8(0):
            cells[column + k] = OBJECT
            if (k & 1) == 0:
                even += 1
            else:
                odd += 1
    base = 4 * (i & 1) + 2 * (j & 1)
    if even > 0:
        wp.atomic_add(capacities, base, even)
    if odd > 0:
        wp.atomic_add(capacities, base + 1, odd)


@wp.kernel
def unpad_occupancy_kernel(cells: wp.array[wp.uint8], stride_i: int, stride_j: int, occupancy: wp.array3d[wp.uint8]):
    """Write the padded grid's object cells back to a (nx, ny, nz) occupancy, 1 = object; ``dim=(nx, ny)``."""
    i, j = wp.tid()
    column = (i + 1) * stride_i + (j + 1) * stride_j + 1
    for k in range(occupancy.shape[2]):
        occupancy[i, j, k] = wp.where(cells[column + k] == OBJECT, wp.uint8(1), wp.uint8(0))
