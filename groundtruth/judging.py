"""Judging a rig against the ground truth: which limb an end node lies in, and joints outside the body.

Shared by the benchmarks (``bench_auto_limbs``, ``bench_broad``) so both judge labels the same way.
"""

from __future__ import annotations

import numpy as np

from groundtruth.characters import Character, limb_owner_joints, subtree
from rigwarp.limb_tags import LIMBS
from rigwarp.types import GeometricSkeleton, Mesh, VoxelGrid

__all__ = ["end_body_parts", "outside_solid", "true_end_nodes"]


def end_body_parts(
    character: Character, mesh: Mesh, geometric: GeometricSkeleton, *, neighbours: int = 5
) -> dict[int, str | None]:
    """The limb (tag) whose body part holds each end node, from the character's own skin weights.

    A posed vertex belongs to a limb's part when its heaviest joint lies at or below the limb's
    owner joint (the head joint; the wrist; the ankle). An end node takes the part most of its
    ``neighbours`` nearest posed vertices belong to (``None``: the trunk, a neck, an arm above the
    wrist). This is what a user means by "the head": any end inside the head, the face included.

    Args:
        character: The rigged character whose weights posed ``mesh`` vertex for vertex.
        mesh: The posed mesh [mesh units].
        geometric: Its geometric skeleton.
        neighbours: Posed vertices voting for each end node.

    Returns:
        End-node id -> limb tag of :data:`rigwarp.limb_tags.LIMBS`, or ``None``.
    """
    from scipy.spatial import cKDTree

    owners = limb_owner_joints(character)
    part_of_joint = np.full(character.joint_count, -1)
    for i, tag in enumerate(LIMBS):
        part_of_joint[subtree(character.parents, owners[tag])] = i
    rows = np.arange(len(character.skin_indices))
    dominant = character.skin_indices[rows, np.argmax(character.skin_weights, axis=1)]
    vertex_part = part_of_joint[dominant]
    ends = geometric.end_nodes
    _, nearest = cKDTree(mesh.vertices).query(geometric.positions[ends], k=neighbours)
    out: dict[int, str | None] = {}
    for e, near in zip(ends, np.atleast_2d(nearest), strict=True):
        votes = np.bincount(vertex_part[near] + 1, minlength=len(LIMBS) + 1)
        best = int(np.argmax(votes))
        out[int(e)] = LIMBS[best - 1] if best > 0 and votes[best] * 2 > len(near) else None
    return out


def true_end_nodes(
    parts: dict[int, str | None], geometric: GeometricSkeleton, tips: dict[str, np.ndarray]
) -> dict[str, int]:
    """The oracle end node of each limb: the one nearest the true tip among the ends in its body part.

    A limb with no end node in its part (fused with another part) takes the end node nearest its tip,
    which the judge then counts wrong.

    Args:
        parts: From :func:`end_body_parts`.
        geometric: The geometric skeleton.
        tips [mesh units]: True extremity point (3,) per limb tag.
    """
    ends = np.array(sorted(parts))
    out = {}
    for tag in LIMBS:
        own = np.array([e for e in ends if parts[int(e)] == tag])
        pool = own if len(own) else ends
        d = np.linalg.norm(geometric.positions[pool] - tips[tag], axis=1)
        out[tag] = int(pool[int(np.argmin(d))])
    return out


def outside_solid(solid: VoxelGrid, points: np.ndarray) -> np.ndarray:
    """Which points lie outside the voxelized body, bool (P,).

    A point is outside when the voxel containing it is empty and none of its 26 neighbours is
    occupied, i.e. it is more than one voxel from the solid (a point on the surface, in a boundary
    voxel or beside one, is inside: voxelization moves the surface by up to one voxel). Points off
    the grid are outside.

    Args:
        solid: The occupancy grid (:attr:`rigwarp.types.GeometricSkeleton.solid`).
        points [mesh units]: Shape (P, 3).
    """
    from scipy.ndimage import binary_dilation

    occupied = np.asarray(solid.occupancy) > 0
    near = binary_dilation(occupied, structure=np.ones((3, 3, 3), dtype=bool))
    ijk = np.floor((np.asarray(points, dtype=np.float64) - solid.origin) / solid.voxel_length).astype(np.int64)
    on_grid = ((ijk >= 0) & (ijk < np.array(occupied.shape))).all(axis=1)
    out = np.ones(len(ijk), dtype=bool)
    i, j, k = ijk[on_grid].T
    out[on_grid] = ~near[i, j, k]
    return out
