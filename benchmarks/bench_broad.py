"""Broad benchmark: every rigged human of ``../shared/data`` in every kind of pose (issue 24).

Usage::

    python -m benchmarks.bench_broad --seed 1 --quick --no-write        # a few cases, to debug
    python -m benchmarks.bench_broad --seed 1 --jobs 2 --cache ../cache-broad   # full set, writes
        # BENCHMARKS.md section "broad" and benchmarks/results/broad_cases.csv
    python -m benchmarks.bench_broad --seed 1 --cache DIR --pickers auto --skeletons own \
        --placements refined --characters makehuman witch --no-write     # iterate on auto_limbs.py

From a script (posing and extraction come from the cache after the first run)::

    from benchmarks.bench_broad import load_cases, evaluate, summarize
    cases = load_cases(1, cache="../cache-broad")
    rows = evaluate(cases, pickers=("auto",), skeletons=("own",), placements=("refined",))
    print(summarize(rows))

Cases: every character of :data:`groundtruth.characters.ALL_CHARACTERS` (as it ships) in the rest
pose, the hard poses of :data:`groundtruth.posing.HARD_POSES` and frames of every BVH of
:data:`groundtruth.posing.ALL_BVH_FILES`, drawn with ``--seed`` (named in the report; change it between
runs). No case is rejected: a case whose overlapping volume exceeds
:data:`groundtruth.posing.OVERLAP_LIMIT` is its own pose class, ``self-contact``. Each case's
geometric skeleton is extracted once (:func:`rigwarp.pipeline.extract_skeleton`, default 0.65%), then
fitted with every limb picker x skeleton x placement:

* pickers: ``auto`` (rig's labelled extraction, :func:`rigwarp.pipeline.extract_labelled`, then
  ``fit``: the user's path; a stop is "not rigged"), ``tips`` (the true tips - top of the head,
  longest fingertip, toe tip - passed as point picks, as a user clicking them) and ``ends``
  (ORACLE: the true end node of each limb by id, which no user knows);
* skeletons: ``own`` (the character's joints, :func:`groundtruth.posing.character_logic_skeleton`),
  ``cmu`` (``bvh/cmu/01_01.bvh``), ``mocapbank`` (``bvh/misc/test_mocapbank.bvh``);
* placements: every ``joint_placement`` that :func:`rigwarp.fit.fit` accepts (read from its code).

A label is right when its end node lies in that limb's body part (:func:`groundtruth.judging.end_body_parts`).
Joint errors are distances to the true major joints in % of the standing height; a joint is outside
when :func:`groundtruth.judging.outside_solid` says so (more than one voxel from the solid).
"""

from __future__ import annotations

import argparse
import csv
import os
import pickle
import re
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from groundtruth.characters import ALL_CHARACTERS, MAJOR_JOINT_TAGS, Character, default_data_dir, major_joints
from groundtruth.judging import end_body_parts, outside_solid, true_end_nodes
from groundtruth.posing import (
    ALL_BVH_FILES,
    HARD_POSES,
    OVERLAP_LIMIT,
    POSE_CLASSES,
    PosedCase,
    character_logic_skeleton,
    generate_character_cases,
    overlap_ratio,
    pose_class,
    sample_bvh_frames,
)

__all__ = [
    "PICKERS",
    "SKELETONS",
    "BroadCase",
    "evaluate",
    "load_cases",
    "main",
    "placements",
    "summarize",
]

PICKERS = ("auto", "tips", "ends")
"""Limb pickers; ``ends`` is an ORACLE (true end nodes by id)."""
SKELETONS = {"own": None, "cmu": "bvh/cmu/01_01.bvh", "mocapbank": "bvh/misc/test_mocapbank.bvh"}
"""Logic skeletons: label -> BVH under the data folder (``own``: the character's own joints)."""
CONFIDENT = 0.8
"""A wrong label at or above this confidence counts as "wrong and confident" (issue 24's target: none)."""
QUICK_CHARACTERS = ("makehuman", "spacesuit", "m2m-kenney-zombie")
QUICK_POSES = ("rest", "arms_overhead")
QUICK_BVH = {"01_01": 1, "60_10_salsa": 1}
RESULTS_CSV = Path(__file__).resolve().parent / "results" / "broad_cases.csv"
_CACHE_VERSION = 1


