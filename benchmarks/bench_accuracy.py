"""Joint accuracy of rigwarp on posed characters with known joints (issue 5).

For every posed case of :func:`groundtruth.posing.generate_cases` the geometric skeleton is extracted
once, then fitted with every configuration: skeleton x joint placement, where the skeleton is

* ``own``: the character's own joints (:func:`groundtruth.posing.character_logic_skeleton`), whose
  rig joints correspond 1:1 to the truth;
* ``mocapbank`` (``bvh/misc/test_mocapbank.bvh``) and ``cmu`` (``bvh/cmu/01_01.bvh``): foreign
  skeletons, their major joints matched by the tag tables of :data:`groundtruth.posing.BVH_TAG_NAMES`;

and the placement ``arclength`` (the paper) or ``refined`` (:mod:`rigwarp.placement`). Limbs are
picked at the true extremities (``fit`` takes the end node nearest each; a pick farther than 10 %
of the model from every end node makes the case "not rigged", reason kept). A third limb mode,
``"auto"``, lets ``fit`` label the limbs automatically (a low-confidence stop counts as not rigged).

Errors are distances between fitted and true major joints (:data:`groundtruth.characters.MAJOR_JOINT_TAGS`)
in percent of the character's standing height. Run::

    python -m benchmarks.bench_accuracy            # full set, writes BENCHMARKS.md "accuracy"
    python -m benchmarks.bench_accuracy --quick    # a few cases, prints only
"""

from __future__ import annotations

import argparse
import csv
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from groundtruth.characters import (
    LIMB_TAGS,
    MAJOR_JOINT_TAGS,
    default_data_dir,
    limb_owner_joints,
    major_joints,
    subtree,
)
from groundtruth.posing import (
    BVH_TAG_NAMES,
    OVERLAP_LIMIT,
    PosedCase,
    character_logic_skeleton,
    generate_cases,
)
from rigwarp.errors import RigwarpError
from rigwarp.fit import fit
from rigwarp.skeleton_io import read_bvh
from rigwarp.types import GeometricSkeleton, LogicSkeleton

__all__ = [
    "FOREIGN_SKELETONS",
    "LIMB_PICKERS",
    "PLACEMENTS",
    "CaseResult",
    "aggregate",
    "automatic_limbs",
    "body_part_limbs",
    "evaluate_case",
    "foreign_major_joints",
    "main",
    "per_joint_means",
    "run_benchmark",
    "true_extremity_limbs",
]

PLACEMENTS = ("arclength", "refined")
FOREIGN_SKELETONS = {"mocapbank": "bvh/misc/test_mocapbank.bvh", "cmu": "bvh/cmu/01_01.bvh"}
"""Foreign logic skeletons: label -> path under the data folder (label = its naming in BVH_TAG_NAMES)."""

RESULTS_CSV = Path(__file__).resolve().parent / "results" / "accuracy_cases.csv"


def true_extremity_limbs(case: PosedCase, geometric: GeometricSkeleton) -> dict[str, np.ndarray]:
    """Limb picks at the case's true extremity points (fit takes the nearest end node of each)."""
    return dict(case.extremities)


def body_part_limbs(case: PosedCase, geometric: GeometricSkeleton) -> dict[str, int | np.ndarray]:
    """End node nearest each true extremity among the end nodes lying in that limb's body part.

    An end node lies in a part when the posed vertex nearest it is skinned mostly to a joint of the
    part (the head; the wrist and below; the ankle and below). This is what a user clicking "the
    head" does where the head's skeleton ends at the face rather than the scalp. A tag with no end
    node in its part keeps the point pick (and ``fit``'s 10 % rule).
    """
    from scipy.spatial import cKDTree

    character = case.character
    owners = limb_owner_joints(character)
    rows = np.arange(len(character.skin_indices))
    dominant = character.skin_indices[rows, np.argmax(character.skin_weights, axis=1)]
    ends = geometric.end_nodes
    _, nearest = cKDTree(case.mesh.vertices).query(geometric.positions[ends])
    picks: dict[str, int | np.ndarray] = {}
    for tag in LIMB_TAGS:
        part = set(subtree(character.parents, owners[tag]).tolist())
        inside = [i for i, v in enumerate(nearest) if int(dominant[v]) in part]
        if not inside:
            picks[tag] = case.extremities[tag]
            continue
        d = np.linalg.norm(geometric.positions[ends[inside]] - case.extremities[tag], axis=1)
        picks[tag] = int(ends[inside[int(np.argmin(d))]])
    return picks


