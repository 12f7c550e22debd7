"""Fingers fitted into the mesh at a finer voxel size (issue 17).

The body's geometric skeleton is extracted at about 0.65 % of the height, coarser than a finger, so
:func:`rigwarp.fit.fit` places only the hand chain (the middle finger on the arm's curve) and carries
every other finger joint rigidly with the hand. :func:`fit_hands` then refits each hand:

1. **Local grid.** The mesh vertices within reach of the fitted wrist (the logic hand's reach, scaled
   to the fit, plus a quarter) and beyond a plane one wrist radius behind the wrist (normal: wrist ->
   hand end) bound a box, voxelized at ``wrist radius / HAND_VOXELS_PER_RADIUS`` (0.13-0.19 % of the
   height on the benchmark's characters; kept within a fifth and a half of the body's voxel) with the
   body's crossing fill (:mod:`rigwarp.voxelize`) on the box's columns only (:func:`box_solid`). The
   voxels behind the plane are cleared and the 26-component holding the hand end is kept.
2. **Hand tree.** The component is thinned (:mod:`rigwarp.thin`) and walked into a tree
   (:mod:`rigwarp.tree`); its end nodes beyond the wrist are finger tips, each with a branch: the tree
   path from the tip toward the node nearest the wrist, up to where it meets another tip's path.
   Branches shorter than 0.15 hand lengths are spurs; the five longest (or as many as the skeleton has
   fingers) are the fingers.
3. **Labels.** The logic skeleton's finger chains (each child of the hand joint down to a leaf) get
   names where their joint names say (``thumb``, ``index``, ``middle``, ``ring``, ``pinky``/``little``;
   MakeHuman's ``finger1`` .. ``finger5``), else the thumb is the chain whose rest direction turns
   farthest from the others'. On the mesh, the thumb is the finger whose tip reaches least far along
   the hand (wrist -> mean tip; its base is at the wrist, the others' at the knuckles); the other
   fingers are ordered across the palm from the thumb side, logic and mesh alike, by their tips'
   position along the direction from the other tips' mean toward the thumb's tip, across the hand.
   A skeleton with fewer fingers (CMU's one ``LFingers`` chain) takes the branch nearest its tip.
4. **Placement.** Each labelled chain (hand joint -> its tip) is placed by normalized arc length on its
   geometric path: the fitted wrist, then the tree path from the wrist's node to the finger's tip.
   The hand joint then takes the least-squares rotation of its rest child directions onto the fitted
   ones, and each finger joint its parent's plus the shortest arc onto its fitted bone
   (:func:`rigwarp.fit.fit`'s convention).
5. **Unseparated fingers.** Where the tree has fewer long branches than the logic skeleton has fingers
   (a mitten, a fist, fingers fused at this voxel size) or more than ten (a hand touching the body),
   the carried joints are kept (the skeleton's proportions along the hand's axis) and each is moved
   into the hand's solid toward its parent; the hand is counted in the report's ``hands_unseparated``.
6. **Limb ends inside the mesh.** Every joint below the head, hand and foot joints (eyes, jaw, tongue,
   toes, fingers) is checked on a local grid at a third of the body's voxel and, where outside, moved
   toward its parent into the mesh (:func:`move_limb_ends_inside`): the body's solid misses what is
   thinner than a voxel or two.

The local grids use :mod:`rigwarp.voxelize`'s fill on a sub-box (its private ``_fill``: a public
"voxelize a box" there would be the cleaner seam). Measured by ``benchmarks/bench_hands.py``
(BENCHMARKS.md, section ``hands``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .limb_tags import LimbJoints, normalize_joint_name
from .placement import SolidDistance, pull_inside
from .polyline import arc_lengths, at_arc_length
from .transforms import align_directions, shortest_arc
from .types import GeometricSkeleton, LogicSkeleton, Mesh, VoxelGrid

__all__ = [
    "FINGER_NAMES",
    "HAND_VOXELS_PER_RADIUS",
    "LIMB_END_VOXEL_SHARE",
    "HandTree",
    "box_solid",
    "face_columns",
    "finger_chains",
    "fit_hands",
    "hand_tree",
    "move_limb_ends_inside",
    "place_fingers",
]

FINGER_NAMES = ("thumb", "index", "middle", "ring", "pinky")
"""Finger labels, thumb first, then across the palm."""
HAND_VOXELS_PER_RADIUS = 8.0
"""Voxels per wrist radius of the hand's grid: fingers about a third of the wrist's radius thick get
2-3 voxels of radius, and the gaps between fingers in a rest pose at least one voxel."""
_FINGER_WORDS = {"thumb": 0, "index": 1, "pointer": 1, "middle": 2, "ring": 3, "pinky": 4, "little": 4}
_MIN_BRANCH = 0.15  # shorter branches (in hand lengths, wrist -> mean tip) are spurs: a finger is about 0.4
_HUMAN_FINGERS = 5
# Five fingers and up to five long spurs of the palm (the UAL2 mannequin's raised hands have 10 branch
# tips of which 8-10 long); more: the hand touches something and its tree is not trusted.
_MAX_BRANCHES = 10
_REACH_MARGIN = 1.25  # the hand's box reaches this much beyond the logic hand's (scaled) reach


@dataclass
class HandTree:
    """The fine tree of one hand.

    Attributes:
        geometric: The hand's geometric skeleton (its own grid, ``voxel_length`` finer than the body's).
        wrist_node: The node nearest the fitted wrist.
        tips: Finger-tip end nodes, shape (B,), int64.
        bases: For each tip, the node where its branch meets another tip's path to the wrist, (B,).
    """

    geometric: GeometricSkeleton
    wrist_node: int
    tips: np.ndarray
    bases: np.ndarray


def finger_chains(logic: LogicSkeleton, hand: int) -> list[list[int]]:
    """The finger chains below joint ``hand``: each child's joints down to a leaf (first child at forks)."""
    chains = []
    for child in logic.children(hand):
        chain = [int(child)]
        while len(kids := logic.children(chain[-1])):
            chain.append(int(kids[0]))
        chains.append(chain)
    return chains