def placements() -> tuple[str, ...]:
    """Every ``joint_placement`` that :func:`rigwarp.fit.fit` accepts (:data:`rigwarp.fit.JOINT_PLACEMENTS`)."""
    from rigwarp.fit import JOINT_PLACEMENTS

    return tuple(JOINT_PLACEMENTS)


@dataclass
class BroadCase:
    """A posed case with its extraction, as cached.

    Attributes:
        label: Character label (a key of :data:`ALL_CHARACTERS`).
        posed: The posed case (mesh, true joints, tips); its ``geometric`` holds the extraction.
        pose_class: One of :data:`groundtruth.posing.POSE_CLASSES`.
        extract_seconds: Wall time of the extraction.
    """

    label: str
    posed: PosedCase
    pose_class: str
    extract_seconds: float

    @property
    def name(self) -> str:
        return self.posed.name


@dataclass
class Row:
    """One case fitted with one picker x skeleton x placement (see :func:`evaluate`)."""

    case: str
    character: str
    pose: str
    pose_class: str
    overlap: float
    picker: str
    skeleton: str
    placement: str
    rigged: bool
    reason: str = ""
    labels_right: bool = False
    wrong_confident: int = 0
    errors: dict[str, float] = field(default_factory=dict)
    major_outside: int = 0
    joints_outside: int = 0
    extract_seconds: float = 0.0
    fit_seconds: float = 0.0
    label_seconds: float = 0.0
    voxel_length: float = float("nan")

    @property
    def mean_error(self) -> float:
        return float(np.mean(list(self.errors.values()))) if self.errors else float("nan")


# --------------------------------------------------------------------------------------------------
# Cases
# --------------------------------------------------------------------------------------------------


def _device() -> str:
    """The Warp device extraction runs on (``--device``; spawned workers read it from the environment)."""
    return os.environ.get("RIGWARP_BENCH_DEVICE", "cpu")


def _case_file(cache: Path, seed: int, label: str, pose: str) -> Path:
    return cache / f"v{_CACHE_VERSION}-seed{seed}" / label / f"{pose}.pkl"


class _CaseUnpickler(pickle.Unpickler):
    """Reads cache files written by ``python -m benchmarks.bench_broad`` (classes under ``__main__``)."""

    def find_class(self, module, name):
        if module in ("__main__", "__mp_main__") and name in ("BroadCase", "Row"):
            return globals()[name]
        return super().find_class(module, name)


def _character_cases(label: str, seed: int, quick: bool, cache: str | None, data_dir: str | None) -> list[BroadCase]:
    """Pose, extract and classify one character's cases (from the cache where present)."""
    from rigwarp.pipeline import extract_skeleton

    character = ALL_CHARACTERS[label](data_dir)
    files = {k: (v[0], v[1], QUICK_BVH.get(k, 0) if quick else v[2]) for k, v in ALL_BVH_FILES.items()}
    motions = sample_bvh_frames(seed, files=files, data_dir=data_dir)
    poses = QUICK_POSES if quick else ("rest", *(spec.name for spec in HARD_POSES))
    posed = generate_character_cases(character, motions, poses=poses, label=label)
    out = []
    rest_ratio = None
    with warnings.catch_warnings():
        # Multi-part characters have holes: the winding-number warning would repeat for every case.
        warnings.simplefilter("ignore", UserWarning)
        for case in posed:
            path = _case_file(Path(cache), seed, label, case.pose) if cache else None
            if path is not None and path.is_file():
                with open(path, "rb") as handle:
                    stored = _CaseUnpickler(handle).load()
                stored.posed.character = character
                out.append(stored)
                continue
            if rest_ratio is None:
                rest = extract_skeleton(character.mesh, device=_device())
                rest_ratio = overlap_ratio(character.mesh, rest)
            start = time.perf_counter()
            case.geometric = extract_skeleton(case.mesh, device=_device())
            seconds = time.perf_counter() - start
            case.overlap = overlap_ratio(case.mesh, case.geometric, rest_ratio)
            item = BroadCase(label, case, pose_class(case.pose, case.overlap), seconds)
            if path is not None:
                path.parent.mkdir(parents=True, exist_ok=True)
                item.posed.character = None  # the character is reloaded, not stored once per case
                with open(path.with_suffix(".tmp"), "wb") as handle:
                    pickle.dump(item, handle, protocol=pickle.HIGHEST_PROTOCOL)
                os.replace(path.with_suffix(".tmp"), path)
                item.posed.character = character
            out.append(item)
    return out


