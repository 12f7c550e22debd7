"""Step 7 of :func:`rigwarp.tree.build_skeleton_tree`: extend each end node to the extremity of its limb.

Curve thinning stops an end point about one local radius inside the body; :func:`extend_ends` moves
each end (but the root) in a straight line to the solid voxel within reach that lies farthest from the
limb's connection node and along the limb, adding a flow node about every voxel. The search over the
solid's inside surface layer (:class:`rigwarp.tree_thickness.SolidSurface`) works on the few box
columns around each end that can hold a best candidate.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rigwarp.tree_thickness import SolidSurface
from rigwarp.types import NodeKind, VoxelGrid

__all__ = ["extend_ends"]


@dataclass(frozen=True)
class _BallRuns:
    """The ball's voxel runs along k in the columns of a box that meet it (C order of the columns).

    ``ii``, ``jj`` (C,) int64 box-local column indices; ``first``, ``last`` (C,) int64 the run's
    box-local k range (inclusive); ``low_end`` and ``high_start`` (C,) int64 split it into the low
    shell part ``[first, low_end]``, the middle ``[low_end + 1, high_start)`` and the high shell part
    ``[high_start, last]`` (see :func:`_region_boundary`). ``base`` (C,) int64 is the grid's linear
    C-order index of box-local k = 0 in each column.
    """

    ii: np.ndarray
    jj: np.ndarray
    first: np.ndarray
    last: np.ndarray
    low_end: np.ndarray
    high_start: np.ndarray
    base: np.ndarray


def _settled_run_end(end, column, depth, limit, nearest, sign) -> np.ndarray:
    """Each column's run end (C,) int64 moved by unit steps until it is exact (see :func:`_ball_runs`).

    ``sign`` -1 settles the low ends, +1 the high ends: an end moves outward (by ``sign``) while the
    next voxel is in the ball (``column + depth[k] <= limit``, the dense test's expression) and inward
    while it is not in the ball itself, never past ``nearest`` (the ball's deepest k). A column that
    does not move in a step never moves again, so each step looks only at the columns that just moved.
    """
    end = end.copy()
    last_k = len(depth) - 1
    moving = np.arange(end.size)
    while moving.size:
        k, part = end[moving], column[moving]
        outward = (k != (0 if sign < 0 else last_k)) & (part + depth[np.clip(k + sign, 0, last_k)] <= limit)
        inward = ~outward & (sign * (k - nearest) >= 0) & ~(part + depth[np.clip(k, 0, last_k)] <= limit)
        end[moving] = k + sign * (outward.astype(np.int64) - inward)
        moving = moving[outward | inward]
    return end


def _ball_runs(shape, lo, hi, first_center, size, point, reach) -> _BallRuns:
    """Runs of ball(point, reach) ∩ box [lo, hi) along k, for a grid of ``shape``; see :func:`_region_boundary`."""
    lo, hi = np.asarray(lo, dtype=np.int64), np.asarray(hi, dtype=np.int64)
    n = hi - lo
    axes = [(first_center[a] + size * np.arange(n[a]) - point[a]) ** 2 for a in range(3)]
    limit = reach * reach
    column = axes[0][:, None] + axes[1][None, :]  # the same sum, in the same order, as a dense test
    depth = axes[2]
    nearest = int(np.argmin(depth))

    # In-ball run [first, last] of every column: the real-valued solution, then exact unit steps.
    centre = (point[2] - first_center[2]) / size
    half = np.sqrt(np.maximum(limit - column, 0.0)) / size
    first = np.clip(np.ceil(centre - half), 0, nearest).astype(np.int64)
    last = np.clip(np.floor(centre + half), nearest, n[2] - 1).astype(np.int64)
    first = _settled_run_end(first.ravel(), column.ravel(), depth, limit, nearest, -1).reshape(column.shape)
    last = _settled_run_end(last.ravel(), column.ravel(), depth, limit, nearest, 1).reshape(column.shape)
    empty = column + depth[nearest] > limit
    first = np.where(empty, n[2], first)
    last = np.where(empty, -1, last)

    # The four face-neighbour columns' runs (outside the box: empty), intersected.
    pf = np.full((n[0] + 2, n[1] + 2), n[2], dtype=np.int64)
    pf[1:-1, 1:-1] = first
    pl = np.full((n[0] + 2, n[1] + 2), -1, dtype=np.int64)
    pl[1:-1, 1:-1] = last
    common_first = np.maximum.reduce([pf[:-2, 1:-1], pf[2:, 1:-1], pf[1:-1, :-2], pf[1:-1, 2:]])
    common_last = np.minimum.reduce([pl[:-2, 1:-1], pl[2:, 1:-1], pl[1:-1, :-2], pl[1:-1, 2:]])

    ii, jj = np.nonzero(first <= last)  # C order
    first, last = first[ii, jj], last[ii, jj]
    low_end = np.maximum(first, np.minimum(last, common_first[ii, jj] - 1))
    high_start = np.maximum(low_end + 1, np.minimum(last, np.maximum(first, common_last[ii, jj] + 1)))
    base = ((ii + lo[0]) * shape[1] + (jj + lo[1])) * shape[2] + lo[2]
    return _BallRuns(ii, jj, first, last, low_end, high_start, base)


def _boundary_in_columns(surface: SolidSurface, runs: _BallRuns, columns: np.ndarray) -> np.ndarray:
    """Grid linear indices (N,) int64 of the region boundary's voxels in ``columns`` (ascending positions in ``runs``).

    The output is ascending (C order) when ``columns`` is. Per column, three consecutive segments of
    linear indices: the low shell part, the middle's ``surface.inside`` voxels, the high shell part.
    """
    first, last = runs.first[columns], runs.last[columns]
    low_end, high_start, base = runs.low_end[columns], runs.high_start[columns], runs.base[columns]
    middle_from = np.searchsorted(surface.inside_linear, base + low_end + 1)
    middle_to = np.searchsorted(surface.inside_linear, base + high_start)
    starts = np.stack([base + first, middle_from, base + high_start], axis=1).ravel()
    counts = np.stack([low_end - first + 1, middle_to - middle_from, last - high_start + 1], axis=1).ravel()
    gathered = np.tile([False, True, False], len(first))
    step = np.arange(int(counts.sum())) - np.repeat(np.cumsum(counts) - counts, counts)
    source = np.repeat(starts, counts) + step
    from_inside = np.repeat(gathered, counts)
    linear = np.where(from_inside, surface.inside_linear[np.where(from_inside, source, 0)], source)
    return linear[from_inside | (surface.occupancy.reshape(-1)[np.where(from_inside, 0, linear)] != 0)]


def _region_boundary(surface: SolidSurface, lo, hi, first_center, size, point, reach) -> np.ndarray:
    """Box-local indices (N, 3), C order, of the voxels on the boundary of solid ∩ ball(point, reach) ∩ box [lo, hi).

    :func:`_extend_ends` maximises a convex score (distance from the anchor plus distance along the
    limb) over that region. Along any grid line a convex function of a voxel inside the region is
    at most that of one of its two neighbours, so walking uphill ends on the region's boundary:
    the boundary holds the region's maximum while far fewer voxels than the whole box (the boxes
    of thick limbs hold millions of voxels at fine grids). The extension's other filters (in front
    of the end, farther from the anchor) then act on the boundary only, so where they reject the
    maximum the runner-up may differ from a search of the whole region (the posed benchmark's
    joint errors did not move by more than 0.03 % of height).

    A region voxel is on the boundary when a face neighbour is not in the region: it is background
    (the voxel is in ``surface.inside``), or outside the ball or the box (the voxel is on the ball's
    shell). Both are found column by column without sweeping the box, in O(reach^2) work plus the
    output (:func:`_ball_runs`, :func:`_boundary_in_columns`). Along a k column the ball is one run
    of voxels (the squared distance along k, rounded, is unimodal in k, and its rounded sum with the
    column's part is monotone in it). A voxel of the run is on the shell when it ends the run or
    lies outside the run of one of the four neighbouring columns, so each run splits into a low
    shell part, a middle and a high shell part: the boundary is the object voxels of the shell parts
    and the ``surface.inside`` voxels of the middle, which a binary search of their sorted linear
    indices yields. Every in-ball test is the same floating-point expression that a dense test of
    the box evaluates, so the set is exactly the dense definition's.
    """
    runs = _ball_runs(surface.shape, lo, hi, first_center, size, point, reach)
    linear = _boundary_in_columns(surface, runs, np.arange(len(runs.ii)))
    return np.stack(np.unravel_index(linear, tuple(surface.shape)), axis=1) - np.asarray(lo, dtype=np.int64)


@dataclass(frozen=True)
class _EndSearch:
    """Where :func:`_extension_target` looks for end node ``end``'s extremity.

    ``anchor``: the node the limb leaves the tree at (its connection node); ``direction`` (3,): unit
    direction of the chain's last stretch; ``reach`` [mesh units]: the search ball's radius.
    """

    end: int
    anchor: int
    direction: np.ndarray
    reach: float


def _end_search(end, positions, thickness, parent_list, edge_length, is_connection, size, window) -> _EndSearch | None:
    """The search of end node ``end``, or None when the chain's last stretch has no direction.

    See :func:`_extend_ends`; ``edge_length`` [mesh units] is each node's distance to its parent
    (a list), ``window`` is (window_voxels * ``size``, window_thickness).
    """
    back, walked, radius = end, 0.0, thickness[end]
    while parent_list[back] >= 0 and walked < max(window[0], window[1] * radius):
        walked += edge_length[back]
        back = parent_list[back]
        radius = max(radius, thickness[back])
    anchor = back
    while not is_connection[anchor] and parent_list[anchor] >= 0:
        anchor = parent_list[anchor]
    direction = positions[end] - positions[back]
    norm = np.linalg.norm(direction)
    if norm < 1e-12:
        return None
    return _EndSearch(end, anchor, direction / norm, 2.0 * radius + 3.0 * size)


_TRIED_TARGETS = 16
"""Best-scored candidates whose straight line from the end node is tested before an end is left as it is."""

_UNPRUNED_COLUMNS = 512
"""Box columns up to which an end's region boundary is gathered whole, without bounding its columns first."""


def _extension_target(search: _EndSearch, positions, solid, surface, *, weights, min_cos) -> np.ndarray | None:
    """The point [mesh units] (3,) that ``search.end`` extends to, or None (see :func:`_extend_ends`).

    ``weights`` is (anchor_weight, along_weight).

    Only the best :data:`_TRIED_TARGETS` candidates of the region boundary matter, so columns are
    scored before their voxels: the score is convex, so along a column's run it is at most its value
    at one of the run's two ends. Columns are gathered in order of falling bound, in growing chunks,
    until the next bound is below the 16th best score found. The candidates, their scores and their
    order (score, then C order) are those of the whole boundary.
    """
    size = float(solid.voxel_length)
    occupancy, shape = surface.occupancy, surface.shape
    end, anchor, direction, reach = search.end, search.anchor, search.direction, search.reach
    lo = np.maximum(solid.indices((positions[end] - reach)[None])[0], 0)
    hi = np.minimum(solid.indices((positions[end] + reach)[None])[0] + 1, shape)
    if np.any(hi <= lo):
        return None
    runs = _ball_runs(shape, lo, hi, solid.centers(lo[None])[0], size, positions[end], reach)
    origin, point, anchor_point = np.asarray(solid.origin, dtype=np.float64), positions[end], positions[anchor]
    here = float(np.linalg.norm(point - anchor_point))

    def scored(linear):
        """Score and the filters' verdict of grid voxels ``linear`` (N,) (C-order indices)."""
        # VoxelGrid.centers' expression per coordinate: no (N, 3) temporaries on these large lists.
        centers = [origin[a] + (index + 0.5) * size for a, index in enumerate(np.unravel_index(linear, tuple(shape)))]
        offsets = [centers[a] - point[a] for a in range(3)]
        distance = np.sqrt(offsets[0] * offsets[0] + offsets[1] * offsets[1] + offsets[2] * offsets[2])
        to_anchor = [centers[a] - anchor_point[a] for a in range(3)]
        from_anchor = np.sqrt(to_anchor[0] * to_anchor[0] + to_anchor[1] * to_anchor[1] + to_anchor[2] * to_anchor[2])
        along = offsets[0] * direction[0] + offsets[1] * direction[1] + offsets[2] * direction[2]
        keep = (along >= min_cos * distance) & (distance > 0.5 * size) & (from_anchor > here)
        return weights[0] * from_anchor + weights[1] * along, keep

    column_count = len(runs.ii)
    if column_count <= _UNPRUNED_COLUMNS:
        by_bound, bound, margin = np.arange(column_count), np.full(column_count, np.inf), 0.0
    else:
        # The score at the run's two ends bounds each column (the score is convex along the column).
        x = origin[0] + (runs.ii + lo[0] + 0.5) * size
        y = origin[1] + (runs.jj + lo[1] + 0.5) * size
        planar = (x - anchor_point[0]) ** 2 + (y - anchor_point[1]) ** 2
        planar_along = (x - point[0]) * direction[0] + (y - point[1]) * direction[1]
        bound = np.full(column_count, -np.inf)
        for k in (runs.first, runs.last):
            z = origin[2] + (k + lo[2] + 0.5) * size
            column_score = weights[0] * np.sqrt(planar + (z - anchor_point[2]) ** 2)
            bound = np.maximum(bound, column_score + weights[1] * (planar_along + (z - point[2]) * direction[2]))
        # Rounding puts a voxel's computed score at most a few ulps above its column's computed bound.
        margin = 1e-9 * (here + 4.0 * reach + size)
        by_bound = np.argsort(-bound, kind="stable")
    linear_parts, score_parts = [], []
    cut, done, chunk = -np.inf, 0, max(_UNPRUNED_COLUMNS, column_count // 32, 1)
    while done < len(by_bound) and bound[by_bound[done]] >= cut - margin:
        columns = by_bound[done : done + chunk]
        columns = np.sort(columns[bound[columns] >= cut - margin])
        linear = _boundary_in_columns(surface, runs, columns)
        score, keep = scored(linear)
        linear_parts.append(linear[keep])
        score_parts.append(score[keep])
        done, chunk = done + chunk, 2 * chunk
        kept_scores = np.concatenate(score_parts)
        if kept_scores.size >= _TRIED_TARGETS:
            cut = -np.partition(-kept_scores, _TRIED_TARGETS - 1)[_TRIED_TARGETS - 1]
    if not linear_parts:
        return None
    linear, score = np.concatenate(linear_parts), np.concatenate(score_parts)
    best = np.flatnonzero(score >= cut)  # everything when fewer than 16 were kept
    best = best[np.lexsort((linear[best], -score[best]))][:_TRIED_TARGETS]
    centers = origin + (np.stack(np.unravel_index(linear[best], tuple(shape)), axis=1) + 0.5) * size
    offsets = centers - point
    distance = np.linalg.norm(offsets, axis=1)
    for i in range(len(best)):
        samples = point + np.linspace(0.0, 1.0, int(distance[i] / (0.5 * size)) + 2)[:, None] * offsets[i]
        ijk = solid.indices(samples)
        if np.all((ijk >= 0) & (ijk < shape)) and np.all(occupancy[tuple(ijk.T)] > 0):
            return point + offsets[i] + 0.5 * size * offsets[i] / distance[i]
    return None


def extend_ends(
    positions,
    parents,
    kinds,
    thickness,
    solid: VoxelGrid,
    surface: SolidSurface,
    *,
    window_voxels=6.0,
    window_thickness=2.0,
    anchor_weight=1.0,
    along_weight=1.0,
    min_cos=0.0,
):
    """Step 7 of :func:`build_skeleton_tree`: extend each end node to the extremity of its limb.

    The extremity of a limb is the point of the body farthest from where the limb leaves the rest
    of the tree (its connection node, the "anchor") and farthest along the limb's own direction:
    the top of the head rather than the nose, the fingertip, the tip of the toes rather than the
    heel or the sole. The target is the solid voxel maximising ``anchor_weight * distance from the
    anchor + along_weight * distance along the chain's end direction`` (weights 1 and 1 measured
    best on the posed benchmark cases) within reach of the end node (``2 * thickness + 3`` voxels, with the
    largest thickness over the last ``max(window_voxels voxels, window_thickness * thickness)`` of
    the chain, so a spur ending in the nose still reaches the scalp), in front of the end (its
    cosine to the chain's direction at least ``min_cos``), farther from the anchor than the end,
    and seen from it in a straight line through
    the solid.
    """
    size = float(solid.voxel_length)
    parent_list = parents.tolist()
    is_connection = (kinds == NodeKind.CONNECTION).tolist()
    new_positions, new_parents, new_thickness = [], [], []
    kinds = kinds.copy()
    next_id = len(positions)
    window = (window_voxels * size, window_thickness)
    edge_length = np.linalg.norm(positions - positions[np.maximum(parents, 0)], axis=1).tolist()
    searches = [
        search
        for end in np.flatnonzero(kinds == NodeKind.END).tolist()
        if parent_list[end] >= 0
        and (search := _end_search(end, positions, thickness, parent_list, edge_length, is_connection, size, window))
        is not None
    ]

    weights = (anchor_weight, along_weight)
    # Serial on purpose: a thread pool over the ends was 2-3x slower on a 16-core host (the searches'
    # numpy calls are too short to run outside the GIL), measured in BENCHMARKS.md's gpu section.
    targets = [
        _extension_target(search, positions, solid, surface, weights=weights, min_cos=min_cos) for search in searches
    ]
    for search, target in zip(searches, targets, strict=True):
        end = search.end
        if target is None:
            continue
        length = float(np.linalg.norm(target - positions[end]))
        count = max(1, round(length / size))
        parent = end
        for k in range(1, count + 1):
            new_positions.append(positions[end] + (k / count) * (target - positions[end]))
            new_parents.append(parent)
            new_thickness.append(thickness[end] * (1.0 - k / count))
            parent = next_id
            next_id += 1
        kinds[end] = NodeKind.FLOW
    if not new_positions:
        return positions, parents, kinds, thickness
    added = len(new_positions)
    kinds = np.concatenate([kinds, np.full(added, NodeKind.FLOW, dtype=np.int8)])
    parents = np.concatenate([parents, np.array(new_parents, dtype=np.int64)])
    has_child = np.zeros(len(parents), dtype=bool)
    has_child[parents[parents >= 0]] = True
    kinds[len(positions) :][~has_child[len(positions) :]] = NodeKind.END
    return (
        np.concatenate([positions, np.array(new_positions)]),
        parents,
        kinds,
        np.concatenate([thickness, np.array(new_thickness)]),
    )
