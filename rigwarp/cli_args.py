"""The command line's parser: every command's options, and the keywords `rig`'s options give.

Apart from :mod:`rigwarp.cli` so that `rigwarp pick` parses and reproduces a `rig` command line with
exactly `rig`'s parser without importing the CLI that launches it (data flows one way).
"""

from __future__ import annotations

import argparse

from ._version import __version__
from .errors import InputError

DESCRIPTION = """rigwarp: rig a human-like mesh in any pose with the skeleton of an animation file (UsdSkel / glTF out).

Output, as other Unix tools: stdout carries only the result (the table or summary; with --json one
JSON document), so it can be piped; progress, stage times and warnings go to stderr. -q silences
the progress, -v adds Warp's own start-up output. "rigwarp COMMAND --help" lists a command's options.
"""
"""``rigwarp --help``'s text."""

__all__ = ["DESCRIPTION", "build_parser", "parse_frames", "parse_pairs", "rig_keywords"]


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
        description=DESCRIPTION,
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
