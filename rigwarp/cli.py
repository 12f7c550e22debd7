"""rigwarp: rig a human-like mesh in any pose with the skeleton of an animation file (UsdSkel / glTF out).

Output, as other Unix tools: stdout carries only the result (the table or summary; with --json one
JSON document), so it can be piped; progress, stage times and warnings go to stderr. -q silences
the progress, -v adds Warp's own start-up output. "rigwarp COMMAND --help" lists a command's options.
"""

from __future__ import annotations

import json
import sys
import threading
import time
import traceback
import warnings

from .cli_args import build_parser, rig_keywords
from .errors import InputError, RigwarpError
from .limb_args import parse_limbs

__all__ = ["main"]

LIMB_NAMES = ("head", "left_hand", "right_hand", "left_foot", "right_foot")


class _Printer:
    """Progress to stderr (silenced by ``-q``); the result to stdout (to stderr under ``--json``).

    ``say(...)`` is progress; ``say.result(...)`` a line of the command's result, which with
    ``--json`` is progress too, so stdout holds the JSON document alone.
    """

    # A stage still running after PROGRESS_AFTER_S says so, then again every PROGRESS_EVERY_S: the
    # stage lines come only when a stage ends, and a fine grid or a million-triangle write runs for
    # many seconds. Short stages (most of them) stay one line each.
    PROGRESS_AFTER_S = 2.0
    PROGRESS_EVERY_S = 5.0

    def __init__(self, quiet: bool, *, json_output: bool = False):
        self.quiet = quiet
        self.json_output = json_output
        self._running: threading.Event | None = None

    def __call__(self, *parts) -> None:
        if not self.quiet:
            print(*parts, file=sys.stderr, flush=True)

    def result(self, *parts) -> None:
        if self.json_output:
            self(*parts)
        else:
            print(*parts, flush=True)

    def stage_started(self, name: str) -> None:
        """Watch a stage from another thread: a line once it has run PROGRESS_AFTER_S, then every
        PROGRESS_EVERY_S, until :meth:`stage` reports its end."""
        self.stop_progress()
        if self.quiet:
            return
        done = self._running = threading.Event()

        def watch() -> None:
            start = time.perf_counter()
            wait = self.PROGRESS_AFTER_S
            while not done.wait(wait):
                self(f"  {name:<14} running, {time.perf_counter() - start:.0f} s so far")
                wait = self.PROGRESS_EVERY_S

        threading.Thread(target=watch, name=f"rigwarp progress: {name}", daemon=True).start()

    def stop_progress(self) -> None:
        """End the watch of the running stage (one that failed never reports its end)."""
        if self._running is not None:
            self._running.set()
            self._running = None

    def stage(self, name: str, seconds: float) -> None:
        self.stop_progress()
        self(f"  {name:<14} {seconds * 1000:9.1f} ms")


