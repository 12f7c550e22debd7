"""Walk a thinned curve voxel grid into a rooted n-ary tree: :func:`build_skeleton_tree`.

numpy/scipy: the curve has few voxels (typically 1e3 to 1e5) even when the grid is 512^3, so
everything here works on voxel lists. The only dense work, listing the curve voxels and the layers
of the solid's surface (for thickness and for the end extension), is done once by
:mod:`rigwarp.voxel_lists`, on the device where the grids live when they are given there; a solid
on CUDA also answers the thickness query there (:mod:`rigwarp.distance`).
"""

from __future__ import annotations

import itertools
import logging
import time

import numpy as np
import scipy.sparse as sp
import warp as wp
from scipy.sparse import csgraph

from rigwarp import tree_ends
from rigwarp.errors import InputError, SkeletonError
from rigwarp.polyline import polyline_length
from rigwarp.tree_thickness import SolidSurface, thickness_at
from rigwarp.types import GeometricSkeleton, NodeKind, Segment, VoxelGrid
from rigwarp.voxel_lists import object_voxels

__all__ = ["build_skeleton_tree"]

_LOG = logging.getLogger(__name__)

# Half of the 26-neighbourhood (first non-zero component positive): each voxel pair is met once.
_HALF_OFFSETS = tuple(
    d for d in itertools.product((-1, 0, 1), repeat=3) if d != (0, 0, 0) and next(c for c in d if c != 0) > 0
)


def _witness_offsets(d: tuple[int, int, int]) -> tuple[tuple[int, int, int], ...]:
    """Offsets ``e`` of the voxels that make the edge ``0 -> d`` redundant: both ``e`` and ``d - e``
    are 26-neighbour steps strictly shorter than ``d`` (a face step beats an edge diagonal, which
    beats a corner diagonal). Every such ``e`` lies in the box spanned by 0 and ``d``."""
    dd = sum(c * c for c in d)
    out = []
    for e in itertools.product((-1, 0, 1), repeat=3):
        f = tuple(a - b for a, b in zip(d, e, strict=True))
        if e == (0, 0, 0) or f == (0, 0, 0) or max(abs(c) for c in f) > 1:
            continue
        if sum(c * c for c in e) < dd and sum(c * c for c in f) < dd:
            out.append(e)
    return tuple(out)


_WITNESSES = {d: _witness_offsets(d) for d in _HALF_OFFSETS}


