"""rigwarp: rig a human-like mesh in any pose with the skeleton of an animation file (UsdSkel / glTF out).

Output, as other Unix tools: stdout carries only the result (the table or summary; with --json one
JSON document), so it can be piped; progress, stage times and warnings go to stderr. -q silences
the progress, -v adds Warp's own start-up output. "rigwarp COMMAND --help" lists a command's options.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
import traceback
import warnings

from ._version import __version__
from .errors import InputError, RigwarpError
from .limb_args import parse_limbs

__all__ = ["main"]

LIMB_NAMES = ("head", "left_hand", "right_hand", "left_foot", "right_foot")


def parse_pairs(items: list[str] | None, flag: str) -> dict[str, str]:
    pairs = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key or not value:
            raise InputError(f"{flag} {item!r}: write tag=NAME, e.g. {flag} left_hand=LeftWrist")
        pairs[key.strip()] = value.strip()
    return pairs


def parse_frames(text: str | None) -> tuple[int, int] | None:
    if text is None:
        return None
    first, _sep, stop = text.partition(":")
    try:
        return int(first), int(stop)
    except ValueError:
        raise InputError(f"--frames {text!r}: write FIRST:STOP, e.g. --frames 0:120") from None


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


_SKINNING_METHODS = {"lbs": "classicLinear", "dqs": "dualQuaternion"}  # --skinning -> skel:skinningMethod


def rig_keywords(args) -> dict:
    """The keywords of :func:`rigwarp.pipeline.rig_to_usd` that `rig`'s options give (all but the
    mesh, skeleton, output and limbs), so `rigwarp pick`'s Rig button runs exactly what `rig` runs."""
    return dict(
        limb_joints=parse_pairs(args.limb_joint, "--limb-joint"),
        joint_placement=args.joint_placement,
        hands=args.hands,
        skeleton_up=args.skeleton_up,
        voxel_size=args.voxel_size,
        voxel_length=args.voxel_length,
        max_voxels=args.max_voxels,
        influences=args.influences,
        frame_range=parse_frames(args.frames),
        stride=args.stride,
        animate=not args.no_motion,
        debug_layer=args.debug_layer,
        device=args.device,
        skinning_method=_SKINNING_METHODS[args.skinning],
    )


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


class _HelpFormatter(argparse.HelpFormatter):
    """Help with each option's default, where it has one worth showing (not None, False or a flag)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        if (
            "default" in text
            or default is None
            or default is False
            or default == argparse.SUPPRESS
            or not action.option_strings
            or action.nargs == 0
        ):
            return text
        shown = " ".join(map(str, default)) if isinstance(default, (list, tuple)) else "%(default)s"
        return f"{text} (default: {shown})"


_OUTPUT_OPTIONS = argparse.ArgumentParser(add_help=False)
"""-q / -v / --debug, accepted before the command (``rigwarp -q rig ...``) and after it (``rig ... -q``).

