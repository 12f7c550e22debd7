"""The whole method in order: mesh -> voxels -> curve skeleton -> tree -> fitted rig -> weights -> motion."""

from __future__ import annotations

import os
import time
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ._version import __version__
from .auto_limbs import (
    DEFAULT_THRESHOLD,
    LimbLabelError,
    LimbProposal,
    NotHumanError,
    TooFewLimbsError,
    low_confidence_message,
    not_human_message,
    propose_limbs,
)
from .diagnose import check_usable_ends
from .errors import InputError
from .extract import StageCallback, StageStartCallback, StageTimer, as_mesh, extract_skeleton, extract_skeleton_device
from .fit import LimbPick, fit
from .gltf import GLTF_SUFFIXES, write_gltf
from .limb_picks import resolve_limb_nodes
from .limb_tags import LIMBS
from .memory import resolve_voxel_length
from .retarget import retarget_motion
from .skeleton_io import load_skeleton, turn_up_axis
from .skin import SKINNING_METHOD, skin_weights
from .surface_distance import SurfaceDistance
from .types import GeometricSkeleton, JointAnimation, LogicSkeleton, Mesh, Rig
from .usdskel import SKINNING_METHODS, USD_SUFFIXES, write_usd
from .writing import check_output_path

__all__ = ["LabelledSkeleton", "RigResult", "extract_labelled", "extract_skeleton", "rig", "rig_to_usd"]

# Finer grids tried, as shares of the voxel size asked for, where the automatic limb labels are unsure
# or a limb has no end of its own: a finer grid separates limbs that touch at the coarser one (a hand
# on the hip, an arm against the body, clasped hands). At the default 0.65% these are 0.5% and 0.4% of
# the model. On the benchmark's posed cases (seeds 1 and 2, own skeleton) trying them in turn and
# taking the first confident labelling raised the share rigged with all five labels right from 80%
# to 87% with no more confident wrong labels; 0.3% added nothing over 0.4% and costs twice its time.
# On the broad benchmark (18 characters, 450 cases, seed 1, own skeleton) it turned 43 stops into 30
# right rigs and 13 wrong ones and lost no right rig; so a finer grid's labelling must clear a
# stricter bar than the first grid's (:func:`_attempt_threshold`).
FINER_VOXEL_SHARES = (0.5 / 0.65, 0.4 / 0.65)


def _attempt_threshold(threshold: float, attempt: int) -> float:
    """The confidence a labelling at the ``attempt``-th voxel size (0: the one asked for) must reach.

    Each finer grid tried is one more chance for a wrong labelling to look confident, so the doubt
    allowed, ``1 - threshold``, is divided by the number of sizes tried so far: 0.8, 0.9, 0.933 at
    the default. On the broad benchmark (450 cases, own skeleton) this stopped 4 (seed 1) and 2
    (seed 2) rigs with wrong labels for 4 and 5 right ones: at the third size (0.4% of the model)
    6 of the 15 labellings that passed 0.8 were wrong.
    """
    return 1.0 - (1.0 - float(threshold)) / (attempt + 1)


def _as_logic(skeleton: LogicSkeleton | str | os.PathLike, skeleton_up: str | None, mesh: Mesh) -> LogicSkeleton:
    """The skeleton (loaded Y up, ``skeleton_up`` overriding the file's axis) turned to the mesh's up axis."""
    if not isinstance(skeleton, LogicSkeleton):
        skeleton = load_skeleton(skeleton, up_axis=skeleton_up)
    elif skeleton_up is not None:  # a skeleton read elsewhere, said to be Z (or Y) up
        skeleton = turn_up_axis(skeleton, skeleton_up, "Y")
    # Retargeting plays the source's world rotations on the mesh, so both must stand along one axis.
    return turn_up_axis(skeleton, "Y", mesh.up_axis) if mesh.up_axis in ("Y", "Z") else skeleton


@dataclass
class LabelledSkeleton:
    """A geometric skeleton with its limb labels, as :func:`extract_labelled` chose them.

    Attributes:
        geometric: The skeleton the labels are end nodes of (at the voxel size that labelled them).
        limb_nodes: Limb -> end-node id for all five limbs; the user's picks resolved, the rest labelled.
        proposal: The automatic proposal (``None`` where the user picked all five limbs).
        occupancy: The solid's occupancy still on the device (for skinning), a Warp array.
        tried: (voxel edge [mesh units], end-node count, lowest label confidence or ``None``) of every
            extraction tried, in order.
    """

    geometric: GeometricSkeleton
    limb_nodes: dict[str, int]
    proposal: LimbProposal | None
    occupancy: object
    tried: list[tuple[float, int, float | None]] = field(default_factory=list)