def _finger_label(logic: LogicSkeleton, chain: list[int]) -> int | None:
    """Index in :data:`FINGER_NAMES` from the chain's joint names, or None where none names a finger."""
    for j in chain:
        _, words = normalize_joint_name(logic.joint_names[j])
        for w in words:
            if w in _FINGER_WORDS:
                return _FINGER_WORDS[w]
        if len(words) >= 2 and words[0] == "finger" and words[1] in "12345":  # MakeHuman: finger1 is the thumb
            return int(words[1]) - 1
    return None


def hand_tree(
    mesh: Mesh,
    wrist: np.ndarray,
    end: np.ndarray,
    reach: float,
    voxel_length: float,
    behind: float,
    *,
    face_bounds: tuple[np.ndarray, np.ndarray] | None = None,
    device=None,
) -> HandTree | None:
    """Voxelize, thin and walk the hand beyond ``wrist`` (3,) toward ``end`` (3,) [mesh units].

    Args:
        mesh: The body mesh, counter-clockwise outward.
        wrist, end: The fitted wrist and the hand chain's end point [mesh units].
        reach [mesh units]: Largest distance from the wrist to any hand vertex taken.
        behind [mesh units]: How far behind the wrist (against wrist -> end) the hand's box starts.
        voxel_length [mesh units]: The hand grid's voxel edge.
        device: Warp device.

    Returns:
        The hand's tree, or None where the hand has no voxels at this size.
    """
    from scipy import ndimage

    from .thin import thin_voxels
    from .tree import build_skeleton_tree

    axis = end - wrist
    axis = axis / max(float(np.linalg.norm(axis)), 1e-12)
    vertices = mesh.vertices
    offsets = vertices - wrist
    # The plane lies one wrist radius behind the fitted wrist: the fit may put the wrist a little
    # distal, and a plane through it would cut the thumb's base off the hand.
    near = (np.linalg.norm(offsets, axis=1) < reach) & (offsets @ axis > -behind)
    if not near.any():
        return None
    lo = vertices[near].min(axis=0) - 2.0 * voxel_length
    hi = vertices[near].max(axis=0) + 2.0 * voxel_length
    occupancy = box_solid(mesh, lo, hi, voxel_length, face_bounds=face_bounds, device=device).occupancy
    shape = occupancy.shape
    # Voxel centres relative to the wrist, one array per axis, broadcast (no (N, 3) array of centres).
    x, y, z = (lo[a] - wrist[a] + (np.arange(shape[a]) + 0.5) * voxel_length for a in range(3))
    x, y, z = x[:, None, None], y[None, :, None], z[None, None, :]
    cut = (x * axis[0] + y * axis[1] + z * axis[2] < -behind) | (x * x + y * y + z * z > reach * reach)
    occupancy[cut] = 0
    labels, count = ndimage.label(occupancy, structure=np.ones((3, 3, 3)))
    if count == 0:
        return None
    at_end = _nearest_voxel(occupancy, lo, voxel_length, end)  # the labelled voxels are the object voxels
    occupancy = (labels == labels[tuple(at_end)]).astype(np.uint8)
    solid = VoxelGrid(occupancy, lo, voxel_length)
    curve = thin_voxels(solid, device=device)
    if int(curve.occupancy.sum()) < 2:
        return None
    geometric = build_skeleton_tree(curve, solid)
    # The wrist node is the tree's node nearest the wrist: the forearm's stub behind it may have
    # been pruned, and then the end nearest the wrist is the thumb's tip.
    wrist_node = int(np.argmin(np.linalg.norm(geometric.positions - wrist, axis=1)))
    tips = np.array(
        [e for e in geometric.end_nodes if e != wrist_node and (geometric.positions[e] - wrist) @ axis > 0],
        dtype=np.int64,
    )
    if len(tips) == 0:
        return None
    # A tip's base is the first node of its path (tip -> wrist node) that another tip's path holds:
    # every path ends at the wrist node, so one there is always found (a lone tip's base is the wrist node).
    paths = [geometric.path(int(t), wrist_node) for t in tips]
    on_paths = np.bincount(np.concatenate(paths), minlength=len(geometric.positions))
    if len(tips) == 1:
        on_paths[wrist_node] = 2
    bases = [int(p[np.argmax(on_paths[p] >= 2)]) for p in paths]
    return HandTree(geometric, wrist_node, tips, np.array(bases, dtype=np.int64))


