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
  (:func:`fill_winding_kernel`).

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
    count_touches: int,
    crossings: wp.array3d[wp.int32],
    touches: wp.array3d[wp.int32],
):
    """Scan-convert one triangle onto the column centres and record where the columns pierce it.

    ``crossings[i, j, k]`` gains the crossing sign (+1 entering through a front face, -1 leaving
    through a back face, for a ray along +z) at the first voxel k whose centre lies strictly above
    the hit. With ``count_touches`` set, ``touches[i, j, k]`` also gains 1 per hit (sign-less),
    marking where the column meets the surface. Launch with ``dim=face_count``.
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
                wp.atomic_add(crossings, i, j, k, sign)
                if count_touches != 0:
                    wp.atomic_add(touches, i, j, k, 1)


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
