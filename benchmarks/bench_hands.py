"""Hands benchmark (issue 17): finger joints, thumbs and joints outside the mesh.

Usage::

    python -m benchmarks.bench_hands --cache ../cache-broad            # writes BENCHMARKS.md section "hands"
    python -m benchmarks.bench_hands --cache ../cache-broad --no-write --characters superhero

Cases (a subset of the broad benchmark's, to stay within a few minutes on a 2-core CPU): the characters
with true finger joints, :data:`CHARACTERS` (MakeHuman's base mesh, Quaternius' Superhero and UAL2
mannequin, Mesh2Motion's mannequin), each in the rest pose and the nine
:data:`groundtruth.posing.HARD_POSES`; the cases and their extraction come from the broad benchmark's
cache (``--cache``, :func:`benchmarks.bench_broad.load_cases`' layout) where present, else are extracted.
Limbs are picked by ORACLE end ids (:func:`groundtruth.judging.true_end_nodes`, which no user knows),
placement ``refined``. Each case is fitted with and without the hand fit (``hands=True/False``).

Skeletons:

* ``own``: the character's own joints (:func:`groundtruth.posing.character_logic_skeleton`); for
  MakeHuman, whose shipped rig (CMU, 31 bones) has one finger bone, its 163-bone ``default.mhskel``
  instead: each joint is the mean of its listed ``base.obj`` vertices (helper cubes included), leaf
  bones get an end joint at their tail, and a joint's posed truth is its rest position moved by the
  linear blend of the character's skinning transforms with the weights of its nearest body vertices.
* ``cmu`` (``bvh/cmu/01_01.bvh``), ``walk1`` and ``tpose`` (``bvh/makehuman``): joints outside only.

Finger joints are every joint of a thumb/index/middle/ring/pinky chain, knuckles and tips (UE:
``*_01`` .. ``*_04_leaf``; MakeHuman: ``finger1-1`` .. ``finger5-3`` and their tails). Errors are in % of
the standing height. A thumb is labelled right when the fitted thumb chain lies nearer the true thumb
chain (mean joint distance) than any other true finger chain. A joint is outside when
:func:`groundtruth.judging.outside_solid` says so (more than one voxel from the solid).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import time
import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np

CHARACTERS = ("makehuman", "superhero", "ual2-mannequin-f", "m2m-mannequin-male")
"""Characters with true finger joints (labels of :data:`groundtruth.characters.ALL_CHARACTERS`)."""
FOREIGN = {"cmu": ("bvh/cmu/01_01.bvh", "Y"), "walk1": ("bvh/makehuman/walk1.bvh", "Z"),
           "tpose": ("bvh/makehuman/tpose.bvh", "Z")}  # fmt: skip
"""Foreign skeletons: label -> (BVH under the data folder, its up axis)."""
FINE_JUDGE = 0.0025
"""Voxel size (share of the mesh's extent) of the grid judging "outside the mesh": a finger is 3-4 voxels thick."""
FINGERS = ("thumb", "index", "middle", "ring", "pinky")
_UE_FINGER = re.compile(r"^(thumb|index|middle|ring|pinky)_0\d(_leaf)?_[lr]$")
_MH_FINGER = re.compile(r"^finger([1-5])-[1-3]\.[LR](_end)?$")


# --------------------------------------------------------------------------------------------------
# Cases and skeletons
# --------------------------------------------------------------------------------------------------


def load_hand_cases(cache: str | None, characters: Sequence[str], data_dir: str | None = None) -> list:
    """Rest and hard-pose cases of ``characters`` with their extraction (from the broad cache where present)."""
    from benchmarks import bench_broad
    from groundtruth.characters import ALL_CHARACTERS
    from groundtruth.posing import HARD_POSES, generate_character_cases, overlap_ratio, pose_class
    from rigwarp.pipeline import extract_skeleton

    out = []
    for label in characters:
        character = ALL_CHARACTERS[label](data_dir)
        poses = ("rest", *(spec.name for spec in HARD_POSES))
        cases = generate_character_cases(character, {}, poses=poses, label=label)
        rest_ratio = None
        for case in cases:
            path = bench_broad._case_file(Path(cache), 1, label, case.pose) if cache else None
            if path is not None and path.is_file():
                with open(path, "rb") as handle:
                    stored = bench_broad._CaseUnpickler(handle).load()
                stored.posed.character = character
                out.append(stored)
                continue
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)
                if rest_ratio is None:
                    rest_ratio = overlap_ratio(character.mesh, extract_skeleton(character.mesh, device="cpu"))
                start = time.perf_counter()
                case.geometric = extract_skeleton(case.mesh, device="cpu")
                seconds = time.perf_counter() - start
            case.overlap = overlap_ratio(case.mesh, case.geometric, rest_ratio)
            out.append(bench_broad.BroadCase(label, case, pose_class(case.pose, case.overlap), seconds))
    return out