def build_skeleton_tree(
    curve: VoxelGrid,
    solid: VoxelGrid,
    *,
    spur_ratio: float = 1.5,
    min_spur_length: float = 0.0,
    smooth_window: int = 5,
    root: int | None = None,
    extend_ends: bool = True,
    curve_voxels: np.ndarray | None = None,
    solid_device: wp.array | None = None,
) -> GeometricSkeleton:
    """Turn a one-voxel-wide curve skeleton into a rooted tree of end, flow and connection nodes.

    Steps:

    1. **Voxel graph.** Curve voxels are joined to their 26-neighbours (linear indices looked up with
       ``np.searchsorted``). A diagonal edge is dropped where a voxel adjacent to both ends offers a
       path of strictly shorter steps (face < edge < corner diagonal): this removes the "triangles"
       of 26-connectivity at staircase corners, which would otherwise fake junctions, and never
       disconnects the graph. Of several connected components only the largest (most voxels; ties:
       the one holding the lowest voxel index) is kept: it is the body, the rest (eyes, specks) is
       dropped and logged at INFO level.
    2. **Junction clusters.** Voxels of degree > 2 that touch each other merge into one connection
       node at the mean of their voxel centres; every other voxel is a node of its own.
    3. **Loops.** The tree is the maximum spanning tree of the node graph with edge weight the
       thickness at the edge (the smaller of its two nodes' thicknesses; ties: the same with the
       thickness averaged over a few graph neighbourhoods, so the cut falls mid-way along a thin
       stretch, then the thicker other node, the shorter edge, node order), so every cycle is cut at
       its thinnest edge.
       Limbs thin toward their tips and a contact between two body parts is a narrow crease, so a
       hand touching the hip is cut at the hand or the contact and the arm stays on the shoulder;
       the hip keeps at most a short stub, which step 4 prunes. (A rule such as "farthest from the
       root" would depend on a root that is only chosen once the loops are gone.)
    4. **Spurs.** A terminal branch (an end node up to its connection node) shorter, in arc length
       of the unsmoothed node positions, than ``max(spur_ratio * thickness[connection],
       min_spur_length)`` is removed, shortest first, but a connection node of degree d loses at
       most d - 2 branches per pass, so a line keeps both ends and a star of short arms keeps its
       two longest. Connection nodes left with two branches become flow nodes; passes repeat until
       nothing changes.
    5. **Root.** The root is the most central connection node: the one minimising the largest arc
       length to any node (ties: the one whose first voxel comes first in C order). With ``root``
       given, it is instead the connection node nearest, along the unpruned tree, to that voxel. A
       tree without connection nodes (a line) is rooted at its end whose voxel comes first in C
       order (or the end nearest ``root``).
    6. **Smoothing.** Each chain of flow nodes between two fixed (end or connection) nodes is
       smoothed by a centred moving average over ``smooth_window`` nodes along the chain; the window
       shrinks symmetrically near the chain's fixed ends (so straight, evenly spaced chains stay put)
       and fixed nodes do not move.
    7. **End extension.** Curve thinning stops an end point about one local radius inside the
       body (the centre of the head, the middle of the fingertips' pad), but the extremity that
       limbs are picked at and logic chains end at (top of the head, fingertip, toe tip) is on the
       surface. Each end node but the root is therefore extended in a straight line to the solid
       voxel within reach that lies farthest from the limb's connection node (see
       :func:`rigwarp.tree_ends.extend_ends`), with a new flow node about every voxel; the last one
       becomes the end node. Extension nodes are appended after the breadth-first nodes (parents
       still come before children).
    8. **Segments.** For every end node but the root, the path from the first connection node above
       it down to the end, with its arc length along the smoothed positions. No connection node: no
       segments.

    Node ids run 0..N-1 in breadth-first order from the root (children in the order of their first
    voxel), so parents come before children and ``parents[root] = -1`` with ``root = 0``.

    Args:
        curve: One-voxel-wide, 26-connected curve voxels (the thinning result).
        solid: The voxelized mesh the curve was thinned from; same shape, origin and voxel size.
        spur_ratio: Terminal branches shorter than this many times the thickness of the connection
            node they hang from are spurs. 1.5 removes surface bumps up to half the local radius and
            keeps limbs, which are several radii long.
        min_spur_length [mesh units]: Terminal branches shorter than this are spurs too, whatever the
            thickness (0: thickness alone decides).
        smooth_window [nodes]: Moving-average window along chains; an even value is rounded up to the
            next odd one; 0 or 1 turns smoothing off.
        extend_ends: Extend end nodes to the surface (step 7).
        root: Optional start voxel as a linear C-order index into ``curve.occupancy``
            (``np.ravel_multi_index(ijk, curve.shape)``); it must be a curve voxel of the kept component.
        curve_voxels: The curve's voxels as ascending linear C-order indices into ``curve.occupancy``,
            when the caller already has them (:func:`rigwarp.voxel_lists.object_voxels` of the curve
            still on the device): the dense curve grid is then not swept again.
        solid_device: The solid still on a device (e.g. from
            :func:`rigwarp.voxelize.voxelize_mesh_device`), a (nx, ny, nz) uint8 Warp array. On a CUDA
            device its inside surface layer is listed there and the thickness computed there, and only
            the list and the curve voxels' distances cross to the host (the dense host grid is then read
            only at the few voxels the tree looks up). The tree is the same either way.

    Returns:
        The tree. ``positions`` (N, 3) float64 mesh units; ``parents`` (N,) int64; ``kinds`` (N,) int8
        from the tree degree (1 or 0: END, 2: FLOW, >= 3: CONNECTION); ``thickness`` (N,) float64 mesh
        units: the Euclidean distance from the node's voxel centre to the nearest background voxel
        centre of ``solid`` (``scipy.ndimage.distance_transform_edt(solid.occupancy) * voxel_length``,
        except that voxels outside the grid count as background), the maximum over a merged node's
        voxels, 0 for a voxel outside the solid. ``timings`` [s]: ``"tree"`` the whole build, and of it
        ``"tree.surface"`` (listing the solid's surface layers), ``"tree.thickness"`` (the distance
        query) and ``"tree.extension"`` (step 7).

    Raises:
        InputError: If ``curve`` or ``solid`` is not a :class:`VoxelGrid`, the grids disagree in shape,
            origin or voxel length, a parameter is out of range, or ``root`` is not a kept curve voxel.
        SkeletonError: If the curve grid has no voxels.
    """
    t0 = time.perf_counter()
    _check_inputs(curve, solid, spur_ratio, min_spur_length, smooth_window)
    shape = curve.shape
    _check_device_grid("solid_device", solid_device, solid.shape)
    lin = object_voxels(curve.occupancy) if curve_voxels is None else _checked_voxels(curve_voxels, curve)
    if lin.size == 0:
        raise SkeletonError(
            "no skeleton voxels: the thinned curve grid is empty (the mesh may be thinner than one voxel, "
            "or not closed); try a smaller voxel size or check the voxelized solid"
        )
    if root is not None:
        root = int(root)
        if not (0 <= root < int(np.prod(shape))) or lin[min(np.searchsorted(lin, root), lin.size - 1)] != root:
            raise InputError(f"root must be the linear index of a curve voxel, got {root}")

    # 1. voxel graph, largest component
    ijk = np.stack(np.unravel_index(lin, shape), axis=1).astype(np.int64)
    eu, ev = _voxel_edges(lin, ijk, shape)
    dropped, lin, ijk, eu, ev = _largest_component(lin, ijk, eu, ev)
    if dropped:
        _LOG.info("dropped %d smaller skeleton components", dropped)
    if root is not None and lin[min(np.searchsorted(lin, root), lin.size - 1)] != root:
        raise InputError(f"root voxel {root} is not on the largest skeleton component; pick a voxel of the body")
    voxel_count = lin.size
    t_surface = time.perf_counter()
    surface = SolidSurface(solid, solid_device)
    t_thickness = time.perf_counter()
    voxel_thickness = thickness_at(surface, ijk) * float(solid.voxel_length)
    timings = {"tree.surface": t_thickness - t_surface, "tree.thickness": time.perf_counter() - t_thickness}

    # 2. merge junction clusters
    node_count, node_of_voxel, positions, thickness, na, nb = _merge_junctions(
        eu, ev, voxel_count, curve.centers(ijk), voxel_thickness
    )

    # 3. break loops at their thinnest edge (maximum spanning tree on thickness)
    na, nb = _thickest_spanning_tree(na, nb, positions, thickness, node_count)
    lengths = np.linalg.norm(positions[na] - positions[nb], axis=1)
    full_tree = _symmetric(na, nb, lengths, node_count)

    # 4. prune spurs
    alive = _prune_spurs(full_tree, thickness, spur_ratio, min_spur_length)

    # re-index the survivors (old order), then 5. pick the root
    old_ids = np.flatnonzero(alive)
    new_of_old = np.full(node_count, -1, dtype=np.int64)
    new_of_old[old_ids] = np.arange(old_ids.size)
    kept_edge = alive[na] & alive[nb]
    ta, tb, tl = new_of_old[na[kept_edge]], new_of_old[nb[kept_edge]], lengths[kept_edge]
    tree = _symmetric(ta, tb, tl, old_ids.size)
    tree_degree = np.diff(tree.indptr)
    start_node = None if root is None else _nearest_surviving_node(root, lin, node_of_voxel, full_tree, old_ids)
    root_node = _choose_root(tree, tree_degree, start_node)

    # breadth-first order from the root: parents before children
    order, parents, kinds = _breadth_first(tree, tree_degree, root_node)
    node_positions = positions[old_ids[order]]
    node_thickness = thickness[old_ids[order]]

    # 6. smooth, 7. extend the ends to the surface, 8. segments
    chains = _fixed_chains(parents, kinds)
    node_positions = _smooth_chains(node_positions, chains, smooth_window)
    if extend_ends:
        t_extension = time.perf_counter()
        node_positions, parents, kinds, node_thickness = tree_ends.extend_ends(
            node_positions, parents, kinds, node_thickness, solid, surface
        )
        timings["tree.extension"] = time.perf_counter() - t_extension
    segments = _segments(parents, kinds, node_positions)

    return GeometricSkeleton(
        positions=node_positions,
        parents=parents,
        kinds=kinds,
        thickness=node_thickness,
        segments=segments,
        root=0,
        solid=solid,
        curve=curve,
        timings={"tree": time.perf_counter() - t0, **timings},
    )