def automatic_limbs(case: PosedCase, geometric: GeometricSkeleton) -> str:
    """Automatic limb labels: ``fit`` labels the limbs itself with the logic skeleton at hand; a
    low-confidence proposal stops with :class:`~rigwarp.auto_limbs.LimbLabelError` (not rigged)."""
    return "auto"


LIMB_PICKERS: dict[str, Callable[[PosedCase, GeometricSkeleton], dict]] = {
    "point": true_extremity_limbs,
    "part": body_part_limbs,
    "auto": automatic_limbs,
}
"""How limbs are picked: ``point`` (the true extremity points, nearest end node within 10 %), ``part``
(the nearest end node inside the limb's body part) and the ``auto`` hook (not available yet)."""


@dataclass
class CaseResult:
    """One case fitted with one configuration.

    Attributes:
        case: Case name (``character/pose``).
        character: Character label.
        pose: Pose label.
        skeleton: ``own`` or a :data:`FOREIGN_SKELETONS` label.
        placement: ``arclength`` or ``refined``.
        limbs: Limb picker label.
        rigged: Whether ``fit`` produced a rig.
        reason: The error message where it did not.
        errors [% of height]: Error of each major joint the skeleton has, by tag.
        fit_seconds: Wall time of ``fit``; extract_seconds: of the (shared) extraction.
    """

    case: str
    character: str
    pose: str
    skeleton: str
    placement: str
    limbs: str
    rigged: bool
    reason: str = ""
    errors: dict[str, float] = field(default_factory=dict)
    fit_seconds: float = 0.0
    extract_seconds: float = 0.0

    @property
    def mean_error(self) -> float:
        return float(np.mean(list(self.errors.values()))) if self.errors else float("nan")


def foreign_major_joints(logic: LogicSkeleton, naming: str) -> dict[str, int]:
    """Joint index of each major-joint tag in a foreign skeleton, from :data:`BVH_TAG_NAMES`.

    Raises:
        ValueError: If a tabled name is not in the skeleton (the table does not fit the file).
    """
    table = BVH_TAG_NAMES[naming]
    missing = [n for n in table.values() if n not in logic.joint_names]
    if missing:
        raise ValueError(f"{logic.source}: joints {missing} of the {naming} table are not in the file")
    return {tag: logic.index(name) for tag, name in table.items()}


def evaluate_case(
    case: PosedCase,
    geometric: GeometricSkeleton,
    logic: LogicSkeleton,
    logic_major: dict[str, int],
    *,
    skeleton: str,
    placement: str,
    limbs: str = "part",
    limb_joints: dict[str, str] | None = None,
) -> CaseResult:
    """Fit one logic skeleton into one case and measure its major-joint errors."""
    truth_major = major_joints(case.character)
    result = CaseResult(case.name, case.name.split("/")[0], case.pose, skeleton, placement, limbs, rigged=False)
    start = time.perf_counter()
    try:
        picks = LIMB_PICKERS[limbs](case, geometric)
        rig = fit(logic, geometric, limbs=picks, limb_joints=limb_joints, joint_placement=placement)
    except (RigwarpError, NotImplementedError) as exc:
        result.reason = str(exc).splitlines()[0][:300]
        result.fit_seconds = time.perf_counter() - start
        return result
    result.fit_seconds = time.perf_counter() - start
    result.extract_seconds = float(sum(geometric.timings.get(k, 0.0) for k in ("voxelize", "thin", "tree")))
    result.rigged = True
    for tag in MAJOR_JOINT_TAGS:
        if tag in logic_major:
            d = np.linalg.norm(rig.positions[logic_major[tag]] - case.joint_positions[truth_major[tag]])
            result.errors[tag] = float(100.0 * d / case.height)
    return result


