"""Accuracy of the automatic limb labels (:mod:`rigwarp.auto_limbs`) over posed characters.

Cases: the demo mannequin and the ground-truth characters of :mod:`groundtruth.characters`, each in
its rest pose and in poses made here with the character's own skin weights (linear blend skinning:
arms overhead, arms forward, one leg raised with the knee bent, sitting, a walking stride), each of
those also turned whole (lying on the back, lying on the side, upside down, seeded random rotations)
and mirrored (x -> -x, true left and right swapped). Where ``groundtruth/posing.py`` exists its accepted
cases (hard poses and BVH frames of every character, see :func:`groundtruth.posing.generate_cases`) are
added as ``posing/...``.

A label is right when its end node lies on the true limb: in the same part of the tree, once the true
trunk (hip node to chest node) is cut out, as the end node nearest the true extremity (a different
finger of the right hand counts as right). Reported: the share of cases with all five right,
left/right swaps, wrong labels that came with a confidence at or above the threshold (the target is
none), stops (some label below the threshold), the joint errors of fits with the automatic labels
beside fits with the true picks, and the proposals on ``../shared/data/meshes`` (armadillo, statue).

Run ``python -m benchmarks.bench_auto_limbs`` (``--no-write`` to leave BENCHMARKS.md alone).
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from groundtruth.characters import (
    MAJOR_JOINT_NAMES,
    Character,
    default_data_dir,
    extremities,
    load_cesiumman,
    load_makehuman,
    load_quaternius,
    major_joints,
)
from groundtruth.judging import end_body_parts
from rigwarp.auto_limbs import DEFAULT_THRESHOLD, LimbProposal, propose_limbs
from rigwarp.limb_tags import LIMBS
from rigwarp.types import Mesh

__all__ = ["PosedCase", "build_cases", "evaluate_case", "main", "pose_character"]

# Whole-body turns applied to every pose: name -> rotation (scipy).
TURNS = {
    "standing": Rotation.identity(),
    "lying_back": Rotation.from_euler("x", -90, degrees=True),
    "lying_side": Rotation.from_euler("z", 90, degrees=True),
    "upside_down": Rotation.from_euler("x", 180, degrees=True),
}
RANDOM_TURNS = 2
SEED = 6


@dataclass
class PosedCase:
    """A mesh with its true limb extremities.

    Attributes:
        name: ``character/pose/turn[/mirrored]``.
        mesh: The posed mesh, mesh units.
        extremities [mesh units]: True extremity point, shape (3,), per limb tag.
        joints [mesh units]: True major joint positions (tags of :data:`groundtruth.characters.MAJOR_JOINT_TAGS`)
            where known, else empty.
        geometric: Its geometric skeleton where already extracted (the posing module's cases), else None.
        character: The rigged character whose skin weights posed ``mesh`` vertex for vertex (the posing
            module's cases), else None; with it labels are judged by body part (:func:`end_body_parts`).
        source: The :class:`groundtruth.posing.PosedCase` it came from, else None.
    """

    name: str
    mesh: Mesh
    extremities: dict[str, np.ndarray]
    joints: dict[str, np.ndarray]
    geometric: object | None = None
    character: object | None = None
    source: object | None = None


def _align(source: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) turning direction ``source`` onto ``target`` by the shortest arc."""
    a, b = source / np.linalg.norm(source), target / np.linalg.norm(target)
    rotation, _ = Rotation.align_vectors([b], [a])
    return rotation.as_matrix()


def pose_character(character: Character, targets: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Pose a character by linear blend skinning.

    Args:
        character: The character in its rest pose (faces +Z, Y up, left at +X).
        targets: Major joint tag (``left_shoulder``, ``left_elbow``, ``left_upper_leg``, ``left_knee``...)
            -> new world direction of the bone that starts there (towards its child major joint), in the
            pose built so far (parents first).

    Returns:
        Posed vertices (V, 3) and the skinning matrices (J, 4, 4) of every joint.
    """
    major = major_joints(character)
    child_of = {
        "left_shoulder": "left_elbow",
        "left_elbow": "left_wrist",
        "right_shoulder": "right_elbow",
        "right_elbow": "right_wrist",
        "left_upper_leg": "left_knee",
        "left_knee": "left_ankle",
        "right_upper_leg": "right_knee",
        "right_knee": "right_ankle",
    }
    rest = character.joint_positions
    skinning = np.tile(np.eye(4), (character.joint_count, 1, 1))
    by_joint = {major[tag]: tag for tag in targets}
    for j in range(character.joint_count):
        parent = character.parents[j]
        m = skinning[parent].copy() if parent >= 0 else np.eye(4)
        if j in by_joint:
            tag = by_joint[j]
            start = m[:3, :3] @ rest[j] + m[:3, 3]
            end_rest = rest[major[child_of[tag]]]
            end = m[:3, :3] @ end_rest + m[:3, 3]
            r = _align(end - start, np.asarray(targets[tag], dtype=np.float64))
            local = np.eye(4)
            local[:3, :3] = r
            local[:3, 3] = start - r @ start
            m = local @ m
        skinning[j] = m
    weights = character.dense_weights()
    vertices = character.mesh.vertices
    homogeneous = np.c_[vertices, np.ones(len(vertices))]
    posed = np.einsum("vj,jab,vb->va", weights, skinning, homogeneous)[:, :3]
    return posed, skinning


POSES = {
    "rest": {},
    "arms_overhead": {"left_shoulder": (0.35, 1.0, 0.05), "right_shoulder": (-0.35, 1.0, 0.05)},
    "arms_forward": {"left_shoulder": (0.2, -0.1, 1.0), "right_shoulder": (-0.2, -0.1, 1.0)},
    "leg_raised": {
        "left_upper_leg": (0.1, -0.45, 1.0),
        "left_knee": (0.05, -1.0, 0.1),
        "right_shoulder": (-0.4, -1.0, 0.3),
    },
    "sitting": {
        "left_upper_leg": (0.15, -0.2, 1.0),
        "right_upper_leg": (-0.15, -0.2, 1.0),
        "left_knee": (0.1, -1.0, 0.05),
        "right_knee": (-0.1, -1.0, 0.05),
    },
    "stride": {
        "left_upper_leg": (0.05, -1.0, 0.5),
        "right_upper_leg": (-0.05, -1.0, -0.35),
        "right_knee": (-0.05, -1.0, -0.6),
        "left_shoulder": (0.3, -1.0, -0.4),
        "right_shoulder": (-0.3, -1.0, 0.4),
    },
}


def _character_cases(character: Character) -> list[PosedCase]:
    tips = extremities(character)
    tip_vertex = {tag: int(np.argmin(np.linalg.norm(character.mesh.vertices - p, axis=1))) for tag, p in tips.items()}
    major = major_joints(character)
    out = []
    # CesiumMan's own weights do not survive large bone turns (the posed head collapses into the
    # arms' loop), so it stays in its rest pose.
    poses = {"rest": {}} if character.name == "cesiumman" else POSES
    for pose, targets in poses.items():
        vertices, skinning = pose_character(character, targets) if targets else (character.mesh.vertices, None)
        joints = {}
        for tag, j in major.items():
            p = character.joint_positions[j]
            joints[tag] = p if skinning is None else skinning[j, :3, :3] @ p + skinning[j, :3, 3]
        out.append(
            PosedCase(
                f"{character.name}/{pose}",
                Mesh(vertices, character.mesh.faces, name=character.name),
                {tag: vertices[v].copy() for tag, v in tip_vertex.items()},
                joints,
            )
        )
    return out


def _mannequin_case() -> PosedCase:
    from scenes.mannequin import build_mannequin

    mannequin = build_mannequin(pose="demo")
    return PosedCase("mannequin/demo", mannequin.mesh, mannequin.limb_picks(), {})


def _turned(case: PosedCase, name: str, rotation: Rotation) -> PosedCase:
    m = rotation.as_matrix()
    centre = case.mesh.vertices.mean(axis=0)

    def move(p):
        return (np.asarray(p) - centre) @ m.T + centre

    return PosedCase(
        f"{case.name}/{name}",
        Mesh(move(case.mesh.vertices), case.mesh.faces, name=case.mesh.name),
        {t: move(p) for t, p in case.extremities.items()},
        {t: move(p) for t, p in case.joints.items()},
    )


def _mirrored(case: PosedCase) -> PosedCase:
    flip = np.array([-1.0, 1.0, 1.0])

    def swap(tag: str) -> str:
        if tag.startswith("left_"):
            return "right_" + tag[5:]
        if tag.startswith("right_"):
            return "left_" + tag[6:]
        return tag

    return PosedCase(
        f"{case.name}/mirrored",
        Mesh(case.mesh.vertices * flip, case.mesh.faces[:, ::-1].copy(), name=case.mesh.name),
        {swap(t): p * flip for t, p in case.extremities.items()},
        {swap(t): p * flip for t, p in case.joints.items()},
    )


def build_cases(data_dir: Path | None = None, *, quick: bool = False, posing: bool = True) -> list[PosedCase]:
    """Every posed case: characters (where the data is present) x poses x turns, plus mirrored copies.

    Args:
        data_dir: The shared data folder (``None``: :func:`groundtruth.characters.default_data_dir`).
        quick: Only the rest pose and two turns of each character (for tests).
        posing: Add the accepted cases of :func:`posing_cases` (not with ``quick``).
    """
    rng = np.random.default_rng(SEED)
    bases = [_mannequin_case()]
    for loader in (load_makehuman, load_quaternius, load_cesiumman):
        try:
            character = loader(data_dir)
        except FileNotFoundError:
            continue
        posed = _character_cases(character)
        bases.extend(posed[:1] if quick else posed)
    turns = dict(TURNS)
    if quick:
        turns = {k: turns[k] for k in ("standing", "upside_down")}
    else:
        for i in range(RANDOM_TURNS):
            turns[f"random{i}"] = Rotation.random(random_state=int(rng.integers(1 << 31)))
    cases = []
    for base in bases:
        for name, rotation in turns.items():
            case = _turned(base, name, rotation)
            cases.append(case)
            if name in ("standing", "lying_side") and not quick:
                cases.append(_mirrored(case))
    if posing and not quick:
        cases.extend(posing_cases(data_dir))
    return cases


def posing_cases(data_dir: Path | None = None) -> list[PosedCase]:
    """The accepted cases of :func:`groundtruth.posing.generate_cases` (hard poses, BVH frames), where present."""
    try:
        from groundtruth import posing
    except ImportError:
        return []
    try:
        accepted, _rejected = posing.generate_cases(data_dir=data_dir)
    except FileNotFoundError:
        return []
    out = []
    for item in accepted:
        major = major_joints(item.character)
        joints = {tag: item.joint_positions[j] for tag, j in major.items()}
        out.append(
            PosedCase(
                f"posing/{item.name}", item.mesh, dict(item.extremities), joints, item.geometric, item.character, item
            )
        )
    return out


def label_truth(geometric, extremity_points: dict[str, np.ndarray]) -> dict[str, int]:
    """The end node nearest each true extremity."""
    ends = geometric.end_nodes
    return {
        tag: int(ends[np.argmin(np.linalg.norm(geometric.positions[ends] - p, axis=1))])
        for tag, p in extremity_points.items()
    }


def judge(geometric, truth: dict[str, int], proposal: LimbProposal) -> dict[str, bool]:
    """Per tag: whether the proposed end lies on the true limb (see :func:`limb_regions`)."""
    regions = limb_regions(geometric, truth)
    return {tag: bool(regions[tag][proposal.labels[tag]]) for tag in LIMBS}


def limb_regions(geometric, truth: dict[str, int]) -> dict[str, np.ndarray]:
    """Per tag: the nodes of the true limb's own branch, bool (N,).

    The branch of a limb is the part of the tree hanging off the subtree that joins the other four
    true ends: cut the tree at the node where the limb's path reaches that subtree, and keep the part
    holding the limb's end (other fingers of the same hand count; the head's branch never holds a
    hand). Where the true end of a limb lies on the others' subtree (two limbs share their nearest
    end node: the skeleton has no end of its own for one of them) the branch is empty and no label
    of that limb is right.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n = geometric.node_count
    child = np.flatnonzero(geometric.parents >= 0)
    out = {}
    for tag in LIMBS:
        others = [truth[t] for t in LIMBS if t != tag]
        joined = np.zeros(n, dtype=bool)
        for o in others[1:]:
            joined[geometric.path(others[0], o)] = True
        joined[others[0]] = True
        region = np.zeros(n, dtype=bool)
        if not joined[truth[tag]]:
            route = geometric.path(truth[tag], others[0])
            cut = int(route[np.argmax(joined[route])])
            keep = child[(child != cut) & (geometric.parents[child] != cut)]
            graph = coo_matrix((np.ones(len(keep)), (keep, geometric.parents[keep])), (n, n))
            _, labels = connected_components(graph, directed=False)
            region = labels == labels[truth[tag]]
            region[cut] = False
        out[tag] = region
    return out


def _is_swap(geometric, truth, proposal, part: str) -> bool:
    regions = limb_regions(geometric, truth)
    left, right = proposal.labels[f"left_{part}"], proposal.labels[f"right_{part}"]
    return bool(regions[f"right_{part}"][left] and regions[f"left_{part}"][right])


def evaluate_case(case: PosedCase, *, threshold: float = DEFAULT_THRESHOLD, logic=None, fit_joints: bool = False):
    """Extract, propose and judge one case; returns a dict of results.

    With the case's character known, a label is right when its end lies in the limb's body part
    (:func:`end_body_parts`); otherwise when it lies on the true limb's branch (:func:`limb_regions`).
    ``unlabelable`` marks cases where some limb has no end node of its own (none in its body part, or
    its true end shared with another limb), so that no labelling can be all right.
    """
    from rigwarp.pipeline import extract_skeleton

    geometric = case.geometric if case.geometric is not None else extract_skeleton(case.mesh, device="cpu")
    start = time.perf_counter()
    proposal = propose_limbs(geometric, logic=logic)
    seconds = time.perf_counter() - start
    truth = label_truth(geometric, case.extremities)
    if case.character is not None:
        parts = end_body_parts(case.character, case.mesh, geometric)
        right = {tag: parts[proposal.labels[tag]] == tag for tag in LIMBS}
        swaps = [
            p
            for p in ("hand", "foot")
            if parts[proposal.labels[f"left_{p}"]] == f"right_{p}"
            and parts[proposal.labels[f"right_{p}"]] == f"left_{p}"
        ]
        unlabelable = not set(LIMBS) <= set(parts.values())
    else:
        right = judge(geometric, truth, proposal)
        swaps = [p for p in ("hand", "foot") if _is_swap(geometric, truth, proposal, p)]
        unlabelable = len(set(truth.values())) < len(LIMBS)
    wrong_confident = [t for t in LIMBS if not right[t] and proposal.confidence[t] >= threshold]
    result = {
        "name": case.name,
        "all_right": all(right.values()),
        "right": right,
        "swaps": swaps,
        "wrong_confident": wrong_confident,
        "stopped": not proposal.confident(threshold),
        "unlabelable": unlabelable,
        "min_confidence": min(proposal.confidence.values()),
        "cue": proposal.front_cue,
        "seconds": seconds,
        "proposal": proposal,
    }
    if fit_joints and case.joints and logic is not None:
        result["joint_errors"] = _joint_errors(logic, geometric, proposal.labels, truth, case)
    return result


# The demo BVH has CMU names but no Spine1 (chest): its limb, hip and head joints are compared.
_DEMO_JOINTS = {tag: name for tag, name in MAJOR_JOINT_NAMES["cmu"].items() if tag not in ("spine", "chest", "neck")}


def _joint_errors(logic, geometric, auto_labels, truth_labels, case) -> tuple[float, float]:
    """Mean joint error (share of the mesh extent) of the fit with auto labels and with the true picks."""
    from rigwarp.errors import RigwarpError
    from rigwarp.fit import fit

    errors = []
    for labels in (auto_labels, truth_labels):
        try:
            rig = fit(logic, geometric, limbs=labels)
        except RigwarpError:
            errors.append(float("nan"))
            continue
        d = [
            np.linalg.norm(rig.positions[logic.index(name)] - case.joints[tag])
            for tag, name in _DEMO_JOINTS.items()
            if tag in case.joints
        ]
        errors.append(float(np.mean(d)) / case.mesh.extent)
    return errors[0], errors[1]


def shared_mesh_proposals(data_dir: Path | None = None) -> list[tuple[str, LimbProposal, object]]:
    """Proposals on the unrigged meshes of ``shared/data/meshes`` (armadillo, dancing statue)."""
    from rigwarp.mesh_io import load_mesh
    from rigwarp.pipeline import extract_skeleton

    folder = (data_dir or default_data_dir()) / "meshes"
    out = []
    for name in ("armadillo_odedstein.obj", "DancingGirl_statue.ply"):
        path = folder / name
        if path.is_file():
            geometric = extract_skeleton(load_mesh(path), device="cpu")
            out.append((name, propose_limbs(geometric), geometric))
    return out


def auto_picker(case, geometric) -> str:
    """:data:`benchmarks.bench_accuracy.LIMB_PICKERS` ``auto``: let ``fit`` label the limbs itself.

    ``fit(..., limbs="auto")`` runs :func:`rigwarp.auto_limbs.auto_limbs` with the fitted logic
    skeleton's proportions and stops with :class:`rigwarp.auto_limbs.LimbLabelError` (a case "not
    rigged") where a label is unsure, as the CLI does.
    """
    return "auto"


def proposal_picker(case, geometric) -> dict[str, int]:
    """A limb picker taking the proposal's labels even where unsure (what a user accepting them gets)."""
    return dict(propose_limbs(geometric).labels)


def joint_error_rows(cases: list[PosedCase], placement: str = "refined") -> tuple[list[list], list]:
    """Joint errors [% of height] of fits with true picks (``point``), ``auto`` and ``proposal`` labels.

    Uses :func:`benchmarks.bench_accuracy.run_benchmark` with each case's own skeleton and the
    pickers above registered in its :data:`~benchmarks.bench_accuracy.LIMB_PICKERS`.
    """
    from benchmarks import bench_accuracy

    bench_accuracy.LIMB_PICKERS["auto"] = auto_picker
    bench_accuracy.LIMB_PICKERS["proposal"] = proposal_picker
    sources = [c.source for c in cases if c.source is not None]
    results = bench_accuracy.run_benchmark(
        sources, skeletons=("own",), placements=(placement,), limbs=("point", "auto", "proposal")
    )
    by = {(r.case, r.limbs): r for r in results}
    rows = []
    auto_rigged = [s.name for s in sources if by[(s.name, "auto")].rigged and by[(s.name, "point")].rigged]
    for picker, names in (
        ("point (true extremities)", [s.name for s in sources]),
        ("auto (fit labels; stops not rigged)", [s.name for s in sources]),
        ("point, on the cases auto rigged", auto_rigged),
        ("auto, on the same cases", auto_rigged),
        ("proposal (labels even where unsure)", [s.name for s in sources]),
    ):
        key = picker.split()[0].rstrip(",")
        members = [by[(n, key)] for n in names]
        rigged = [r for r in members if r.rigged]
        errors = [e for r in rigged for e in r.errors.values()]
        rows.append(
            [
                picker,
                f"{len(rigged)}/{len(members)}",
                f"{np.mean(errors):.2f}" if errors else "-",
                f"{np.median(errors):.2f}" if errors else "-",
                f"{max(r.mean_error for r in rigged):.2f}" if rigged else "-",
            ]
        )
    return rows, results


def _summary(results: list[dict], threshold: float) -> list[list]:
    n = len(results)
    all_right = sum(r["all_right"] for r in results)
    unlabelable = sum(r["unlabelable"] for r in results)
    swaps = sum(len(r["swaps"]) for r in results)
    swap_cases = sum(bool(r["swaps"]) for r in results)
    wrong_conf = sum(bool(r["wrong_confident"]) for r in results)
    stops = sum(r["stopped"] for r in results)
    right_stops = sum(r["stopped"] and r["all_right"] for r in results)
    wrong_unstopped = sum(not r["all_right"] and not r["stopped"] for r in results)
    times = np.array([r["seconds"] for r in results]) * 1000
    return [
        ["cases", n],
        ["all five right", f"{all_right}/{n} ({100 * all_right / n:.1f} %)"],
        ["cases no labelling can get right (a limb has no end node of its own)", unlabelable],
        ["left/right swaps (cases, pairs)", f"{swap_cases}, {swaps}"],
        [f"cases with a wrong label of confidence >= {threshold}", wrong_conf],
        ["cases with a wrong label and no stop", wrong_unstopped],
        ["stops (some label below threshold)", f"{stops} (of which all right: {right_stops})"],
        ["propose_limbs time median / max [ms]", f"{np.median(times):.1f} / {times.max():.1f}"],
    ]


def _failure_rows(results: list[dict]) -> list[list]:
    rows = []
    for r in results:
        if r["all_right"] and not r["stopped"]:
            continue
        p = r["proposal"]
        rows.append(
            [
                r["name"],
                "right" if r["all_right"] else "wrong: " + ", ".join(t for t in LIMBS if not r["right"][t]),
                f"{r['min_confidence']:.2f} ({p.least_confident()})",
                "stop" if r["stopped"] else "rig",
                "yes" if r["unlabelable"] else "",
            ]
        )
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--no-write", action="store_true", help="print only; leave BENCHMARKS.md alone")
    parser.add_argument("--threshold", type=float, default=DEFAULT_THRESHOLD)
    parser.add_argument("--no-joints", action="store_true", help="skip the joint errors (fits)")
    args = parser.parse_args(argv)

    from benchmarks.report import machine_description, markdown_table, update_section
    from rigwarp.skeleton_io import load_skeleton
    from scenes.mannequin import DEMO_BVH_PATH

    logic = load_skeleton(DEMO_BVH_PATH)
    posed = posing_cases()
    extra = build_cases(posing=False)
    sections = {}
    for label, cases in (("posed", posed), ("extra", extra)):
        results = []
        for case in cases:
            r = evaluate_case(case, threshold=args.threshold, logic=logic)
            results.append(r)
            flag = "ok" if r["all_right"] else "WRONG " + ",".join(t for t in LIMBS if not r["right"][t])
            print(
                f"{r['name']:<48} {flag:<28} min conf {r['min_confidence']:.2f} cue {r['cue']:<6} "
                f"{'STOP' if r['stopped'] else '':<4} {r['seconds'] * 1000:5.0f} ms",
                flush=True,
            )
        sections[label] = results
    posed_results = sections["posed"]
    group_rows = []
    by_group: dict[str, list] = {}
    for r in sections["extra"]:
        parts = r["name"].split("/")
        by_group.setdefault(f"{parts[0]}/{parts[1]}", []).append(r)
    for r in posed_results:
        by_group.setdefault(r["name"].split("/")[1], []).append(r)
    group_rows = [
        [g, len(rs), sum(x["all_right"] for x in rs), sum(bool(x["swaps"]) for x in rs), sum(x["stopped"] for x in rs)]
        for g, rs in by_group.items()
    ]
    mesh_rows = []
    for name, proposal, geometric in shared_mesh_proposals():
        mesh_rows.append(
            [
                name,
                len(geometric.end_nodes),
                ", ".join(f"{t}={proposal.labels[t]} ({proposal.confidence[t]:.2f})" for t in LIMBS),
                proposal.front_cue,
                "stop" if not proposal.confident(args.threshold) else "rig",
            ]
        )
    parts = [
        "## Automatic limb labels (`python -m benchmarks.bench_auto_limbs`)",
        f"Machine: {machine_description('cpu')}. Threshold {args.threshold}. Logic skeleton: the demo BVH "
        "(its chain proportions steer the lengths).",
        "### Posed cases of the accuracy benchmark (`groundtruth.posing.generate_cases`)",
        "A label is right when its end node lies in the limb's body part: most of the 5 posed vertices "
        "nearest it are skinned to the head joint (face included), the wrist and below, or the ankle and "
        "below (the character's own weights).",
        markdown_table(["measure", "value"], _summary(posed_results, args.threshold)),
        "Cases wrong or stopped:",
        markdown_table(
            ["case", "labels", "lowest confidence", "rig or stop", "no labelling right"], _failure_rows(posed_results)
        ),
    ]
    if not args.no_joints:
        rows, _ = joint_error_rows(posed)
        parts += [
            "Major-joint errors [% of height] of fits with each case's own skeleton, `refined` placement "
            "(`benchmarks.bench_accuracy.run_benchmark`; `auto` registered in its `LIMB_PICKERS`):",
            markdown_table(["limbs", "rigged", "mean", "median", "worst case mean"], rows),
        ]
    parts += [
        "### Extra set: characters posed here, turned and mirrored",
        "Poses by linear blend skinning with each character's weights (arms overhead / forward, leg "
        "raised, sitting, stride; CesiumMan in rest only), every pose turned (standing, lying on the back "
        "/ side, upside down, 2 seeded random rotations) and mirrored when standing / lying on the side; "
        "the demo mannequin too. A label is right when it lies on the true limb's branch (the part of the "
        "tree hanging off the subtree joining the other four true ends, holding the end nearest the true "
        "extremity).",
        markdown_table(["measure", "value"], _summary(sections["extra"], args.threshold)),
        markdown_table(
            ["character/pose (posed set: character)", "cases", "all right", "swap cases", "stops"], group_rows
        ),
        "### Unrigged shared meshes",
        markdown_table(["mesh", "end nodes", "proposal (confidence)", "left/right cue", "rig or stop"], mesh_rows),
    ]
    text = "\n\n".join(parts)
    print(text)
    if not args.no_write:
        update_section("auto_limbs", text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