def _merge_junctions(eu, ev, voxel_count, centers, voxel_thickness):
    """Step 2: merge touching junction voxels (degree > 2) into one node each; every other voxel is a node.

    Args:
        eu, ev: The voxel graph's edges, (E,) int64 voxel ids.
        voxel_count: Number of curve voxels.
        centers [mesh units]: Voxel centres, (voxel_count, 3).
        voxel_thickness [mesh units]: Thickness per voxel, (voxel_count,).

    Returns:
        ``node_count``; ``node_of_voxel`` (voxel_count,); node ``positions`` (node_count, 3), the mean
        of their voxel centres; node ``thickness`` (node_count,), the largest of their voxels'; and the
        node graph's edges ``na`` < ``nb``, unique.
    """
    degree = np.bincount(eu, minlength=voxel_count) + np.bincount(ev, minlength=voxel_count)
    junction = degree > 2
    jj = junction[eu] & junction[ev]
    cluster_graph = sp.coo_matrix((np.ones(int(jj.sum())), (eu[jj], ev[jj])), shape=(voxel_count, voxel_count))
    node_count, node_of_voxel = csgraph.connected_components(cluster_graph, directed=False)
    members = np.bincount(node_of_voxel, minlength=node_count).astype(np.float64)
    positions = (
        np.stack([np.bincount(node_of_voxel, weights=centers[:, c], minlength=node_count) for c in range(3)], axis=1)
        / members[:, None]
    )
    thickness = np.full(node_count, -np.inf)
    np.maximum.at(thickness, node_of_voxel, voxel_thickness)
    na, nb = node_of_voxel[eu], node_of_voxel[ev]
    different = na != nb
    pairs = np.unique(np.stack([np.minimum(na, nb), np.maximum(na, nb)], axis=1)[different], axis=0)
    na, nb = pairs[:, 0], pairs[:, 1]
    return node_count, node_of_voxel, positions, thickness, na, nb


