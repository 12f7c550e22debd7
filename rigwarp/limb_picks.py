"""Limb picks: the user's choice of the five limb end nodes, as end-node ids or points.

The paper lets the user click the five end nodes (head, hands, feet) in a viewer; here a pick is
an end-node id or a point in mesh coordinates near the limb's tip. :func:`resolve_limb_nodes`
turns all five into end nodes for :func:`rigwarp.fit.fit`; with ``partial=True`` it resolves the
ones given, which :func:`rigwarp.auto_limbs.propose_limbs` keeps fixed while it labels the rest.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from .errors import InputError, SkeletonError
from .limb_tags import LIMBS
from .types import GeometricSkeleton

__all__ = ["LimbPick", "end_listing", "resolve_limb_nodes"]

LimbPick = int | Sequence[float] | np.ndarray

# A point pick farther than this share of the model size from every end node is probably a mistake.
_FAR_PICK_RATIO = 0.1


def resolve_limb_nodes(
    geometric: GeometricSkeleton, limbs: Mapping[str, LimbPick], *, partial: bool = False
) -> dict[str, int]:
    """Turn limb picks into end-node ids.

    Args:
        geometric: The mesh's geometric skeleton.
        limbs: For each of :data:`LIMBS`, an end-node id (int) or a point [mesh units] (3 floats).
            Points get distinct end nodes, the assignment of least total distance (each within 10 %
            of the model size) among the end nodes no id took.
        partial: Resolve only the tags given (the fixed labels of automatic labelling) instead of
            requiring all five.

    Returns:
        End-node id of each tag, in :data:`LIMBS` order.

    Raises:
        InputError: If a tag is unknown or (unless ``partial``) missing, an id is not an end node,
            a point is not 3 finite numbers or lies far from every free end node, or two ids name
            the same end node.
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
    size = float(np.ptp(geometric.positions, axis=0).max()) if geometric.node_count else 1.0
    nodes: dict[str, int] = {}
    points: dict[str, np.ndarray] = {}
    end_set = set(geometric.end_nodes.tolist())
    for tag in (t for t in LIMBS if t in limbs):
        pick = limbs[tag]
        if isinstance(pick, (int, np.integer)) and not isinstance(pick, bool):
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
        nodes.update(_assign_points(geometric, points, taken=set(nodes.values()), size=size, listing=listing))
    nodes = {tag: nodes[tag] for tag in LIMBS if tag in nodes}
    seen: dict[int, str] = {}
    for tag, node in nodes.items():
        if node in seen:
            raise InputError(f"limbs {seen[node]} and {tag} both got end node {node}: each limb needs its own end node")
        seen[node] = tag
    return nodes


def _assign_points(
    geometric: GeometricSkeleton, points: Mapping[str, np.ndarray], *, taken: set[int], size: float, listing: str
) -> dict[str, int]:
    """Give each point pick its own end node, the assignment of least total distance.

    Nearest-per-point alone hands two touching hands (clasped, or resting on each other) the same
    end node, although the fused blob's skeleton often has an end for each; the joint assignment
    keeps them apart. Ids given explicitly are not offered to the points.
    """
    from scipy.optimize import linear_sum_assignment

    if len(geometric.end_nodes) == 0:
        raise SkeletonError("the geometric skeleton has no end nodes to pick limbs from")
    free = np.array([e for e in geometric.end_nodes.tolist() if e not in taken], dtype=np.int64)
    tags = list(points)
    if len(free) < len(tags):
        raise InputError(
            f"limbs {', '.join(tags)} were given as points but only {len(free)} end node(s) are left for them; "
            f"end nodes: {listing}"
        )
    distance = np.linalg.norm(
        geometric.positions[free][None, :, :] - np.stack([points[t] for t in tags])[:, None], axis=2
    )
    rows, cols = linear_sum_assignment(distance)
    nodes: dict[str, int] = {}
    for row, col in zip(rows.tolist(), cols.tolist(), strict=True):
        tag, d = tags[row], float(distance[row, col])
        if d > _FAR_PICK_RATIO * size:
            nearest = int(np.argmin(distance[row]))
            raise InputError(
                f"limb {tag}={tuple(points[tag].round(4).tolist())}: the nearest end node still free "
                f"({int(free[nearest])}) is {distance[row, nearest]:.4g} away "
                f"({100 * distance[row, nearest] / size:.0f}% of the model size)"
                + ("" if nearest == col else f" and another limb needs it; the next is {d:.4g} away")
                + f"; pick a point near an end node or give its id; end nodes: {listing}"
            )
        nodes[tag] = int(free[col])
    return nodes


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
