"""Voxelization: mark the voxels of a regular grid whose centre lies inside a triangle mesh.

The grid is the mesh's bounding box padded by empty voxels; see :class:`rigwarp.types.VoxelGrid`
for its conventions (axis order (i, j, k) = (x, y, z), voxel centres at ``origin + (ijk + 0.5) * h``).
The kernels live in :mod:`rigwarp.kernels.voxelize`.
"""

from __future__ import annotations

import enum
import warnings

import numpy as np
import warp as wp
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from . import memory as _memory
from .device import resolve_device
from .errors import InputError, is_integer
from .kernels import voxelize as _kernels
from .mesh_topology import mesh_topology, orient_faces, weld_vertices
from .types import Mesh, VoxelGrid

__all__ = [
    "InsideTest",
    "estimate_voxelize_bytes",
    "grid_shape",
    "voxel_length",
    "voxelize_mesh",
    "voxelize_mesh_device",
]


class InsideTest(str, enum.Enum):
    """How a voxel centre is classified as inside the mesh.

    Attributes:
        AUTO: ``CROSSINGS`` for a closed mesh (no boundary edges after welding), else ``WINDING``.
        CROSSINGS: Signed ray crossings along +z; exact for closed meshes, overlapping shells and
            self-intersections (a centre inside two shells is inside).
        WINDING: Generalized winding number > 0.5; tolerates holes, slower.
    """

    AUTO = "auto"
    CROSSINGS = "crossings"
    WINDING = "winding"


# The grid planning lives in rigwarp.memory (below this stage, so the memory checks can use it);
# these names stay here, where the voxelize API has always offered them.
voxel_length = _memory.resolve_voxel_length
grid_shape = _memory.grid_shape


def estimate_voxelize_bytes(shape: tuple[int, int, int], inside: InsideTest | str = "crossings") -> int:
    """Peak device memory [bytes] that :func:`voxelize_mesh` needs for a grid of ``shape`` (mesh buffers excluded)."""
    return _memory.voxelize_device_bytes(shape, winding=InsideTest(inside) is InsideTest.WINDING)


def voxelize_mesh(
    mesh: Mesh,
    *,
    voxel_size: float = 0.0065,
    voxel_length: float | None = None,
    inside: InsideTest | str = "auto",
    padding: int = 1,
    max_voxels: int = 512**3,
    device: wp.DeviceLike = None,
) -> VoxelGrid:
    """Mark the voxels whose centre lies inside ``mesh``.

    Args:
        mesh: Triangle mesh, counter-clockwise seen from outside (a mesh wound the other way as a
            whole, i.e. with negative signed volume, is flipped with a warning).
        voxel_size: Voxel edge as a fraction of ``mesh.extent`` (largest bounding-box edge); 0.0065 = 0.65 %.
        voxel_length [mesh units]: Absolute voxel edge; overrides ``voxel_size``.
        inside: :class:`InsideTest` (or its value): ``"auto"``, ``"crossings"`` or ``"winding"``.
        padding [voxels]: Empty layers around the mesh's bounding box, at least 1.
        max_voxels: Largest grid (nx * ny * nz) allowed.
        device: Warp device; ``None`` uses Warp's current default.

    Returns:
        Grid with ``occupancy`` a host numpy array of shape (nx, ny, nz), uint8, 1 where the voxel
        centre is inside; voxel (i, j, k) is centred at ``origin + (ijk + 0.5) * voxel_length``.
        A mesh without triangles gives an empty (0, 0, 0) grid.

    Raises:
        InputError: If a size, ``padding``, ``inside`` or ``max_voxels`` is invalid, or the grid
            would exceed ``max_voxels`` or the device's free memory (checked before allocating;
            the message names a voxel size that fits).
    """
    occupancy, origin, length = _voxelize_device(
        mesh, voxel_size, voxel_length, inside, padding, max_voxels, device, stacklevel=3
    )
    return VoxelGrid(occupancy=occupancy.numpy(), origin=origin, voxel_length=length)


