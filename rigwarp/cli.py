"""The rigwarp command line: inspect a mesh's geometric skeleton, rig it with a skeleton file, batches."""

from __future__ import annotations

import argparse
import json
import sys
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
    def __init__(self, quiet: bool):
        self.quiet = quiet

    def __call__(self, *parts) -> None:
        if not self.quiet:
            print(*parts, flush=True)

    def stage(self, name: str, seconds: float) -> None:
        self(f"  {name:<14} {seconds * 1000:9.1f} ms")


def _end_table(skeleton, labels: dict[str, int] | None = None) -> list[str]:
    by_node = {node: tag for tag, node in (labels or {}).items()}
    segments = {seg.end: seg for seg in skeleton.segments}
    rows = [f"  {'id':>6}  {'x':>9} {'y':>9} {'z':>9}  {'segment':>9}  {'thickness':>9}  label"]
    for node in skeleton.end_nodes:
        x, y, z = skeleton.positions[node]
        segment = segments.get(int(node))
        length = segment.length if segment is not None else float("nan")
        # The limb's thickness near its end: the end node itself sits on the surface.
        tip = segment.nodes[-max(2, len(segment.nodes) // 4) :] if segment is not None else [node]
        rows.append(
            f"  {node:>6}  {x:9.4g} {y:9.4g} {z:9.4g}  {length:9.4g}  "
            f"{skeleton.thickness[tip].max():9.4g}  {by_node.get(int(node), '')}"
        )
    return rows


def _load_kernels(device, say: _Printer) -> None:
    """Load the Warp kernels up front, saying so first: the first run after an install compiles them."""
    import time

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
        labelled = extract_labelled(mesh, logic, device=args.device, on_stage=say.stage, **grid)
        skeleton, proposal = labelled.geometric, labelled.proposal
    except LimbLabelError as exc:
        skeleton, proposal, problem = exc.geometric, exc.proposal, exc
    except SkeletonError as exc:  # fewer than five ends at every size: show the skeleton asked for
        skeleton, proposal, problem = extract_skeleton(mesh, device=args.device, **grid), None, exc
    say(
        f"voxel {skeleton.voxel_length:.4g}, grid {skeleton.solid.shape}, {skeleton.node_count} nodes, "
        f"{len(skeleton.end_nodes)} end nodes, {len(skeleton.connection_nodes)} connection nodes, root {skeleton.root}"
    )
    if logic is None:
        say("no --skeleton given: the proposal uses human proportions (rig uses the skeleton's own)")
    labels = proposal.labels if proposal is not None else None
    for row in _end_table(skeleton, labels):
        say(row)
    if proposal is not None:
        say(f"proposed limbs (left/right decided by: {proposal.front_cue}):")
        for tag, node in proposal.labels.items():
            runner = proposal.runner_up.get(tag)
            say(f"  {tag:<11} end {node:<6} confidence {proposal.confidence[tag]:.2f}   runner-up {runner}")
    if problem is not None:
        say(str(problem))
    elif proposal is not None:
        say(f"to rig with these (edit any that are wrong): {format_limbs_line(proposal.labels)}")
    if proposal is not None and problem is not None and not isinstance(problem, NotHumanError):
        say(f"to rig, check and complete: {format_limbs_line(proposal.labels)}")
    if args.output:
        path = write_inspect_stage(args.output, mesh, skeleton, labels=labels)
        say(f"wrote {path} (open in usdview; each end node is a sphere prim end_<id>)")
    if args.preview:
        from .render import render_preview

        say(f"wrote {render_preview(args.preview, mesh, skeleton=skeleton, labels=labels)}")
    return 0


_SKINNING_METHODS = {"lbs": "classicLinear", "dqs": "dualQuaternion"}  # --skinning -> skel:skinningMethod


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
        limb_joints=parse_pairs(args.limb_joint, "--limb-joint"),
        joint_placement=args.joint_placement,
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
        on_stage=say.stage,
        skinning_method=_SKINNING_METHODS[args.skinning],
    )
    rig = result.rig
    say(f"  {'total':<14} {sum(result.timings.values()) * 1000:9.1f} ms")
    say("limbs: " + ", ".join(f"{tag}=end {node}" for tag, node in rig.limb_nodes.items()))
    if result.proposal is not None:
        lowest = min(result.proposal.confidence.values())
        edge = rig.geometric.voxel_length
        say(f"labelled automatically at a voxel edge of {edge:.4g} (lowest confidence {lowest:.2f})")
    say(f"root: hip node {rig.hip_node}, chest node {rig.chest_node}; {rig.joint_count} joints")
    if result.animation is not None:
        count = result.animation.frame_count
        say(f"motion: {count} frame{'s' if count != 1 else ''} at {result.animation.frames_per_second:.4g} fps")
    if result.path is not None:
        say(f"wrote {result.path}")
    if args.preview:
        from .render import render_preview

        preview = render_preview(
            args.preview, result.mesh, rig=rig, weights=(result.joint_indices, result.joint_weights)
        )
        say(f"wrote {preview}")
    if args.json:
        summary = {
            "output": str(result.path) if result.path else None,
            "limbs": rig.limb_nodes,
            "hip_node": rig.hip_node,
            "chest_node": rig.chest_node,
            "end_nodes": {int(n): rig.geometric.positions[n].round(6).tolist() for n in rig.geometric.end_nodes},
            "joints": {n: rig.positions[i].round(6).tolist() for i, n in enumerate(rig.joint_names)},
            "timings": result.timings,
            "voxel_length": float(rig.geometric.voxel_length),
            "limb_confidence": None if result.proposal is None else result.proposal.confidence,
            "diagnostics": rig.diagnostics,
        }
        print(json.dumps(summary, indent=2))
    return 0


def _cmd_demo(args, say: _Printer) -> int:
    from .scenes.mannequin import DEMO_BVH_PATH, build_mannequin, load_demo_limbs
    from .skeleton_io import load_skeleton

    say("building the procedural mannequin (bundled demo scene)")
    mannequin = build_mannequin(pose="demo")
    skeleton = load_skeleton(DEMO_BVH_PATH)
    limbs = {tag: tuple(float(c) for c in point) for tag, point in load_demo_limbs().items()}
    return _cmd_rig(args, say, mesh=mannequin.mesh, skeleton=skeleton, limbs=limbs)


def _cmd_render(args, say: _Printer) -> int:
    from .render import render_usd

    width, _, height = args.size.partition("x")
    try:
        size = (int(width), int(height))
    except ValueError:
        raise InputError(f"--size {args.size!r}: write WIDTHxHEIGHT, e.g. 1200x800") from None
    path = render_usd(args.input, args.output, frame=args.frame, views=tuple(args.views), size=size)
    say(f"wrote {path}")
    return 0


def _cmd_batch(args, say: _Printer) -> int:
    import dataclasses

    from .batch import format_summary, run_batch

    def on_row(row) -> None:
        say(f"  [{row.status}] {row.mesh} -> {row.output} ({row.seconds:.2f} s) {row.message or ''}".rstrip())

    rows = run_batch(
        args.manifest,
        jobs=args.jobs,
        skeleton=args.skeleton,
        output_dir=args.output_dir,
        device=args.device,
        resume=not args.no_resume,
        on_row=on_row,
        max_voxels=args.max_voxels,
    )
    say(format_summary(rows))
    if args.json:
        print(
            json.dumps(
                [{k: str(v) if k in ("mesh", "output") else v for k, v in dataclasses.asdict(r).items()} for r in rows],
                indent=2,
            )
        )
    return 1 if any(r.status == "failed" for r in rows) else 0


def _cmd_warmup(args, say: _Printer) -> int:
    from .warmup import load_kernels

    say("compiling or loading rigwarp's Warp kernels (the first run after an install compiles for a few seconds)")
    for name, seconds in load_kernels(args.device).items():
        say(f"  {name:<10} {seconds * 1000:9.1f} ms")
    return 0


def _add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--voxel-size", type=float, default=0.0065, help="voxel edge as a fraction of the model's height")
    p.add_argument("--voxel-length", type=float, default=None, help="absolute voxel edge in mesh units (overrides)")
    p.add_argument(
        "--max-voxels",
        type=int,
        default=512**3,
        help="largest grid allowed (default 512^3); raise it for finer voxels where memory allows",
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
        help="skinning the USD file asks for: linear blend or dual quaternion (glTF has only linear; default: lbs)",
    )
    p.add_argument("--frames", default=None, metavar="FIRST:STOP", help="source frames to retarget (stop exclusive)")
    p.add_argument("--stride", type=int, default=1, help="retarget every N-th source frame")
    p.add_argument("--no-motion", action="store_true", help="write the rig without the file's motion")
    p.add_argument("--debug-layer", action="store_true", help="also write end nodes as spheres, flow nodes as cubes")
    p.add_argument("--json", action="store_true", help="print a JSON summary")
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


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="rigwarp", description=__doc__)
    parser.add_argument("--debug", action="store_true", help="show the full traceback of errors")
    parser.add_argument("-q", "--quiet", action="store_true", help="print nothing but errors")
    parser.add_argument("--version", action="version", version=f"rigwarp {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("inspect", help="extract the geometric skeleton and list its end nodes")
    p.add_argument("mesh")
    p.add_argument("-o", "--output", default=None, help="write an inspection stage (.usda) for usdview")
    p.add_argument("--preview", default=None, metavar="PNG", help="render the skeleton and proposed labels")
    p.add_argument(
        "--skeleton", default=None, help="BVH or USD file to be fitted: the proposal then matches `rig`'s exactly"
    )
    _add_group_options(p)
    _add_common(p)

    p = sub.add_parser("rig", help="rig a mesh with a skeleton file and write UsdSkel")
    p.add_argument("mesh")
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

    p = sub.add_parser("demo", help="rig the bundled procedural mannequin with the bundled BVH")
    p.add_argument("-o", "--output", default="demo.usda", help="output .usda / .usdc / .glb (default demo.usda)")
    _add_common(p)
    _add_rig_options(p)

    p = sub.add_parser("render", help="render a picture of a rigwarp USD stage (rig or inspection)")
    p.add_argument("input", help="a .usda / .usdc written by rigwarp rig, demo or inspect")
    p.add_argument("-o", "--output", required=True, help="output .png")
    p.add_argument("--frame", type=int, default=None, help="time code to pose the mesh at (default: bind pose)")
    p.add_argument("--views", nargs="+", default=["front", "side"], help="front, side, back, top")
    p.add_argument("--size", default="1200x800", help="image size WIDTHxHEIGHT in pixels")

    p = sub.add_parser("batch", help="rig many meshes listed in a CSV or JSON manifest")
    p.add_argument("manifest")
    p.add_argument("-j", "--jobs", type=int, default=1, help="parallel worker processes")
    p.add_argument("--skeleton", default=None, help="skeleton file for rows that name none")
    p.add_argument("--output-dir", default=None, help="folder for relative outputs")
    p.add_argument("--device", default=None, help="Warp device per worker: cpu or cuda")
    p.add_argument("--strict-device", action="store_true", help="fail where the CUDA device asked for is absent")
    p.add_argument("--no-resume", action="store_true", help="redo rows whose output is already up to date")
    p.add_argument("--max-voxels", type=int, default=512**3, help="largest grid of every row (default 512^3)")
    p.add_argument("--json", action="store_true", help="print the rows as JSON")

    p = sub.add_parser("warmup", help="compile rigwarp's Warp kernels once (first run after an install)")
    p.add_argument("--device", default=None, help="Warp device: cpu, cuda or cuda:N")
    p.add_argument("--strict-device", action="store_true", help="fail where the CUDA device asked for is absent")
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    say = _Printer(args.quiet)
    commands = {
        "inspect": _cmd_inspect,
        "rig": _cmd_rig,
        "demo": _cmd_demo,
        "render": _cmd_render,
        "batch": _cmd_batch,
        "warmup": _cmd_warmup,
    }
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("default")
            warnings.showwarning = lambda message, *rest: print(f"warning: {message}", file=sys.stderr)
            import warp as wp

            wp.config.quiet = True  # no start-up banner
            wp.config.log_level = wp.LOG_WARNING  # no per-module load lines: the stages print their times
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


if __name__ == "__main__":
    sys.exit(main())
