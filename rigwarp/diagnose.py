"""Diagnosis of a good mesh that still fails for too few usable limb ends (glue above the stages).

Too few ends: at a coarse voxel size, arms held close to the body fuse with it and thin limbs
vanish, so the geometric skeleton has fewer than five end nodes (head, two hands, two feet).
:func:`suggest_voxel_size` re-extracts the skeleton at smaller voxel sizes until one separates
five usable ends (ones the automatic limb labelling can assign), and :func:`diagnose_ends` compares
that skeleton with the failing one to say which limbs seem missing. :func:`check_usable_ends` turns
the diagnosis into a :class:`~rigwarp.errors.SkeletonError` whose message says all of it.

The other way, too little memory, is planned before anything is allocated, in :mod:`rigwarp.memory`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import warp as wp

from .auto_limbs import propose_limbs
from .device import resolve_device
from .errors import InputError, SkeletonError
from .extract import extract_skeleton
from .limb_tags import LIMBS
from .memory import MEMORY_HEADROOM, available_memory_bytes, estimate_pipeline_bytes, plan_grid, resolve_voxel_length
from .types import GeometricSkeleton, Mesh

__all__ = [
    "EndsDiagnosis",
    "VoxelSuggestion",
    "VoxelTrial",
    "check_usable_ends",
    "diagnose_ends",
    "suggest_voxel_size",
]

# Voxel edges tried by suggest_voxel_size, as multiples of the failing one.
_SUGGEST_FACTORS = (0.75, 0.56, 0.42, 0.32, 0.24, 0.18)
# A coarse end within this share of the model's size (or this many coarse voxels, if more) of a limb
# end of the finer skeleton is that limb: coarse curves stop a voxel or two short of the tips.
_SAME_END_SHARE = 0.08
_SAME_END_VOXELS = 2.5


# --------------------------------------------------------------------------------------------------
# Too few ends
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class VoxelTrial:
    """One extraction tried by :func:`suggest_voxel_size`.

    Attributes:
        voxel_size: Voxel edge as a fraction of the mesh's extent.
        voxel_length [mesh units]: The same edge, absolute.
        end_count: End nodes of the skeleton extracted at that size (-1 where it was not run).
        usable: Whether five limbs could be labelled among the ends.
        seconds [s]: Wall time of the extraction and labelling.
        note: Why it was not usable (or not run), for messages.
    """

    voxel_size: float
    voxel_length: float
    end_count: int
    usable: bool
    seconds: float
    note: str = ""


@dataclass
class VoxelSuggestion:
    """What :func:`suggest_voxel_size` found.

    Attributes:
        voxel_size: The largest tried relative size that separates five usable ends, or ``None``.
        voxel_length [mesh units]: The same, absolute, or ``None``.
        trials: Every size tried, in order (largest first).
        skeleton: The geometric skeleton at ``voxel_size`` (``None`` where none worked).
        labels: Limb -> end node of ``skeleton``, from the automatic labelling.
    """

    voxel_size: float | None
    voxel_length: float | None
    trials: list[VoxelTrial] = field(default_factory=list)
    skeleton: GeometricSkeleton | None = None
    labels: dict[str, int] = field(default_factory=dict)


@dataclass
class EndsDiagnosis:
    """Why a skeleton has too few usable ends, and what to do.

    Attributes:
        end_count: End nodes of the failing skeleton.
        found: Limb -> end node of the failing skeleton that seems to be that limb.
        missing: Limbs with no end node in the failing skeleton, in :data:`~rigwarp.limb_tags.LIMBS` order.
        suggestion: The smaller voxel sizes tried.
        message: One paragraph saying all of the above.
    """

    end_count: int
    found: dict[str, int]
    missing: list[str]
    suggestion: VoxelSuggestion
    message: str


def suggest_voxel_size(
    mesh: Mesh,
    geometric: GeometricSkeleton | None = None,
    *,
    voxel_size: float = 0.0065,
    voxel_length: float | None = None,
    factors: tuple[float, ...] = _SUGGEST_FACTORS,
    max_voxels: int = 512**3,
    time_budget: float = 120.0,
    device: wp.DeviceLike = None,
) -> VoxelSuggestion:
    """Try smaller voxel sizes until one separates five usable limb ends.

    A size is usable when its skeleton has at least five end nodes and
    :func:`rigwarp.auto_limbs.propose_limbs` can assign head, hands and feet among them. Sizes
    are tried from the largest down; grids over ``max_voxels`` or the free memory are skipped
    (recorded with a note), and trying stops once ``time_budget`` is spent.

    Args:
        mesh: The mesh.
        geometric: The failing skeleton; its voxel edge is the starting size (else the size from
            ``voxel_size`` / ``voxel_length``).
        voxel_size, voxel_length: The failing size when ``geometric`` is not given.
        factors: Voxel edges to try, as multiples of the starting edge, each in (0, 1).
        max_voxels: Largest grid tried.
        time_budget [s]: Stop trying after this much wall time (the running trial finishes).
        device: Warp device.

    Returns:
        The suggestion; ``voxel_size`` is ``None`` where no size worked.

    Raises:
        InputError: If a factor is not in (0, 1) or the starting size is invalid.
    """
    if not factors or any(not (0.0 < float(f) < 1.0) for f in factors):
        raise InputError(f"factors must be numbers in (0, 1), got {factors!r}")
    device = resolve_device(device)
    start = (
        float(geometric.voxel_length)
        if geometric is not None
        else resolve_voxel_length(mesh, voxel_size=voxel_size, voxel_length=voxel_length)
    )
    extent = mesh.extent
    free = available_memory_bytes(device)
    suggestion = VoxelSuggestion(None, None)
    began = time.perf_counter()
    for factor in sorted((float(f) for f in factors), reverse=True):
        length = start * factor
        relative = length / extent
        if time.perf_counter() - began > time_budget:
            suggestion.trials.append(VoxelTrial(relative, length, -1, False, 0.0, "not tried: time budget spent"))
            continue
        shape, _ = plan_grid(mesh, voxel_length=length)
        voxels = int(np.prod(shape, dtype=np.int64))
        need = estimate_pipeline_bytes(shape, device=device)
        if voxels > max_voxels or (free is not None and need > MEMORY_HEADROOM * free):
            note = f"not tried: {shape[0]}x{shape[1]}x{shape[2]} grid too large"
            suggestion.trials.append(VoxelTrial(relative, length, -1, False, 0.0, note))
            continue
        t0 = time.perf_counter()
        try:
            skeleton = extract_skeleton(mesh, voxel_length=length, max_voxels=max_voxels, device=device)
        except (InputError, SkeletonError) as exc:
            suggestion.trials.append(VoxelTrial(relative, length, -1, False, time.perf_counter() - t0, str(exc)))
            continue
        end_count = len(skeleton.end_nodes)
        labels, note = {}, ""
        if end_count >= len(LIMBS):
            try:
                labels = dict(propose_limbs(skeleton).labels)
            except SkeletonError as exc:
                note = str(exc)
        else:
            note = f"{end_count} end nodes"
        usable = bool(labels)
        suggestion.trials.append(VoxelTrial(relative, length, end_count, usable, time.perf_counter() - t0, note))
        if usable:
            suggestion.voxel_size, suggestion.voxel_length = relative, length
            suggestion.skeleton, suggestion.labels = skeleton, labels
            break
    return suggestion


def diagnose_ends(
    mesh: Mesh,
    geometric: GeometricSkeleton,
    *,
    suggestion: VoxelSuggestion | None = None,
    device: wp.DeviceLike = None,
    **suggest_options,
) -> EndsDiagnosis:
    """Say which limbs seem missing from ``geometric`` and which voxel size separates them.

    With a finer skeleton that works (from ``suggestion``, else from running
    :func:`suggest_voxel_size` with ``suggest_options``), a limb is *found* where an end of
    ``geometric`` lies within :data:`_SAME_END_SHARE` of the model's size (or
    :data:`_SAME_END_VOXELS` of its voxel edges, if more) of that limb's end in the finer skeleton,
    else *missing*. Without one, ends are guessed by height along the mesh's up
    axis (the highest is the head, those in the lowest fifth feet, the others hands).

    Args:
        mesh: The mesh.
        geometric: Its failing skeleton.
        suggestion: A :func:`suggest_voxel_size` result to reuse.
        device: Warp device for the trials.
        suggest_options: Passed to :func:`suggest_voxel_size`.

    Returns:
        The diagnosis; its ``message`` is ready to show.
    """
    if suggestion is None:
        suggestion = suggest_voxel_size(mesh, geometric, device=device, **suggest_options)
    ends = geometric.end_nodes
    size = max(mesh.extent, 1e-12)
    found: dict[str, int] = {}
    if suggestion.skeleton is not None and suggestion.labels and len(ends):
        taken: set[int] = set()
        for tag in LIMBS:
            target = suggestion.skeleton.positions[suggestion.labels[tag]]
            distance = np.linalg.norm(geometric.positions[ends] - target, axis=1)
            distance[[i for i, n in enumerate(ends) if int(n) in taken]] = np.inf
            best = int(np.argmin(distance))
            if distance[best] <= max(_SAME_END_SHARE * size, _SAME_END_VOXELS * float(geometric.voxel_length)):
                found[tag] = int(ends[best])
                taken.add(int(ends[best]))
        basis = f"compared with the skeleton at voxel size {suggestion.voxel_size:.4g}"
    else:
        found = _guess_by_height(mesh, geometric)
        basis = "guessed from the ends' heights"
    missing = [tag for tag in LIMBS if tag not in found]
    message = _ends_message(geometric, found, missing, suggestion, basis)
    return EndsDiagnosis(len(ends), found, missing, suggestion, message)


def check_usable_ends(
    mesh: Mesh, geometric: GeometricSkeleton, *, device: wp.DeviceLike = None, **suggest_options
) -> None:
    """Raise a :class:`SkeletonError` with :func:`diagnose_ends`'s message where ``geometric`` has < 5 ends.

    Costs nothing for a skeleton with five or more ends; otherwise it runs the smaller voxel
    sizes (see :func:`suggest_voxel_size`).
    """
    if len(geometric.end_nodes) >= len(LIMBS):
        return
    raise SkeletonError(diagnose_ends(mesh, geometric, device=device, **suggest_options).message)


def _guess_by_height(mesh: Mesh, geometric: GeometricSkeleton) -> dict[str, int]:
    ends = geometric.end_nodes
    if not len(ends):
        return {}
    axis = 2 if str(mesh.up_axis).upper() == "Z" else 1
    lo, hi = mesh.bounds[:, axis]
    height = (geometric.positions[ends, axis] - lo) / max(hi - lo, 1e-12)
    order = np.argsort(-height)
    found: dict[str, int] = {}
    feet = [i for i in order[::-1] if height[i] < 0.2][:2]
    rest = [i for i in order if i not in feet]
    if rest:
        found["head"] = int(ends[rest[0]])
    for tag, i in zip(("left_hand", "right_hand"), rest[1:3], strict=False):
        found[tag] = int(ends[i])
    for tag, i in zip(("left_foot", "right_foot"), feet, strict=False):
        found[tag] = int(ends[i])
    return found


def _ends_message(
    geometric: GeometricSkeleton,
    found: dict[str, int],
    missing: list[str],
    suggestion: VoxelSuggestion,
    basis: str,
) -> str:
    ends = geometric.end_nodes
    voxel_edge = float(geometric.voxel_length)
    have = ", ".join(f"{tag}=end {node}" for tag, node in found.items()) or "none of the limbs"
    pairs = {"hands": ("left_hand", "right_hand"), "feet": ("left_foot", "right_foot")}
    lost = list(missing)
    for word, (a, b) in pairs.items():
        if a in lost and b in lost:
            lost = [t for t in lost if t not in (a, b)] + [f"both {word}"]
    parts = [
        f"the geometric skeleton has {len(ends)} end node(s) at a voxel edge of {voxel_edge:.4g} mesh units; "
        f"a body needs five (head, two hands, two feet)."
    ]
    if missing:
        parts.append(
            f"Missing, it seems ({basis}): {', '.join(lost)}; found {have}. "
            "Arms or legs held against the body fuse with it at this size, and thin limbs vanish."
        )
    tried = "; ".join(
        f"{t.voxel_size:.4g} -> {t.end_count} ends" + (" (usable)" if t.usable else "")
        if t.end_count >= 0
        else f"{t.voxel_size:.4g} {t.note}"
        for t in suggestion.trials
    )
    if suggestion.voxel_size is not None:
        labels = " ".join(f"{tag}={node}" for tag, node in suggestion.labels.items())
        parts.append(
            f"Tried smaller voxel sizes ({tried}): --voxel-size {suggestion.voxel_size:.4g} separates five limbs "
            f"(automatic labels there: {labels}); rerun with it."
        )
    elif suggestion.trials:
        parts.append(
            f"Tried smaller voxel sizes ({tried}) and none separated five limbs: check that the mesh is one "
            "closed body with its limbs apart (`rigwarp inspect MESH --preview p.png`), or pose it so they are."
        )
    return " ".join(parts)