def _nearest_voxel(mask: np.ndarray, lo: np.ndarray, voxel_length: float, point: np.ndarray) -> np.ndarray:
    """Index (3,) of the ``mask`` voxel whose centre is nearest ``point`` (3,) [mesh units]; ties: first in C order.

    Searched in cubes of growing half-width r around the point's voxel (4, 8, 16... voxels), not over
    the whole box (a hand beside the thigh has hundreds of thousands of object voxels): every centre
    outside the cube is at least r + 0.5 voxels away, so a nearest one found nearer than that is the
    nearest of all, and the distances are the same expression per voxel as over the whole mask.
    ``mask`` must have an object voxel.
    """
    shape = np.array(mask.shape)
    inside = (point - lo) / voxel_length
    centre = np.floor(inside).astype(np.int64)
    in_grid = bool(np.all((inside >= 0) & (centre < shape)))
    r = 4
    while True:
        low, high = (np.maximum(centre - r, 0), np.minimum(centre + r + 1, shape)) if in_grid else (0 * shape, shape)
        whole = bool(np.all(low == 0) and np.all(high == shape))
        found = np.argwhere(mask[low[0] : high[0], low[1] : high[1], low[2] : high[2]]) + low
        if len(found):
            distance = np.linalg.norm(lo + (found + 0.5) * voxel_length - point, axis=1)
            best = int(np.argmin(distance))
            # Strictly nearer than any centre outside the cube, with a margin for round-off.
            if whole or distance[best] < (r + 0.5) * voxel_length * (1.0 - 1e-9):
                return found[best]
        r *= 2