def load_cases(
    seed: int,
    *,
    cache: str | os.PathLike | None = None,
    quick: bool = False,
    characters: Sequence[str] | None = None,
    data_dir: str | os.PathLike | None = None,
) -> list[BroadCase]:
    """Every posed, extracted case of the broad benchmark (in memory: a few hundred MB for the full set).

    Args:
        seed: Seed of the BVH frame sampling.
        cache: Folder keeping each case (posed mesh, truth, geometric skeleton) between runs.
        quick: A few characters and poses only.
        characters: Labels of :data:`ALL_CHARACTERS` (default: all, or the quick set).
        data_dir: The shared data folder.

    Raises:
        ValueError: If a character label is unknown.
    """
    labels = _labels(characters, quick)
    data = None if data_dir is None else str(data_dir)
    return [
        c for label in labels for c in _character_cases(label, seed, quick, None if cache is None else str(cache), data)
    ]


def _labels(characters: Sequence[str] | None, quick: bool) -> list[str]:
    labels = list(characters) if characters else list(QUICK_CHARACTERS if quick else ALL_CHARACTERS)
    unknown = [c for c in labels if c not in ALL_CHARACTERS]
    if unknown:
        raise ValueError(f"unknown character(s) {unknown}; use {', '.join(ALL_CHARACTERS)}")
    return labels


# --------------------------------------------------------------------------------------------------
# Evaluation
# --------------------------------------------------------------------------------------------------


def _skeletons(labels: Sequence[str], data_dir: str | None):
    from benchmarks.bench_accuracy import foreign_major_joints
    from rigwarp.skeleton_io import read_bvh

    data = Path(data_dir) if data_dir is not None else default_data_dir()
    out = {}
    for label in labels:
        if label == "own":
            continue
        if label not in SKELETONS:
            raise ValueError(f"unknown skeleton {label!r}; use {', '.join(SKELETONS)}")
        logic = read_bvh(data / SKELETONS[label])
        out[label] = (logic, foreign_major_joints(logic, label), None)
    return out


def _ancestors(parents: np.ndarray, joint: int) -> list[int]:
    chain = [int(joint)]
    while parents[chain[-1]] >= 0:
        chain.append(int(parents[chain[-1]]))
    return chain


def _own_skeleton(character: Character):
    """The character's own logic skeleton, its major joints and the limb joints ``fit`` needs.

    The ``hips`` limb joint is where the legs and the spine part (the lowest common ancestor of both
    upper legs and the spine joint): the hips joint itself, except in Quaternius' modular rigs, whose
    legs hang off ``Body``, the parent of ``Hips``.
    """
    logic = character_logic_skeleton(character)
    major = major_joints(character)
    names = character.joint_names
    common = set(_ancestors(character.parents, major["spine"]))
    for tag in ("left_upper_leg", "right_upper_leg"):
        common &= set(_ancestors(character.parents, major[tag]))
    hips = max(common)  # parents come before children: the deepest common ancestor has the largest index
    limb_joints = {"hips": names[hips], "head": names[major["head"]]}
    for side in ("left", "right"):
        limb_joints[f"{side}_hand"] = names[major[f"{side}_wrist"]]
        limb_joints[f"{side}_foot"] = names[major[f"{side}_ankle"]]
    return logic, major, limb_joints