# The same keywords as voxelize_mesh, on purpose: the device form of one call.
def voxelize_mesh_device(
    mesh: Mesh,
    *,
    voxel_size: float = 0.0065,
    voxel_length: float | None = None,
    inside: InsideTest | str = "auto",
    padding: int = 1,
    max_voxels: int = 512**3,
    device: wp.DeviceLike = None,
) -> tuple[wp.array, np.ndarray, float]:
    """Like :func:`voxelize_mesh`, leaving the occupancy on the device (for :func:`rigwarp.thin.thin_device`).

    Args:
        As for :func:`voxelize_mesh`.

    Returns:
        ``occupancy``, a Warp array of shape (nx, ny, nz), uint8 (1 inside) on ``device``; ``origin``
        [mesh units] (3,) float64, the corner of voxel (0, 0, 0); ``voxel_length`` [mesh units]. A
        mesh without triangles gives a (0, 0, 0) array. Nothing is read back to the host.

    Raises:
        As for :func:`voxelize_mesh`.
    """
    return _voxelize_device(mesh, voxel_size, voxel_length, inside, padding, max_voxels, device, stacklevel=3)


def _voxelize_device(
    mesh: Mesh,
    voxel_size: float,
    voxel_length: float | None,
    inside: InsideTest | str,
    padding: int,
    max_voxels: int,
    device: wp.DeviceLike,
    *,
    stacklevel: int,
) -> tuple[wp.array, np.ndarray, float]:
    """:func:`voxelize_mesh_device`, its warnings attributed ``stacklevel`` frames up (the public caller's caller).

    The steps: check the options, plan the grid (:mod:`rigwarp.memory`), choose the inside test and
    orient the faces (one weld serves both), refuse a grid too large, then launch the kernels.
    """
    device = resolve_device(device)
    test = _check_options(inside, padding, max_voxels)
    faces = np.asarray(mesh.faces, dtype=np.int64).reshape(-1, 3)
    if len(faces) == 0:
        if voxel_length is not None:
            _memory.check_finite_positive("voxel_length", voxel_length)
        _memory.check_finite_positive("voxel_size", voxel_size)
        # No extent to take a fraction of: the empty grid keeps the number it was given.
        return wp.zeros((0, 0, 0), dtype=wp.uint8, device=device), np.zeros(3), float(voxel_length or voxel_size)
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    bounds = mesh.bounds
    extent = float(np.max(bounds[1] - bounds[0]))
    length = _memory.resolve_length(mesh.name, extent, voxel_size, voxel_length)
    padding = int(padding)
    shape, origin = _memory.grid_shape(bounds, length, padding)
    wp_faces = wp.array(faces.astype(np.int32), dtype=wp.vec3i, device=device)
    test, topology = _choose_inside_test(mesh.name, test, vertices, faces, wp_faces, device, stacklevel + 1)
    winding = test is InsideTest.WINDING
    _memory.check_voxelize_grid(mesh.name, extent, shape, bounds, length, padding, int(max_voxels), winding=winding)
    _memory.check_voxelize_memory(mesh.name, extent, shape, bounds, length, padding, device, winding=winding)
    wp_vertices = wp.array(vertices, dtype=wp.vec3d, device=device)
    faces, wp_faces = _oriented_faces(
        mesh.name, vertices, faces, wp_vertices, wp_faces, topology, device, stacklevel + 1
    )
    with wp.ScopedDevice(device):
        occupancy = _fill(vertices, faces, wp_vertices, wp_faces, shape, origin, length, test, device)
    return occupancy, origin, length


def _check_options(inside: InsideTest | str, padding: int, max_voxels: int) -> InsideTest:
    """The inside test named by ``inside``, after checking it, ``padding`` and ``max_voxels``."""
    try:
        test = InsideTest(inside)
    except ValueError:
        raise InputError(f"inside must be one of {[t.value for t in InsideTest]}, got {inside!r}") from None
    if not is_integer(padding) or padding < 1:
        raise InputError(f"padding must be an integer >= 1 (empty voxel layers), got {padding!r}")
    if not is_integer(max_voxels) or max_voxels < 1:
        raise InputError(f"max_voxels must be a positive integer, got {max_voxels!r}")
    return test