def extract_labelled(
    mesh: Mesh,
    logic: LogicSkeleton | None,
    *,
    limbs: Mapping[str, LimbPick] | str = "auto",
    limb_joints: Mapping[str, str] | None = None,
    threshold: float = DEFAULT_THRESHOLD,
    voxel_size: float = 0.0065,
    voxel_length: float | None = None,
    inside: str = "auto",
    max_voxels: int = 512**3,
    device=None,
    on_stage: StageCallback | None = None,
    on_stage_start: StageStartCallback | None = None,
) -> LabelledSkeleton:
    """Extract the geometric skeleton and label its limbs, on finer grids where the labels are unsure.

    ``rigwarp rig`` and ``rigwarp inspect`` both run this, so they propose the same labels. Where the
    user picked all five limbs the skeleton is extracted once at the size asked for. Otherwise the
    automatic labels (:func:`rigwarp.auto_limbs.propose_limbs`, the user's partial picks fixed) are
    taken at the first voxel size of ``voxel_size`` then :data:`FINER_VOXEL_SHARES` of it at which
    every label reaches ``threshold``, a stricter bar at each finer size (:func:`_attempt_threshold`;
    a size whose skeleton has fewer than five ends or five separate limbs is passed over;
    one whose grid would not fit the memory or ``max_voxels`` ends the search).

    Args:
        mesh: The mesh.
        logic: The logic skeleton to be fitted (its chain proportions steer the labels), or ``None``.
        limbs, limb_joints: As for :func:`rigwarp.fit.fit`.
        threshold: Smallest confidence (0..1) accepted for every automatic label.
        voxel_size, voxel_length, inside, max_voxels, device, on_stage: As for :func:`extract_skeleton`.
        on_stage_start: Called with each extraction stage's name as it starts (every size tried).

    Returns:
        The skeleton, the five limb end nodes and the proposal.

    Raises:
        SkeletonError: If no size gives five ends (with :func:`rigwarp.diagnose.diagnose_ends`' advice),
            or five separate limbs (:class:`rigwarp.auto_limbs.TooFewLimbsError`).
        LimbLabelError: If no size gives confident labels (the most confident proposal, its message
            naming the sizes tried), or the ends do not look like a human body.
        InputError: As for :func:`extract_skeleton` and :func:`rigwarp.limb_picks.resolve_limb_nodes`.
    """
    picked = not isinstance(limbs, str) and set(limbs) >= set(LIMBS)
    if isinstance(limbs, str) and limbs != "auto":
        raise InputError(f"limbs must be 'auto' or a mapping of limb picks, got {limbs!r}")
    fixed = None if isinstance(limbs, str) else dict(limbs)
    base = resolve_voxel_length(mesh, voxel_size=voxel_size, voxel_length=voxel_length)
    lengths = [base] if picked else [base, *(share * base for share in FINER_VOXEL_SHARES)]
    tried: list[tuple[float, int, float | None]] = []
    first = best = None
    unlabelled: TooFewLimbsError | None = None
    proposals: list[LimbProposal] = []
    surface: SurfaceDistance | None = None  # built once, at the first labelling
    for attempt, length in enumerate(lengths):
        try:
            geometric, occupancy = extract_skeleton_device(
                mesh, voxel_size, length, inside, max_voxels, device, on_stage, on_stage_start
            )
        except InputError:
            if attempt == 0:
                raise
            break  # a finer grid than the memory or max_voxels allows: keep what the coarser ones gave
        first = first or (geometric, occupancy)
        if len(geometric.end_nodes) < len(LIMBS):
            tried.append((length, len(geometric.end_nodes), None))
            continue
        surface = surface or SurfaceDistance(mesh)
        if picked:
            nodes = resolve_limb_nodes(geometric, limbs)
            check = propose_limbs(geometric, logic=logic, fixed=nodes, limb_joints=limb_joints, surface=surface)
            if not check.looks_human:  # the user's choice stands, but say what it rigs
                warnings.warn(
                    "the picked limbs do not form a human body: " + not_human_message(check).split(": ", 1)[1],
                    stacklevel=2,
                )
            return LabelledSkeleton(geometric, nodes, None, occupancy, tried)
        try:
            proposal = propose_limbs(geometric, logic=logic, fixed=fixed, limb_joints=limb_joints, surface=surface)
        except TooFewLimbsError as error:  # a finer grid may part the limbs that touch here
            unlabelled = unlabelled or error
            tried.append((length, len(geometric.end_nodes), None))
            continue
        low = min(proposal.confidence.values())
        tried.append((length, len(geometric.end_nodes), low))
        proposals.append(proposal)
        bar = _attempt_threshold(threshold, attempt)
        if proposal.confident(bar):
            return LabelledSkeleton(geometric, dict(proposal.labels), proposal, occupancy, tried)
        if best is None or low > min(best[2].confidence.values()):
            best = (geometric, occupancy, proposal, bar)
    if best is None:
        check_usable_ends(mesh, first[0], device=device)  # raises with the ends diagnosis
        raise unlabelled  # five ends or more, but no grid separates five limbs
    geometric, _, proposal, best_threshold = best
    if all(not p.looks_human for p in proposals):  # no size shows a human body plan
        error = NotHumanError(not_human_message(min(proposals, key=lambda p: p.body_energy)), proposal)
    else:
        sizes = ", ".join(
            f"{length:.4g} ({ends} ends"
            + (f", lowest {low:.2f} of {_attempt_threshold(threshold, k):.2f} needed)" if low is not None else ")")
            for k, (length, ends, low) in enumerate(tried)
        )
        error = LimbLabelError(
            low_confidence_message(geometric, proposal, best_threshold) + f"; voxel edges tried: {sizes}", proposal
        )
    error.geometric = geometric  # the skeleton the proposal labels, for `rigwarp inspect`
    raise error