def evaluate(
    cases: Sequence[BroadCase],
    *,
    pickers: Sequence[str] = PICKERS,
    skeletons: Sequence[str] = tuple(SKELETONS),
    placements: Sequence[str] | None = None,
    data_dir: str | os.PathLike | None = None,
) -> list[Row]:
    """Fit every case with every picker x skeleton x placement; one :class:`Row` each.

    Args:
        cases: From :func:`load_cases`.
        pickers: Of :data:`PICKERS`.
        skeletons: Of :data:`SKELETONS`.
        placements: ``joint_placement`` values (default: every one ``fit`` accepts, :func:`placements`).
        data_dir: The shared data folder (for the foreign skeletons).
    """
    from rigwarp.auto_limbs import LimbLabelError
    from rigwarp.errors import RigwarpError
    from rigwarp.fit import fit
    from rigwarp.limb_tags import LIMBS

    bad = [p for p in pickers if p not in PICKERS]
    if bad:
        raise ValueError(f"unknown picker(s) {bad}; use {', '.join(PICKERS)}")
    chosen_placements = tuple(placements) if placements else globals()["placements"]()
    foreign = _skeletons(skeletons, None if data_dir is None else str(data_dir))
    own_cache: dict[str, tuple] = {}
    rows = []
    for item in cases:
        case, geometric = item.posed, item.posed.geometric
        character = case.character
        parts = end_body_parts(character, case.mesh, geometric)
        oracle = true_end_nodes(parts, geometric, case.extremities)
        truth_major = major_joints(character)
        for skeleton in skeletons:
            if skeleton == "own":
                if item.label not in own_cache:
                    own_cache[item.label] = _own_skeleton(character)
                logic, logic_major, limb_joints = own_cache[item.label]
            else:
                logic, logic_major, limb_joints = foreign[skeleton]
            labelled, labelled_seconds = None, 0.0
            for placement in chosen_placements:
                for picker in pickers:
                    row = Row(
                        case.name,
                        item.label,
                        case.pose,
                        item.pose_class,
                        float(case.overlap),
                        picker,
                        skeleton,
                        placement,
                        rigged=False,
                        extract_seconds=item.extract_seconds,
                    )
                    limbs = {"auto": "auto", "tips": dict(case.extremities), "ends": oracle}[picker]
                    start = time.perf_counter()
                    fitted_geometric, fitted_parts = geometric, parts
                    try:
                        if picker == "auto":  # the user's path: rig's labelled extraction (finer grids if unsure)
                            if labelled is None:
                                labelled_start = time.perf_counter()
                                labelled = _labelled(item, logic, limb_joints)
                                labelled_seconds = time.perf_counter() - labelled_start
                            row.label_seconds = labelled_seconds
                            if isinstance(labelled, Exception):
                                raise labelled
                            fitted_geometric = labelled.geometric
                            if fitted_geometric is not geometric:
                                fitted_parts = end_body_parts(character, case.mesh, fitted_geometric)
                            limbs = labelled.limb_nodes
                            row.voxel_length = float(fitted_geometric.voxel_length)
                        # With the mesh, as rig does: the fingers are refitted on the hands' finer grids.
                        rig = fit(
                            logic,
                            fitted_geometric,
                            limbs=limbs,
                            limb_joints=limb_joints,
                            joint_placement=placement,
                            mesh=case.mesh,
                        )
                    except (RigwarpError, NotImplementedError) as exc:
                        row.fit_seconds = time.perf_counter() - start
                        row.reason = str(exc).splitlines()[0][:200]
                        if picker == "auto" and isinstance(exc, LimbLabelError):
                            got, where = getattr(exc, "proposal", None), getattr(exc, "geometric", None)
                            if got is not None:
                                same = where is None or where is geometric
                                judged = parts if same else end_body_parts(character, case.mesh, where)
                                row.wrong_confident = sum(
                                    judged.get(got.labels[t]) != t and got.confidence[t] >= CONFIDENT for t in LIMBS
                                )
                        rows.append(row)
                        continue
                    row.fit_seconds = time.perf_counter() - start
                    row.rigged = True
                    right = {t: fitted_parts.get(rig.limb_nodes[t]) == t for t in LIMBS}
                    row.labels_right = all(right.values())
                    if picker == "auto" and not row.labels_right:
                        proposal = labelled.proposal
                        row.wrong_confident = sum(
                            not right[t]
                            and proposal.labels[t] == rig.limb_nodes[t]
                            and proposal.confidence[t] >= CONFIDENT
                            for t in LIMBS
                        )
                    for tag in MAJOR_JOINT_TAGS:
                        if tag in logic_major:
                            d = np.linalg.norm(rig.positions[logic_major[tag]] - case.joint_positions[truth_major[tag]])
                            row.errors[tag] = float(100.0 * d / case.height)
                    outside = outside_solid(fitted_geometric.solid, rig.positions)
                    row.joints_outside = int(outside.sum())
                    row.major_outside = int(outside[list(logic_major.values())].sum())
                    rows.append(row)
    return rows