def _choose_inside_test(name, test, vertices, faces, wp_faces, device, stacklevel):
    """Resolve ``AUTO`` to crossings (closed mesh) or winding (holes, with a warning).

    Returns:
        The test and the mesh topology computed for it (``None`` where ``test`` was not ``AUTO``);
        the topology also serves the winding check, so a closed, consistently wound mesh (the usual
        case) needs neither a second weld nor the re-winding walk.
    """
    if test is not InsideTest.AUTO:
        return test, None
    topology = mesh_topology(faces, vertices, device=device, device_faces=wp_faces)
    open_edges = topology.boundary_edge_count
    if open_edges:
        warnings.warn(
            f"{name}: the mesh has {open_edges} boundary edges (holes), so voxels are classified "
            "by generalized winding number (slower); close the holes for exact signed crossings",
            stacklevel=stacklevel,
        )
    return (InsideTest.WINDING if open_edges else InsideTest.CROSSINGS), topology


def _oriented_faces(name, vertices, faces, wp_vertices, wp_faces, topology, device, stacklevel):
    """Faces re-wound consistently with their neighbours, then outward as a whole (each with a warning).

    Returns:
        ``faces`` (F, 3) int64 and the same as a Warp ``vec3i`` array on ``device``.
    """
    faces, flipped = orient_faces(vertices, faces, topology=topology)
    if flipped:
        warnings.warn(
            f"{name}: {flipped} of {len(faces)} triangles were wound against their neighbours; "
            "voxelizing with them re-wound consistently (outward)",
            stacklevel=stacklevel,
        )
        wp_faces = wp.array(faces.astype(np.int32), dtype=wp.vec3i, device=device)
    if _signed_volume(wp_vertices, wp_faces, vertices.mean(axis=0), device) < 0:
        warnings.warn(
            f"{name}: the mesh's signed volume is negative (faces wound clockwise seen from outside); "
            "voxelizing it with the winding flipped",
            stacklevel=stacklevel,
        )
        faces = faces[:, [0, 2, 1]]
        wp_faces = wp.array(faces.astype(np.int32), dtype=wp.vec3i, device=device)
    return faces, wp_faces


# Fill every z run from winding-number samples, votes ignored: the reference the voted fill must
# equal (tests and benchmarks set it; never set in the library).
_SAMPLE_EVERY_RUN = False

# Column axes of the three scatters: the grid rotated so that the axis is last (cyclic permutations
# of (x, y, z), which keep the crossing signs), as :func:`rigwarp.kernels.voxelize.column_voxel` maps back.
_ROTATIONS = {0: (1, 2, 0), 1: (2, 0, 1), 2: (0, 1, 2)}