def face_columns(mesh: Mesh) -> tuple[np.ndarray, np.ndarray]:
    """Each triangle's bounds [mesh units]: lows (F, 3) and highs (F, 3), for :func:`box_solid`.

    The (x, y) bounds pick the triangles over a box's columns, the lowest z drops those above the box.
    """
    # Three (F, 3) gathers and elementwise min/max: the same values as reducing an (F, 3, 3) gather
    # over its middle axis, several times faster on a million triangles.
    a, b, c = (mesh.vertices[mesh.faces[:, k]] for k in range(3))
    return np.minimum(np.minimum(a, b), c), np.maximum(np.maximum(a, b), c)


def box_solid(
    mesh: Mesh,
    lo: np.ndarray,
    hi: np.ndarray,
    voxel_length: float,
    *,
    face_bounds: tuple[np.ndarray, np.ndarray] | None = None,
    device=None,
) -> VoxelGrid:
    """Voxelize the part of ``mesh`` in the box ``lo`` .. ``hi`` (3,) [mesh units] at ``voxel_length``.

    The body's crossing fill (:mod:`rigwarp.voxelize`) run on the box's columns only: a column's
    crossings below the box count at its first voxel, so the parity is the whole mesh's. The mesh must
    be closed and wound counter-clockwise outward (as :func:`rigwarp.voxelize.voxelize_mesh` leaves it).
    ``face_bounds`` (:func:`face_columns`) saves recomputing them for several boxes of one mesh.

    Returns:
        The box's grid, occupancy (nx, ny, nz) uint8, origin ``lo``.
    """
    import warp as wp

    from . import voxelize as _voxelize

    shape = tuple(max(int(n), 1) for n in np.ceil((hi - lo) / voxel_length))
    vertices, faces = mesh.vertices, mesh.faces
    corners_low, corners_high = face_columns(mesh) if face_bounds is None else face_bounds
    # Only triangles over the box's (x, y) columns can cross them (the fill runs along +z).
    over = (corners_high[:, 0] >= lo[0]) & (corners_high[:, 1] >= lo[1])
    over &= (corners_low[:, 0] <= hi[0]) & (corners_low[:, 1] <= hi[1])
    # Only triangles reaching down into the box can cross its columns' voxels: a crossing above
    # the box's top voxel is never counted (:func:`rigwarp.kernels.voxelize.scatter_crossings_kernel`);
    # one voxel of margin over that exact bound keeps the crossings the same under round-off.
    over &= corners_low[:, 2] <= lo[2] + (shape[2] + 1) * voxel_length
    box_faces = faces[over]
    device = wp.get_device(device)
    # The used vertices, ascending, and the faces renumbered onto them (np.unique's answer, by a
    # mask over the vertices instead of a sort of the corners).
    taken = np.zeros(len(vertices), dtype=bool)
    taken[box_faces] = True
    used = np.flatnonzero(taken)
    renumber = np.cumsum(taken) - 1
    local_faces = renumber[box_faces]
    local_vertices = vertices[used]
    wp_vertices = wp.array(local_vertices, dtype=wp.vec3d, device=device)
    wp_faces = wp.array(local_faces.astype(np.int32), dtype=wp.vec3i, device=device)
    occupancy = _voxelize._fill(
        local_vertices, local_faces, wp_vertices, wp_faces, shape, lo, voxel_length,
        _voxelize.InsideTest.CROSSINGS, device,
    ).numpy()  # fmt: skip
    return VoxelGrid(occupancy, np.asarray(lo, dtype=np.float64), float(voxel_length))