def _labelled(item: BroadCase, logic, limb_joints):
    """``rigwarp.pipeline.extract_labelled`` on the case (its cached extraction reused), or the error it raised.

    The extraction at the voxel size asked for comes from the cache; finer sizes, which the labelling
    tries only where it is unsure, are extracted here.
    """
    from rigwarp import pipeline
    from rigwarp.errors import RigwarpError

    cached = item.posed.geometric
    original = pipeline.extract_skeleton_device

    def extract(mesh, voxel_size, voxel_length, *args):
        if voxel_length is not None and abs(voxel_length - cached.voxel_length) <= 1e-9 * voxel_length:
            return cached, None
        return original(mesh, voxel_size, voxel_length, *args)

    pipeline.extract_skeleton_device = extract
    try:
        return pipeline.extract_labelled(item.posed.mesh, logic, limb_joints=limb_joints, device=_device())
    except RigwarpError as exc:
        return exc
    finally:
        pipeline.extract_skeleton_device = original


def _evaluate_character(task) -> tuple[list[Row], int, float]:
    label, seed, quick, cache, data_dir, pickers, skeletons, chosen = task
    start = time.perf_counter()
    cases = _character_cases(label, seed, quick, cache, data_dir)
    rows = evaluate(cases, pickers=pickers, skeletons=skeletons, placements=chosen, data_dir=data_dir)
    return rows, len(cases), time.perf_counter() - start


# --------------------------------------------------------------------------------------------------
# Report
# --------------------------------------------------------------------------------------------------


def _stats(values: Sequence[float]) -> tuple[float, float, float, float]:
    if not len(values):
        return (float("nan"),) * 4
    a = np.asarray(values)
    return float(a.mean()), float(np.median(a)), float(np.percentile(a, 95)), float(a.max())


def _group(rows: Sequence[Row], keys: Sequence[str]) -> list[list]:
    groups: dict[tuple, list[Row]] = {}
    for r in rows:
        groups.setdefault(tuple(getattr(r, k) for k in keys), []).append(r)
    out = []
    for key, members in groups.items():
        n = len(members)
        rigged = [r for r in members if r.rigged]
        errors = [e for r in rigged for e in r.errors.values()]
        mean, median, p95, worst = _stats(errors)
        out.append(
            [
                *key,
                n,
                f"{100 * len(rigged) / n:.0f}%",
                f"{100 * sum(r.labels_right for r in rigged) / n:.0f}%",
                sum(r.wrong_confident for r in members),
                f"{mean:.2f}",
                f"{median:.2f}",
                f"{p95:.2f}",
                f"{worst:.1f}",
                sum(r.major_outside for r in rigged),
                sum(r.joints_outside for r in rigged),
                f"{1000 * np.mean([r.extract_seconds for r in members]):.0f}",
                f"{1000 * np.mean([r.fit_seconds for r in members]):.0f}",
            ]
        )
    return out


_HEADER = [
    "cases",
    "rigged",
    "all 5 labels right",
    f"wrong labels conf >= {CONFIDENT}",
    "mean %",
    "median %",
    "p95 %",
    "max %",
    "major joints outside",
    "joints outside",
    "extract ms",
    "fit ms",
]


def summarize(rows: Sequence[Row], keys: Sequence[str] = ("picker", "skeleton", "placement")) -> str:
    """A markdown table of ``rows`` grouped by ``keys`` (rates over all cases of a group)."""
    from benchmarks.report import markdown_table

    label = {"ends": "ends (ORACLE)"}
    body = _group(rows, keys)
    for row in body:
        for i, k in enumerate(keys):
            if k == "picker":
                row[i] = label.get(row[i], row[i])
    return markdown_table([*keys, *_HEADER], body)


def _summary_lines(head, rigged, tips, mean: float, p95: float) -> list[str]:
    """The summary's bullet lines (automatic labels, own skeleton, refined); one line where the run has none."""
    if not head:
        return ["- (this run has no automatic-label rows with the own skeleton and `refined`: see the tables)"]
    return [
        f"- rigged {len(rigged)}/{len(head)} ({100 * len(rigged) / max(len(head), 1):.1f}%), all five labels "
        f"right {sum(r.labels_right for r in rigged)}/{len(head)}; wrong labels at confidence >= {CONFIDENT}: "
        f"{sum(r.wrong_confident for r in head)} (stopped cases included)",
        f"- major-joint error mean {mean:.2f}% / p95 {p95:.2f}% of the height",
        f"- point picks at the true tips rig {sum(r.rigged for r in tips)}/{len(tips)}",
        f"- major joints outside the body {sum(r.major_outside for r in rigged)}, all joints outside "
        f"{sum(r.joints_outside for r in rigged)} (summed over rigged cases)",
        f"- time per case (extraction at 0.65% + labelling, with finer grids where unsure, + fit): mean "
        f"{1000 * np.mean([r.extract_seconds + r.fit_seconds for r in head]):.0f} ms, of which labelling "
        f"{1000 * np.mean([r.label_seconds for r in head]):.0f} ms",
    ]