@dataclass
class RigResult:
    """Everything :func:`rig_to_usd` made: the rig, its weights and motion, stage times [s], and the
    automatic limb proposal it rigged with (``None`` where the user picked all five limbs)."""

    mesh: Mesh
    rig: Rig
    joint_indices: np.ndarray
    joint_weights: np.ndarray
    animation: JointAnimation | None
    path: Path | None
    timings: dict[str, float] = field(default_factory=dict)
    proposal: LimbProposal | None = None


def rig(
    mesh: Mesh | str | os.PathLike,
    skeleton: LogicSkeleton | str | os.PathLike,
    *,
    limbs: Mapping[str, LimbPick] | str = "auto",
    limb_joints: Mapping[str, str] | None = None,
    joint_placement: str = "refined",
    hands: bool = True,
    skeleton_up: str | None = None,
    voxel_size: float = 0.0065,
    voxel_length: float | None = None,
    max_voxels: int = 512**3,
    device=None,
) -> Rig:
    """Fit a logic skeleton into a mesh in one call (extraction then :func:`rigwarp.fit.fit`).

    Args:
        mesh: A :class:`Mesh` or a mesh file.
        skeleton: A :class:`LogicSkeleton` or a BVH / USD file.
        limbs: End-node id or point [mesh units] for head, left_hand, right_hand, left_foot,
            right_foot; ``"auto"`` (or a partial mapping) labels the missing ones automatically.
        limb_joints: Logic joint names overriding the automatic limb tags.
        joint_placement: ``"refined"`` (default), ``"arclength"`` or ``"paper"``; see :func:`rigwarp.fit.fit`.
        hands: Refit the fingers on a finer grid around each hand (:mod:`rigwarp.hands`); ``False``
            carries them with the hand.
        skeleton_up: ``"Y"`` or ``"Z"``: the skeleton file's up axis; ``None`` detects it (see
            :func:`rigwarp.skeleton_io.load_skeleton`). The skeleton is then turned to the mesh's up axis.
        voxel_size, voxel_length, max_voxels, device: As for :func:`extract_skeleton`.
    """
    mesh = as_mesh(mesh)
    logic = _as_logic(skeleton, skeleton_up, mesh)
    grid = dict(voxel_size=voxel_size, voxel_length=voxel_length, max_voxels=max_voxels, device=device)
    return _fit_labelled(mesh, logic, StageTimer(None), limbs, limb_joints, joint_placement, grid, hands)[1]


def _fit_labelled(
    mesh, logic, stages, limbs, limb_joints, joint_placement, grid, hands=True
) -> tuple[LabelledSkeleton, Rig]:
    """:func:`extract_labelled` then :func:`rigwarp.fit.fit`, timed into ``stages`` (``label``, ``fit``)."""
    start = time.perf_counter()
    labelled = extract_labelled(
        mesh,
        logic,
        limbs=limbs,
        limb_joints=limb_joints,
        on_stage=stages.on_stage,
        on_stage_start=stages.on_start,
        **grid,
    )
    geometric = labelled.geometric
    stages.timings.update({k: v for k, v in geometric.timings.items() if k in ("voxelize", "thin", "tree")})
    # Extractions at finer sizes and the labelling, beyond the chosen extraction's own stages.
    stages.timings["label"] = time.perf_counter() - start - sum(geometric.timings.values())
    fitted = stages.run(
        "fit",
        fit,
        logic,
        geometric,
        limbs=labelled.limb_nodes,
        limb_joints=limb_joints,
        joint_placement=joint_placement,
        mesh=mesh,
        hands=hands,
    )
    return labelled, fitted