def _breadth_first(tree: sp.csr_matrix, tree_degree: np.ndarray, root_node: int):
    """Breadth-first order of the pruned tree from ``root_node``, with parents and kinds in that order.

    Returns:
        ``order`` (N,) the surviving nodes' ids (rows of ``tree``) in breadth-first order; ``parents``
        (N,) int64 in the new ids (root -1); ``kinds`` (N,) int8 :class:`NodeKind` from the tree degree.
    """
    order, predecessors = csgraph.breadth_first_order(tree, root_node, directed=False, return_predecessors=True)
    bfs_id = np.empty(tree.shape[0], dtype=np.int64)
    bfs_id[order] = np.arange(order.size)
    parents = np.where(predecessors[order] < 0, -1, bfs_id[np.maximum(predecessors[order], 0)]).astype(np.int64)
    parents[0] = -1
    kinds = np.full(order.size, NodeKind.FLOW, dtype=np.int8)
    deg = tree_degree[order]
    kinds[deg <= 1] = NodeKind.END
    kinds[deg >= 3] = NodeKind.CONNECTION
    return order, parents, kinds


def _check_inputs(curve, solid, spur_ratio, min_spur_length, smooth_window) -> None:
    for name, grid in (("curve", curve), ("solid", solid)):
        if not isinstance(grid, VoxelGrid):
            raise InputError(f"{name} must be a VoxelGrid, got {type(grid).__name__}")
        if np.ndim(grid.occupancy) != 3:
            raise InputError(f"{name}.occupancy must be 3-D (nx, ny, nz), got shape {np.shape(grid.occupancy)}")
    if curve.shape != solid.shape:
        raise InputError(f"curve and solid grids differ in shape: {curve.shape} vs {solid.shape}")
    if not np.allclose(curve.origin, solid.origin) or not np.isclose(curve.voxel_length, solid.voxel_length):
        raise InputError(
            f"curve and solid grids are placed differently: origin {np.asarray(curve.origin).tolist()} vs "
            f"{np.asarray(solid.origin).tolist()}, voxel_length {curve.voxel_length} vs {solid.voxel_length}"
        )
    if not solid.voxel_length > 0:
        raise InputError(f"voxel_length must be positive, got {solid.voxel_length}")
    if not spur_ratio >= 0:
        raise InputError(f"spur_ratio must be >= 0, got {spur_ratio}")
    if not min_spur_length >= 0:
        raise InputError(f"min_spur_length must be >= 0 mesh units, got {min_spur_length}")
    if int(smooth_window) != smooth_window or smooth_window < 0:
        raise InputError(f"smooth_window must be a non-negative integer number of nodes, got {smooth_window}")


