"""Limb picks: the user's choice of the five limb end nodes, as end-node ids or points.

The paper lets the user click the five end nodes (head, hands, feet) in a viewer; here a pick is
an end-node id or a point in mesh coordinates on (or near) the limb, typically its tip.
:func:`resolve_limb_nodes` turns all five into end nodes for :func:`rigwarp.fit.fit`; with
``partial=True`` it resolves the ones given, which :func:`rigwarp.auto_limbs.propose_limbs` keeps
fixed while it labels the rest.

A point picks the end of the limb it lies on, measured through the body rather than in a straight
line to the end nodes (the curve of a head often ends at the face, a third of the head away from
a click on the crown; a fingertip's own branch may be pruned, leaving the finger beside it):

1. **Onto the body.** The point goes to the nearest voxel of the solid. A point farther than
   :data:`_OFF_BODY_VOXELS` voxels from it is off the body: refused, with that distance.
2. **Into the skeleton.** From that voxel a 26-connected Dijkstra over the solid's voxels (in a box
   around the point, just large enough to be exact) reaches the tree nodes near it *through the
   body*: a fingertip pressed into a hip enters the hand's nodes through the hand as well as the
   thigh's through the contact.
3. **Along the skeleton to an end.** From each node entered, the path goes on along the tree to
   every end node; a point's distance to an end is the shortest such route. Its nearest end is the
   end of the limb it lies on: the face end of a crown's head (the rest of the body is farther
   through the neck), the neighbour of a pruned finger, and an end node itself for a click on it
   (exactly what its id picks). Where a branch splits (fingers, toes, face stubs), the end nearest
   the point is taken: the user's click names the tip, not the branch's longest end.

Several points get distinct ends by one joint assignment (least total distance): two clasped hands
clicked side by side get one end each. A point may end up farther than its nearest end (taken by an
id or by another point) by at most :data:`_FAR_PICK_RATIO` of the model size; more than that means
two picks on one limb, refused with the end both want.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from .errors import InputError, SkeletonError, is_integer
from .limb_tags import LIMBS
from .types import GeometricSkeleton

__all__ = ["LimbPick", "end_listing", "resolve_limb_nodes"]

LimbPick = int | Sequence[float] | np.ndarray

# A point on the mesh surface lies within about one voxel of the solid's voxel centres (sqrt(3)/2
# for a voxel cut by the surface, more where a part thinner than a voxel, a fingertip, voxelized
# short); the benchmark's true tips lie within 2.0 voxels of the solid. Twice that is on the body.
_OFF_BODY_VOXELS = 4.0

# A point may take an end this much farther (a share of the model size) than its nearest, which
# another pick took: the other hand of two clasped hands lies within it; another limb does not (the
# shortest limb, a head, is about 15% of the height).
_FAR_PICK_RATIO = 0.1

# The 13 voxel offsets of half the 26-neighbourhood (the other half are their negatives).
_HALF_OFFSETS = np.array(
    [(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1) if (i, j, k) > (0, 0, 0)], dtype=np.int64
)


def resolve_limb_nodes(
    geometric: GeometricSkeleton, limbs: Mapping[str, LimbPick], *, partial: bool = False
) -> dict[str, int]:
    """Turn limb picks into end-node ids.

    Args:
        geometric: The mesh's geometric skeleton.
        limbs: For each of :data:`LIMBS`, an end-node id (int) or a point [mesh units] (3 floats) on
            or near the limb's surface. A point takes an end node of the branch it lies on (see the
            module docstring); points get distinct end nodes, among those no id took.
        partial: Resolve only the tags given (the fixed labels of automatic labelling) instead of
            requiring all five.

    Returns:
        End-node id of each tag, in :data:`LIMBS` order.

    Raises:
        InputError: If a tag is unknown or (unless ``partial``) missing, an id is not an end node,
            a point is not 3 finite numbers or lies off the body, a point's branch has no free end
            and no other free end is near it, or two ids name the same end node.
        SkeletonError: If a point is given and the skeleton has no end nodes.
    """
    listing = end_listing(geometric)
    unknown = sorted(set(limbs) - set(LIMBS))
    if unknown:
        raise InputError(f"unknown limb name(s) {', '.join(unknown)}; the limbs are {', '.join(LIMBS)}")
    missing = [tag for tag in LIMBS if tag not in limbs]
    if missing and not partial:
        raise InputError(
            f"limb pick(s) missing for {', '.join(missing)}: give all five as end-node ids or points, "
            f"e.g. --limbs head=ID left_hand=X,Y,Z ...; end nodes: {listing}"
        )
    nodes: dict[str, int] = {}
    points: dict[str, np.ndarray] = {}
    end_set = set(geometric.end_nodes.tolist())
    for tag in (t for t in LIMBS if t in limbs):
        pick = limbs[tag]
        if is_integer(pick):
            node = int(pick)
            if node not in end_set:
                raise InputError(f"limb {tag}={node}: node {node} is not an end node; end nodes: {listing}")
            nodes[tag] = node
        else:
            point = np.asarray(pick, dtype=np.float64) if _is_number_list(pick) else None
            if point is None or point.shape != (3,) or not np.isfinite(point).all():
                raise InputError(f"limb {tag}={pick!r}: give an end-node id or a point x,y,z")
            points[tag] = point
    if points:
        nodes.update(_assign_points(geometric, points, taken=nodes, listing=listing))
    nodes = {tag: nodes[tag] for tag in LIMBS if tag in nodes}
    seen: dict[int, str] = {}
    for tag, node in nodes.items():
        if node in seen:
            raise InputError(f"limbs {seen[node]} and {tag} both got end node {node}: each limb needs its own end node")
        seen[node] = tag
    return nodes


def _assign_points(
    geometric: GeometricSkeleton, points: Mapping[str, np.ndarray], *, taken: Mapping[str, int], listing: str
) -> dict[str, int]:
    """Give each point pick its own end node: the joint assignment of least total distance through the body.

    Nearest-per-point alone hands two touching hands (clasped, resting on each other) the same
    end node, although the fused blob's skeleton often has an end for each; the joint assignment
    keeps them apart. Ids given explicitly are not offered to the points.
    """
    from scipy.optimize import linear_sum_assignment

    ends = geometric.end_nodes
    if len(ends) == 0:
        raise SkeletonError("the geometric skeleton has no end nodes to pick limbs from")
    taken_by = {node: tag for tag, node in taken.items()}
    is_free = np.array([e not in taken_by for e in ends.tolist()])
    free = ends[is_free]
    tags = list(points)
    if len(free) < len(tags):
        raise InputError(
            f"limbs {', '.join(tags)} were given as points but only {len(free)} end node(s) are left for them; "
            f"end nodes: {listing}"
        )
    size = _model_size(geometric)
    body = _BodyDistances(geometric)
    reach = np.stack([body.to_ends(tag, points[tag], size) for tag in tags])  # (P, E) [mesh units]
    nearest = np.argmin(reach, axis=1)
    distance = reach[:, is_free]
    allowed = distance <= reach[np.arange(len(tags)), nearest][:, None] + _FAR_PICK_RATIO * size
    # linear_sum_assignment wants finite costs; a forbidden pair costs more than any allowed assignment,
    # so it is chosen only where no assignment of allowed pairs exists.
    forbidden = len(tags) * (float(np.max(distance, where=allowed, initial=0.0)) + size) + 1.0
    rows, cols = linear_sum_assignment(np.where(allowed, distance, forbidden))
    nodes = {tags[r]: int(free[c]) for r, c in zip(rows.tolist(), cols.tolist(), strict=True)}
    for row, col in zip(rows.tolist(), cols.tolist(), strict=True):
        if not allowed[row, col]:
            tag, end = tags[row], int(ends[nearest[row]])
            owner = taken_by.get(end) or next((t for t, n in nodes.items() if n == end), "another limb")
            extra = float(distance[row, col] - reach[row, nearest[row]])
            raise InputError(
                f"limb {tag}={tuple(points[tag].round(4).tolist())}: it lies on the limb of end node {end}, "
                f"which {owner} takes, and the end node left for it ({int(free[col])}) is {extra:.4g} farther "
                f"through the body ({100 * extra / size:.0f}% of the model size); give each limb a point on its "
                f"own tip, or end-node ids; end nodes: {listing}"
            )
    return nodes


def _model_size(geometric: GeometricSkeleton) -> float:
    """Largest extent [mesh units] of the solid's voxels (the mesh's, within a voxel); of the nodes without a solid."""
    occupancy = geometric.solid.occupancy
    occupied = [np.flatnonzero(occupancy.any(axis=tuple(b for b in range(3) if b != a))) for a in range(3)]
    if all(len(o) for o in occupied):
        return float(max(o[-1] - o[0] + 1 for o in occupied) * geometric.voxel_length)
    return float(np.ptp(geometric.positions, axis=0).max()) if geometric.node_count else 1.0


class _BodyDistances:
    """Distances [mesh units] from points to the end nodes: into the solid, then along the tree.

    A point enters the skeleton at the tree nodes near it *through the solid* (a 26-connected
    Dijkstra over the solid's voxels in a box around it) and goes on along the tree's edges to each
    end node: a hand resting on a thigh reaches the hand's end through the hand, a crown the face
    end of its head. Without a solid to walk through (a hand-built tree) it enters at the nearest
    node in a straight line.
    """

    def __init__(self, geometric: GeometricSkeleton):
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import dijkstra

        self.geometric = geometric
        solid = geometric.solid
        occupancy = np.asarray(solid.occupancy)
        self.occupancy = occupancy.view(np.bool_) if occupancy.dtype == np.uint8 else occupancy.astype(bool)
        # Nodes enter through their voxel; those outside the solid (an end pushed to the surface, a
        # hand-built tree) are reached along the tree from their neighbours.
        node_voxels = solid.indices(geometric.positions)
        inside = np.all((node_voxels >= 0) & (node_voxels < np.array(solid.shape)), axis=1)
        inside[inside] = self.occupancy[tuple(node_voxels[inside].T)]
        self.entries = np.flatnonzero(inside)
        self.entry_voxels = node_voxels[self.entries]
        # Tree distance from every end node to every node, (E, N) [mesh units].
        child = np.flatnonzero(geometric.parents >= 0)
        parent = geometric.parents[child]
        length = np.linalg.norm(geometric.positions[child] - geometric.positions[parent], axis=1)
        n = geometric.node_count
        tree = coo_matrix((np.maximum(length, 1e-12), (child, parent)), (n, n)).tocsr()
        self.along_tree = dijkstra(tree, directed=False, indices=geometric.end_nodes)

    def to_ends(self, tag: str, point: np.ndarray, size: float) -> np.ndarray:
        """Distance [mesh units] from ``point`` (3,) to each end node (:attr:`GeometricSkeleton.end_nodes` order).

        Raises:
            InputError: If the point lies off the body.
        """
        geometric = self.geometric
        if len(self.entries) == 0:
            node = self._nearest_node(point)
            gap = float(np.linalg.norm(geometric.positions[node] - point))
            self._check_on_body(tag, point, max(0.0, gap - float(geometric.thickness[node])), size)
            return gap + self.along_tree[:, node]
        start, gap = self._nearest_voxel(point)
        self._check_on_body(tag, point, gap, size)
        # The box must hold every path as long as the nearest end's: a path of length L [voxels]
        # stays within L of its start along each axis. A first box sized by the nearest node in a
        # straight line gives an upper bound on that length; a second box that large is exact.
        nearest = float(np.min(np.linalg.norm(self.entry_voxels - start, axis=1)))
        radius = int(np.ceil(1.25 * nearest)) + 2
        while True:
            reach = self._reach_in_box(start, radius)
            best = float(np.min(reach)) / geometric.voxel_length
            if best <= radius or radius >= max(self.occupancy.shape):
                break
            # No node within the box's reach (a point in a wide part): a larger box.
            radius = int(np.ceil(best)) if np.isfinite(best) else 2 * radius
        if not np.isfinite(reach).any():
            # A loose part the tree does not reach (a prop, a detached piece): enter at the nearest node.
            node = self._nearest_node(point)
            reach = np.linalg.norm(geometric.positions[node] - point) + self.along_tree[:, node]
        return reach + gap

    def _nearest_node(self, point: np.ndarray) -> int:
        return int(np.argmin(np.linalg.norm(self.geometric.positions - point, axis=1)))

    def _nearest_voxel(self, point: np.ndarray) -> tuple[np.ndarray, float]:
        """The solid voxel (3,) whose centre is nearest ``point``, and that distance [mesh units].

        Searched first in the box the on-body tolerance allows (a few voxels), over the whole solid
        only for a point off the body (to say how far it is).
        """
        solid = self.geometric.solid
        reach = int(np.ceil(_OFF_BODY_VOXELS)) + 1
        at = solid.indices(point[None])[0]
        shape = np.array(self.occupancy.shape)
        lo, hi = np.clip(at - reach, 0, shape), np.clip(at + reach + 1, 0, shape)
        voxels = np.argwhere(self.occupancy[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]]) + lo
        tolerance = _OFF_BODY_VOXELS * solid.voxel_length
        if len(voxels) == 0 or np.min(np.linalg.norm(solid.centers(voxels) - point, axis=1)) > tolerance:
            voxels = np.argwhere(self.occupancy)
        distance = np.linalg.norm(solid.centers(voxels) - point, axis=1)
        best = int(np.argmin(distance))
        return voxels[best], float(distance[best])

    def _reach_in_box(self, start: np.ndarray, radius: int) -> np.ndarray:
        """Distance [mesh units] from voxel ``start`` (3,) to each end node, entering the tree within the box."""
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import dijkstra

        shape = np.array(self.occupancy.shape)
        lo, hi = np.maximum(start - radius, 0), np.minimum(start + radius + 1, shape)
        box = self.occupancy[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]]
        count = int(box.sum())
        ids = np.full(box.shape, -1, dtype=np.int64)
        ids[box] = np.arange(count)
        rows, cols, weights = [], [], []
        for offset in _HALF_OFFSETS:
            a = tuple(slice(max(0, -o), box.shape[d] - max(0, o)) for d, o in enumerate(offset))
            b = tuple(slice(max(0, o), box.shape[d] - max(0, -o)) for d, o in enumerate(offset))
            pair = box[a] & box[b]
            rows.append(ids[a][pair])
            cols.append(ids[b][pair])
            weights.append(np.full(len(rows[-1]), float(np.linalg.norm(offset))))
        graph = coo_matrix((np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))), (count, count))
        steps = dijkstra(graph.tocsr(), directed=False, indices=int(ids[tuple(start - lo)]), limit=float(radius))
        in_box = np.all((self.entry_voxels >= lo) & (self.entry_voxels < hi), axis=1)
        entry = steps[ids[tuple((self.entry_voxels[in_box] - lo).T)]] * self.geometric.voxel_length
        nodes = self.entries[in_box]
        if len(nodes) == 0:
            return np.full(len(self.along_tree), np.inf)
        return np.min(entry[None, :] + self.along_tree[:, nodes], axis=1)

    def _check_on_body(self, tag: str, point: np.ndarray, gap: float, size: float) -> None:
        tolerance = _OFF_BODY_VOXELS * self.geometric.voxel_length
        if gap > tolerance:
            raise InputError(
                f"limb {tag}={tuple(point.round(4).tolist())}: the point is {gap:.4g} away from the body "
                f"({100 * gap / size:.0f}% of the model size; a point on the surface is within {tolerance:.3g}); "
                f"click on the limb's tip on the mesh surface (mesh coordinates), or give its end-node id; "
                f"end nodes: {end_listing(self.geometric)}"
            )


def _is_number_list(value) -> bool:
    try:
        np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        return False
    return True


def end_listing(geometric: GeometricSkeleton, limit: int = 20) -> str:
    """The end nodes as ``"id at (x, y, z); ..."``, the first ``limit`` of them, for error messages."""
    parts = [f"{n} at ({', '.join(f'{c:.3g}' for c in geometric.positions[n])})" for n in geometric.end_nodes[:limit]]
    more = len(geometric.end_nodes) - limit
    return "; ".join(parts) + (f"; ... {more} more" if more > 0 else "") if parts else "(none)"