LIMB_END_VOXEL_SHARE = 1.0 / 3.0
"""Voxel edge of the local grids that keep the limb ends' joints inside, as a share of the body's voxel."""


def move_limb_ends_inside(
    logic: LogicSkeleton,
    positions: np.ndarray,
    tags: LimbJoints,
    mesh: Mesh,
    geometric: GeometricSkeleton,
    *,
    face_bounds: tuple[np.ndarray, np.ndarray] | None = None,
    device=None,
) -> int:
    """Move every joint below the head, hand and foot joints that lies outside the mesh into it (in place).

    The body's solid (0.65 %) misses what is thinner than a voxel or two (fingers, toes, the nose and the
    eyes' sockets), so each limb's joints below its limb joint are checked on a local grid at
    :data:`LIMB_END_VOXEL_SHARE` of the body's voxel (:func:`box_solid`). Parents first, a joint follows
    its parent's move; then one outside moves along the line to its parent to the first point inside
    (:func:`rigwarp.placement.pull_inside`), so each bone keeps its direction and the orientations stay.

    ``face_bounds`` (:func:`face_columns` of ``mesh``) saves recomputing them.

    Returns:
        The number of joints moved (not counting those only following their parent).
    """
    moved = 0
    voxel_length = LIMB_END_VOXEL_SHARE * geometric.voxel_length
    if face_bounds is None:
        face_bounds = face_columns(mesh)
    for top in tags.joints.values():
        joints = (np.flatnonzero(_subtree(logic.parents, top)[top + 1 :]) + top + 1).tolist()
        if not joints or np.isnan(positions[[top, *joints]]).any():
            continue
        points = positions[[top, *joints]]
        lo, hi = points.min(axis=0) - 3 * voxel_length, points.max(axis=0) + 3 * voxel_length
        solid = SolidDistance(box_solid(mesh, lo, hi, voxel_length, face_bounds=face_bounds, device=device))
        if solid.empty:
            continue
        shift = {top: np.zeros(3)}
        for j in joints:
            start = positions[j].copy()
            positions[j] += shift[int(logic.parents[j])]
            if not solid.inside(positions[j][None])[0]:
                positions[j] = pull_inside(positions[j], positions[int(logic.parents[j])], solid)
                moved += 1
            shift[j] = positions[j] - start
    return moved