def run_benchmark(
    cases: Sequence[PosedCase],
    *,
    skeletons: Sequence[str] = ("own", *FOREIGN_SKELETONS),
    placements: Sequence[str] = PLACEMENTS,
    limbs: Sequence[str] = ("point", "part", "auto"),
    data_dir: Path | None = None,
    progress: Callable[[str], None] | None = None,
) -> list[CaseResult]:
    """Every case x skeleton x placement x limb picker; extraction once per case (reused from the case)."""
    from rigwarp.pipeline import extract_skeleton

    data = Path(data_dir) if data_dir is not None else default_data_dir()
    foreign = {}
    for label in skeletons:
        if label != "own":
            logic = read_bvh(data / FOREIGN_SKELETONS[label])
            foreign[label] = (logic, foreign_major_joints(logic, label))
    results = []
    own_cache: dict[str, tuple[LogicSkeleton, dict[str, int]]] = {}
    for case in cases:
        geometric = case.geometric if case.geometric is not None else extract_skeleton(case.mesh)
        for label in skeletons:
            if label == "own":
                key = case.character.name
                if key not in own_cache:
                    own_cache[key] = (character_logic_skeleton(case.character), major_joints(case.character))
                logic, logic_major = own_cache[key]
                names = case.character.joint_names
                limb_joints = {"hips": names[logic_major["hips"]], "head": names[logic_major["head"]]}
                for side in ("left", "right"):
                    limb_joints[f"{side}_hand"] = names[logic_major[f"{side}_wrist"]]
                    limb_joints[f"{side}_foot"] = names[logic_major[f"{side}_ankle"]]
            else:
                logic, logic_major = foreign[label]
                limb_joints = None
            for placement in placements:
                for picker in limbs:
                    results.append(
                        evaluate_case(
                            case,
                            geometric,
                            logic,
                            logic_major,
                            skeleton=label,
                            placement=placement,
                            limbs=picker,
                            limb_joints=limb_joints,
                        )
                    )
        if progress is not None:
            own = [
                r
                for r in results[-len(skeletons) * len(placements) * len(limbs) :]
                if r.skeleton == "own" and r.limbs == limbs[-1]
            ]
            progress(f"{case.name}: " + ", ".join(f"{r.placement} {r.mean_error:.2f}%" for r in own))
    return results


def _stats(values: list[float]) -> tuple[float, float, float, float]:
    if not values:
        return (float("nan"),) * 4
    a = np.asarray(values)
    return float(a.mean()), float(np.median(a)), float(np.percentile(a, 95)), float(a.max())


def aggregate(results: Sequence[CaseResult], keys: Sequence[str]) -> list[dict]:
    """Statistics of the major-joint errors (pooled over joints and cases) grouped by ``keys``.

    Returns:
        One dict per group: the key values, ``cases``, ``rigged`` (share), ``mean``, ``median``,
        ``p95``, ``max`` [% of height], ``case_mean_max`` (worst per-case mean) and ``fit_ms``.
    """
    groups: dict[tuple, list[CaseResult]] = {}
    for r in results:
        groups.setdefault(tuple(getattr(r, k) for k in keys), []).append(r)
    rows = []
    for key, members in groups.items():
        errors = [e for r in members if r.rigged for e in r.errors.values()]
        mean, median, p95, worst = _stats(errors)
        case_means = [r.mean_error for r in members if r.rigged]
        rows.append(
            {
                **dict(zip(keys, key, strict=True)),
                "cases": len(members),
                "rigged": sum(r.rigged for r in members) / len(members),
                "mean": mean,
                "median": median,
                "p95": p95,
                "max": worst,
                "case_mean_max": max(case_means) if case_means else float("nan"),
                "fit_ms": 1000.0 * float(np.mean([r.fit_seconds for r in members])),
            }
        )
    return rows