def _markdown(
    rows: Sequence[Row], seed: int, case_count: int, seconds: float, machine: str, quick: bool, csv: Path = RESULTS_CSV
) -> str:
    classes = {c: len({r.case for r in rows if r.pose_class == c}) for c in POSE_CLASSES}
    default = [r for r in rows if r.placement == "refined"] or list(rows)
    head = [r for r in default if r.picker == "auto" and r.skeleton == "own"]
    rigged = [r for r in head if r.rigged]
    mean, _median, p95, _worst = _stats([e for r in rigged for e in r.errors.values()])
    tips = [r for r in default if r.picker == "tips" and r.skeleton == "own"]
    lines = [
        "## Broad benchmark (`python -m benchmarks.bench_broad`)",
        "",
        f"Seed {seed}{' (quick set)' if quick else ''}. Machine: {machine}. {case_count} cases: "
        + ", ".join(f"{n} {c}" for c, n in classes.items())
        + f" (self-contact: overlapping volume > {100 * OVERLAP_LIMIT:.0f}% of the body; kept, not removed). "
        f"Total wall time {seconds:.0f} s.",
        "",
        "### Summary (automatic labels, own skeleton, `refined`, 0.65%)",
        "",
        *_summary_lines(head, rigged, tips, mean, p95),
        "",
        "Pickers: `auto` = rig's own labelling (`rigwarp.pipeline.extract_labelled`: finer grids where the "
        "labels are unsure, then `fit`), a stop counts as not rigged; `tips` = the true tips (top of "
        "the head, longest fingertip, toe tip) as point picks; `ends (ORACLE)` = the true end node of each "
        "limb by id, which no user has. Rates are over all cases of a row; errors over the rigged ones, in % "
        "of the standing height, pooled over the major joints. A joint is outside when its voxel and the 26 "
        f"around it are empty. Per-case rows (own skeleton) and every failure: `benchmarks/results/{csv.name}`. "
        "Overlap of the multi-part characters (Spacesuit, Witch, zombie: meshes with holes) is approximate: "
        "their signed volume is not a volume.",
        "",
        "### By picker, skeleton and placement",
        "",
        summarize(rows),
        "",
        "### By pose class (own skeleton, `refined`)",
        "",
        summarize([r for r in default if r.skeleton == "own"], ("pose_class", "picker")),
        "",
        "### By character (automatic labels, `refined`)",
        "",
        summarize([r for r in default if r.picker == "auto"], ("character", "skeleton")),
        "",
        "### By skeleton and pose class (automatic labels, `refined`)",
        "",
        summarize([r for r in default if r.picker == "auto"], ("skeleton", "pose_class")),
        "",
        "### Most common reasons a case did not rig (own skeleton, `refined`)",
        "",
        _reasons([r for r in default if r.skeleton == "own" and not r.rigged]),
    ]
    return "\n".join(lines)


def _reasons(rows: Sequence[Row]) -> str:
    counts: dict[tuple[str, str], int] = {}
    for r in rows:
        key = (r.picker, re.sub(r"-?\d+(\.\d+)?", "N", r.reason)[:75])
        counts[key] = counts.get(key, 0) + 1
    top = sorted(counts.items(), key=lambda kv: -kv[1])[:8]
    return "\n".join(f"- {n} x `{picker}`: {reason}" for (picker, reason), n in top) or "none"