def fit_hands(
    logic: LogicSkeleton,
    positions: np.ndarray,
    rotations: np.ndarray,
    fitted: np.ndarray,
    tags: LimbJoints,
    mesh: Mesh,
    geometric: GeometricSkeleton,
    *,
    device=None,
) -> dict:
    """Refit the finger joints of both hands into the mesh (``positions``, ``rotations``, ``fitted`` in place).

    Args:
        logic: The logic skeleton being fitted.
        positions [mesh units]: Every joint's fitted position (J, 3), the fingers carried.
        rotations: World delta rotations (J, 3, 3) (see :func:`rigwarp.fit.fit`).
        fitted: Which joints are placed on the body's curves (J,), bool; the refitted fingers are added.
        tags: The logic skeleton's limb joints.
        mesh: The body mesh the geometric skeleton was extracted from [mesh units].
        geometric: The body's geometric skeleton.
        device: Warp device.

    Returns:
        Report entries for ``rig.diagnostics``: ``hands_fitted`` (hands whose fingers were matched to
        branches), ``hands_unseparated`` (hands placed along the hand's axis instead),
        ``hand_seconds`` [s] (both hands) and ``hand_voxel_length`` [mesh units] (the last hand's).
    """
    start = time.perf_counter()
    mesh = _outward(mesh)
    face_bounds = face_columns(mesh)
    report = {"hands_fitted": 0, "hands_unseparated": 0, "hand_voxel_length": float("nan")}
    rest = logic.world_rest_transforms()[:, :3, 3]
    for tag in ("left_hand", "right_hand"):
        hand = tags.joints.get(tag)
        chains = finger_chains(logic, hand) if hand is not None else []
        if len(chains) < 2 or np.isnan(positions[hand]).any():
            continue
        wrist = positions[hand].copy()
        end = positions[tags.ends[tag]]
        logic_length = float(np.linalg.norm(rest[tags.ends[tag]] - rest[hand]))
        scale = float(np.linalg.norm(end - wrist)) / logic_length if logic_length > 0 else 0.0
        below = [j for c in chains for j in c]
        reach = _REACH_MARGIN * scale * float(np.max(np.linalg.norm(rest[below] - rest[hand], axis=1)))
        node = int(np.argmin(np.linalg.norm(geometric.positions - wrist, axis=1)))
        # Kept within a fifth and half of the body's voxel: a wrist fitted onto the fingers or into
        # the torso reads a radius far off the wrist's.
        voxel_length = float(
            np.clip(
                geometric.thickness[node] / HAND_VOXELS_PER_RADIUS,
                0.2 * geometric.voxel_length,
                0.5 * geometric.voxel_length,
            )
        )
        report["hand_voxel_length"] = voxel_length
        if reach <= 0:
            continue
        tree = hand_tree(
            mesh,
            wrist,
            end,
            reach,
            voxel_length,
            float(geometric.thickness[node]),
            face_bounds=face_bounds,
            device=device,
        )
        placed = None if tree is None else place_fingers(logic, rest, hand, chains, wrist, tree, positions)
        if placed is None:
            report["hands_unseparated"] += 1
            if tree is not None:
                _carried_inside(positions, logic.parents, hand, below, SolidDistance(tree.geometric.solid))
            continue
        report["hands_fitted"] += 1
        for joint, point in placed.items():
            positions[joint] = point
            fitted[joint] = True
        _orient_hand(logic, rest, positions, rotations, hand, scale)
    report["hand_seconds"] = time.perf_counter() - start
    report["limb_end_joints_moved_inside"] = move_limb_ends_inside(
        logic, positions, tags, mesh, geometric, face_bounds=face_bounds, device=device
    )
    return report


def _outward(mesh: Mesh) -> Mesh:
    """``mesh``, or a copy wound the other way where its signed volume is negative (the fill needs outward faces)."""
    # Per coordinate, (F,) gathers only: no (F, 3, 3) temporaries (only the volume's sign is used).
    centred = mesh.vertices - mesh.vertices.mean(axis=0)
    (ax, ay, az), (bx, by, bz), (cx, cy, cz) = (centred[mesh.faces[:, k]].T for k in range(3))
    volume = float((ax * (by * cz - bz * cy) + ay * (bz * cx - bx * cz) + az * (bx * cy - by * cx)).sum())
    if volume >= 0:
        return mesh
    return Mesh(
        mesh.vertices,
        mesh.faces[:, [0, 2, 1]],
        name=mesh.name,
        up_axis=mesh.up_axis,
        meters_per_unit=mesh.meters_per_unit,
    )