def per_joint_means(results: Sequence[CaseResult], keys: Sequence[str]) -> list[dict]:
    """Mean error [% of height] of each major-joint tag (left/right pooled) by ``keys``."""
    parts = ["hips", "spine", "chest", "neck", "head", "shoulder", "elbow", "wrist", "upper_leg", "knee", "ankle"]
    groups: dict[tuple, dict[str, list[float]]] = {}
    for r in results:
        if not r.rigged:
            continue
        bucket = groups.setdefault(tuple(getattr(r, k) for k in keys), {p: [] for p in parts})
        for tag, e in r.errors.items():
            bucket[tag.split("_", 1)[1] if tag.startswith(("left_", "right_")) else tag].append(e)
    return [
        {**dict(zip(keys, key, strict=True)), **{p: (float(np.mean(v)) if v else float("nan")) for p, v in b.items()}}
        for key, b in groups.items()
    ]


def write_csv(results: Sequence[CaseResult], path: Path = RESULTS_CSV) -> None:
    """Per-case rows (limbs ``part``): configuration, rigged, mean error, each joint's error [% of height]."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["case", "skeleton", "placement", "limbs", "rigged", "mean", *MAJOR_JOINT_TAGS, "reason"])
        for r in results:
            if r.limbs != "part":  # the point picks differ only in which cases rig; keep the file small
                continue
            writer.writerow(
                [r.case, r.skeleton, r.placement, r.limbs, int(r.rigged), f"{r.mean_error:.3f}"]
                + [f"{r.errors[t]:.3f}" if t in r.errors else "" for t in MAJOR_JOINT_TAGS]
                + [r.reason[:120]]
            )


def _markdown(results, rejected, accepted_count, seconds, machine, seed) -> str:
    from benchmarks.report import markdown_table

    def table(rows, keys):
        header = [*keys, "cases", "rigged", "mean %", "median %", "p95 %", "max %", "worst case mean %", "fit ms"]
        body = [
            [
                *(row[k] for k in keys),
                row["cases"],
                f"{100 * row['rigged']:.0f}%",
                row["mean"],
                row["median"],
                row["p95"],
                row["max"],
                row["case_mean_max"],
                row["fit_ms"],
            ]
            for row in rows
        ]
        return markdown_table(header, body)

    overall = sorted(
        aggregate(results, ["limbs", "skeleton", "placement"]),
        key=lambda r: (r["limbs"] != "part", r["skeleton"] != "own", r["skeleton"], r["placement"]),
    )
    part = [r for r in results if r.limbs == "part"]
    per_char = sorted(
        aggregate(part, ["character", "skeleton", "placement"]),
        key=lambda r: (r["skeleton"] != "own", r["skeleton"], r["character"], r["placement"]),
    )
    per_kind = aggregate([_with_kind(r) for r in part if r.skeleton == "own"], ["pose", "placement"])
    joints = per_joint_means(part, ["skeleton", "placement"])
    joint_header = list(joints[0].keys()) if joints else []
    failures = [r for r in results if not r.rigged]
    lines = [
        "## Joint accuracy on posed characters (`python -m benchmarks.bench_accuracy`)",
        "",
        f"Machine: {machine}. {accepted_count} cases (seed {seed}) from `groundtruth/posing.py`: MakeHuman "
        "(base, female, male targets; CMU rig), Quaternius Superhero Male, CesiumMan, each in the rest pose, "
        "9 hard poses and sampled frames of `cmu/01_01.bvh` and `makehuman/walk1.bvh`, posed by LBS with "
        f"their own weights. {len(rejected)} generated poses were rejected for self-intersection "
        f"(overlapping volume > {100 * OVERLAP_LIMIT:.0f}% of the body): "
        + (", ".join(f"`{c.name}` ({100 * c.overlap:.1f}%)" for c in rejected) or "none")
        + ".",
        "",
        "Errors: distance between fitted and true major joints (hips, spine, chest, neck, head, shoulders, "
        "elbows, wrists, upper legs, knees, ankles) in % of the character's standing height, pooled over "
        "joints and cases. Limbs: `point` passes the true extremity points (head top, longest finger tip, "
        "toe tip) and `fit` takes the nearest end node, refusing one farther than 10% of the model; `part` takes "
        "the end node nearest the tip among those inside the limb's body part (what a user clicking the head "
        "does where the head's curve skeleton ends at the face, not the scalp). "
        "`own` = the character's own joints as the "
        "logic skeleton (plus an end site at each limb tip); `mocapbank`/`cmu` = foreign BVH skeletons "
        "whose joints are matched by anatomical name (their spine/neck joints sit at other heights than "
        "the characters', which bounds their accuracy). `auto`: `fit` labels the limbs itself "
        "(:func:`rigwarp.auto_limbs.auto_limbs`); a low-confidence proposal stops and counts as not rigged.",
        "",
        f"Total wall time {seconds:.0f} s (generation + extraction + {len(results)} fits).",
        "",
        "### By limb picks, skeleton and placement",
        "",
        table(overall, ["limbs", "skeleton", "placement"]),
        "",
        "### By character (limbs `part`)",
        "",
        table(per_char, ["character", "skeleton", "placement"]),
        "",
        "### Own skeleton by pose kind (limbs `part`)",
        "",
        table(per_kind, ["pose", "placement"]),
        "",
        "### Mean error per joint [% of height] (limbs `part`, left/right pooled)",
        "",
        markdown_table(joint_header, [list(j.values()) for j in joints]) if joints else "(none rigged)",
        "",
        "### Cases that did not rig",
        "",
        _failure_lines(failures),
    ]
    return "\n".join(lines)


def _failure_lines(failures: Sequence[CaseResult]) -> str:
    """One line per failing case and limb mode (skeletons and placements folded: they fail alike)."""
    by_case: dict[tuple[str, str], tuple[set, str]] = {}
    for r in failures:
        configs, _ = by_case.setdefault((r.case, r.limbs), (set(), r.reason))
        configs.add(f"{r.skeleton}/{r.placement}")
    return (
        "\n".join(
            f"- `{case}` limbs `{limbs}` ({len(configs)} configurations): {reason[:110]}"
            for (case, limbs), (configs, reason) in sorted(by_case.items())
        )
        or "none"
    )


def _with_kind(r: CaseResult) -> CaseResult:
    kind = r.pose.split("-f")[0] if "-f" in r.pose else ("rest" if r.pose == "rest" else "hard poses")
    return CaseResult(
        r.case,
        r.character,
        kind,
        r.skeleton,
        r.placement,
        r.limbs,
        r.rigged,
        r.reason,
        r.errors,
        r.fit_seconds,
        r.extract_seconds,
    )


QUICK_CASES = (("makehuman", "rest"), ("makehuman", "arms_overhead"), ("cesiumman", "rest"))


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a few cases only; print, do not write BENCHMARKS.md")
    parser.add_argument("--seed", type=int, default=0, help="seed of the BVH frame sampling")
    parser.add_argument("--characters", nargs="*", default=None, help="character labels (default: all)")
    parser.add_argument("--no-write", action="store_true", help="do not update BENCHMARKS.md / the CSV")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    if args.quick:
        accepted, rejected = [], []
        for character, pose in QUICK_CASES:
            a, r = generate_cases([character], poses=[pose], bvh_frames={})
            accepted += a
            rejected += r
    else:
        accepted, rejected = generate_cases(args.characters, seed=args.seed)
    print(f"{len(accepted)} cases, {len(rejected)} rejected ({time.perf_counter() - start:.1f} s)", flush=True)
    results = run_benchmark(accepted, progress=lambda line: print(line, flush=True))
    seconds = time.perf_counter() - start
    for row in aggregate(results, ["limbs", "skeleton", "placement"]):
        print(
            f"{row['limbs']:6s} {row['skeleton']:10s} {row['placement']:10s} "
            f"rigged {100 * row['rigged']:5.1f}%  mean {row['mean']:.2f}  "
            f"median {row['median']:.2f}  p95 {row['p95']:.2f}  max {row['max']:.2f}  fit {row['fit_ms']:.0f} ms"
        )
    print(f"total {seconds:.1f} s")
    if not args.quick and not args.no_write:
        from benchmarks.report import machine_description, update_section

        write_csv(results)
        update_section(
            "accuracy", _markdown(results, rejected, len(accepted), seconds, machine_description(), args.seed)
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