def _end_rows(skeleton, labels: dict[str, int] | None = None) -> list[dict]:
    """One record per end node: id, position, its segment's length and the limb's thickness near it."""
    by_node = {node: tag for tag, node in (labels or {}).items()}
    segments = {seg.end: seg for seg in skeleton.segments}
    rows = []
    for node in skeleton.end_nodes:
        segment = segments.get(int(node))
        # The limb's thickness near its end: the end node itself sits on the surface.
        tip = segment.nodes[-max(2, len(segment.nodes) // 4) :] if segment is not None else [node]
        rows.append(
            {
                "id": int(node),
                "position": [round(float(c), 6) for c in skeleton.positions[node]],
                "segment_length": None if segment is None else float(segment.length),
                "thickness": float(skeleton.thickness[tip].max()),
                "label": by_node.get(int(node)),
            }
        )
    return rows


def _end_table(skeleton, labels: dict[str, int] | None = None) -> list[str]:
    lines = [f"  {'id':>6}  {'x':>9} {'y':>9} {'z':>9}  {'segment':>9}  {'thickness':>9}  label"]
    for row in _end_rows(skeleton, labels):
        x, y, z = row["position"]
        length = float("nan") if row["segment_length"] is None else row["segment_length"]
        label = row["label"] or ""
        lines.append(f"  {row['id']:>6}  {x:9.4g} {y:9.4g} {z:9.4g}  {length:9.4g}  {row['thickness']:9.4g}  {label}")
    return lines


def _load_kernels(device, say: _Printer) -> None:
    """Load the Warp kernels up front, saying so first: the first run after an install compiles them."""
    from .warmup import load_kernels

    say("  loading Warp kernels (compiled once after an install; `rigwarp warmup` does it ahead)")
    start = time.perf_counter()
    load_kernels(device)
    say.stage("kernels", time.perf_counter() - start)


def _cmd_inspect(args, say: _Printer) -> int:
    from .auto_limbs import LimbLabelError, NotHumanError, format_limbs_line
    from .errors import SkeletonError
    from .mesh_io import load_mesh
    from .pipeline import extract_labelled, extract_skeleton
    from .skeleton_io import load_skeleton
    from .usdskel import write_inspect_stage

    mesh = load_mesh(args.mesh, groups=args.groups, exclude_groups=args.exclude_groups)
    logic = load_skeleton(args.skeleton) if args.skeleton else None
    say(f"{args.mesh}: {len(mesh.vertices)} vertices, {len(mesh.faces)} triangles, extent {mesh.extent:.4g}")
    _load_kernels(args.device, say)
    grid = dict(voxel_size=args.voxel_size, voxel_length=args.voxel_length, max_voxels=args.max_voxels)
    # The same extraction and labelling as `rig` (finer grids where the labels are unsure), so both
    # propose the same limbs for the same mesh and skeleton.
    problem = None
    try:
        labelled = extract_labelled(
            mesh, logic, device=args.device, on_stage=say.stage, on_stage_start=say.stage_started, **grid
        )
        skeleton, proposal = labelled.geometric, labelled.proposal
    except LimbLabelError as exc:
        skeleton, proposal, problem = exc.geometric, exc.proposal, exc
    except SkeletonError as exc:  # fewer than five ends at every size: show the skeleton asked for
        skeleton, proposal, problem = extract_skeleton(mesh, device=args.device, **grid), None, exc
    say.result(
        f"voxel {skeleton.voxel_length:.4g}, grid {skeleton.solid.shape}, {skeleton.node_count} nodes, "
        f"{len(skeleton.end_nodes)} end nodes, {len(skeleton.connection_nodes)} connection nodes, root {skeleton.root}"
    )
    if logic is None:
        say("no --skeleton given: the proposal uses human proportions (rig uses the skeleton's own)")
    labels = proposal.labels if proposal is not None else None
    for row in _end_table(skeleton, labels):
        say.result(row)
    if proposal is not None:
        say.result(f"proposed limbs (left/right decided by: {proposal.front_cue}):")
        for tag, node in proposal.labels.items():
            runner = proposal.runner_up.get(tag)
            say.result(f"  {tag:<11} end {node:<6} confidence {proposal.confidence[tag]:.2f}   runner-up {runner}")
    limbs_line = None if proposal is None else format_limbs_line(proposal.labels)
    if problem is not None:
        say.result(str(problem))
    elif proposal is not None:
        say.result(f"to rig with these (edit any that are wrong): {limbs_line}")
    if proposal is not None and problem is not None and not isinstance(problem, NotHumanError):
        say.result(f"to rig, check and complete: {limbs_line}")
    written = []
    if args.output:
        path = write_inspect_stage(args.output, mesh, skeleton, labels=labels)
        written.append(str(path))
        say.result(f"wrote {path} (open in usdview; each end node is a sphere prim end_<id>)")
    if args.preview:
        from .render import render_preview

        preview = render_preview(args.preview, mesh, skeleton=skeleton, labels=labels)
        written.append(str(preview))
        say.result(f"wrote {preview}")
    if args.json:
        summary = {
            "mesh": str(args.mesh),
            "vertex_count": len(mesh.vertices),
            "face_count": len(mesh.faces),
            "voxel_length": float(skeleton.voxel_length),
            "grid": [int(n) for n in skeleton.solid.shape],
            "node_count": int(skeleton.node_count),
            "root": int(skeleton.root),
            "end_nodes": _end_rows(skeleton, labels),
            "proposal": None
            if proposal is None
            else {
                "limbs": {tag: int(node) for tag, node in proposal.labels.items()},
                "confidence": {tag: float(c) for tag, c in proposal.confidence.items()},
                "runner_up": {tag: None if n is None else int(n) for tag, n in proposal.runner_up.items()},
                "front_cue": proposal.front_cue,
                "limbs_line": limbs_line,
            },
            "problem": None if problem is None else str(problem),
            "written": written,
        }
        _print_json(summary)
    return 0


def _cmd_rig(args, say: _Printer, *, mesh=None, skeleton=None, limbs=None) -> int:
    from .pipeline import rig_to_usd

    if limbs is None:
        limbs = "auto" if not args.limbs or args.limbs == ["auto"] else parse_limbs(args.limbs)
    if mesh is None and (getattr(args, "groups", None) or getattr(args, "exclude_groups", None)):
        from .mesh_io import load_mesh

        mesh = load_mesh(args.mesh, groups=args.groups, exclude_groups=args.exclude_groups)
    mesh_label = args.mesh if mesh is None else mesh.name
    say(f"rigging {mesh_label} with {args.skeleton if skeleton is None else skeleton.source}")
    _load_kernels(args.device, say)
    result = rig_to_usd(
        mesh if mesh is not None else args.mesh,
        skeleton if skeleton is not None else args.skeleton,
        args.output,
        limbs=limbs,
        **rig_keywords(args),
        on_stage=say.stage,
        on_stage_start=say.stage_started,
    )
    rig = result.rig
    say(f"  {'total':<14} {sum(result.timings.values()) * 1000:9.1f} ms")
    say.result("limbs: " + ", ".join(f"{tag}=end {node}" for tag, node in rig.limb_nodes.items()))
    if result.proposal is not None:
        lowest = min(result.proposal.confidence.values())
        edge = rig.geometric.voxel_length
        say.result(f"labelled automatically at a voxel edge of {edge:.4g} (lowest confidence {lowest:.2f})")
    say.result(f"root: hip node {rig.hip_node}, chest node {rig.chest_node}; {rig.joint_count} joints")
    if result.animation is not None:
        count = result.animation.frame_count
        fps = result.animation.frames_per_second
        say.result(f"motion: {count} frame{'s' if count != 1 else ''} at {fps:.4g} fps")
    if result.path is not None:
        say.result(f"wrote {result.path}")
    preview = None
    if args.preview:
        from .render import render_preview

        preview = render_preview(
            args.preview, result.mesh, rig=rig, weights=(result.joint_indices, result.joint_weights)
        )
        say.result(f"wrote {preview}")
    if args.json:
        summary = {
            "output": str(result.path) if result.path else None,
            "preview": None if preview is None else str(preview),
            "limbs": rig.limb_nodes,
            "hip_node": rig.hip_node,
            "chest_node": rig.chest_node,
            "end_nodes": {int(n): rig.geometric.positions[n].round(6).tolist() for n in rig.geometric.end_nodes},
            "joints": {n: rig.positions[i].round(6).tolist() for i, n in enumerate(rig.joint_names)},
            "frame_count": None if result.animation is None else result.animation.frame_count,
            "frames_per_second": None if result.animation is None else result.animation.frames_per_second,
            "timings": result.timings,
            "voxel_length": float(rig.geometric.voxel_length),
            "limb_confidence": None if result.proposal is None else result.proposal.confidence,
            "diagnostics": rig.diagnostics,
        }
        _print_json(summary)
    return 0


def _json_ready(value):
    """``value`` with numpy scalars as Python numbers and non-finite floats as ``None`` (strict JSON)."""
    import math

    if isinstance(value, dict):
        return {str(k): _json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_ready(v) for v in value]
    if hasattr(value, "item") and callable(value.item) and getattr(value, "ndim", 1) == 0:
        value = value.item()  # a numpy scalar
    if hasattr(value, "tolist"):
        return _json_ready(value.tolist())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _print_json(value) -> None:
    """The command's whole stdout: one strict JSON document (no NaN, which json.loads of other languages refuse)."""
    print(json.dumps(_json_ready(value), indent=2, allow_nan=False), flush=True)


def _cmd_demo(args, say: _Printer) -> int:
    from .scenes.mannequin import DEMO_BVH_PATH, build_mannequin, load_demo_limbs
    from .skeleton_io import load_skeleton

    say("building the procedural mannequin (bundled demo scene)")
    mannequin = build_mannequin(pose="demo")
    skeleton = load_skeleton(DEMO_BVH_PATH)
    limbs = {tag: tuple(float(c) for c in point) for tag, point in load_demo_limbs().items()}
    return _cmd_rig(args, say, mesh=mannequin.mesh, skeleton=skeleton, limbs=limbs)


def _cmd_render(args, say: _Printer) -> int:
    from .render import render_file

    width, _, height = args.size.partition("x")
    try:
        size = (int(width), int(height))
    except ValueError:
        raise InputError(f"--size {args.size!r}: write WIDTHxHEIGHT, e.g. 1200x800") from None
    path = render_file(args.input, args.output, frame=args.frame, views=tuple(args.views), size=size)
    say.result(f"wrote {path}")
    return 0


class _BatchProgress:
    """Rows done / failed and the ETA on stderr: a tqdm bar where tqdm is installed, else one line a row."""

    def __init__(self, say: _Printer, total: int):
        self.say = say
        self.failed = 0
        self.bar = None
        if say.quiet:
            return
        try:
            from tqdm import tqdm
        except ImportError:
            return
        self.bar = tqdm(total=total, unit="row", file=sys.stderr, dynamic_ncols=True, desc="batch")

    def __call__(self, row) -> None:
        self.failed += row.status == "failed"
        line = f"  [{row.status}] {row.mesh.name} -> {row.output.name} ({row.seconds:.2f} s) {row.message or ''}"
        if self.bar is None:
            self.say(line.rstrip())
            return
        if row.status == "failed":
            self.bar.write(line.rstrip(), file=sys.stderr)
        self.bar.set_postfix(failed=self.failed, refresh=False)
        self.bar.update(1)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _cmd_batch(args, say: _Printer) -> int:
    import dataclasses

    from .batch import format_summary, read_manifest, run_batch

    total = len(
        read_manifest(args.manifest, skeleton=args.skeleton, output_dir=args.output_dir, max_voxels=args.max_voxels)
    )
    progress = _BatchProgress(say, total)
    try:
        rows = run_batch(
            args.manifest,
            jobs=args.jobs,
            skeleton=args.skeleton,
            output_dir=args.output_dir,
            device=args.device,
            resume=not args.no_resume,
            on_row=progress,
            max_voxels=args.max_voxels,
            executor=args.executor,
            address=args.address,
            verbose=args.verbose,
        )
    finally:
        progress.close()
    say.result(format_summary(rows))
    if args.json:
        _print_json(
            [{k: str(v) if k in ("mesh", "output") else v for k, v in dataclasses.asdict(r).items()} for r in rows]
        )
    return 1 if any(r.status == "failed" for r in rows) else 0


def _cmd_pick(args, say: _Printer) -> int:
    from .pick import serve_pick  # viser is imported in there, only for this command

    return serve_pick(args, say)


def _cmd_warmup(args, say: _Printer) -> int:
    from .warmup import load_kernels

    say("compiling or loading rigwarp's Warp kernels (the first run after an install compiles for a few seconds)")
    for name, seconds in load_kernels(args.device).items():
        say.result(f"  {name:<10} {seconds * 1000:9.1f} ms")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    say = _Printer(args.quiet, json_output=getattr(args, "json", False))
    commands = {
        "inspect": _cmd_inspect,
        "rig": _cmd_rig,
        "demo": _cmd_demo,
        "render": _cmd_render,
        "batch": _cmd_batch,
        "warmup": _cmd_warmup,
        "pick": _cmd_pick,
    }
    try:
        with warnings.catch_warnings():
            from .console import init_warp, show_warnings_once

            show_warnings_once()
            # Before anything else touches Warp: its banner and driver notes print at the first init.
            # `pick` starts Warp in its worker process instead, once its page is served (rigwarp.pick).
            if args.command != "pick":
                init_warp(verbose=args.verbose)
            if args.command != "pick" and getattr(args, "strict_device", False) and args.device is not None:
                from .device import resolve_device

                resolve_device(args.device, strict=True)
            return commands[args.command](args, say)
    except RigwarpError as exc:
        if args.debug:
            traceback.print_exc()
        print(f"rigwarp {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("rigwarp: interrupted", file=sys.stderr)
        return 130
    finally:
        say.stop_progress()


if __name__ == "__main__":
    sys.exit(main())