def place_fingers(
    logic: LogicSkeleton,
    rest: np.ndarray,
    hand: int,
    chains: list[list[int]],
    wrist: np.ndarray,
    tree: HandTree,
    current: np.ndarray | None = None,
) -> dict[int, np.ndarray] | None:
    """Label the hand tree's branches with the logic fingers and place each finger's joints on its branch.

    Args:
        logic: The logic skeleton.
        rest [file units]: World rest positions of its joints, shape (J, 3).
        hand: The hand joint.
        chains: Its finger chains (:func:`finger_chains`).
        wrist [mesh units]: The fitted hand joint, shape (3,).
        tree: The hand's tree (:func:`hand_tree`).
        current [mesh units]: Every joint's position so far (J, 3), which picks the branches of unnamed
            chains where the skeleton has fewer fingers than the mesh; None uses ``rest`` moved to the wrist.

    Returns:
        Joint -> position [mesh units] (3,) for every joint of ``chains``, or None where the tree has
        fewer finger branches than ``chains`` has fingers (or far more: a hand touching the body).
    """
    if len(tree.tips) < len(chains):
        return None
    g = tree.geometric
    if current is None:
        current = rest - rest[hand] + wrist
    hand_axis = g.positions[tree.tips].mean(axis=0) - wrist
    hand_length = float(np.linalg.norm(hand_axis))
    hand_axis /= max(hand_length, 1e-12)
    branch = np.array([g.path_length(g.path(int(t), int(b))) for t, b in zip(tree.tips, tree.bases, strict=True)])
    # Spurs of the palm (a knuckle's bump, the heel of the hand) are short; fingers are not.
    keep = np.flatnonzero(branch >= _MIN_BRANCH * hand_length)
    if not len(chains) <= len(keep) <= _MAX_BRANCHES:
        return None  # fused fingers, or a hand in contact with the body (its tree then branches everywhere)
    # The fingers are the longest branches, five of a human hand (or as many as the skeleton has):
    # a sixth long one is the heel of the hand or a knuckle, and would pass for the thumb.
    count = max(len(chains), _HUMAN_FINGERS)
    keep = np.sort(keep[np.argsort(-branch[keep], kind="stable")[:count]])
    tips = tree.tips[keep]
    tip_points = g.positions[tips]
    labels = [_finger_label(logic, c) for c in chains]
    named = any(lab is not None for lab in labels)
    thumb_chain = (labels.index(0) if 0 in labels else None) if named else _logic_thumb(rest, hand, chains)
    order = list(range(len(tips)))
    geo_thumb = None
    if thumb_chain is not None:
        # The thumb's tip reaches least far along the hand (its base is at the wrist, the others' at the knuckles).
        geo_thumb = int(np.argmin((tip_points - wrist) @ hand_axis))
        order.remove(geo_thumb)
    # Across the palm from the thumb side: along the axis from the other tips' mean toward the thumb.
    others = tip_points[order].mean(axis=0) if order else wrist
    toward = (tip_points[geo_thumb] if geo_thumb is not None else tip_points[0]) - others
    toward -= (toward @ hand_axis) * hand_axis
    order.sort(key=lambda i: -float(tip_points[i] @ toward))
    rest_others = [i for i in range(len(chains)) if i != thumb_chain]
    rest_order = _logic_order(logic, rest, hand, chains, rest_others, labels, thumb_chain)
    assignment = {} if thumb_chain is None else {thumb_chain: geo_thumb}
    if len(order) == len(rest_order):
        assignment.update(dict(zip(rest_order, order, strict=True)))
    elif len(order) == 4 and all(labels[c] is not None and labels[c] > 0 for c in rest_order):
        # Four fingers on the mesh and fewer named in the skeleton: each to its own place across the palm.
        assignment.update({c: order[labels[c] - 1] for c in rest_order})
    else:
        # Fewer fingers in the skeleton, unnamed (CMU's one "fingers" chain): the branch nearest where
        # the fit (the arm's curve, or carrying) put the chain's tip, each branch once.
        free = list(order)
        for c in rest_order:
            best = min(free, key=lambda i: float(np.linalg.norm(tip_points[i] - current[chains[c][-1]])))
            assignment[c] = best
            free.remove(best)
    out = {}
    for c, b in assignment.items():
        path = np.vstack([wrist[None], g.positions[g.path(tree.wrist_node, int(tips[b]))]])
        chain = [hand, *chains[c]]
        fractions = arc_lengths(rest[chain])
        fractions = fractions / fractions[-1] if fractions[-1] > 0 else fractions
        along = arc_lengths(path)
        points = at_arc_length(path, along, fractions * along[-1])
        out.update({j: p for j, p in zip(chains[c], points[1:], strict=True)})
    return out