def _check_device_grid(name: str, grid, shape) -> None:
    if grid is None:
        return
    if not isinstance(grid, wp.array) or grid.ndim != 3 or grid.dtype != wp.uint8 or tuple(grid.shape) != shape:
        found = (
            f"shape {tuple(grid.shape)}, {wp.types.type_repr(grid.dtype)}"
            if isinstance(grid, wp.array)
            else type(grid).__name__
        )
        raise InputError(f"{name} must be the grid's (nx, ny, nz) = {shape} uint8 Warp array, got {found}")


def _checked_voxels(voxels, curve: VoxelGrid) -> np.ndarray:
    """``curve_voxels`` as int64 after checking that they are ascending linear indices of curve voxels."""
    lin = np.asarray(voxels)
    occupancy = np.asarray(curve.occupancy).reshape(-1)
    if (
        lin.ndim != 1
        or not np.issubdtype(lin.dtype, np.integer)
        or np.any(np.diff(lin) <= 0)
        or (lin.size and (lin[0] < 0 or lin[-1] >= occupancy.size))
        or not np.all(occupancy[lin] != 0)
    ):
        raise InputError(
            "curve_voxels must be the curve's voxels as ascending linear C-order indices into curve.occupancy "
            "(rigwarp.voxel_lists.object_voxels); leave it out to list them from the grid"
        )
    return lin.astype(np.int64, copy=False)


def _lookup(lin: np.ndarray, query: np.ndarray) -> np.ndarray:
    """Position of each ``query`` linear index in the sorted ``lin``, or -1 where absent."""
    pos = np.minimum(np.searchsorted(lin, query), lin.size - 1)
    return np.where(lin[pos] == query, pos, -1)