def makehuman_default_skeleton(character, data_dir: str | None = None):
    """MakeHuman's ``default.mhskel`` as a logic skeleton on the base mesh, and how to pose its joints.

    Returns:
        (logic, weights): ``logic`` with 163 bones (parents first) plus an ``<bone>_end`` joint at each
        leaf's tail [decimetres]; ``weights`` (J, character joints), each logic joint's blend of the
        character's skinning transforms (the mean skin weights of its 8 nearest rest body vertices).
    """
    from scipy.spatial import cKDTree

    from groundtruth.characters import _read_obj_groups, default_data_dir
    from rigwarp.types import LogicSkeleton

    folder = (Path(data_dir) if data_dir else default_data_dir()) / "characters" / "makehuman"
    skeleton = json.loads((folder / "default.mhskel").read_text())
    vertices, _ = _read_obj_groups(folder / "base.obj")
    bones = skeleton["bones"]
    names: list[str] = []
    pending = list(bones)
    while pending:  # parents first
        ready = [n for n in pending if bones[n]["parent"] is None or bones[n]["parent"] in names]
        names += ready
        pending = [n for n in pending if n not in ready]

    def at(key: str) -> np.ndarray:
        return vertices[np.asarray(skeleton["joints"][key], dtype=np.int64)].mean(axis=0)

    positions = [at(bones[n]["head"]) for n in names]
    parents = [names.index(bones[n]["parent"]) if bones[n]["parent"] else -1 for n in names]
    leaves = [n for n in names if not any(bones[m]["parent"] == n for m in names)]
    for leaf in leaves:
        names.append(f"{leaf}_end")
        parents.append(names.index(leaf))
        positions.append(at(bones[leaf]["tail"]))
    positions = np.asarray(positions)
    parents = np.asarray(parents, dtype=np.int64)
    local = np.tile(np.eye(4), (len(names), 1, 1))
    local[:, :3, 3] = positions - np.where(parents[:, None] >= 0, positions[np.maximum(parents, 0)], 0.0)
    is_end = np.zeros(len(names), dtype=bool)
    is_end[len(bones) :] = True
    logic = LogicSkeleton(names, parents, local, is_end, None, source="makehuman default.mhskel")
    _, near = cKDTree(character.mesh.vertices).query(positions, k=8)
    dense = np.zeros((len(character.mesh.vertices), character.joint_count))
    np.add.at(dense, (np.arange(len(dense))[:, None], character.skin_indices), character.skin_weights)
    weights = dense[near].mean(axis=1)
    return logic, weights / weights.sum(axis=1, keepdims=True)