In the subcommands their default is SUPPRESS: argparse then leaves the value the main parser set
alone unless the option is given after the command too.
"""
_OUTPUT_OPTIONS.add_argument(
    "-q",
    "--quiet",
    action="store_true",
    default=argparse.SUPPRESS,
    help="no progress on stderr, only warnings and errors",
)
_OUTPUT_OPTIONS.add_argument(
    "-v",
    "--verbose",
    action="store_true",
    default=argparse.SUPPRESS,
    help="also Warp's own output (banner, CUDA driver notes, kernel module loads)",
)
_OUTPUT_OPTIONS.add_argument(
    "--debug", action="store_true", default=argparse.SUPPRESS, help="show the full traceback of errors"
)


def _add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--voxel-size", type=float, default=0.0065, help="voxel edge as a fraction of the model's height")
    p.add_argument("--voxel-length", type=float, default=None, help="absolute voxel edge in mesh units (overrides)")
    p.add_argument(
        "--max-voxels",
        type=int,
        default=512**3,
        help="largest grid allowed (default: 512^3); raise it for finer voxels where memory allows",
    )
    p.add_argument("--device", default=None, help="Warp device: cpu, cuda or cuda:N (default: Warp's default)")
    p.add_argument(
        "--strict-device",
        action="store_true",
        help="fail instead of falling back to the CPU when the CUDA device asked for is absent",
    )


def _add_rig_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--limb-joint", nargs="+", metavar="TAG=NAME", help="logic joint for a limb tag, e.g. head=Head")
    p.add_argument(
        "--joint-placement",
        choices=("refined", "arclength", "paper"),
        default="refined",
        help="refined: move joints to the body's evidence (bends, thickness); arclength: arc length per chain "
        "split at the chest; paper: the paper's arc length from the root to each end",
    )
    p.add_argument(
        "--no-hands",
        dest="hands",
        action="store_false",
        help="carry the fingers with the hand instead of refitting them on a finer grid around each hand",
    )
    p.add_argument(
        "--skeleton-up",
        type=str.upper,
        choices=("Y", "Z"),
        default=None,
        help="up axis of the skeleton file's motion (default: detected for BVH, a warning names a Z-up one)",
    )
    p.add_argument("--influences", type=int, default=4, help="joints per vertex in the skin weights")
    p.add_argument(
        "--skinning",
        choices=("lbs", "dqs"),
        default="lbs",
        help="skinning the USD file asks for: linear blend or dual quaternion (glTF has only linear)",
    )
    p.add_argument(
        "--frames", default=None, metavar="FIRST:STOP", help="source frames to retarget, stop exclusive (default: all)"
    )
    p.add_argument("--stride", type=int, default=1, help="retarget every N-th source frame")
    p.add_argument("--no-motion", action="store_true", help="write the rig without the file's motion")
    p.add_argument("--debug-layer", action="store_true", help="also write end nodes as spheres, flow nodes as cubes")
    p.add_argument("--json", action="store_true", help="print a JSON summary on stdout (progress stays on stderr)")
    p.add_argument("--preview", default=None, metavar="PNG", help="also render a front and side picture")


def _add_group_options(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--groups",
        nargs="+",
        default=None,
        metavar="NAME",
        help="keep only these mesh groups/parts (OBJ groups, glTF mesh nodes, USD prims; shell patterns "
        "like 'body' or 'Body*'); default: all but helper groups (helper-*, joint-*)",
    )
    p.add_argument(
        "--exclude-groups",
        nargs="+",
        default=None,
        metavar="NAME",
        help="leave out these mesh groups/parts (names or shell patterns); default: none",
    )


_MESH_HELP = "mesh file: .obj, .ply, .stl, .off, .glb / .gltf or .usd / .usda / .usdc"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="rigwarp",
        description=__doc__,
        formatter_class=lambda prog: argparse.RawDescriptionHelpFormatter(prog, max_help_position=30),
    )
    parser.add_argument("--version", action="version", version=f"rigwarp {__version__}")
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr, only warnings and errors")
    parser.add_argument("-v", "--verbose", action="store_true", help="also Warp's own output (banner, driver notes)")
    parser.add_argument("--debug", action="store_true", help="show the full traceback of errors")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def command(name: str, text: str) -> argparse.ArgumentParser:
        return sub.add_parser(
            name, help=text, description=text, parents=[_OUTPUT_OPTIONS], formatter_class=_HelpFormatter
        )

    p = command("inspect", "extract the geometric skeleton and list its end nodes with the proposed limbs")
    p.add_argument("mesh", help=_MESH_HELP)
    p.add_argument("-o", "--output", default=None, help="write an inspection stage (.usda) for usdview")
    p.add_argument("--preview", default=None, metavar="PNG", help="render the skeleton and proposed labels")
    p.add_argument(
        "--skeleton", default=None, help="BVH or USD file to be fitted: the proposal then matches `rig`'s exactly"
    )
    p.add_argument("--json", action="store_true", help="print the end nodes and proposal as JSON on stdout")
    _add_group_options(p)
    _add_common(p)

    p = command("rig", "rig a mesh with a skeleton file and write UsdSkel or glTF")
    p.add_argument("mesh", help=_MESH_HELP)
    p.add_argument("--skeleton", required=True, help="BVH, USD or glTF/GLB file with the logic skeleton (and motion)")
    p.add_argument(
        "--limbs",
        nargs="+",
        metavar="TAG=ID|X,Y,Z",
        help="end node (id or point) of each limb; 'auto' or omitted: labelled automatically, and a "
        "partial list fixes those limbs and labels the rest",
    )
    p.add_argument("-o", "--output", required=True, help="output .usda / .usdc (UsdSkel) or .glb / .gltf")
    _add_group_options(p)
    _add_common(p)
    _add_rig_options(p)

    p = command("demo", "rig the bundled procedural mannequin with the bundled BVH")
    p.add_argument("-o", "--output", default="demo.usda", help="output .usda / .usdc / .glb")
    _add_common(p)
    _add_rig_options(p)

    p = command("render", "render a picture of a rigwarp output (USD rig or inspection stage, or glTF)")
    p.add_argument("input", help="a .usda / .usdc / .glb / .gltf written by rigwarp rig, demo or inspect")
    p.add_argument("-o", "--output", required=True, help="output .png")
    p.add_argument("--frame", type=int, default=None, help="frame to pose the mesh at (default: bind pose)")
    p.add_argument("--views", nargs="+", default=["front", "side"], help="any of front, side, back, top")
    p.add_argument("--size", default="1200x800", help="image size WIDTHxHEIGHT in pixels")

    p = command("batch", "rig many meshes listed in a CSV or JSON manifest (README: Batch manifest)")
    p.add_argument("manifest", help="a .csv (header row) or .json (list of objects) manifest")
    p.add_argument(
        "--executor",
        choices=("local", "dask", "ray"),
        default="local",
        help="local: worker processes on this machine; dask / ray: one task per row on a cluster "
        "(pip install 'rigwarp[dask]' / 'rigwarp[ray]')",
    )
    p.add_argument(
        "--address",
        default=None,
        help="dask scheduler (tcp://host:8786) or ray cluster (auto, ray://host:10001) address; "
        "default: a local cluster of --jobs workers",
    )
    p.add_argument("-j", "--jobs", type=int, default=1, help="parallel workers (local or a local dask/ray cluster)")
    p.add_argument("--skeleton", default=None, help="skeleton file for rows that name none")
    p.add_argument("--output-dir", default=None, help="folder for relative outputs (default: the manifest's)")
    p.add_argument("--device", default=None, help="Warp device per worker: cpu or cuda (one GPU per task)")
    p.add_argument("--strict-device", action="store_true", help="fail where the CUDA device asked for is absent")
    p.add_argument("--no-resume", action="store_true", help="redo rows whose output is already up to date")
    p.add_argument("--max-voxels", type=int, default=512**3, help="largest grid of every row (default: 512^3)")
    p.add_argument("--json", action="store_true", help="print the rows as JSON on stdout")

    p = command("pick", "pick the five limbs on a local web page, then rig (pip install 'rigwarp[ui]')")
    p.add_argument("mesh", help=_MESH_HELP)
    p.add_argument("--skeleton", required=True, help="BVH, USD or glTF/GLB file with the logic skeleton (and motion)")
    p.add_argument("-o", "--output", default=None, help="file the Rig button writes (default: MESH_rig.usda here)")
    p.add_argument("--port", type=int, default=8080, help="port of the page (0: any free port)")
    p.add_argument("--host", default="127.0.0.1", help="address to serve on (0.0.0.0: reachable from other machines)")
    p.add_argument("--no-browser", action="store_true", help="serve the page without opening a browser")
    _add_group_options(p)
    _add_common(p)
    _add_rig_options(p)  # the Rig button runs `rig` with them, and the command line it shows carries them

    p = command("warmup", "compile rigwarp's Warp kernels once (first run after an install)")
    p.add_argument("--device", default=None, help="Warp device: cpu, cuda or cuda:N (default: Warp's default)")
    p.add_argument("--strict-device", action="store_true", help="fail where the CUDA device asked for is absent")
    return parser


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
            init_warp(verbose=args.verbose)
            if getattr(args, "strict_device", False) and args.device is not None:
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
