"""Fitting a logic skeleton (BVH, USD) into a geometric skeleton by normalized arc length.

The stages, in the order :func:`fit` runs them:

1. :func:`resolve_limb_nodes` turns the user's limb picks (end-node ids or points) into the five
   end nodes ``head``, ``left_hand``, ``right_hand``, ``left_foot``, ``right_foot``. Everything
   of the tree that is not on a path between them is ignored (the paper deletes those segments).
2. :func:`assign_root` picks the hip node and the chest node among the connection nodes that
   remain (the paper's two- and three-connection rules, and rules for one and four or more).
3. Joint positions: the logic skeleton is cut at its hips and at its chest joint (the lowest
   common ancestor of the head and both hands) into *chains*: the spine (hips -> chest joint),
   three upper chains (chest joint -> head end, -> each hand end) and two legs (hips -> each foot
   end). Each chain and its geometric path (hip -> chest node, chest node -> end node, hip ->
   foot end node) are parametrised 0..1 by cumulative length, and every logic joint is placed at
   its own normalized distance on the geometric curve. The spine joints are thereby shared by the
   head and arm chains and get one position. Where the geometric spine is too short to carry the
   logic spine (all limbs meet at one connection node), spine joints are placed along the
   hip -> head path instead, the paper's own parametrisation. With ``joint_placement="refined"``
   three things change (:mod:`rigwarp.placement`): where the thighs are fused the hip point moves
   up the spine (:func:`rigwarp.placement.fused_legs_shift`; the legs' curves then start there),
   the hips joint goes below the hip point (:func:`rigwarp.placement.hips_below_node`; the spine
   curve starts there), and the arm joints keep their logic distances from the hand end, scaled by
   the global scale, rather than their fractions of the whole chest -> hand path (whose start,
   from the chest joint up to the clavicle, has no counterpart in the curve); then each inner joint
   moves to nearby evidence of a joint (:func:`rigwarp.placement.refine_fractions`).
   With ``joint_placement="paper"`` the placement is exactly the paper's: nothing is cut at the
   chest. Each limb's chain is the logic joints from the hips joint to that limb's end, its curve
   the tree path from the hip node to the limb's end node, and each joint goes to its normalized
   arc length of the hips -> end chain at the same normalized arc length of the hip -> end path.
   The spine, chest and neck joints lie on the head chain and on both arm chains; each segment's
   fractions are measured from the root, and a shared joint takes the position of the first chain
   of :data:`LIMBS` that contains it, so the head chain (hips -> head end) places the spine. The
   legs share only the hips joint, at the hip node in every chain.
4. Every joint inside the body: a chain joint farther than
   :data:`rigwarp.placement.INSIDE_TOLERANCE` (one voxel) from the solid is pulled back along the
   line toward the nearest point of its chain's curve until it is inside
   (:func:`rigwarp.placement.pull_inside`). A refined shoulder is moved beside the torso only where
   that point lies in the body (:func:`rigwarp.placement.shoulder_on_torso`).
5. Joint orientations (see :func:`fit` for the convention), and the joints off the five chains
   (fingers, toes, jaw, eyes, extra roots) carried rigidly with their parent, scaled by their
   limb's scale. A carried joint that falls off the solid (a thumb beside a thin hand) then moves
   back along its bone toward its parent to the first point inside, its descendants with it; the
   bone keeps its direction, so the carried rotation stays valid. Joints above the hips (a
   reference root at the floor) carry no body part and keep their place. :attr:`Rig.diagnostics`
   counts the joints moved inside.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping

import numpy as np

from .errors import InputError, SkeletonError
from .hands import fit_hands
from .limb_picks import LimbPick, resolve_limb_nodes
from .limb_tags import LIMBS, LimbJoints, find_limb_joints
from .placement import (
    INSIDE_TOLERANCE,
    SolidDistance,
    fused_legs_shift,
    hips_below_node,
    nearest_on_polyline,
    pull_inside,
    refine_fractions,
    shoulder_on_torso,
)
from .polyline import arc_lengths, at_arc_length
from .surface_distance import SurfaceDistance
from .transforms import align_directions, compose, local_from_world
from .types import GeometricSkeleton, LogicSkeleton, Mesh, Rig

__all__ = ["JOINT_PLACEMENTS", "LIMBS", "assign_root", "fit", "resolve_limb_nodes"]

JOINT_PLACEMENTS = ("refined", "arclength", "paper")
"""Accepted ``joint_placement`` values of :func:`fit` (see the module docstring)."""


def assign_root(geometric: GeometricSkeleton, limb_nodes: Mapping[str, int]) -> tuple[int, int]:
    """Choose the hip node and the chest node of the geometric skeleton.

    Only the part of the tree that joins the five limb end nodes counts; its connection nodes are
    the nodes where three or more of its paths meet. The rules, by their number:

    * one: all limbs meet there; it is both hip and chest.
    * two (the paper): the hip is the one with the smaller segment set (the two legs, against the
      two arms and the head); the other is the chest.
    * three (the paper): the chest pair is the pair closest to each other (path length along flow
      nodes); the hip is the third; of the chest pair, the one nearer the hip is the chest node (the
      other only forks one arm or the head off the spine).
    * four or more, or where the rules above contradict the limb tags (a foot whose path to the
      chest does not pass the hip): the hip is the tree median of the two feet and the head (the
      one node on all three paths between them), and the chest is the node where the first hand's
      path meets the hip -> head path, going up from the hip.

    Returns:
        (hip node id, chest node id).
    """
    tags = {tag: int(limb_nodes[tag]) for tag in LIMBS}
    branch = _branch_nodes(geometric, list(tags.values()))
    if len(branch) == 1:
        return branch[0], branch[0]
    hip = chest = -1
    if len(branch) == 2:
        counts = [sum(_first_branch(geometric, tags[t], branch) == b for t in LIMBS) for b in branch]
        hip, chest = (branch[0], branch[1]) if counts[0] < counts[1] else (branch[1], branch[0])
    elif len(branch) == 3:
        pairs = [(a, b) for i, a in enumerate(branch) for b in branch[i + 1 :]]
        a, b = min(pairs, key=lambda ab: geometric.path_length(geometric.path(*ab)))
        hip = next(n for n in branch if n not in (a, b))
        chest = min((a, b), key=lambda n: geometric.path_length(geometric.path(hip, n)))
    if hip < 0 or not _consistent(geometric, tags, hip, chest):
        hip = _median(geometric, tags["left_foot"], tags["right_foot"], tags["head"])
        chest = _chest_on_spine(geometric, tags, hip)
    return hip, chest


def fit(
    logic: LogicSkeleton,
    geometric: GeometricSkeleton,
    *,
    limbs: Mapping[str, LimbPick] | str = "auto",
    limb_joints: Mapping[str, str] | None = None,
    joint_placement: str = "refined",
    mesh: Mesh | None = None,
    hands: bool = True,
) -> Rig:
    """Fit a logic skeleton into a geometric skeleton.

    Orientation convention: each fitted joint ``j`` gets a world rotation ``G[j]`` relative to the
    logic skeleton's rest pose, so that its bind rotation is ``G[j] @ R_rest_world[j]``. ``G`` is
    built parents first: a joint with one fitted child takes its parent's ``G`` (twist inherited)
    and adds the shortest arc that turns the rest bone direction so carried onto the fitted bone
    direction; a joint with several fitted children (hips, chest) takes the least-squares rotation
    of all its rest child directions onto the fitted ones; a leaf keeps its parent's. The file's
    local rotations therefore keep their meaning about the same joint axes.

    Args:
        logic: The skeleton to fit, in its file's units.
        geometric: The mesh's geometric skeleton.
        limbs: End-node id or point [mesh units] for each of :data:`LIMBS`; ``"auto"`` labels them
            automatically (:func:`rigwarp.auto_limbs.auto_limbs`; with ``mesh`` the chain lengths
            are measured along its surface, as ``rig`` does, else along the tree only), and a
            partial mapping fixes those limbs and labels the rest.
        limb_joints: Overrides of the logic skeleton's limb joints by name (see
            :func:`rigwarp.limb_tags.find_limb_joints`).
        joint_placement: One of :data:`JOINT_PLACEMENTS`. ``"paper"`` places each joint at its
            normalized arc length from the root along each limb's root -> end path (the paper);
            ``"arclength"`` does the same per chain, cut at the hips and the chest; ``"refined"``
            corrects the hip point and the hips joint, measures arm joints from the hand and moves
            each inner joint of a limb to the geometric evidence of a joint near it (see the module
            docstring and :mod:`rigwarp.placement`). Under every placement, joints are kept within
            one voxel of the solid (module docstring, step 4), unless the solid is empty.
        mesh: The mesh ``geometric`` was extracted from [mesh units]; with ``hands``, the fingers are
            refitted on finer local grids and the joints below the head, hands and feet kept inside
            the mesh (:func:`rigwarp.hands.fit_hands`); automatic limbs are measured along its
            surface. None: fingers carried with the hand, limbs measured along the tree.
        hands: Refit the hands where ``mesh`` is given (see :mod:`rigwarp.hands`).

    Returns:
        The rig in mesh units, joints in the logic skeleton's order. ``rig.diagnostics`` holds
        ``chain_joints_moved_inside``, ``carried_joints_moved_inside`` and their sum
        ``joints_moved_inside``: joints placed farther than one voxel from the solid and moved in; with
        the hand fit, :func:`rigwarp.hands.fit_hands`' entries too.

    Raises:
        InputError: For bad limb picks or limb joint names.
        LimbLabelError: If automatic labels are not confident; it carries the proposal.
        SkeletonError: If the picked limbs do not form a body (e.g. a limb's path is empty).
    """
    if joint_placement not in JOINT_PLACEMENTS:
        raise InputError(
            f"joint_placement must be one of {', '.join(repr(p) for p in JOINT_PLACEMENTS)}, got {joint_placement!r}"
        )
    tags = find_limb_joints(logic, dict(limb_joints) if limb_joints else None)
    if isinstance(limbs, str) or set(limbs) < set(LIMBS):
        if isinstance(limbs, str) and limbs != "auto":
            raise InputError(f"limbs must be 'auto' or a mapping of limb picks, got {limbs!r}")
        from .auto_limbs import auto_limbs  # auto_limbs builds on this module

        surface = SurfaceDistance(mesh) if mesh is not None else None
        limbs = auto_limbs(
            geometric,
            logic=logic,
            fixed=None if isinstance(limbs, str) else limbs,
            limb_joints=limb_joints,
            surface=surface,
        )
    limb_nodes = resolve_limb_nodes(geometric, limbs)
    hip, chest = assign_root(geometric, limb_nodes)

    rest_world = logic.world_rest_transforms()
    rest_positions = rest_world[:, :3, 3]
    chains, paths = _chains_and_paths(logic, geometric, tags, limb_nodes, hip, chest, rest_positions, joint_placement)
    curves = _chain_curves(geometric, chains, paths, rest_positions, joint_placement)

    global_scale = _global_scale(rest_positions, chains, curves)
    solid = SolidDistance(geometric.solid)
    positions, chain_scale, placed_by = _place_chain_joints(
        logic.joint_count, chains, curves, rest_positions, global_scale, geometric.voxel_length, joint_placement
    )
    if joint_placement == "refined":
        _place_fused_shoulders(positions, chains, tags, rest_positions, global_scale, solid)
        _spread_hip_joints(positions, chains, rest_positions, global_scale, solid)
    chain_scale[np.isnan(chain_scale)] = global_scale
    fitted = ~np.isnan(positions[:, 0])
    chain_moved = _move_chain_joints_inside(positions, placed_by, curves, solid)

    rotations = _orient(logic, rest_world, positions, chain_scale, tags.hips, global_scale)
    hand_report = {}
    if mesh is not None and hands:  # fingers at a finer voxel size, limb ends inside the mesh (rigwarp.hands)
        hand_report = fit_hands(logic, positions, rotations, fitted, tags, mesh, geometric)
    carried_moved = _move_carried_joints_inside(positions, logic.parents, fitted, tags.hips, solid)
    bind = compose(rotations @ rest_world[:, :3, :3], positions)
    return Rig(
        joint_names=list(logic.joint_names),
        parents=np.asarray(logic.parents, dtype=np.int64).copy(),
        bind_transforms=bind,
        rest_transforms=local_from_world(bind, logic.parents),
        logic=logic,
        geometric=geometric,
        limb_nodes=dict(limb_nodes),
        limb_joints={**tags.ends, "hips": int(tags.hips)},
        hip_node=int(hip),
        chest_node=int(chest),
        diagnostics={
            "chain_joints_moved_inside": chain_moved,
            "carried_joints_moved_inside": carried_moved,
            "joints_moved_inside": chain_moved + carried_moved,
            **hand_report,
        },
    )


# Chains whose joints keep their (scaled) logic distance from the end under refined placement: the
# arms, whose logic chains start at the chest joint, often well below and behind the point where the
# arm's curve leaves the spine's. Measured on the posed benchmark: the head and legs do better by fractions.
_FROM_END_CHAINS = ("left_hand", "right_hand")


def _chains_and_paths(
    logic: LogicSkeleton,
    geometric: GeometricSkeleton,
    tags: LimbJoints,
    limb_nodes: Mapping[str, int],
    hip: int,
    chest: int,
    rest_positions: np.ndarray,
    joint_placement: str,
) -> tuple[dict[str, list[int]], dict[str, np.ndarray]]:
    """The logic chains (name -> joint ids) and their tree paths (name -> node ids) for ``joint_placement``."""
    chains = _logic_chains(logic, tags)
    paths = {
        "spine": geometric.path(hip, chest),
        "head": geometric.path(chest, limb_nodes["head"]),
        "left_hand": geometric.path(chest, limb_nodes["left_hand"]),
        "right_hand": geometric.path(chest, limb_nodes["right_hand"]),
        "left_foot": geometric.path(hip, limb_nodes["left_foot"]),
        "right_foot": geometric.path(hip, limb_nodes["right_foot"]),
    }
    if joint_placement == "paper":
        # One chain per limb from the hips joint, on the tree path from the hip node (see the module docstring).
        chains = {tag: _path_up(logic.parents, tags.ends[tag], tags.hips) for tag in LIMBS}
        paths = {tag: geometric.path(hip, limb_nodes[tag]) for tag in LIMBS}
    elif _spine_share(geometric.path_length(paths["spine"]), geometric.path_length(paths["head"])) < 0.25 * (
        _spine_share(_chain_length(rest_positions, chains["spine"]), _chain_length(rest_positions, chains["head"]))
    ):
        # The geometric spine is too short for the logic one: spread spine and head joints along hip -> head.
        chains["head"] = chains["spine"][:-1] + chains["head"]
        paths["head"] = geometric.path(hip, limb_nodes["head"])
        chains["spine"], paths["spine"] = chains["spine"][:1], paths["spine"][:1]
    return chains, paths


def _chain_curves(
    geometric: GeometricSkeleton,
    chains: dict[str, list[int]],
    paths: dict[str, np.ndarray],
    rest_positions: np.ndarray,
    joint_placement: str,
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Each chain's curve: (points (N,3) [mesh units], thickness (N,)), the hip and chest moved when refined."""
    curves = {name: (geometric.positions[nodes], geometric.thickness[nodes]) for name, nodes in paths.items()}
    if joint_placement == "refined" and len(chains["spine"]) > 1:
        _raise_fused_hip(curves, chains, rest_positions, geometric.voxel_length)
        _raise_fused_chest(curves, chains, rest_positions)
        spine, spine_thickness = curves["spine"]
        hips_position = hips_below_node(spine, float(spine_thickness[0]))
        # The spine chain starts at the hips joint, below the hip point.
        curves["spine"] = (
            np.vstack([hips_position[None], spine]),
            np.concatenate([spine_thickness[:1], spine_thickness]),
        )
    return curves


def _place_chain_joints(
    joint_count: int,
    chains: dict[str, list[int]],
    curves: dict[str, tuple[np.ndarray, np.ndarray]],
    rest_positions: np.ndarray,
    global_scale: float,
    voxel_length: float,
    joint_placement: str,
) -> tuple[np.ndarray, np.ndarray, dict[int, str]]:
    """Chain joints on their curves: positions (J,3) [mesh units], scales (J,) (NaN off chains), joint -> chain."""
    positions = np.full((joint_count, 3), np.nan)
    chain_scale = np.full(joint_count, np.nan)
    placed_by: dict[int, str] = {}  # chain joint -> the chain that placed it
    for name, chain in chains.items():
        polyline, thickness = curves[name]
        logic_length = _chain_length(rest_positions, chain)
        geo_length = _polyline_length(polyline)
        fractions = _cumulative_fractions(rest_positions[chain])
        if joint_placement == "refined" and name in _FROM_END_CHAINS and geo_length > 0:
            fractions = _fractions_from_end(fractions, logic_length * global_scale, geo_length)
        if joint_placement == "refined":
            fractions = refine_fractions(polyline, thickness, fractions, chain=name, voxel_length=voxel_length)
        points = _points_at_fractions(polyline, fractions)
        for joint, point in zip(chain, points, strict=True):
            if np.isnan(positions[joint, 0]):  # the first chain to reach a shared joint places it
                positions[joint] = point
                chain_scale[joint] = geo_length / logic_length if logic_length > 0 else np.nan
                placed_by[joint] = name
    return positions, chain_scale, placed_by


def _hip_joint_index(rest_positions: np.ndarray, leg: list[int]) -> int | None:
    """Index in the leg chain (hips first) of the hip joint: where the first long bone (the thigh) starts.

    Helper joints between the hips and the thigh (CMU's ``LHipJoint``) come before it. ``None`` for a
    chain without such a bone.
    """
    points = rest_positions[leg]
    bones = np.linalg.norm(np.diff(points, axis=0), axis=1)
    total = float(bones.sum())
    # The thigh is about half of a leg chain and pelvis helpers a few per cent, so a quarter tells
    # them apart on any human skeleton (structural, not measured: no benchmark case chose it).
    long = np.flatnonzero(bones > 0.25 * total)
    if total <= 0 or not len(long) or long[0] == 0:
        return None
    return int(long[0])


_HIPS_ACROSS_COS = 0.7
"""The hip joints are spread only where the line between them is within about 45 degrees of square
to the spine (cosine <= 0.7): the pelvis's axis. Thighs fused into one trunk put them one above the
other, and spreading along that line moved a hip joint down the thigh (makehuman 01_01 frame 1466:
upper leg 4.3 -> 8.0 %). 45 degrees is the structural half-way between across and along, not tuned.
Over the whole broad benchmark, ORACLE ends, seed 1 (442 cases): own mean 3.57 -> 3.55 %, mocapbank
4.82 -> 4.81 %, CMU 6.05 % both; seed 2 (with the legs-split-at-the-feet rule, against neither):
3.535 -> 3.516 %."""


def _spread_hip_joints(
    positions: np.ndarray,
    chains: dict[str, list[int]],
    rest_positions: np.ndarray,
    global_scale: float,
    solid: SolidDistance,
) -> None:
    """Set the two hip joints as far apart as the logic skeleton has them (``positions`` edited in place).

    The legs' curves meet at the crotch, well inside the hip joints, so the arc-length placement
    puts the hip joints too close together: on the broad benchmark's rest and hard poses (ORACLE end
    ids, own skeleton) they sat 2.3-2.4 % of the height too far in, the same on every character (sd
    1.1 %). The pelvis is rigid, so the animation file's own hip width, at the fit's scale, holds in
    any pose: each hip joint moves outward along the line between the two, by half the shortfall (never
    inward), and stays in the solid where there is one (:func:`rigwarp.placement.pull_inside`); not
    where that line runs along the spine (:data:`_HIPS_ACROSS_COS`). Joints
    between the hips and a moved hip joint are spread on the straight line between them by their logic
    fractions. Measured on all 450 broad cases of two seeds (ORACLE end ids, own skeleton; mean of the
    case means / upper legs, % height): seed 1 3.71 -> 3.65 / 5.0 -> 4.5, seed 2 3.59 -> 3.54 / 4.7 -> 4.2.
    """
    legs = [chains["left_foot"], chains["right_foot"]]
    at = [_hip_joint_index(rest_positions, leg) for leg in legs]
    if None in at:
        return
    joints = [leg[k] for leg, k in zip(legs, at, strict=True)]
    if joints[0] == joints[1]:
        return
    width = float(np.linalg.norm(rest_positions[joints[0]] - rest_positions[joints[1]])) * global_scale
    across = positions[joints[0]] - positions[joints[1]]
    gap = float(np.linalg.norm(across))
    if not np.isfinite(gap) or gap <= 0 or gap >= width:
        return
    spine = chains["spine"]
    up = positions[spine[1] if len(spine) > 1 else chains["head"][-1]] - positions[spine[0]]
    if np.linalg.norm(up) > 0 and abs(across @ up) / (gap * np.linalg.norm(up)) > _HIPS_ACROSS_COS:
        return
    shift = 0.5 * (width - gap) * across / gap
    for leg, k, sign in zip(legs, at, (1.0, -1.0), strict=True):
        joint = leg[k]
        moved = positions[joint] + sign * shift
        if not solid.empty and not solid.inside(moved[None])[0]:
            moved = pull_inside(moved, positions[joint], solid)
        positions[joint] = moved
        inner = _cumulative_fractions(rest_positions[leg[: k + 1]])
        for j, f in zip(leg[1:k], inner[1:k], strict=True):
            positions[j] = (1.0 - f) * positions[leg[0]] + f * moved


def _fractions_from_end(fractions: np.ndarray, logic_length: float, geo_length: float) -> np.ndarray:
    """Fractions (k,) of a geometric path of length ``geo_length`` that put each joint at its logic
    distance from the chain's end, ``(1 - fraction) * logic_length`` (already scaled to mesh units);
    first 0 and last 1. Joints farther from the end than the path is long (the chest joint and a
    clavicle, where the arm's curve leaves the spine beside the shoulder) are spread over the path's
    stretch before the first joint that fits, by their logic fractions, so no bone has zero length."""
    from_end = (1.0 - fractions) * logic_length
    out = np.clip(1.0 - from_end / geo_length, 0.0, 1.0)
    out[0], out[-1] = 0.0, 1.0
    out = np.maximum.accumulate(out)
    first = int(np.argmax(out > 0.0))
    if first > 1 and fractions[first] > 0:
        out[1:first] = out[first] * fractions[1:first] / fractions[first]
    return out


def _place_fused_shoulders(
    positions: np.ndarray,
    chains: dict[str, list[int]],
    tags: LimbJoints,
    rest_positions: np.ndarray,
    global_scale: float,
    solid: SolidDistance,
) -> None:
    """Move each shoulder of an arm fused with the torso beside the torso (``positions`` edited in place).

    The shoulder is the arm chain's joint two above the hand joint (upper arm, elbow, hand); its
    level along the torso's joints (hips -> head end) and its distance from them come from the
    logic rest pose (:func:`rigwarp.placement.shoulder_on_torso`); it moves only where that point
    lies in the ``solid``. Joints between the chest joint
    and a moved shoulder (a clavicle) are spread on the straight line between them by their logic
    fractions.
    """
    torso = chains["spine"] + chains["head"][1:]
    rest_torso = rest_positions[torso]
    for tag in ("left_hand", "right_hand"):
        arm = chains[tag]
        hand = tags.joints.get(tag)
        if hand not in arm or arm.index(hand) < 3:
            continue
        k = arm.index(hand) - 2
        level, offset = _project_on_polyline(rest_torso, rest_positions[arm[k]])
        moved = shoulder_on_torso(
            positions[torso], level, offset * global_scale, positions[arm[k + 1]], positions[arm[k]], solid=solid
        )
        if np.allclose(moved, positions[arm[k]]):
            continue
        positions[arm[k]] = moved
        inner = _cumulative_fractions(rest_positions[arm[: k + 1]])
        for joint, f in zip(arm[1:k], inner[1:k], strict=True):
            positions[joint] = (1.0 - f) * positions[arm[0]] + f * moved


def _move_chain_joints_inside(
    positions: np.ndarray, placed_by: dict[int, str], curves: dict, solid: SolidDistance
) -> int:
    """Pull each chain joint lying off the solid back toward its chain's curve (``positions`` edited in place).

    A joint farther than :data:`rigwarp.placement.INSIDE_TOLERANCE` voxels from the solid (a shoulder
    set beside the torso, a hips joint dropped below the crotch) moves along the line to the
    nearest point of the curve it was placed on, the curve skeleton inside the body, to the first
    point inside (:func:`rigwarp.placement.pull_inside`). Nothing moves where the solid is empty.

    Returns:
        The number of joints moved.
    """
    joints = np.array(sorted(placed_by), dtype=np.int64)
    if solid.empty or len(joints) == 0 or solid.inside(positions[joints]).all():
        return 0
    moved = 0
    far = joints[solid.distance(positions[joints]) > INSIDE_TOLERANCE]
    for joint in far:
        target = nearest_on_polyline(curves[placed_by[int(joint)]][0], positions[joint])
        positions[joint] = pull_inside(positions[joint], target, solid)
        moved += 1
    return moved


def _move_carried_joints_inside(
    positions: np.ndarray, parents: np.ndarray, fitted: np.ndarray, hips: int, solid: SolidDistance
) -> int:
    """Keep the joints carried with their parent (fingers, toes, jaw, eyes) inside the solid (in place).

    Parents first, each carried joint first follows any move of its parent (or of the hips, for a
    second root); then, if it lies farther than :data:`rigwarp.placement.INSIDE_TOLERANCE` voxels
    from the solid, it moves back along the line toward its parent to the first point within that
    tolerance (so a bone whose parent sits at the surface keeps about a voxel of length). Both
    keep the direction from the parent, so the carried rotations stay those of the bones. Joints
    above the hips (a reference root at the floor) carry no body part and keep their place.

    Returns:
        The number of joints moved (not counting those only following their parent).
    """
    above = set(_ancestors(parents, hips))
    carried = np.array([j for j in range(len(parents)) if not fitted[j] and j not in above], dtype=np.int64)
    if solid.empty or len(carried) == 0 or solid.inside(positions[carried]).all():
        return 0
    shift = np.zeros_like(positions)
    moved = 0
    for joint in carried:
        anchor = hips if parents[joint] < 0 else int(parents[joint])
        start = positions[joint].copy()
        positions[joint] += shift[anchor]
        if solid.distance(positions[joint])[0] > INSIDE_TOLERANCE:
            positions[joint] = pull_inside(positions[joint], positions[anchor], solid, within=INSIDE_TOLERANCE)
            moved += 1
        shift[joint] = positions[joint] - start
    return moved


def _project_on_polyline(polyline: np.ndarray, point: np.ndarray) -> tuple[float, float]:
    """(arc-length fraction 0..1, distance) of the point of ``polyline`` (n, 3) nearest ``point`` (3,)."""
    if len(polyline) < 2:
        return 0.0, float(np.linalg.norm(point - polyline[0]))
    a, b = polyline[:-1], polyline[1:]
    ab = b - a
    t = np.clip(np.einsum("ij,ij->i", point - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-24), 0.0, 1.0)
    nearest = a + t[:, None] * ab
    distance = np.linalg.norm(nearest - point, axis=1)
    best = int(np.argmin(distance))
    steps = np.linalg.norm(ab, axis=1)
    total = steps.sum()
    at = steps[:best].sum() + t[best] * steps[best]
    return (float(at / total) if total > 0 else 0.0), float(distance[best])


FUSED_ARMS_RATIO = 0.5
"""A spine shorter than this share of the logic skeleton's spine-to-head proportion has its arms fused low."""


def _raise_fused_chest(curves: dict, chains: dict[str, list[int]], rest_positions: np.ndarray) -> None:
    """Where the arms join the spine too low, move the chest point up the head path (``curves`` edited in place).

    Arms hanging against the torso merge with it and their curves leave the spine's low, so the
    geometric spine (hip -> chest node) is short and the chest -> head path long for the logic
    skeleton. Where ``spine / head < FUSED_ARMS_RATIO * logic_spine / logic_head`` the chest point
    moves up the head path by the ``s`` that restores the proportion, ``(spine + s) / (head - s) =
    logic ratio``; the spine curve gains that stretch and each arm curve gains it, reversed, in front.
    """
    logic_spine = _chain_length(rest_positions, chains["spine"])
    logic_head = _chain_length(rest_positions, chains["head"])
    spine, spine_thickness = curves["spine"]
    head, head_thickness = curves["head"]
    spine_length, head_length = _polyline_length(spine), _polyline_length(head)
    if logic_head <= 0 or head_length <= 0 or len(head) < 3:
        return
    ratio = logic_spine / logic_head
    if spine_length / head_length >= FUSED_ARMS_RATIO * ratio:
        return
    shift = (ratio * head_length - spine_length) / (1.0 + ratio)
    if not 0.0 < shift < 0.5 * head_length:
        return
    cut, point, point_thickness = _point_at_length(head, head_thickness, shift)
    trunk = np.vstack([head[1:cut], point[None]])
    trunk_thickness = np.concatenate([head_thickness[1:cut], [point_thickness]])
    curves["spine"] = (np.vstack([spine, trunk]), np.concatenate([spine_thickness, trunk_thickness]))
    curves["head"] = (np.vstack([point[None], head[cut:]]), np.concatenate([[point_thickness], head_thickness[cut:]]))
    for tag in ("left_hand", "right_hand"):
        arm, arm_thickness = curves[tag]
        curves[tag] = (np.vstack([trunk[::-1], arm]), np.concatenate([trunk_thickness[::-1], arm_thickness]))


def _raise_fused_hip(
    curves: dict, chains: dict[str, list[int]], rest_positions: np.ndarray, voxel_length: float
) -> None:
    """Where the thighs are fused, move the hip point up the spine (``curves`` edited in place).

    The spine curve loses its first ``s`` of arc length (:func:`rigwarp.placement.fused_legs_shift`)
    and each leg curve gains it, reversed, in front: the legs then start at the new hip point.
    """
    logic_legs = np.mean([_chain_length(rest_positions, chains[t]) for t in ("left_foot", "right_foot")])
    logic_upper = _chain_length(rest_positions, chains["spine"]) + _chain_length(rest_positions, chains["head"])
    spine, spine_thickness = curves["spine"]
    spine_length = _polyline_length(spine)
    legs = np.mean([_polyline_length(curves[t][0]) for t in ("left_foot", "right_foot")])
    upper = spine_length + _polyline_length(curves["head"][0])
    ratio = logic_legs / logic_upper if logic_upper > 0 else 0.0
    shift = fused_legs_shift(spine, spine_thickness, legs, upper, ratio, voxel_length=voxel_length)
    if not 0.0 < shift < spine_length:
        return
    cut, point, point_thickness = _point_at_length(spine, spine_thickness, shift)
    trunk = np.vstack([spine[:cut], point[None]])[::-1]
    trunk_thickness = np.concatenate([spine_thickness[:cut], [point_thickness]])[::-1]
    curves["spine"] = (
        np.vstack([point[None], spine[cut:]]),
        np.concatenate([[point_thickness], spine_thickness[cut:]]),
    )
    for tag in ("left_foot", "right_foot"):
        leg, leg_thickness = curves[tag]
        curves[tag] = (np.vstack([trunk[:-1], leg]), np.concatenate([trunk_thickness[:-1], leg_thickness]))


def _point_at_length(polyline: np.ndarray, thickness: np.ndarray, length: float) -> tuple[int, np.ndarray, float]:
    """Where arc length ``length`` [mesh units] falls on ``polyline`` (n, 3) with per-node ``thickness`` (n,).

    Returns the index of the first node at or past it, the interpolated point (3,) and its thickness.
    """
    along = arc_lengths(polyline)
    return (
        int(np.searchsorted(along, length)),
        at_arc_length(polyline, along, length),
        float(np.interp(length, along, thickness)),
    )


def _orient(
    logic: LogicSkeleton,
    rest_world: np.ndarray,
    positions: np.ndarray,
    chain_scale: np.ndarray,
    hips: int,
    global_scale: float,
) -> np.ndarray:
    """World delta rotations G (J, 3, 3); fills ``positions`` of joints off the chains in place."""
    parents = logic.parents
    rest_positions = rest_world[:, :3, 3]
    fitted = ~np.isnan(positions[:, 0])
    rotations = np.tile(np.eye(3), (logic.joint_count, 1, 1))
    ancestors = _ancestors(parents, hips)

    def delta(j: int, inherited: np.ndarray) -> np.ndarray:
        kids = [c for c in logic.children(j) if fitted[c]]
        if not kids:
            return inherited
        targets = positions[kids] - positions[j]
        sources = rest_positions[kids] - rest_positions[j]
        if len(kids) == 1:
            carried = inherited @ sources[0]
            return align_directions(targets[0], carried) @ inherited
        return align_directions(targets, sources)

    rotations[hips] = delta(hips, np.eye(3))
    for a in ancestors:  # joints above the hips (a "root" or "reference") move rigidly with them
        rotations[a] = rotations[hips]
    for a in reversed(ancestors):
        child = next(c for c in [*ancestors, hips] if parents[c] == a)
        positions[a] = positions[child] - global_scale * rotations[hips] @ (rest_positions[child] - rest_positions[a])
        chain_scale[a] = global_scale
    for j in range(logic.joint_count):
        p = parents[j]
        if j == hips or j in ancestors:
            continue
        if p < 0:  # a second root: carried with the first one
            positions[j] = positions[hips] + global_scale * rotations[hips] @ (rest_positions[j] - rest_positions[hips])
            rotations[j] = rotations[hips]
            continue
        if not fitted[j]:  # off the five chains: rigid with the parent, scaled by the parent's limb
            scale = chain_scale[p]
            positions[j] = positions[p] + scale * rotations[p] @ (rest_positions[j] - rest_positions[p])
            chain_scale[j] = scale
            rotations[j] = rotations[p]
            continue
        rotations[j] = delta(j, rotations[p])
    return rotations


def _logic_chains(logic: LogicSkeleton, tags: LimbJoints) -> dict[str, list[int]]:
    """Joint index lists of the spine, upper and leg chains (see the module docstring)."""
    up = {tag: _path_up(logic.parents, tags.ends[tag], tags.hips) for tag in LIMBS}
    for tag, chain in up.items():
        if chain is None:
            raise InputError(
                f"{logic.source}: limb joint {logic.joint_names[tags.ends[tag]]!r} ({tag}) is not below the hips "
                f"joint {logic.joint_names[tags.hips]!r}; name the joints with limb_joints={{...}}"
            )
    # Chest joint: the deepest joint shared by the head chain and both hand chains.
    shared = [j for j in up["head"] if j in set(up["left_hand"]) and j in set(up["right_hand"])]
    chest = shared[-1]
    spine = up["head"][: up["head"].index(chest) + 1]
    chains = {"spine": spine}
    for tag in ("head", "left_hand", "right_hand"):
        chain = up[tag]
        chains[tag] = chain[chain.index(chest) :]
    for tag in ("left_foot", "right_foot"):
        chains[tag] = up[tag]
    for tag in LIMBS:
        if len(chains[tag]) < 2:
            raise InputError(
                f"{logic.source}: the {tag} chain of the logic skeleton has no bones (its end joint is the "
                f"{'chest' if tag in ('head', 'left_hand', 'right_hand') else 'hips'} joint)"
            )
    return chains


def _path_up(parents: np.ndarray, joint: int, top: int) -> list[int] | None:
    """Joints from ``top`` down to ``joint`` (both included), or None if ``top`` is not an ancestor."""
    chain = [joint]
    while chain[-1] != top:
        parent = int(parents[chain[-1]])
        if parent < 0:
            return None
        chain.append(parent)
    return chain[::-1]


def _ancestors(parents: np.ndarray, joint: int) -> list[int]:
    """Ancestors of ``joint`` from the root down, ``joint`` excluded."""
    out = []
    p = int(parents[joint])
    while p >= 0:
        out.append(p)
        p = int(parents[p])
    return out[::-1]


def _spine_share(spine_length: float, head_length: float) -> float:
    """The spine's share of the hip -> head length."""
    total = spine_length + head_length
    return spine_length / total if total > 0 else 0.0


def _chain_length(positions: np.ndarray, chain: list[int]) -> float:
    return _polyline_length(positions[chain])


def _polyline_length(points: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum()) if len(points) > 1 else 0.0


def _cumulative_fractions(points: np.ndarray) -> np.ndarray:
    """Normalized arc length 0..1 at each point of a polyline (n, 3); a zero-length one gives 0s."""
    cumulative = arc_lengths(points)
    return cumulative / cumulative[-1] if cumulative[-1] > 0 else np.zeros(len(points))


def _points_at_fractions(polyline: np.ndarray, fractions: np.ndarray) -> np.ndarray:
    """Points at normalized arc lengths ``fractions`` (k,) along ``polyline`` (n, 3), shape (k, 3)."""
    if len(polyline) == 1:
        return np.repeat(polyline, len(fractions), axis=0)
    along = _cumulative_fractions(polyline)
    return at_arc_length(polyline, along, fractions)


def _global_scale(rest_positions, chains, curves) -> float:
    logic_total = sum(_chain_length(rest_positions, c) for c in chains.values())
    geo_total = sum(_polyline_length(curves[name][0]) for name in chains)
    if logic_total <= 0:
        raise SkeletonError("the logic skeleton's limb chains have zero length: its OFFSETs are all zero")
    return geo_total / logic_total


def _branch_nodes(geometric: GeometricSkeleton, ends: list[int]) -> list[int]:
    """Nodes where three or more paths of the subtree joining ``ends`` meet, ascending."""
    degree: dict[int, set[int]] = {}
    for a in ends:
        for b in ends:
            if a < b:
                path = geometric.path(a, b)
                for u, v in itertools.pairwise(path):
                    degree.setdefault(int(u), set()).add(int(v))
                    degree.setdefault(int(v), set()).add(int(u))
    branch = sorted(n for n, nb in degree.items() if len(nb) >= 3)
    if not branch:
        raise SkeletonError(
            "the five limb end nodes lie on one line of the skeleton: no node joins them; "
            "check the limb picks (rigwarp inspect lists the end nodes)"
        )
    return branch


def _first_branch(geometric: GeometricSkeleton, end: int, branch: list[int]) -> int:
    """The first of ``branch`` met walking from ``end`` toward the root, via the tree path to each."""
    return min(branch, key=lambda b: len(geometric.path(end, b)))


def _median(geometric: GeometricSkeleton, a: int, b: int, c: int) -> int:
    """The unique node on all three tree paths between a, b and c."""
    common = set(geometric.path(a, b).tolist())
    common &= set(geometric.path(a, c).tolist())
    common &= set(geometric.path(b, c).tolist())
    return int(next(iter(common)))


def _chest_on_spine(geometric: GeometricSkeleton, tags: Mapping[str, int], hip: int) -> int:
    spine = geometric.path(hip, tags["head"]).tolist()
    joins = []
    for hand in ("left_hand", "right_hand"):
        path = set(geometric.path(tags[hand], hip).tolist())
        joins.append(max(i for i, n in enumerate(spine) if n in path))
    return int(spine[min(joins)])


def _consistent(geometric: GeometricSkeleton, tags: Mapping[str, int], hip: int, chest: int) -> bool:
    """Feet reach the hip without passing the chest; head and hands reach the chest without the hip."""
    if hip == chest:
        return True
    for foot in ("left_foot", "right_foot"):
        if chest in set(geometric.path(tags[foot], hip).tolist()):
            return False
    for upper in ("head", "left_hand", "right_hand"):
        if hip in set(geometric.path(tags[upper], chest).tolist()):
            return False
    return True