def _logic_thumb(rest: np.ndarray, hand: int, chains: list[list[int]]) -> int | None:
    """The unnamed chain whose rest direction (hand -> tip) turns farthest from the mean of the others."""
    if len(chains) < 2:
        return None
    directions = np.array([rest[c[-1]] - rest[hand] for c in chains])
    directions /= np.maximum(np.linalg.norm(directions, axis=1, keepdims=True), 1e-12)
    mean = directions.sum(axis=0)
    angles = [np.arccos(np.clip(d @ (mean - d) / max(np.linalg.norm(mean - d), 1e-12), -1, 1)) for d in directions]
    return int(np.argmax(angles))


def _logic_order(logic, rest, hand, chains, indices, labels, thumb) -> list[int]:
    """Chains ``indices`` ordered across the palm from the thumb side (by name where every one has one)."""
    if all(labels[i] is not None for i in indices):
        return sorted(indices, key=lambda i: labels[i])
    tips = np.array([rest[chains[i][-1]] for i in indices])
    mean = tips.mean(axis=0)
    axis = (mean - rest[hand]) / max(float(np.linalg.norm(mean - rest[hand])), 1e-12)
    toward = (rest[chains[thumb][-1]] if thumb is not None else tips[0]) - mean
    toward -= (toward @ axis) * axis  # across the palm only
    return [indices[k] for k in np.argsort(-(tips @ toward), kind="stable")]


def _carried_inside(positions, parents, hand, joints, solid: SolidDistance) -> None:
    """Move each carried finger joint outside the hand's solid toward its parent into it (parents first)."""
    for joint in sorted(joints):
        parent = int(parents[joint])
        if not solid.inside(positions[joint][None])[0]:
            moved = pull_inside(positions[joint], positions[parent], solid)
            shift = moved - positions[joint]
            positions[joint] = moved
            below = _subtree(parents, joint)
            for k in joints:  # descendants follow
                if k > joint and below[k]:
                    positions[k] += shift


def _subtree(parents: np.ndarray, top: int) -> np.ndarray:
    """Which joints are ``top`` or below it, (J,) bool: one pass, parents before children."""
    below = [False] * len(parents)
    below[top] = True
    for j, parent in enumerate(parents[top + 1 :].tolist(), start=top + 1):
        below[j] = parent >= 0 and below[parent]
    return np.array(below, dtype=bool)


def _children_lists(parents: np.ndarray) -> list[np.ndarray]:
    """Each joint's children, ascending (:meth:`LogicSkeleton.children` of every joint at once)."""
    order = np.argsort(parents, kind="stable")
    counts = np.bincount(parents[parents >= 0], minlength=len(parents))
    starts = np.concatenate([[0], np.cumsum(counts)]) + int(np.sum(parents < 0))
    return [order[starts[j] : starts[j + 1]] for j in range(len(parents))]


def _orient_hand(logic, rest, positions, rotations, hand: int, scale: float) -> None:
    """Rotations of the hand joint and its descendants from the fitted positions (in place).

    A joint with several children takes the least-squares rotation of its rest child directions onto the
    fitted ones, one with a child its parent's plus the shortest arc, a leaf its parent's.
    """
    parents = logic.parents
    children = _children_lists(parents)
    for j in np.flatnonzero(_subtree(parents, hand)).tolist():
        kids = children[j]
        inherited = rotations[parents[j]] if parents[j] >= 0 else rotations[j]
        if len(kids) == 0:
            rotations[j] = inherited
        elif len(kids) == 1:
            carried = inherited @ (rest[kids[0]] - rest[j])
            rotations[j] = shortest_arc(positions[kids[0]] - positions[j], carried) @ inherited
        else:
            rotations[j] = align_directions(positions[kids] - positions[j], rest[kids] - rest[j])