def _fill(vertices, faces, wp_vertices, wp_faces, shape, origin, length, test, device) -> wp.array:
    """Launch the crossing scatter, then the crossings or winding fill: the occupancy, (nx, ny, nz) uint8.

    The winding fill votes first (:func:`_vote`; only where the caps' zone is large, see
    ``_VOTE_ZONE_FRACTION``), scatters the mesh closed by its caps (:func:`_caps`) along z,
    fills every z run (:func:`rigwarp.kernels.voxelize.fill_winding_votes_kernel`), then
    resamples runs whose votes an exactly decided neighbour contradicts until none is left; the
    solid equals the reference fill's (``_SAMPLE_EVERY_RUN``), which queries winding numbers for
    every run. Device memory: the int32 crossings, the uint8 status and occupancy (6 bytes
    per voxel), a (nx, ny) int32 of column totals, and the two meshes' query structures.
    """
    nx, ny = shape[:2]
    winding = test is InsideTest.WINDING
    crossings = wp.zeros(shape, dtype=wp.int32, device=device)
    occupancy = wp.empty(shape, dtype=wp.uint8, device=device)
    wp_origin = wp.vec3d(*origin)
    touch_weight = int(_kernels.TOUCH_WEIGHT) if winding else 0
    columns = wp.zeros((nx, ny) if winding else (1, 1), dtype=wp.int32, device=device)
    _scatter(wp_vertices, wp_faces, origin, length, shape, touch_weight, crossings, columns, device)
    if not winding:
        wp.launch(_kernels.fill_crossings_kernel, dim=(nx, ny), inputs=[crossings], outputs=[occupancy], device=device)
        return occupancy
    if _SAMPLE_EVERY_RUN:
        mesh_wp = _winding_mesh(vertices, faces, device)
        max_dist = float(4.0 * np.linalg.norm(np.array(shape) * length) + 1.0)
        wp.launch(
            _kernels.fill_winding_kernel,
            dim=(nx, ny),
            inputs=[mesh_wp.id, crossings, wp_origin, wp.float64(length), max_dist],
            outputs=[occupancy],
            device=device,
        )
        return occupancy
    cap_vertices, cap_faces = _caps(vertices, faces)
    cap_bounds = _cap_bounds(cap_vertices, cap_faces, len(vertices))
    use_votes = _cap_zone_fraction(cap_bounds, shape, length) > _VOTE_ZONE_FRACTION
    if use_votes:
        status = _vote(vertices, wp_faces, crossings, columns, shape, origin, length, device)
        # The z scatter again, of the mesh (the x and y scatters took its memory).
        crossings.zero_()
        _scatter(wp_vertices, wp_faces, origin, length, shape, int(_kernels.TOUCH_WEIGHT), crossings, columns, device)
    else:
        status = wp.zeros(shape, dtype=wp.uint8, device=device)
    caps_id, caps_wp = wp.uint64(0), None  # no caps: a closed mesh, whose winding number the crossings count
    centres = wp.array(cap_bounds[:, :3], dtype=wp.vec3d, device=device)
    bounds = wp.array(cap_bounds[:, 3:], dtype=wp.vec2d, device=device)
    if len(cap_faces):
        # The caps add signs, not hits: the runs stay the mesh's.
        wp_cap_vertices = wp.array(cap_vertices, dtype=wp.vec3d, device=device)
        wp_cap_faces = wp.array(cap_faces, dtype=wp.vec3i, device=device)
        _scatter(wp_cap_vertices, wp_cap_faces, origin, length, shape, 0, crossings, columns, device)
        caps_wp = wp.Mesh(
            points=wp.array(cap_vertices.astype(np.float32), dtype=wp.vec3, device=device),
            indices=wp.array(cap_faces.reshape(-1), dtype=wp.int32, device=device),
            support_winding_number=True,
        )
        caps_id = caps_wp.id
    # The mesh's own query structure only where some run needs it (a pass without it defers those).
    mesh_wp = None
    recheck_count = wp.zeros(1, dtype=wp.int32, device=device)
    recheck_only = 0
    while True:
        recheck_count.zero_()
        wp.launch(
            _kernels.fill_winding_votes_kernel,
            dim=(nx, ny),
            inputs=[
                mesh_wp.id if mesh_wp is not None else wp.uint64(0),
                caps_id,
                centres,
                bounds,
                crossings,
                wp_origin,
                wp.float64(length),
                int(use_votes),
                recheck_only,
            ],
            outputs=[status, occupancy, recheck_count],
            device=device,
        )
        if mesh_wp is None and int(recheck_count.numpy()[0]) > 0:  # (synchronization point!)
            mesh_wp = _winding_mesh(vertices, faces, device)
            recheck_only = 1
            continue
        if not use_votes:
            return occupancy  # every run decided from caps or winding numbers: nothing to check
        recheck_count.zero_()
        wp.launch(
            _kernels.check_votes_kernel,
            dim=(nx, ny),
            inputs=[occupancy],
            outputs=[status, recheck_count],
            device=device,
        )
        if int(recheck_count.numpy()[0]) == 0:  # (synchronization point!)
            return occupancy
        if mesh_wp is None:
            mesh_wp = _winding_mesh(vertices, faces, device)
        recheck_only = 1


def _winding_mesh(vertices: np.ndarray, faces: np.ndarray, device) -> wp.Mesh:
    """The mesh as a Warp mesh with winding-number support (float32 points, as the queries take them)."""
    return wp.Mesh(
        points=wp.array(vertices.astype(np.float32), dtype=wp.vec3, device=device),
        indices=wp.array(faces.astype(np.int32).reshape(-1), dtype=wp.int32, device=device),
        support_winding_number=True,
    )


