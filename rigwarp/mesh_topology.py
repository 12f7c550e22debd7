"""Edge facts of a triangle mesh: vertex welding, boundary (hole) and same-way edges, and re-winding.

The host half of :mod:`rigwarp.kernels.mesh_topology` (which sorts and counts half-edge keys on a CUDA
device); :mod:`rigwarp.voxelize` uses both to choose its inside test and to orient the faces.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["MeshTopology", "boundary_edge_count", "mesh_topology", "orient_faces", "weld_vertices"]


def weld_vertices(vertices: np.ndarray, decimals: int = 9) -> np.ndarray:
    """Weld id of each vertex, shape (V,), int64: equal ids exactly where the rounded positions are equal.

    Positions are compared after rounding to ``decimals`` digits, so UV seams and triangle soups
    (every triangle with its own corners) share their edges afterwards. Ids run over
    0..unique-1 in no promised order.
    """
    rounded = np.round(np.asarray(vertices, dtype=np.float64), decimals) + 0.0  # + 0.0 turns -0.0 into 0.0
    if len(rounded) == 0:
        return np.zeros(0, dtype=np.int64)
    # One argsort of a 64-bit hash of the coordinates' bits is ~15x faster than a 3-key lexsort;
    # rows sharing a hash are compared exactly, and a collision (or a NaN) falls back to the lexsort.
    bits = np.ascontiguousarray(rounded).view(np.int64)
    with np.errstate(over="ignore"):
        hashed = (bits[:, 0] * _HASH_X) ^ (bits[:, 1] * _HASH_Y) ^ (bits[:, 2] * _HASH_Z)
    order = np.argsort(hashed)
    ordered = rounded[order]
    differs = np.any(ordered[1:] != ordered[:-1], axis=1)
    new_hash = hashed[order[1:]] != hashed[order[:-1]]
    if np.any(differs & ~new_hash):
        order = np.lexsort(rounded.T[::-1])
        ordered = rounded[order]
        differs = np.any(ordered[1:] != ordered[:-1], axis=1)
    weld = np.empty(len(rounded), dtype=np.int64)
    weld[order] = np.cumsum(np.concatenate([[True], differs])) - 1
    return weld


# Odd 64-bit multipliers (golden-ratio and splitmix constants) mixing the three coordinates' bits.
_HASH_X = np.int64(-7046029254386353131)
_HASH_Y = np.int64(-4658895280553007687)
_HASH_Z = np.int64(7173758461380395033)


@dataclass(frozen=True)
class MeshTopology:
    """Edge facts of a triangle mesh after welding, from one sort of its edge keys.

    Attributes:
        boundary_edge_count: Edges used by exactly one triangle (0 for a closed mesh).
        inconsistent_edge_count: Manifold edges (exactly two triangles) that both triangles traverse
            in the same direction; 0 where the winding is consistent.
        weld: Weld id of each vertex, shape (V,), int64 (:func:`weld_vertices`), or ``None`` where
            no welding was needed: the mesh as indexed was already closed and consistent (welding
            then changes neither count) or no vertices were given.
    """

    boundary_edge_count: int
    inconsistent_edge_count: int
    weld: np.ndarray | None = None

    @property
    def consistent(self) -> bool:
        """Whether every manifold edge is traversed once in each direction."""
        return self.inconsistent_edge_count == 0


def mesh_topology(
    faces: np.ndarray, vertices: np.ndarray | None = None, *, device=None, device_faces=None
) -> MeshTopology:
    """Boundary-edge count and winding consistency of a triangle mesh, O(F log F).

    With ``vertices``, vertices at the same position are welded first (so UV seams of glTF and
    OBJ files are neither holes nor winding breaks), except where the faces as indexed already
    form a closed, consistently wound mesh: welding can only merge edges that each have two or
    more triangles, so it would change neither count, and the weld is skipped.

    Args:
        faces: Shape (F, 3), int.
        vertices [mesh units]: Shape (V, 3), or ``None`` to count the edges as indexed.
        device: Warp device for the first edge sort; a CUDA device sorts there (numpy's sort takes
            about 0.5 s of host time per million triangles), ``None`` or a CPU device sorts in numpy.
            The weld, where one is needed, is always on the host. Counts do not depend on the device.
        device_faces: The same faces already on that CUDA device, a Warp array (F,) of vec3i, so
            they are not uploaded a second time; ``None`` uploads them.
    """
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(faces) == 0:
        return MeshTopology(0, 0)
    boundary, inconsistent = _edge_counts(faces, device, device_faces)
    if vertices is None or (boundary == 0 and inconsistent == 0):
        return MeshTopology(boundary, inconsistent)
    weld = weld_vertices(vertices)
    boundary, inconsistent = _edge_counts(weld[faces])
    return MeshTopology(boundary, inconsistent, weld)


def _edge_counts(faces: np.ndarray, device=None, device_faces=None) -> tuple[int, int]:
    """(boundary edges, same-way manifold edges) of ``faces`` (F, 3) int64 as indexed."""
    if device is not None:
        import warp as wp

        if wp.get_device(device).is_cuda and int(faces.max()) < 2**30:  # keys below 2**61
            return _edge_counts_warp(faces, wp.get_device(device), device_faces)
    start = faces.reshape(-1)
    end = faces[:, [1, 2, 0]].reshape(-1)
    keep = start != end
    start, end = start[keep], end[keep]
    if len(start) == 0:  # every triangle degenerate (all corners one vertex)
        return 0, 0
    base = int(faces.max()) + 1
    low, high = np.minimum(start, end), np.maximum(start, end)
    # Undirected edge key with the traversal direction in the lowest bit: one plain sort groups each
    # edge's half-edges, and the bits of a group say how many run low -> high.
    keys = np.sort((low * base + high) * 2 + (start < end))
    edge = keys >> 1
    starts = np.flatnonzero(np.concatenate([[True], edge[1:] != edge[:-1]]))
    counts = np.diff(np.append(starts, len(keys)))
    forward = np.add.reduceat(keys & 1, starts)
    boundary = int(np.count_nonzero(counts == 1))
    inconsistent = int(np.count_nonzero((counts == 2) & (forward != 1)))
    return boundary, inconsistent


def _edge_counts_warp(faces: np.ndarray, device, device_faces=None) -> tuple[int, int]:
    """:func:`_edge_counts` with the keys built, sorted and counted by Warp kernels on ``device``."""
    import warp as wp

    from .kernels import mesh_topology as _kernels

    count = 3 * len(faces)
    with wp.ScopedDevice(device):
        wp_faces = wp.array(faces.astype(np.int32), dtype=wp.vec3i) if device_faces is None else device_faces
        keys = wp.empty(2 * count, dtype=wp.int64)  # radix_sort_pairs needs twice the room
        values = wp.zeros(2 * count, dtype=wp.int32)
        wp.launch(
            _kernels.half_edge_keys_kernel,
            dim=len(faces),
            inputs=[wp_faces, wp.int64(int(faces.max()) + 1)],
            outputs=[keys],
        )
        wp.utils.radix_sort_pairs(keys, values, count)
        counts = wp.zeros(2, dtype=wp.int32)
        wp.launch(_kernels.count_edge_groups_kernel, dim=count, inputs=[keys, count], outputs=[counts])
        boundary, inconsistent = counts.numpy().tolist()
    return int(boundary), int(inconsistent)


def boundary_edge_count(faces: np.ndarray, vertices: np.ndarray | None = None) -> int:
    """Number of edges used by exactly one triangle (0 for a closed mesh).

    Vertices at the same position are welded first when ``vertices`` is given, so that UV seams
    of glTF and OBJ files do not count as holes. See :func:`mesh_topology` for more edge facts.
    """
    return mesh_topology(faces, vertices).boundary_edge_count


def orient_faces(
    vertices: np.ndarray, faces: np.ndarray, *, topology: MeshTopology | None = None
) -> tuple[np.ndarray, int]:
    """Make the winding of every edge-connected piece consistent, and outward where it encloses a volume.

    Two triangles sharing a (welded) manifold edge are consistent when they traverse it in opposite
    directions. Where some do not, each piece is re-wound by a breadth-first walk from its first
    triangle (flipping a neighbour that traverses the shared edge the same way), then flipped as
    a whole where its signed volume is negative. Non-manifold edges (three or more triangles) do
    not link triangles. A consistently wound mesh is returned unchanged (not copied) after one
    sort of its edges (:func:`mesh_topology`), without the walk.

    Args:
        vertices [mesh units]: Shape (V, 3).
        faces: Shape (F, 3), int.
        topology: ``mesh_topology(faces, vertices)`` of these arrays where the caller has it,
            so the edges are not sorted twice.

    Returns:
        The faces, shape (F, 3) int64, and how many triangles were flipped (0 where it was consistent).
    """
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    face_count = len(faces)
    if face_count == 0:
        return faces, 0
    if topology is None:
        topology = mesh_topology(faces, vertices)
    if topology.consistent:
        return faces, 0

    import scipy.sparse as sp
    from scipy.sparse.csgraph import breadth_first_order, connected_components

    weld = topology.weld if topology.weld is not None else weld_vertices(vertices)
    welded = weld[faces]
    directed = welded[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    face_of_edge = np.repeat(np.arange(face_count), 3)
    keep = directed[:, 0] != directed[:, 1]
    directed, face_of_edge = directed[keep], face_of_edge[keep]
    base = int(welded.max()) + 1
    forward = directed[:, 0] < directed[:, 1]
    undirected = np.where(forward, directed[:, 0] * base + directed[:, 1], directed[:, 1] * base + directed[:, 0])
    order = np.argsort(undirected)  # which of an edge's two half-edges comes first does not matter
    key_sorted = undirected[order]
    starts = np.flatnonzero(np.concatenate([[True], key_sorted[1:] != key_sorted[:-1]]))
    counts = np.diff(np.concatenate([starts, [len(key_sorted)]]))
    pairs = starts[counts == 2]  # manifold edges: exactly two triangles
    a, b = order[pairs], order[pairs + 1]
    same_way = forward[a] == forward[b]  # both traverse the edge in one direction: inconsistent
    fa, fb = face_of_edge[a], face_of_edge[b]
    link = fa != fb
    fa, fb, same_way = fa[link], fb[link], same_way[link]
    # rel[f, g] = 1 + (whether g must be flipped relative to f); 1 = keep, 2 = flip. Node face_count
    # is a virtual root joined to the first triangle of every piece, so one walk covers them all.
    pieces, piece = connected_components(
        sp.coo_matrix((np.ones(len(fa)), (fa, fb)), shape=(face_count, face_count)), directed=False
    )
    firsts = np.unique(piece, return_index=True)[1]
    hub = np.full(len(firsts), face_count)
    rows = np.concatenate([fa, fb, hub, firsts])
    cols = np.concatenate([fb, fa, firsts, hub])
    values = np.concatenate([same_way, same_way, np.zeros(2 * len(firsts), bool)]).astype(np.int8) + 1
    rel = sp.csr_matrix((values, (rows, cols)), shape=(face_count + 1, face_count + 1))
    visit, predecessor = breadth_first_order(rel, face_count, directed=False, return_predecessors=True)
    visit = visit[1:]
    # Flip of a triangle = XOR of the relative flips on its tree path to the root, by pointer
    # jumping (log2(depth) vectorised rounds instead of a Python loop over the triangles).
    up = np.arange(face_count + 1)
    up[visit] = predecessor[visit]
    flip = np.zeros(face_count + 1, dtype=bool)
    flip[visit] = np.asarray(rel[predecessor[visit], visit]).ravel() == 2
    while np.any(up != up[up]):
        flip ^= flip[up]
        up = up[up]
    flip = flip[:face_count]
    component_count, component = pieces, piece
    oriented = np.where(flip[:, None], faces[:, [0, 2, 1]], faces)
    points = np.asarray(vertices, dtype=np.float64)
    centre = points[oriented.reshape(-1)].mean(axis=0)
    p0, p1, p2 = (points[oriented[:, n]] - centre for n in range(3))
    volume = np.bincount(component, weights=np.einsum("ij,ij->i", p0, np.cross(p1, p2)), minlength=component_count)
    inverted = volume[component] < 0
    oriented = np.where(inverted[:, None], oriented[:, [0, 2, 1]], oriented)
    return oriented, int(np.count_nonzero(flip ^ inverted))