def _voxel_edges(lin: np.ndarray, ijk: np.ndarray, shape: tuple[int, int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Non-redundant 26-neighbour edges (u, v) between curve voxels, as positions in ``lin``."""
    strides = np.array([shape[1] * shape[2], shape[2], 1], dtype=np.int64)
    upper = np.array(shape, dtype=np.int64)
    us, vs = [], []
    for d in _HALF_OFFSETS:
        dv = np.array(d, dtype=np.int64)
        q = ijk + dv
        inside = np.all((q >= 0) & (q < upper), axis=1)
        u = np.flatnonzero(inside)
        v = _lookup(lin, lin[u] + int(dv @ strides))
        found = v >= 0
        u, v = u[found], v[found]
        # A witness lies in the box spanned by u and v, so inside the grid.
        redundant = np.zeros(u.size, dtype=bool)
        for e in _WITNESSES[d]:
            redundant |= _lookup(lin, lin[u] + int(np.dot(e, strides))) >= 0
        us.append(u[~redundant])
        vs.append(v[~redundant])
    return np.concatenate(us), np.concatenate(vs)


def _largest_component(lin, ijk, eu, ev):
    """Keep the curve voxels of the largest 26-connected component; re-index the edges to them.

    Returns ``(dropped_component_count, lin, ijk, eu, ev)``.
    """
    n = lin.size
    count, label = csgraph.connected_components(
        sp.coo_matrix((np.ones(eu.size), (eu, ev)), shape=(n, n)), directed=False
    )
    if count == 1:
        return 0, lin, ijk, eu, ev
    # Labels follow the lowest voxel index of each component, so argmax's first-max is the
    # component holding the lowest voxel among the largest.
    big = int(np.argmax(np.bincount(label)))
    keep = label == big
    new = np.cumsum(keep) - 1
    edge_keep = keep[eu]
    return count - 1, lin[keep], ijk[keep], new[eu[edge_keep]], new[ev[edge_keep]]


def _symmetric(a: np.ndarray, b: np.ndarray, w: np.ndarray, n: int) -> sp.csr_matrix:
    """Symmetric CSR adjacency of the undirected edges (a, b) with weights ``w`` (> 0 expected)."""
    # Coincident node positions would give zero weights, which CSR would drop; keep them tiny.
    w = np.maximum(w, 1e-12)
    m = sp.csr_matrix((np.concatenate([w, w]), (np.concatenate([a, b]), np.concatenate([b, a]))), shape=(n, n))
    m.sort_indices()
    return m


def _thickest_spanning_tree(a, b, positions, thickness, n, *, diffusion_steps: int = 4):
    """Edges of the maximum spanning tree (spanning forest) under edge thickness, with a strict order.

    Each edge gets its distinct rank in keep-preference order, so the spanning tree is unique whatever
    algorithm scipy uses, and every cycle loses its thinnest edge. Distance-transform values are
    coarse, so a thin stretch often has many equally thin edges; ties go to the thickness averaged
    over ``diffusion_steps`` graph neighbourhoods, which is lowest in the middle of the stretch.
    """
    if a.size == 0:
        return a, b
    adjacency = sp.csr_matrix((np.ones(2 * a.size), (np.concatenate([a, b]), np.concatenate([b, a]))), shape=(n, n))
    adjacency = adjacency + sp.identity(n, format="csr")
    averaging = sp.diags(1.0 / np.asarray(adjacency.sum(axis=1)).ravel()) @ adjacency
    blurred = thickness
    for _ in range(diffusion_steps):
        blurred = averaging @ blurred
    t_min = np.minimum(thickness[a], thickness[b])
    blurred_min = np.minimum(blurred[a], blurred[b])
    t_max = np.maximum(thickness[a], thickness[b])
    length = np.linalg.norm(positions[a] - positions[b], axis=1)
    rank = np.empty(a.size)
    rank[np.lexsort((b, a, length, -t_max, -blurred_min, -t_min))] = np.arange(1, a.size + 1)
    mst = csgraph.minimum_spanning_tree(sp.csr_matrix((rank, (a, b)), shape=(n, n))).tocoo()
    chosen = np.sort(mst.data.astype(np.int64) - 1)
    order = np.argsort(rank)
    return a[order[chosen]], b[order[chosen]]


def _prune_spurs(tree: sp.csr_matrix, thickness, spur_ratio, min_spur_length) -> np.ndarray:
    """Boolean mask of the nodes that survive spur pruning (see step 4 of build_skeleton_tree)."""
    n = tree.shape[0]
    indptr, indices, weights = tree.indptr, tree.indices.tolist(), tree.data.tolist()
    degree = np.diff(indptr)
    alive = np.ones(n, dtype=bool)
    key_nodes = np.flatnonzero(degree != 2).tolist()
    if len(key_nodes) <= 2:
        return alive  # a single node or a line: nothing to prune
    starts = indptr.tolist()
    is_key = degree != 2

    # Chains between key nodes (degree != 2): node list and arc length, each found from its lower end.
    chain_nodes: list[list[int]] = []
    chain_length: list[float] = []
    incident: dict[int, set[int]] = {k: set() for k in key_nodes}
    for k in key_nodes:
        for slot in range(starts[k], starts[k + 1]):
            prev, node, length, nodes = k, indices[slot], weights[slot], [k]
            while not is_key[node]:
                nodes.append(node)
                s = starts[node]
                nxt = indices[s] if indices[s] != prev else indices[s + 1]
                w = weights[s] if indices[s] != prev else weights[s + 1]
                prev, node, length = node, nxt, length + w
            nodes.append(node)
            if k < node:
                incident[k].add(len(chain_nodes))
                incident[node].add(len(chain_nodes))
                chain_nodes.append(nodes)
                chain_length.append(length)

    def other(c: int, k: int) -> int:
        nodes = chain_nodes[c]
        return nodes[-1] if nodes[0] == k else nodes[0]

    while True:
        removed = False
        for j in sorted(k for k, cs in incident.items() if len(cs) >= 3):
            threshold = max(spur_ratio * thickness[j], min_spur_length)
            terminal = [c for c in incident[j] if len(incident[other(c, j)]) == 1]
            short = sorted((chain_length[c], c) for c in terminal if chain_length[c] < threshold)
            for _, c in short[: len(incident[j]) - 2]:
                end = other(c, j)
                alive[[x for x in chain_nodes[c] if x != j]] = False
                incident[j].discard(c)
                del incident[end]
                removed = True
        if not removed:
            return alive
        for j in sorted(k for k, cs in incident.items() if len(cs) == 2):
            c1, c2 = sorted(incident.pop(j))
            b = other(c2, j)
            first = chain_nodes[c1] if chain_nodes[c1][-1] == j else chain_nodes[c1][::-1]
            second = chain_nodes[c2] if chain_nodes[c2][0] == j else chain_nodes[c2][::-1]
            chain_nodes[c1] = first + second[1:]
            chain_length[c1] += chain_length[c2]
            incident[b].discard(c2)
            incident[b].add(c1)  # c1 now runs from its old far end through j to b


def _nearest_surviving_node(root, lin, node_of_voxel, full_tree, old_ids) -> int:
    """Surviving node (compact id) nearest along the unpruned tree to the node of voxel ``root``."""
    start = int(node_of_voxel[np.searchsorted(lin, root)])
    dist = csgraph.dijkstra(full_tree, directed=False, indices=start)[old_ids]
    return int(np.argmin(dist))


def _choose_root(tree: sp.csr_matrix, degree: np.ndarray, start: int | None) -> int:
    """Root node: see step 5 of build_skeleton_tree."""
    n = tree.shape[0]
    if n == 1:
        return 0
    connections = np.flatnonzero(degree >= 3)
    candidates = connections if connections.size else np.flatnonzero(degree <= 1)
    if start is not None:
        dist = csgraph.dijkstra(tree, directed=False, indices=start)
        return int(candidates[np.argmin(dist[candidates])])
    if not connections.size:
        return int(candidates[0])
    # In a tree the farthest node from any node is an end of a diameter (a, b).
    a = int(np.argmax(csgraph.dijkstra(tree, directed=False, indices=0)))
    dist_a = csgraph.dijkstra(tree, directed=False, indices=a)
    b = int(np.argmax(dist_a))
    dist_b = csgraph.dijkstra(tree, directed=False, indices=b)
    eccentricity = np.maximum(dist_a, dist_b)[connections]
    return int(connections[np.argmin(eccentricity)])


def _children(parents: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """CSR-style child lists: children of node i are ``child[start[i]:start[i + 1]]``, ascending."""
    n = parents.size
    has_parent = parents >= 0
    child = np.flatnonzero(has_parent)
    child = child[np.argsort(parents[child], kind="stable")]
    start = np.zeros(n + 1, dtype=np.int64)
    start[1:] = np.cumsum(np.bincount(parents[has_parent], minlength=n))
    return start, child


def _fixed_chains(parents: np.ndarray, kinds: np.ndarray) -> list[np.ndarray]:
    """Every path from a fixed (END/CONNECTION) node down through flow nodes to the next fixed node."""
    start, child = _children(parents)
    start, child, flow = start.tolist(), child.tolist(), (kinds == NodeKind.FLOW).tolist()
    chains = []
    for f in range(parents.size):
        if flow[f]:
            continue
        for c in child[start[f] : start[f + 1]]:
            nodes = [f]
            while flow[c]:
                nodes.append(c)
                c = child[start[c]]
            nodes.append(c)
            chains.append(np.array(nodes, dtype=np.int64))
    return chains


def _smooth_chains(positions: np.ndarray, chains: list[np.ndarray], window: int) -> np.ndarray:
    """Centred moving average along each chain; the half window shrinks near the fixed ends."""
    half = int(window) // 2
    out = positions.copy()
    if half < 1:
        return out
    for nodes in chains:
        count = nodes.size
        if count < 3:
            continue
        p = positions[nodes]
        cumulative = np.vstack([np.zeros((1, 3)), np.cumsum(p, axis=0)])
        i = np.arange(1, count - 1)
        h = np.minimum(np.minimum(i, count - 1 - i), half)
        out[nodes[1:-1]] = (cumulative[i + h + 1] - cumulative[i - h]) / (2 * h + 1)[:, None]
    return out


def _segments(parents: np.ndarray, kinds: np.ndarray, positions: np.ndarray) -> list[Segment]:
    """Connection-to-end paths, one per end node other than the root, by ascending end id."""
    if not np.any(kinds == NodeKind.CONNECTION):
        return []
    parent_list, connection = parents.tolist(), (kinds == NodeKind.CONNECTION).tolist()
    segments = []
    for end in np.flatnonzero(kinds == NodeKind.END).tolist():
        if parent_list[end] < 0:
            continue
        path = [end]
        while not connection[path[-1]]:
            path.append(parent_list[path[-1]])
        nodes = np.array(path[::-1], dtype=np.int64)
        length = polyline_length(positions[nodes])
        segments.append(Segment(start=int(nodes[0]), end=int(end), nodes=nodes, length=length))
    return segments