# rig's keywords again, on purpose: rig_to_usd is rig plus skinning, motion and writing.
def rig_to_usd(
    mesh: Mesh | str | os.PathLike,
    skeleton: LogicSkeleton | str | os.PathLike,
    output: str | os.PathLike | None,
    *,
    limbs: Mapping[str, LimbPick] | str = "auto",
    limb_joints: Mapping[str, str] | None = None,
    joint_placement: str = "refined",
    hands: bool = True,
    skeleton_up: str | None = None,
    voxel_size: float = 0.0065,
    voxel_length: float | None = None,
    max_voxels: int = 512**3,
    influences: int = 4,
    frame_range: tuple[int, int] | None = None,
    stride: int = 1,
    animate: bool = True,
    debug_layer: bool = False,
    device=None,
    on_stage: StageCallback | None = None,
    on_stage_start: StageStartCallback | None = None,
    skinning_method: str = "classicLinear",
) -> RigResult:
    """The whole ``rigwarp rig`` job: extract, fit, skin, retarget and write UsdSkel.

    Args:
        output: ``.usda`` / ``.usdc`` / ``.usd`` (UsdSkel) or ``.glb`` / ``.gltf`` (glTF 2.0, derived
            from the same rig, weights and motion) path, or ``None`` to skip writing.
        influences: Joints per vertex in the skin weights.
        frame_range, stride: Which source frames to retarget (see :func:`rigwarp.retarget.retarget_motion`).
        animate: Retarget and write the file's motion where it has one.
        debug_layer: Also write the geometric skeleton's inspection prims.
        on_stage: Called with (stage name, seconds) after each stage: ``load``, ``load skeleton``,
            ``voxelize``, ``thin``, ``tree`` (once per voxel size tried), ``fit``, ``skin``,
            ``retarget`` (where there is motion) and ``write`` (where there is an output), in that order.
        on_stage_start: Called with the stage name as each of those stages starts, so a caller can
            show progress on a long one (the CLI prints a line for a stage running over 2 s). Nothing
            is reported without these callbacks.
        skinning_method: ``"classicLinear"`` or ``"dualQuaternion"``, written as the USD file's
            ``skel:skinningMethod`` (:func:`rigwarp.usdskel.write_usd`); glTF has linear blend
            skinning only, so a glTF output warns and stays linear.
        Other arguments: as for :func:`rig`.
    """
    if output is not None:  # a bad output path fails before the work, not after it
        check_output_path(output, USD_SUFFIXES + GLTF_SUFFIXES, "a rigged asset")
    if skinning_method not in SKINNING_METHODS:
        raise InputError(f"skinning method must be one of {', '.join(SKINNING_METHODS)}, got {skinning_method!r}")
    stages = StageTimer(on_stage, on_stage_start)
    mesh = stages.run("load", as_mesh, mesh)
    logic = stages.run("load skeleton", _as_logic, skeleton, skeleton_up, mesh)
    grid = dict(voxel_size=voxel_size, voxel_length=voxel_length, max_voxels=max_voxels, device=device)
    labelled, fitted = _fit_labelled(mesh, logic, stages, limbs, limb_joints, joint_placement, grid, hands)
    geometric, occupancy = labelled.geometric, labelled.occupancy
    indices, weights = stages.run(
        "skin",
        skin_weights,
        fitted,
        mesh,
        geometric.solid,
        influences=influences,
        occupancy_device=occupancy,
        device=device,
    )
    animation = None
    if animate and logic.motion is not None and logic.motion.frame_count > 0:
        animation = stages.run(
            "retarget", retarget_motion, fitted, frame_range=frame_range, stride=stride, up_axis=mesh.up_axis
        )
    path = None
    if output is not None:
        metadata = {
            "rigwarp:version": __version__,
            "rigwarp:skinning": SKINNING_METHOD,
            "rigwarp:voxelLength": float(geometric.voxel_length),
            "rigwarp:skeletonSource": str(logic.source),
            "rigwarp:limbNodes": {k: int(v) for k, v in fitted.limb_nodes.items()},
            "rigwarp:hipNode": int(fitted.hip_node),
        }
        if Path(output).suffix.lower() in GLTF_SUFFIXES:
            if skinning_method != "classicLinear":
                warnings.warn("glTF has no dual-quaternion skinning; the file uses linear blend skinning", stacklevel=2)
            path = stages.run(
                "write",
                write_gltf,
                output,
                fitted,
                mesh,
                weights=(indices, weights),
                animation=animation,
                metadata=metadata,
            )
        else:
            path = stages.run(
                "write",
                write_usd,
                output,
                fitted,
                mesh,
                weights=(indices, weights),
                animation=animation,
                debug=debug_layer,
                metadata=metadata,
                skinning_method=skinning_method,
            )
    return RigResult(mesh, fitted, indices, weights, animation, path, stages.timings, labelled.proposal)