def write_csv(rows: Sequence[Row], path: Path = RESULTS_CSV) -> None:
    """Every case with the own skeleton and ``refined``, plus every failure (keeps the file small).

    A failure of another placement is left out where ``refined`` failed the same case, picker and
    skeleton for the same reason.
    """
    refined = {(r.case, r.picker, r.skeleton): r for r in rows if r.placement == "refined"}

    def kept(r: Row) -> bool:
        if r.rigged:
            return r.placement == "refined" and r.skeleton == "own"
        if r.placement == "refined":
            return True
        same = refined.get((r.case, r.picker, r.skeleton))
        return same is None or same.rigged or same.reason[:60] != r.reason[:60]

    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(
            [
                "case",
                "pose_class",
                "overlap",
                "picker",
                "skeleton",
                "placement",
                "rigged",
                "labels_right",
                "wrong_confident",
                "mean_error",
                "max_error",
                "major_outside",
                "joints_outside",
                "extract_s",
                "fit_s",
                "reason",
            ]
        )
        for r in rows:
            if not kept(r):
                continue
            writer.writerow(
                [
                    r.case,
                    r.pose_class,
                    f"{r.overlap:.4f}",
                    r.picker,
                    r.skeleton,
                    r.placement,
                    int(r.rigged),
                    int(r.labels_right),
                    r.wrong_confident,
                    f"{r.mean_error:.2f}" if r.rigged else "",
                    f"{max(r.errors.values()):.2f}" if r.errors else "",
                    r.major_outside,
                    r.joints_outside,
                    f"{r.extract_seconds:.2f}",
                    f"{r.fit_seconds:.3f}",
                    r.reason[:100],
                ]
            )


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, required=True, help="seed of the BVH frame sampling (named in the report)")
    parser.add_argument("--quick", action="store_true", help="a few characters and poses")
    parser.add_argument("--jobs", type=int, default=1, help="worker processes (one character per task)")
    parser.add_argument("--cache", default=None, help="folder keeping posed meshes and extractions between runs")
    parser.add_argument("--no-write", action="store_true", help="print only; leave BENCHMARKS.md and the CSV alone")
    parser.add_argument(
        "--section", default="broad", help="BENCHMARKS.md section to write (a subset run: a section of its own)"
    )
    parser.add_argument("--pickers", nargs="+", default=list(PICKERS), choices=PICKERS)
    parser.add_argument("--skeletons", nargs="+", default=list(SKELETONS), choices=list(SKELETONS))
    parser.add_argument("--placements", nargs="+", default=None, help="default: every one fit accepts")
    parser.add_argument("--characters", nargs="+", default=None, help=f"of {', '.join(ALL_CHARACTERS)}")
    parser.add_argument("--device", default="cpu", help="Warp device of the extraction (results are the same)")
    args = parser.parse_args(argv)
    os.environ["RIGWARP_BENCH_DEVICE"] = args.device  # read by the spawned workers too

    start = time.perf_counter()
    labels = _labels(args.characters, args.quick)
    chosen = tuple(args.placements) if args.placements else placements()
    tasks = [(label, args.seed, args.quick, args.cache, None, args.pickers, args.skeletons, chosen) for label in labels]
    rows: list[Row] = []
    case_count = 0
    if args.jobs > 1:
        import multiprocessing

        # spawn: each worker starts Warp itself (no forked Warp state).
        with multiprocessing.get_context("spawn").Pool(args.jobs) as pool:
            for label, (got, n, seconds) in zip(labels, pool.imap(_evaluate_character, tasks), strict=True):
                rows += got
                case_count += n
                print(f"{label}: {n} cases, {seconds:.0f} s ({time.perf_counter() - start:.0f} s so far)", flush=True)
    else:
        for label, task in zip(labels, tasks, strict=True):
            got, n, seconds = _evaluate_character(task)
            rows += got
            case_count += n
            print(f"{label}: {n} cases, {seconds:.0f} s ({time.perf_counter() - start:.0f} s so far)", flush=True)
    seconds = time.perf_counter() - start
    print(summarize(rows))
    if not args.no_write:
        from benchmarks.report import machine_description, update_section

        csv = RESULTS_CSV if args.section == "broad" else RESULTS_CSV.with_name(f"{args.section}_cases.csv")
        text = _markdown(rows, args.seed, case_count, seconds, machine_description(args.device), args.quick, csv)
        update_section(args.section, text)
        write_csv(rows, csv)
        print(text)
    print(f"total {seconds:.0f} s")
    return 0


if __name__ == "__main__":
    # Run the importable module's main so cached classes and pool tasks are named
    # benchmarks.bench_broad.*, loadable from a script, not __main__.*.
    from benchmarks.bench_broad import main as _main

    raise SystemExit(_main())