# The votes (three scatters and column passes and a check pass over the grid) pay where most of
# the grid is near a cap: there, without them, every run sample costs a caps query. Measured (CPU
# time, best of 5, both give the same solid): without votes Superhero (zone 0.1 % of the grid) is
# 1.5x faster, spacesuit (1.8 %), witch (15 %) and zombie-chubby (24 %) within 10 % at 0.65 % and
# 0.4 % (zombie 1.3x faster at 0.4 %); base.obj with every group (zone 100 %) is 1.7x faster with
# votes. Half the grid splits the two groups.
_VOTE_ZONE_FRACTION = 0.5


def _cap_zone_fraction(cap_bounds: np.ndarray, shape, length: float) -> float:
    """Share of the grid close enough to a cap for its own bound to reach 0.5 - CAP_MARGIN (balls summed)."""
    if len(cap_bounds) == 0:
        return 0.0
    reach, area = cap_bounds[:, 3], cap_bounds[:, 4]
    radius = reach + np.sqrt(area / (4.0 * np.pi * (0.5 - float(_kernels.CAP_MARGIN))))
    volume = float(np.sum(4.0 / 3.0 * np.pi * radius**3)) / length**3
    return min(volume / float(np.prod(shape)), 1.0)


def _caps(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Fans that close the mesh: a triangle (centroid, b, a) for each boundary edge a -> b of each loop.

    Edges are compared after welding (:func:`rigwarp.mesh_topology.weld_vertices`); an edge
    traversed ``m`` more times one way than the other gets ``m`` fan triangles the other way, so
    mesh and caps together traverse every edge equally often both ways: a closed surface, whose
    winding number is an integer that signed crossings count. Each connected set of boundary
    edges is fanned from the mean of its vertices.

    Returns:
        ``vertices`` (V + L, 3) float64 (the mesh's, then one centroid per loop) and ``faces``
        (C, 3) int32; both empty of fans for a closed mesh.
    """
    weld = weld_vertices(vertices)
    welded = weld[faces]
    tails = welded.reshape(-1)
    heads = welded[:, [1, 2, 0]].reshape(-1)
    corners = faces.reshape(-1)
    next_corners = faces[:, [1, 2, 0]].reshape(-1)
    keys = np.minimum(tails, heads) * (int(weld.max()) + 1) + np.maximum(tails, heads)
    # One sort of the undirected edge keys: per key the net count (ascending minus descending).
    order = np.argsort(keys, kind="stable")
    sorted_keys = keys[order]
    starts = np.flatnonzero(np.concatenate([[True], sorted_keys[1:] != sorted_keys[:-1]]))
    net = np.add.reduceat(np.where(tails < heads, 1, -1)[order], starts)
    open_groups = np.flatnonzero(net != 0)
    if len(open_groups) == 0:
        return vertices, np.zeros((0, 3), dtype=np.int32)
    # One representative directed edge per open key (its first), turned to the excess' direction.
    rep = order[starts[open_groups]]
    forward = tails[rep] < heads[rep]
    same = forward == (net[open_groups] > 0)
    a = np.where(same, corners[rep], next_corners[rep])
    b = np.where(same, next_corners[rep], corners[rep])
    repeat = np.abs(net[open_groups])
    a, b = np.repeat(a, repeat), np.repeat(b, repeat)
    used = np.unique(np.concatenate([weld[a], weld[b]]))
    index = np.searchsorted(used, weld[a])
    graph = coo_matrix((np.ones(len(a)), (index, np.searchsorted(used, weld[b]))), shape=(len(used), len(used)))
    loop_count, loop_of = connected_components(graph, directed=False)
    positions = np.zeros((len(used), 3))
    positions[np.searchsorted(used, weld[a])] = vertices[a]
    positions[np.searchsorted(used, weld[b])] = vertices[b]
    centroids = np.stack([np.bincount(loop_of, weights=positions[:, d], minlength=loop_count) for d in range(3)], 1)
    centroids /= np.bincount(loop_of, minlength=loop_count)[:, None]
    apex = len(vertices) + loop_of[index]
    cap_faces = np.stack([apex, b, a], axis=1).astype(np.int32)
    return np.concatenate([vertices, centroids]), cap_faces


def _cap_bounds(cap_vertices: np.ndarray, cap_faces: np.ndarray, vertex_count: int) -> np.ndarray:
    """Per cap (loop): centre, reach and area, shape (L, 5) float64 [mesh units, mesh units, mesh units^2].

    The centre is the fan's apex, the reach the largest distance from it to a loop vertex (so the
    fan lies in that ball) and the area the sum of the fan triangles' (unsigned) areas. They
    bound the caps' winding number cheaply: a triangle subtends at most its area over its
    distance squared, so from p, ``|w_caps(p)| <= sum(area / (4 pi (|p - centre| - reach)^2))``
    over the caps p lies outside of.
    """
    if len(cap_faces) == 0:
        return np.zeros((0, 5))
    loops = cap_faces[:, 0].astype(np.int64) - vertex_count
    loop_count = len(cap_vertices) - vertex_count
    centres = cap_vertices[vertex_count:]
    apex, b, a = (cap_vertices[cap_faces[:, c]] for c in range(3))
    reach = np.zeros(loop_count)
    np.maximum.at(reach, loops, np.linalg.norm(b - apex, axis=1))
    np.maximum.at(reach, loops, np.linalg.norm(a - apex, axis=1))
    area = np.bincount(loops, weights=0.5 * np.linalg.norm(np.cross(b - apex, a - apex), axis=1), minlength=loop_count)
    return np.column_stack([centres, reach, area])


def _vote(vertices, wp_faces, z_crossings, z_columns, shape, origin, length, device) -> wp.array:
    """The votes of the winding fill: status bits (:mod:`rigwarp.kernels.voxelize`) per voxel, (nx, ny, nz) uint8.

    Signed crossings are counted from both ends of the columns along x, y and z (six rays per
    voxel centre); ``z_crossings`` and ``z_columns`` are the z scatter already made, packed with
    hit counts. The x and y scatters reuse their memory in turn.
    """
    status = wp.zeros(shape, dtype=wp.uint8, device=device)
    buffer, columns = z_crossings, z_columns
    for axis in (2, 0, 1):
        rotation = _ROTATIONS[axis]
        rotated = tuple(shape[a] for a in rotation)
        if axis != 2:
            buffer = z_crossings.reshape(rotated)
            buffer.zero_()
            columns = wp.zeros(rotated[:2], dtype=wp.int32, device=device)
            _scatter(
                wp.array(vertices[:, rotation], dtype=wp.vec3d, device=device),
                wp_faces,
                origin[list(rotation)],
                length,
                rotated,
                int(_kernels.TOUCH_WEIGHT),
                buffer,
                columns,
                device,
            )
        wp.launch(
            _kernels.vote_columns_kernel,
            dim=rotated[:2],
            inputs=[buffer, columns, axis],
            outputs=[status],
            device=device,
        )
    return status


def _scatter(vertices, faces, origin, length, shape, touch_weight, crossings, columns, device) -> None:
    """Add the crossings of ``faces`` (Warp vec3i) of ``vertices`` (Warp vec3d) on a grid of ``shape`` to ``crossings``.

    See :func:`rigwarp.kernels.voxelize.scatter_crossings_kernel`; ``columns`` gains the column
    totals where ``touch_weight`` is set.
    """
    wp.launch(
        _kernels.scatter_crossings_kernel,
        dim=faces.shape[0],
        inputs=[vertices, faces, wp.vec3d(*origin), wp.float64(length), *shape, touch_weight],
        outputs=[crossings, columns],
        device=device,
    )


def _signed_volume(vertices: wp.array, faces: wp.array, centre: np.ndarray, device) -> float:
    """Signed volume [mesh units^3] of the mesh on ``device``: positive for counter-clockwise-outside winding.

    Per-triangle terms come from a kernel (on the host, numpy's gathers and cross products over a
    million triangles took half a second); their sum is taken in numpy, in a fixed order.
    """
    volumes = wp.empty(faces.shape[0], dtype=wp.float64, device=device)
    wp.launch(
        _kernels.signed_volume_kernel,
        dim=faces.shape[0],
        inputs=[vertices, faces, wp.vec3d(*centre)],
        outputs=[volumes],
        device=device,
    )
    return float(volumes.numpy().sum() / 6.0)