def _posed_truth(case, rest: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Rest points (P, 3) moved by the case's skinning transforms blended with ``weights`` (P, J)."""
    rotations = case.rotations
    translations = case.joint_positions - np.einsum("jab,jb->ja", rotations, case.character.joint_positions)
    blended_r = np.einsum("pj,jab->pab", weights, rotations)
    blended_t = weights @ translations
    return np.einsum("pab,pb->pa", blended_r, rest) + blended_t


def finger_chains(names: Sequence[str]) -> dict[tuple[str, str], list[int]]:
    """(side, finger) -> joint indices of that finger, knuckle to tip, for UE and MakeHuman names."""
    out: dict[tuple[str, str], list[int]] = {}
    for j, name in enumerate(names):
        ue, mh = _UE_FINGER.match(name), _MH_FINGER.match(name)
        if ue:
            key = ("left" if name.endswith("_l") else "right", ue.group(1))
        elif mh:
            key = ("left" if ".L" in name else "right", FINGERS[int(mh.group(1)) - 1])
        else:
            continue
        out.setdefault(key, []).append(j)
    return out


def _own(item, data_dir, memo):
    """(logic, limb_joints, truth(case) -> (J, 3) true positions of the logic joints, or None where unknown)."""
    from benchmarks.bench_broad import _own_skeleton

    label = item.label
    if label not in memo:
        character = item.posed.character
        if label == "makehuman":
            logic, weights = makehuman_default_skeleton(character, data_dir)
            rest = logic.world_rest_transforms()[:, :3, 3]
            limb_joints = {"hips": "root", "head": "head", "left_hand": "wrist.L", "right_hand": "wrist.R",
                           "left_foot": "foot.L", "right_foot": "foot.R"}  # fmt: skip
            memo[label] = (logic, limb_joints, lambda case: _posed_truth(case, rest, weights))
        else:
            logic, _, limb_joints = _own_skeleton(character)
            count = character.joint_count

            def truth(case, count=count, extra=logic.joint_count - character.joint_count):
                return np.vstack([case.joint_positions[:count], np.full((extra, 3), np.nan)])

            memo[label] = (logic, limb_joints, truth)
    return memo[label]


# --------------------------------------------------------------------------------------------------
# Evaluation
# --------------------------------------------------------------------------------------------------


def evaluate(cases, *, data_dir: str | None = None, variants: Sequence[bool] = (False, True)) -> list[dict]:
    """One row per case x skeleton x hand fit (``hands`` False: carried rigidly; True: :mod:`rigwarp.hands`)."""
    from groundtruth.characters import default_data_dir
    from groundtruth.judging import end_body_parts, outside_solid, true_end_nodes
    from rigwarp.fit import fit
    from rigwarp.skeleton_io import load_skeleton
    from rigwarp.voxelize import voxelize_mesh

    data = Path(data_dir) if data_dir else default_data_dir()
    foreign = {k: load_skeleton(data / rel, up_axis=up) for k, (rel, up) in FOREIGN.items()}
    memo: dict = {}
    rows = []
    for item in cases:
        case, geometric = item.posed, item.posed.geometric
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            fine = voxelize_mesh(case.mesh, voxel_size=FINE_JUDGE, device="cpu")
        oracle = true_end_nodes(end_body_parts(case.character, case.mesh, geometric), geometric, case.extremities)
        logic, limb_joints, truth = _own(item, data_dir, memo)
        skeletons = {"own": (logic, limb_joints, truth), **{k: (v, None, None) for k, v in foreign.items()}}
        for skeleton, (lg, lj, tr) in skeletons.items():
            for hands in variants:
                row = {"case": case.name, "character": item.label, "pose": case.pose, "skeleton": skeleton,
                       "hands": hands, "height": case.height}  # fmt: skip
                start = time.perf_counter()
                try:
                    rig = fit(lg, geometric, limbs=oracle, limb_joints=lj, mesh=case.mesh, hands=hands)
                except Exception as exc:  # a benchmark reports failures, it does not stop on them
                    row["error"] = f"{type(exc).__name__}: {exc}"[:200]
                    rows.append(row)
                    continue
                row["fit_seconds"] = time.perf_counter() - start
                row["hand_seconds"] = float(rig.diagnostics.get("hand_seconds", 0.0))
                row["mittens"] = int(rig.diagnostics.get("hands_unseparated", 0))
                outside = outside_solid(geometric.solid, rig.positions)
                row["outside"] = int(outside.sum())
                off_mesh = outside_solid(fine, rig.positions)
                row["outside_mesh"] = int(off_mesh.sum())
                row["outside_names"] = [lg.joint_names[j] for j in np.flatnonzero(off_mesh)]
                if tr is not None:
                    row.update(_finger_scores(lg.joint_names, rig.positions, tr(case), case.height))
                rows.append(row)
    return rows


def _finger_scores(names, fitted: np.ndarray, true: np.ndarray, height: float) -> dict:
    chains = finger_chains(names)
    errors = [100.0 * float(np.linalg.norm(fitted[j] - true[j])) / height for c in chains.values() for j in c]
    thumbs_right, thumbs = 0, 0
    for side in ("left", "right"):
        if (side, "thumb") not in chains:
            continue
        thumbs += 1
        fitted_thumb = fitted[chains[side, "thumb"]]
        score = {
            f: float(
                np.mean(np.linalg.norm(fitted_thumb - true[_resampled(chains[side, f], len(fitted_thumb))], axis=1))
            )
            for f in FINGERS
            if (side, f) in chains
        }
        thumbs_right += min(score, key=score.get) == "thumb"
    return {"finger_errors": errors, "thumbs": thumbs, "thumbs_right": thumbs_right}


def _resampled(chain: list[int], count: int) -> list[int]:
    """``count`` joints of ``chain`` spread knuckle to tip (chains of other fingers may be longer or shorter)."""
    return [chain[round(i * (len(chain) - 1) / max(count - 1, 1))] for i in range(count)]


# --------------------------------------------------------------------------------------------------
# Report
# --------------------------------------------------------------------------------------------------


def summarize(rows: list[dict], *, cache: str | None = None) -> str:
    from benchmarks.report import machine_description, markdown_table

    def stats(members):
        errors = [e for r in members for e in r.get("finger_errors", [])]
        thumbs = sum(r.get("thumbs", 0) for r in members)
        return [
            f"{np.mean(errors):.2f}" if errors else "-",
            f"{np.percentile(errors, 95):.2f}" if errors else "-",
            f"{np.max(errors):.2f}" if errors else "-",
            f"{sum(r.get('thumbs_right', 0) for r in members)}/{thumbs}" if thumbs else "-",
            sum(r.get("outside", 0) for r in members),
            sum(r.get("outside_mesh", 0) for r in members),
            sum(r.get("mittens", 0) for r in members),
            sum("error" in r for r in members),
        ]

    header = ["character", "hand fit", "cases", "finger mean %", "finger p95 %", "finger max %", "thumbs right",
              "outside solid", "outside mesh", "hands unseparated", "failed"]  # fmt: skip
    own = [r for r in rows if r["skeleton"] == "own"]
    table = []
    for character in dict.fromkeys(r["character"] for r in own):
        for hands in (False, True):
            members = [r for r in own if r["character"] == character and r["hands"] == hands]
            if members:
                table.append([character, "on" if hands else "off (carried)", len(members), *stats(members)])
    for hands in (False, True):
        members = [r for r in own if r["hands"] == hands]
        if members:
            table.append(["**all**", "on" if hands else "off (carried)", len(members), *stats(members)])
    for hands in (False, True):
        # hands_on_hips: the hands rest on the hips, and the body's fit puts the wrist and the hand's end
        # off the hand (7 % mean error carried or not); the other poses show what the hand fit does.
        members = [r for r in own if r["hands"] == hands and r["pose"] != "hands_on_hips"]
        if members:
            label = "**all but hands_on_hips**"
            table.append([label, "on" if hands else "off (carried)", len(members), *stats(members)])
    foreign_table = []
    for skeleton in dict.fromkeys(r["skeleton"] for r in rows):
        for hands in (False, True):
            members = [r for r in rows if r["skeleton"] == skeleton and r["hands"] == hands]
            if not members:
                continue
            names: dict[str, int] = {}
            for r in members:
                for n in r.get("outside_names", []):
                    names[n] = names.get(n, 0) + 1
            worst = ", ".join(f"{n} ({c})" for n, c in sorted(names.items(), key=lambda kv: -kv[1])[:6])
            foreign_table.append([skeleton, "on" if hands else "off (carried)", len(members),
                                  sum(r.get("outside", 0) for r in members),
                                  sum(r.get("outside_mesh", 0) for r in members), sum("error" in r for r in members),
                                  worst or "-"])  # fmt: skip
    hand_ms = [1000 * r["hand_seconds"] / 2 for r in rows if r.get("hands") and "hand_seconds" in r]
    fit_off = [1000 * r["fit_seconds"] for r in rows if not r.get("hands") and "fit_seconds" in r]
    fit_on = [1000 * r["fit_seconds"] for r in rows if r.get("hands") and "fit_seconds" in r]
    poses = ", ".join(dict.fromkeys(r["pose"] for r in own))
    lines = [
        "## Hands: finger joints and joints outside (issue 17)",
        "",
        f"`python -m benchmarks.bench_hands{' --cache ' + cache if cache else ''}`; {machine_description('cpu')}.",
        "",
        f"Cases: {', '.join(dict.fromkeys(r['character'] for r in own))}, each in {poses}. Limbs by ORACLE end ids "
        "(the true end node of each limb by id, which no user knows), placement `refined`, extraction at the default "
        "0.65 %. "
        'Joints outside: "solid" more than one voxel from the body\'s solid (`groundtruth.judging.outside_solid`, the '
        'broad benchmark\'s judge), "mesh" the same on the posed mesh voxelized at 0.25 % (a finger is 3-4 voxels '
        "thick there, so a finger joint inside the finger counts as inside). Own skeleton (MakeHuman: its 163-bone "
        "`default.mhskel`). Finger joints: knuckles and tips of every "
        'thumb/index/middle/ring/pinky chain, in % of the standing height. "hands unseparated": hands '
        "whose fingers could not be told apart, placed along the hand's axis (flagged in `rig.diagnostics`).",
        "",
        markdown_table(header, table),
        "",
        "Joints outside, every skeleton on the same cases, and the joints most often outside the mesh:",
        "",
        markdown_table(
            ["skeleton", "hand fit", "cases", "outside solid", "outside mesh", "failed", "most often outside the mesh"],
            foreign_table,
        ),
        "",
    ]
    if hand_ms:
        lines += [
            f"Extra time per hand (hand fit on): mean {np.mean(hand_ms):.1f} ms, p95 {np.percentile(hand_ms, 95):.1f} "
            f"ms; whole fit mean {np.mean(fit_off):.0f} ms off, {np.mean(fit_on):.0f} ms on.",
        ]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    from benchmarks.report import update_section

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cache", default=None, help="the broad benchmark's case cache (seed 1), default none")
    parser.add_argument("--characters", nargs="+", default=list(CHARACTERS))
    parser.add_argument("--data-dir", default=None)
    parser.add_argument("--no-write", action="store_true", help="print the section instead of writing it")
    parser.add_argument("--variants", default="both", choices=("both", "off", "on"))
    args = parser.parse_args(argv)
    variants = {"both": (False, True), "off": (False,), "on": (True,)}[args.variants]
    start = time.perf_counter()
    cases = load_hand_cases(args.cache, args.characters, args.data_dir)
    rows = evaluate(cases, data_dir=args.data_dir, variants=variants)
    text = summarize(rows, cache=args.cache)
    text += f"\n\nBenchmark wall time {time.perf_counter() - start:.0f} s."
    print(text)
    for r in rows:
        if "error" in r:
            print("FAILED", r["case"], r["skeleton"], r["hands"], r["error"])
    if not args.no_write:
        update_section("hands", text)
    return 0


if __name__ == "__main__":
    os.environ.setdefault("WARP_CACHE_PATH", str(Path.home() / ".cache" / "warp"))
    raise SystemExit(main())
