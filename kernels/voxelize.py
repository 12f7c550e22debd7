"""Warp kernels that mark the voxels inside a triangle mesh.

Two inside tests, both column-wise along +z:

* Signed crossings (closed meshes): every triangle is scan-converted onto the (x, y) grid of
  column centres, and where column (i, j) pierces it, the triangle adds its crossing sign to the
  first voxel above the hit (:func:`scatter_crossings_kernel`). A running sum up each column
  (:func:`fill_crossings_kernel`) is then the number of shells the voxel centre lies inside:
  entering through a front face adds one, leaving through a back face subtracts one, so
  overlapping shells count 2 and still read as inside.
* Generalized winding number (meshes with holes): the same scan marks where columns meet the
  surface; between two such marks the winding number is smooth, so each run of voxels is
  sampled at its ends and middle and only filled voxel by voxel where the samples disagree
  (:func:`fill_winding_kernel`, the reference). :func:`fill_winding_votes_kernel` fills the
  same runs by the same rule, taking each sample's answer from the cheapest test that decides
  it: the signed crossings counted from both ends of its x, y and z columns where all six agree
  (:func:`vote_columns_kernel`); else the mesh closed by cap fans over its holes, whose winding
  number is an integer crossing count minus the caps' (small) winding number; else the mesh's
  own winding number. :func:`check_votes_kernel` sends runs decided by votes back to be sampled
  where they differ from an exactly decided neighbour with no surface between.

Column-centre containment uses exact tie breaking: each edge function is evaluated with its
endpoints in one canonical order (so the two triangles sharing an edge compute the same value
with opposite signs) and a zero is resolved by symbolic perturbation of the column centre
by (epsilon, epsilon^2). A column through a shared edge or vertex is therefore claimed by
exactly one triangle of every surface sheet there, never by zero or two, even when mesh edges
land exactly on voxel centres.

All sums are integer atomics, so results do not depend on thread order: CPU and CUDA agree bit for bit.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})

# A packed crossing entry is sign_sum + TOUCH_WEIGHT * hit_count: up to 32,767 hits on one segment
# between two voxel centres decode exactly (|sign_sum| <= hit_count), far beyond any real mesh.
TOUCH_WEIGHT = wp.constant(65536)

# Bits of the per-voxel status of the voted winding fill (uint8). An empty column says "outside"
# at both ends and writes nothing: all-zero bits are the unanimous "outside".
VOTE_IN = wp.constant(1)  # some column end (of the six: -x, +x, -y, +y, -z, +z) counts the centre inside
IN_X = wp.constant(2)  # both ends of the x column count it inside
CROSS_X = wp.constant(4)  # the surface crosses the segment from the (i - 1, j, k) centre to this one
CROSS_Y = wp.constant(8)  # ... from (i, j - 1, k)
IN_Y = wp.constant(16)  # both ends of the y column count it inside
IN_Z = wp.constant(128)  # both ends of the z column count it inside
IN_ALL = wp.constant(2 | 16 | 128)  # all six ends count it inside
EXACT = wp.constant(32)  # decided by winding numbers (its z run was sampled)
RECHECK = wp.constant(64)  # voted, but disagrees with an exact neighbour across no surface: sample its run

# Capped winding numbers within this of 0.5 decide nothing: it covers the difference between
# Warp's approximate winding numbers (accuracy 2.0) of the mesh and of mesh-minus-caps, at most
# 0.011 on base.obj (all groups) and 0.0045 on zombie-chubby, measured on every voxel where the
# votes disagree; a voxel left undecided costs one mesh query.
CAP_MARGIN = wp.constant(0.05)


@wp.func
def edge_side(ax: wp.float64, ay: wp.float64, bx: wp.float64, by: wp.float64, px: wp.float64, py: wp.float64) -> int:
    """Side of point p against the directed 2-D edge a->b: +1 left, -1 right, never 0.

    Evaluates the edge function with (a, b) in lexicographic order, so the same edge seen from
    either adjacent triangle gives exactly opposite answers, and breaks ties as if p were moved
    by (epsilon, epsilon^2) (symbolic perturbation). A zero-length edge returns 0.
    """
    flip = int(1)  # noqa: RUF046 (Warp: a mutable int, not a constant)
    x0 = ax
    y0 = ay
    x1 = bx
    y1 = by
    if x1 < x0 or (x1 == x0 and y1 < y0):
        x0 = bx
        y0 = by
        x1 = ax
        y1 = ay
        flip = -1
    dx = x1 - x0
    dy = y1 - y0
    e = dx * (py - y0) - dy * (px - x0)
    side = int(0)  # noqa: RUF046 (Warp: a mutable int, not a constant)
    if e > wp.float64(0.0):
        side = 1
    elif e < wp.float64(0.0):
        side = -1
    elif dy != wp.float64(0.0):
        # d/d(epsilon) of e at p + (epsilon, epsilon^2) is -dy
        side = wp.where(dy < wp.float64(0.0), 1, -1)
    elif dx != wp.float64(0.0):
        side = wp.where(dx > wp.float64(0.0), 1, -1)
    return side * flip


@wp.kernel
def scatter_crossings_kernel(
    vertices: wp.array[wp.vec3d],
    faces: wp.array[wp.vec3i],
    origin: wp.vec3d,
    voxel_length: wp.float64,
    nx: int,
    ny: int,
    nz: int,
    touch_weight: int,
    crossings: wp.array3d[wp.int32],
    columns: wp.array2d[wp.int32],
):
    """Scan-convert one triangle onto the column centres and record where the columns pierce it.

    ``crossings[i, j, k]`` gains the crossing sign (+1 entering through a front face, -1 leaving
    through a back face, for a ray along +z) plus ``touch_weight`` at the first voxel k whose
    centre lies strictly above the hit. With ``touch_weight = TOUCH_WEIGHT`` an entry packs the
    sign sum and the hit count (:func:`unpack_hits`), so it is 0 exactly where no hit lies below,
    and ``columns[i, j]`` gains the same for the whole column (shape (nx, ny)); with 0 an entry
    is the sign sum alone and ``columns`` (any shape) is left alone. Launch with
    ``dim=face_count``; for columns along x or y, pass the vertices, origin and grid sizes with
    their axes rotated (a cyclic permutation keeps the crossing signs).
    """
    tid = wp.tid()
    f = faces[tid]
    a = vertices[f[0]]
    b = vertices[f[1]]
    c = vertices[f[2]]
    area2 = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
    if area2 == wp.float64(0.0):
        return  # vertical in projection: the neighbouring faces own its columns
    # Normal z > 0 (counter-clockwise seen from +z) means the +z ray leaves the solid there.
    sign = wp.where(area2 > wp.float64(0.0), -1, 1)
    if area2 < wp.float64(0.0):
        tmp = b
        b = c
        c = tmp
    h = voxel_length
    half = wp.float64(0.5)
    lo_x = wp.min(wp.min(a[0], b[0]), c[0])
    hi_x = wp.max(wp.max(a[0], b[0]), c[0])
    lo_y = wp.min(wp.min(a[1], b[1]), c[1])
    hi_y = wp.max(wp.max(a[1], b[1]), c[1])
    lo_z = wp.min(wp.min(a[2], b[2]), c[2])
    hi_z = wp.max(wp.max(a[2], b[2]), c[2])
    # Columns whose centre could be inside, widened by one for the tie rule at the bounds.
    i0 = wp.max(int(wp.floor((lo_x - origin[0]) / h - half)), 0)
    i1 = wp.min(int(wp.floor((hi_x - origin[0]) / h - half)) + 1, nx - 1)
    j0 = wp.max(int(wp.floor((lo_y - origin[1]) / h - half)), 0)
    j1 = wp.min(int(wp.floor((hi_y - origin[1]) / h - half)) + 1, ny - 1)
    # Plane of the triangle: z = a.z - (n.x (x - a.x) + n.y (y - a.y)) / n.z.
    e1 = b - a
    e2 = c - a
    normal = wp.cross(e1, e2)
    for i in range(i0, i1 + 1):
        px = origin[0] + (wp.float64(i) + half) * h
        for j in range(j0, j1 + 1):
            py = origin[1] + (wp.float64(j) + half) * h
            if edge_side(a[0], a[1], b[0], b[1], px, py) < 0:
                continue
            if edge_side(b[0], b[1], c[0], c[1], px, py) < 0:
                continue
            if edge_side(c[0], c[1], a[0], a[1], px, py) < 0:
                continue
            z = a[2] - (normal[0] * (px - a[0]) + normal[1] * (py - a[1])) / normal[2]
            # The hit lies on the triangle; clamping guards near-vertical slivers against round-off blow-up.
            z = wp.clamp(z, lo_z, hi_z)
            k = int(wp.floor((z - origin[2]) / h - half)) + 1
            k = wp.max(k, 0)
            if k < nz:
                wp.atomic_add(crossings, i, j, k, sign + touch_weight)
                if touch_weight != 0:
                    wp.atomic_add(columns, i, j, sign + touch_weight)


@wp.kernel
def signed_volume_kernel(
    vertices: wp.array[wp.vec3d], faces: wp.array[wp.vec3i], centre: wp.vec3d, volumes: wp.array[wp.float64]
):
    """Six times the signed volume of the tetrahedron (centre, triangle) per triangle [mesh units^3].

    Launch with ``dim=len(faces)``; the host sums ``volumes`` (a fixed-order sum, so the total does
    not depend on thread scheduling).
    """
    t = wp.tid()
    face = faces[t]
    a = vertices[face[0]] - centre
    b = vertices[face[1]] - centre
    c = vertices[face[2]] - centre
    volumes[t] = wp.dot(a, wp.cross(b, c))


@wp.kernel
def fill_crossings_kernel(crossings: wp.array3d[wp.int32], occupancy: wp.array3d[wp.uint8]):
    """Mark voxels whose centre lies inside at least one shell: running sum of crossings up column (i, j) > 0.

    Launch with ``dim=(nx, ny)``; each thread owns one column.
    """
    i, j = wp.tid()
    depth = int(0)  # noqa: RUF046 (Warp: a mutable int, not a constant)
    for k in range(crossings.shape[2]):
        depth += crossings[i, j, k]
        occupancy[i, j, k] = wp.where(depth > 0, wp.uint8(1), wp.uint8(0))


@wp.func
def winding_inside(
    mesh: wp.uint64, origin: wp.vec3d, voxel_length: wp.float64, max_dist: float, i: int, j: int, k: int
):
    """Whether the centre of voxel (i, j, k) has generalized winding number > 0.5."""
    half = wp.float64(0.5)
    p = wp.vec3(
        float(origin[0] + (wp.float64(i) + half) * voxel_length),
        float(origin[1] + (wp.float64(j) + half) * voxel_length),
        float(origin[2] + (wp.float64(k) + half) * voxel_length),
    )
    query = wp.mesh_query_point_sign_winding_number(mesh, p, max_dist, 2.0, 0.5)
    return query.result and query.sign < 0.0


# Warp exposes the generalized winding number only behind a closest-point search
# (mesh_query_point_sign_winding_number), which costs about five times the winding number itself;
# this calls the same native function with the same accuracy, so the answer is the same.
@wp.func_native("return wp::mesh_query_winding_number(mesh, p, accuracy);")
def mesh_winding_number(mesh: wp.uint64, p: wp.vec3, accuracy: float) -> float: ...


@wp.func
def winding_number_inside(mesh: wp.uint64, origin: wp.vec3d, voxel_length: wp.float64, i: int, j: int, k: int):
    """:func:`winding_inside` without its closest-point search: the same answer, about five times faster."""
    half = wp.float64(0.5)
    p = wp.vec3(
        float(origin[0] + (wp.float64(i) + half) * voxel_length),
        float(origin[1] + (wp.float64(j) + half) * voxel_length),
        float(origin[2] + (wp.float64(k) + half) * voxel_length),
    )
    return mesh_winding_number(mesh, p, 2.0) > 0.5


@wp.kernel
def fill_winding_kernel(
    mesh: wp.uint64,
    touches: wp.array3d[wp.int32],
    origin: wp.vec3d,
    voxel_length: wp.float64,
    max_dist: float,
    occupancy: wp.array3d[wp.uint8],
):
    """Mark voxels of column (i, j) whose centre has generalized winding number > 0.5.

    The column is split into runs at the voxels where ``touches`` records a surface hit just
    below; the winding number is smooth inside a run, so a run is filled from three samples (its
    first, middle and last voxel) where they agree, and voxel by voxel where they do not.
    ``mesh`` must be built with ``support_winding_number=True``. Launch with ``dim=(nx, ny)``.
    """
    i, j = wp.tid()
    nz = touches.shape[2]
    start = int(0)  # noqa: RUF046 (Warp: a mutable int, not a constant)
    while start < nz:
        stop = start + 1
        while stop < nz and touches[i, j, stop] == 0:
            stop += 1
        first = winding_inside(mesh, origin, voxel_length, max_dist, i, j, start)
        last = first
        middle = first
        if stop - start > 1:
            last = winding_inside(mesh, origin, voxel_length, max_dist, i, j, stop - 1)
        if stop - start > 2:
            middle = winding_inside(mesh, origin, voxel_length, max_dist, i, j, (start + stop - 1) // 2)
        if first == last and first == middle:
            value = wp.where(first, wp.uint8(1), wp.uint8(0))
            for k in range(start, stop):
                occupancy[i, j, k] = value
        else:
            for k in range(start, stop):
                inside = winding_inside(mesh, origin, voxel_length, max_dist, i, j, k)
                occupancy[i, j, k] = wp.where(inside, wp.uint8(1), wp.uint8(0))
        start = stop


@wp.func
def hit_count(packed: int):
    """Hit count of a crossing entry scattered with ``touch_weight = TOUCH_WEIGHT`` (signs up to +-32,767 beside it)."""
    return (packed + TOUCH_WEIGHT // 2) >> 16


@wp.func
def unpack_hits(packed: int):
    """(hit count, sign sum) of a crossing entry scattered with ``touch_weight = TOUCH_WEIGHT``."""
    count = hit_count(packed)
    return count, packed - (count << 16)


@wp.func
def column_voxel(axis: int, u: int, v: int, w: int):
    """Voxel (i, j, k) at (u, v, w) of a grid rotated so that ``axis`` (0 x, 1 y, 2 z) is the column (w) axis."""
    if axis == 0:
        return wp.vec3i(w, u, v)
    if axis == 1:
        return wp.vec3i(v, w, u)
    return wp.vec3i(u, v, w)


@wp.kernel
def vote_columns_kernel(
    crossings: wp.array3d[wp.int32], columns: wp.array2d[wp.int32], axis: int, status: wp.array3d[wp.uint8]
):
    """Add the votes of both ends of column (u, v) along ``axis`` to the status of its voxels.

    ``crossings`` and ``columns`` are the packed scatter of the rotated grid (shapes (nu, nv, nw)
    and (nu, nv), see :func:`column_voxel`). Counting signed crossings from the low end gives one
    depth, from the high end another (the low one minus the column's total); they differ only
    where the column passes through a hole. Depth > 0 at either end sets ``VOTE_IN``, at both
    ends the axis' ``IN_*`` bit; a hit between a voxel and its low neighbour sets that voxel's
    ``CROSS_X`` / ``CROSS_Y`` (x, y). A column without hits writes nothing. Each thread owns one
    column, one launch per axis: no two threads write one voxel. Launch with ``dim=(nu, nv)``.
    """
    u, v = wp.tid()
    hits, total = unpack_hits(columns[u, v])
    if hits == 0:
        return
    both = wp.uint8(IN_Z)
    cross = wp.uint8(0)
    if axis == 0:
        both = wp.uint8(IN_X)
        cross = wp.uint8(CROSS_X)
    elif axis == 1:
        both = wp.uint8(IN_Y)
        cross = wp.uint8(CROSS_Y)
    depth = int(0)  # noqa: RUF046 (Warp: a mutable int, not a constant)
    for w in range(crossings.shape[2]):
        count, signs = unpack_hits(crossings[u, v, w])
        depth += signs
        low_in = depth > 0
        high_in = depth - total > 0
        bits = wp.uint8(0)
        if low_in or high_in:
            bits = bits | wp.uint8(VOTE_IN)
        if low_in and high_in:
            bits = bits | both
        if count > 0:
            bits = bits | cross
        if bits != wp.uint8(0):
            ijk = column_voxel(axis, u, v, w)
            status[ijk[0], ijk[1], ijk[2]] = status[ijk[0], ijk[1], ijk[2]] | bits


@wp.func
def unanimous(st: wp.uint8):
    """1 / 0 where all six column ends count the voxel inside / outside, else -1."""
    if (st & wp.uint8(IN_ALL)) == wp.uint8(IN_ALL):
        return 1
    if (st & wp.uint8(VOTE_IN)) == wp.uint8(0):
        return 0
    return -1


@wp.func
def voxel_label(
    mesh: wp.uint64,
    caps: wp.uint64,
    cap_centres: wp.array[wp.vec3d],
    cap_bounds: wp.array[wp.vec2d],
    status: wp.array3d[wp.uint8],
    origin: wp.vec3d,
    voxel_length: wp.float64,
    i: int,
    j: int,
    k: int,
    depth: int,
    votes_decide: bool,
):
    """Whether voxel (i, j, k) is inside, as the mesh's winding number says, from the cheapest test that decides.

    Returns 0 / 1 (outside / inside) from the votes where ``votes_decide``, else 2 / 3: from the capped
    winding number ``depth`` minus the caps' (see :func:`fill_winding_votes_kernel`) where it is
    further than ``CAP_MARGIN`` from 0.5 (without a caps query where ``cap_centres`` and
    ``cap_bounds``, each cap's centre and (reach, area), bound the caps' winding number below
    0.5 - ``CAP_MARGIN``: a triangle subtends at most its area over its distance squared), else
    from the mesh's own winding number; 4 where that is needed and ``mesh`` is 0 (not built).
    """
    if votes_decide:
        return unanimous(status[i, j, k])
    half = wp.float64(0.5)
    centre = wp.vec3d(
        origin[0] + (wp.float64(i) + half) * voxel_length,
        origin[1] + (wp.float64(j) + half) * voxel_length,
        origin[2] + (wp.float64(k) + half) * voxel_length,
    )
    p = wp.vec3(float(centre[0]), float(centre[1]), float(centre[2]))  # the queries take float32
    # Far from every cap the integer depth alone decides.
    bound = wp.float64(0.0)
    for c in range(cap_centres.shape[0]):
        gap = wp.length(centre - cap_centres[c]) - cap_bounds[c][0]
        if gap <= wp.float64(0.0):
            bound = wp.float64(1.0e30)
        else:
            bound += cap_bounds[c][1] / (wp.float64(4.0 * 3.14159265358979) * gap * gap)
    if bound < wp.float64(0.5 - CAP_MARGIN):
        return wp.where(depth > 0, 3, 2)
    winding = float(depth)
    if caps != wp.uint64(0):
        winding -= mesh_winding_number(caps, p, 2.0)
    if winding > 0.5 + CAP_MARGIN:
        return 3
    if winding < 0.5 - CAP_MARGIN:
        return 2
    if mesh == wp.uint64(0):
        return 4  # the mesh's query structure is not built yet: decide later
    return wp.where(mesh_winding_number(mesh, p, 2.0) > 0.5, 3, 2)


@wp.kernel
def fill_winding_votes_kernel(
    mesh: wp.uint64,
    caps: wp.uint64,
    cap_centres: wp.array[wp.vec3d],
    cap_bounds: wp.array[wp.vec2d],
    closed_crossings: wp.array3d[wp.int32],
    origin: wp.vec3d,
    voxel_length: wp.float64,
    use_votes: int,
    recheck_only: int,
    status: wp.array3d[wp.uint8],
    occupancy: wp.array3d[wp.uint8],
    deferred_count: wp.array[wp.int32],
):
    """Fill the z runs of column (i, j) as :func:`fill_winding_kernel` does, each voxel's answer from the cheapest test.

    Runs are those of :func:`fill_winding_kernel` (split where ``closed_crossings`` records a
    hit of the mesh just below), filled by its rule: the first, middle and last voxel's answers,
    where they agree for the whole run, else every voxel's own. An answer comes from
    :func:`voxel_label`: the votes where unanimous (with ``use_votes`` set); else the mesh
    closed by the cap fans ``caps`` (each boundary loop fanned from its centroid), whose winding
    number is the integer depth counted from ``closed_crossings`` (the z scatter of mesh and
    caps, packed with the mesh's hit counts) minus the caps' own (``caps`` 0: no caps, a closed
    mesh); else, within ``CAP_MARGIN`` of 0.5,
    the mesh's own winding number. Runs decided by more than votes are marked ``EXACT``. With
    ``recheck_only`` set, only runs holding a ``RECHECK`` voxel are visited, and those are
    filled from the mesh's winding numbers alone. With ``mesh`` 0 (its query structure not
    built: most meshes never need it), a run that needs a mesh query is marked ``RECHECK`` and
    counted in ``deferred_count`` (an integer sum: the same in any order) for a recheck pass.
    Each thread owns its column. Launch with ``dim=(nx, ny)``.
    """
    i, j = wp.tid()
    nz = status.shape[2]
    depth = int(0)  # noqa: RUF046 (Warp: a mutable int, not a constant)
    start = int(0)  # noqa: RUF046 (Warp: a mutable int, not a constant)
    while start < nz:
        stop = start + 1
        while stop < nz and hit_count(closed_crossings[i, j, stop]) == 0:
            stop += 1
        middle = (start + stop - 1) // 2
        if recheck_only != 0:
            sample = bool(False)
            for k in range(start, stop):
                if (status[i, j, k] & wp.uint8(RECHECK)) != wp.uint8(0):
                    sample = True
            if sample:
                sample_first = winding_number_inside(mesh, origin, voxel_length, i, j, start)
                sample_last = winding_number_inside(mesh, origin, voxel_length, i, j, stop - 1)
                sample_mid = winding_number_inside(mesh, origin, voxel_length, i, j, middle)
                same = sample_first == sample_last and sample_first == sample_mid
                for k in range(start, stop):
                    inside = sample_first
                    if not same:
                        inside = winding_number_inside(mesh, origin, voxel_length, i, j, k)
                    occupancy[i, j, k] = wp.where(inside, wp.uint8(1), wp.uint8(0))
                    status[i, j, k] = (status[i, j, k] | wp.uint8(EXACT)) & ~wp.uint8(RECHECK)
            start = stop
            continue
        # The votes decide a run only where every voxel of it has the same unanimous vote.
        vote = unanimous(status[i, j, start])
        votes_decide = use_votes != 0 and vote >= 0
        for k in range(start + 1, stop):
            if unanimous(status[i, j, k]) != vote:
                votes_decide = False
        run_depth = depth
        first = int(0)  # noqa: RUF046 (Warp: a mutable int, not a constant)
        last = int(0)  # noqa: RUF046 (Warp: a mutable int, not a constant)
        mid = int(0)  # noqa: RUF046 (Warp: a mutable int, not a constant)
        for k in range(start, stop):
            _count, signs = unpack_hits(closed_crossings[i, j, k])
            depth += signs
            if k == start:
                first = voxel_label(
                    mesh, caps, cap_centres, cap_bounds, status, origin, voxel_length, i, j, k, depth, votes_decide
                )
            if k == middle:
                mid = voxel_label(
                    mesh, caps, cap_centres, cap_bounds, status, origin, voxel_length, i, j, k, depth, votes_decide
                )
            if k == stop - 1:
                last = voxel_label(
                    mesh, caps, cap_centres, cap_bounds, status, origin, voxel_length, i, j, k, depth, votes_decide
                )
        deferred = first == 4 or last == 4 or mid == 4
        if not deferred:
            uniform = (first & 1) == (last & 1) and (first & 1) == (mid & 1)
            exact = first >= 2 or last >= 2 or mid >= 2
            depth = run_depth
            for k in range(start, stop):
                _count, signs = unpack_hits(closed_crossings[i, j, k])
                depth += signs
                label = first
                if not uniform:
                    label = voxel_label(
                        mesh, caps, cap_centres, cap_bounds, status, origin, voxel_length, i, j, k, depth, votes_decide
                    )
                    exact = exact or label >= 2
                    deferred = deferred or label == 4
                occupancy[i, j, k] = wp.uint8(label & 1)
            if exact and not deferred:
                for k in range(start, stop):
                    status[i, j, k] = status[i, j, k] | wp.uint8(EXACT)
        if deferred:
            for k in range(start, stop):
                status[i, j, k] = status[i, j, k] | wp.uint8(RECHECK)
            wp.atomic_add(deferred_count, 0, 1)
        start = stop


@wp.func
def disagrees(
    status: wp.array3d[wp.uint8], occupancy: wp.array3d[wp.uint8], value: wp.uint8, i: int, j: int, k: int, open_: bool
):
    """Whether neighbour (i, j, k), reached across no surface (``open_``), is exact and filled unlike ``value``."""
    if not open_:
        return False
    return (status[i, j, k] & wp.uint8(EXACT)) != wp.uint8(0) and occupancy[i, j, k] != value


@wp.kernel
def check_votes_kernel(
    occupancy: wp.array3d[wp.uint8], status: wp.array3d[wp.uint8], recheck_count: wp.array[wp.int32]
):
    """Mark ``RECHECK`` on voted voxels that differ from an exact x or y neighbour with no surface between.

    The winding number is continuous off the surface, so such a pair means the votes were wrong
    there or the 0.5 level set passes between: either way the voted run is sampled next. (Z
    neighbours without a surface between share the run.) A thread writes only its own column's
    status, and only the ``RECHECK`` bit, which no thread reads; ``recheck_count`` sums the marks
    (an integer sum: the same in any order). Launch with ``dim=(nx, ny)`` (a thread per column:
    Warp's CPU backend pays per thread).
    """
    i, j = wp.tid()
    nx = occupancy.shape[0]
    ny = occupancy.shape[1]
    marked = int(0)  # noqa: RUF046 (Warp: a mutable int, not a constant)
    for k in range(occupancy.shape[2]):
        st = status[i, j, k]
        if (st & wp.uint8(EXACT)) != wp.uint8(0):
            continue
        value = occupancy[i, j, k]
        bad = False
        if i > 0:
            bad = bad or disagrees(status, occupancy, value, i - 1, j, k, (st & wp.uint8(CROSS_X)) == wp.uint8(0))
        if i + 1 < nx:
            open_ = (status[i + 1, j, k] & wp.uint8(CROSS_X)) == wp.uint8(0)
            bad = bad or disagrees(status, occupancy, value, i + 1, j, k, open_)
        if j > 0:
            bad = bad or disagrees(status, occupancy, value, i, j - 1, k, (st & wp.uint8(CROSS_Y)) == wp.uint8(0))
        if j + 1 < ny:
            open_ = (status[i, j + 1, k] & wp.uint8(CROSS_Y)) == wp.uint8(0)
            bad = bad or disagrees(status, occupancy, value, i, j + 1, k, open_)
        if bad:
            status[i, j, k] = st | wp.uint8(RECHECK)
            marked += 1
    if marked > 0:
        wp.atomic_add(recheck_count, 0, marked)
