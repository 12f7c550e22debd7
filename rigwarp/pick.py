"""``rigwarp pick``: the paper's limb-picking interface as a local web page (viser), then the rig.

The paper's Maya plug-in shows the geometric skeleton (end nodes as spheres, flow nodes as cubes)
and lets the user click the five end nodes. Here the page shows the mesh (semi-transparent), the
curve skeleton, end nodes as spheres labelled with their ids, flow nodes as small cubes, connection
nodes as larger cubes and the tree's root; the automatic proposal (:mod:`rigwarp.auto_limbs`) fills
the five limbs first, each sphere coloured by its label's confidence. The user clicks a sphere (or a
point on the mesh, resolved to an end node by :func:`rigwarp.limb_picks.resolve_limb_nodes`) then a
limb button; Undo takes the last assignment back; a voxel-size slider re-extracts; Rig runs
:func:`rigwarp.pipeline.rig_to_usd` with exactly the keywords ``rigwarp rig`` would, writes the file,
plays the deforming mesh on a timeline slider and shows the equivalent ``rigwarp rig ... --limbs ...``
command.

Three layers, so the logic is testable without a browser:

- :class:`PickState`: assignments, selection and undo, plain Python.
- :class:`PickSession`: the mesh, its skeleton and proposal, point picks, the command line and the
  rig; no viser.
- :func:`serve_pick`: the viser page bound to a session (viser is imported there only: it is the
  optional extra ``rigwarp[ui]``). Its session's extraction, proposal and rigging run in a worker
  process (:class:`_WorkerEngine`) that starts Warp while the page is served and the mesh sent, so
  the page's process imports neither Warp nor scipy and the page comes up before the skeleton.
"""

from __future__ import annotations

import argparse
import contextlib
import shlex
import sys
import threading
import time
import webbrowser
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import InputError, RigwarpError
from .limb_tags import LIMBS
from .types import GeometricSkeleton, Mesh, NodeKind

__all__ = [
    "Assignment",
    "PickSession",
    "PickState",
    "ViewCamera",
    "confidence_color",
    "front_view",
    "intersect_ray",
    "project_to_screen",
    "serve_pick",
]

# rig options that only steer `rigwarp rig`'s printing: left out of the reproduced command line.
_NOT_REPRODUCED = {"mesh", "skeleton", "output", "limbs", "json", "preview", "help", "quiet", "verbose", "debug"}

_UI_MISSING = "rigwarp pick needs the browser extra: pip install 'rigwarp[ui]' (it installs viser)"


@dataclass(frozen=True)
class Assignment:
    """One limb's end node and where it came from.

    Attributes:
        node: End-node id.
        source: ``"proposal"`` (the automatic labels), ``"sphere"`` (a click on the end node) or
            ``"mesh"`` (a click on the mesh, resolved by region).
        confidence: The automatic label's confidence (0..1) for a proposal; 1 for the user's picks.
        point [mesh units]: The clicked point for a ``"mesh"`` pick, else ``None``.
    """

    node: int
    source: str
    confidence: float = 1.0
    point: tuple[float, float, float] | None = None


@dataclass
class PickState:
    """The page's state machine: a selected end node, the five limb assignments, and their undo history.

    A click selects an end node; a limb button assigns the selection to that limb. An end node
    belongs to one limb at most: assigning it to a second limb takes it from the first. Every
    assignment can be undone, in reverse order, back to the proposal.

    Attributes:
        end_nodes: Ids of the skeleton's end nodes.
        assignments: Limb tag -> :class:`Assignment`, for the limbs assigned so far.
        selected: The end node clicked last and not yet assigned, or ``None``.
        selected_source, selected_point: How it was clicked (as :attr:`Assignment.source`), and the point.
    """

    end_nodes: tuple[int, ...]
    assignments: dict[str, Assignment] = field(default_factory=dict)
    selected: int | None = None
    selected_source: str = "sphere"
    selected_point: tuple[float, float, float] | None = None
    _history: list[dict[str, Assignment]] = field(default_factory=list, repr=False)

    @classmethod
    def from_proposal(
        cls, end_nodes: Sequence[int], labels: Mapping[str, int] | None, confidence: Mapping[str, float] | None
    ) -> PickState:
        """A state pre-filled with the automatic labels (``labels`` ``None``: nothing assigned)."""
        state = cls(tuple(int(n) for n in end_nodes))
        for tag in LIMBS:
            if labels is not None and tag in labels:
                state.assignments[tag] = Assignment(int(labels[tag]), "proposal", float((confidence or {})[tag]))
        return state

    def select(self, node: int, *, source: str = "sphere", point: Sequence[float] | None = None) -> None:
        """Select end node ``node`` for the next limb button.

        Raises:
            InputError: If ``node`` is not an end node.
        """
        if int(node) not in self.end_nodes:
            raise InputError(f"node {node} is not an end node")
        self.selected = int(node)
        self.selected_source = source
        self.selected_point = None if point is None else tuple(float(c) for c in point)

    def assign(self, tag: str) -> Assignment:
        """Give the selected end node to limb ``tag`` (taking it from another limb that had it).

        Raises:
            InputError: If ``tag`` is not a limb, or no end node is selected.
        """
        if tag not in LIMBS:
            raise InputError(f"unknown limb {tag!r}; the limbs are {', '.join(LIMBS)}")
        if self.selected is None:
            raise InputError(f"click an end node (a sphere) or a point on the mesh first, then {tag}")
        self._history.append(dict(self.assignments))
        for other, held in list(self.assignments.items()):
            if held.node == self.selected:
                del self.assignments[other]
        pick = Assignment(self.selected, self.selected_source, 1.0, self.selected_point)
        self.assignments[tag] = pick
        self.selected, self.selected_point = None, None
        return pick

    def undo(self) -> bool:
        """Take the last assignment back; ``False`` where there is none to undo."""
        if not self._history:
            return False
        self.assignments = self._history.pop()
        return True

    @property
    def can_undo(self) -> bool:
        return bool(self._history)

    @property
    def complete(self) -> bool:
        """Whether all five limbs have an end node."""
        return all(tag in self.assignments for tag in LIMBS)

    def limbs(self) -> dict[str, int]:
        """Limb tag -> end-node id, in :data:`LIMBS` order, for the limbs assigned."""
        return {tag: self.assignments[tag].node for tag in LIMBS if tag in self.assignments}

    def limbs_items(self) -> list[str]:
        """The ``--limbs`` items (``head=12`` ...) of the limbs assigned."""
        return [f"{tag}={node}" for tag, node in self.limbs().items()]

    def tag_of(self, node: int) -> str | None:
        """The limb end node ``node`` is assigned to, or ``None``."""
        return next((tag for tag, a in self.assignments.items() if a.node == int(node)), None)


def confidence_color(confidence: float) -> tuple[int, int, int]:
    """RGB 0..255 of a label's confidence: red at 0, yellow at 0.5, green at 1."""
    c = float(np.clip(confidence, 0.0, 1.0))
    red = 1.0 if c < 0.5 else 2.0 * (1.0 - c)
    green = 2.0 * c if c < 0.5 else 1.0
    return round(220 * red), round(200 * green), 40


@dataclass(frozen=True)
class ViewCamera:
    """A perspective camera: position and target [mesh units], up direction, vertical field of view [rad]."""

    position: np.ndarray
    look_at: np.ndarray
    up: np.ndarray
    fov: float


def front_view(vertices: np.ndarray, up_axis: str = "Y", *, fov: float = np.radians(40.0)) -> ViewCamera:
    """The page's first camera: from the front (+Z for a Y-up mesh, -Y for Z-up), the whole mesh in view.

    Args:
        vertices [mesh units]: Shape (V, 3).
        up_axis: ``"Y"`` or ``"Z"``.
        fov [rad]: Vertical field of view.
    """
    lo, hi = np.min(vertices, axis=0), np.max(vertices, axis=0)
    center = (lo + hi) / 2.0
    up = np.array([0.0, 0.0, 1.0]) if up_axis == "Z" else np.array([0.0, 1.0, 0.0])
    toward = np.array([0.0, -1.0, 0.0]) if up_axis == "Z" else np.array([0.0, 0.0, 1.0])
    # Far enough for the height and, on a page about as wide as tall, the width; 15% margin.
    half = 0.5 * float(max(np.dot(hi - lo, up), np.linalg.norm(np.cross(hi - lo, up))))
    depth = 0.5 * float(np.dot(hi - lo, np.abs(toward)))
    distance = 1.15 * half / np.tan(fov / 2.0) + depth
    return ViewCamera(center + distance * toward, center, up, float(fov))


def project_to_screen(points: np.ndarray, camera: ViewCamera, width: float, height: float) -> np.ndarray:
    """Pixel coordinates (N, 2), from the top-left corner, of points (N, 3) seen by ``camera`` on a
    ``width`` x ``height`` canvas (three.js's perspective projection: vertical field of view)."""
    forward = camera.look_at - camera.position
    forward = forward / np.linalg.norm(forward)
    right = np.cross(forward, camera.up)
    right = right / np.linalg.norm(right)
    up = np.cross(right, forward)
    rel = np.atleast_2d(points) - camera.position
    depth = rel @ forward
    scale = (height / 2.0) / np.tan(camera.fov / 2.0) / depth
    return np.stack([width / 2.0 + (rel @ right) * scale, height / 2.0 - (rel @ up) * scale], axis=1)


def intersect_ray(vertices: np.ndarray, faces: np.ndarray, origin, direction) -> np.ndarray | None:
    """The nearest point (3,) where a ray hits the mesh, or ``None`` (Moller-Trumbore over all triangles).

    viser reports a click on the mesh as a ray; the point on the surface is what a region pick needs.
    """
    origin = np.asarray(origin, dtype=np.float64)
    direction = np.asarray(direction, dtype=np.float64)
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    e1, e2 = b - a, c - a
    p = np.cross(direction, e2)
    det = np.einsum("ij,ij->i", e1, p)
    ok = np.abs(det) > 1e-12
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = origin - a
    u = np.einsum("ij,ij->i", s, p) * inv
    q = np.cross(s, e1)
    v = (q @ direction) * inv
    t = np.einsum("ij,ij->i", e2, q) * inv
    hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
    if not hit.any():
        return None
    return origin + float(np.min(t[hit])) * direction


def _rig_subparser() -> argparse.ArgumentParser:
    from .cli_args import build_parser

    parser = build_parser()
    commands = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return commands.choices["rig"]


class PickSession:
    """The mesh, its geometric skeleton and proposal, and the page's :class:`PickState`; no viser.

    Args:
        args: ``rigwarp pick``'s parsed options (they carry every ``rig`` option, see :mod:`rigwarp.cli`).
        mesh: The mesh, loaded as ``rig`` would load it (``--groups`` applied).
        on_stage: Called with (stage name, seconds) after each extraction stage run in this process.
        engine: Where the skeleton file is read and extraction, proposal and rigging run: ``None``
            in this process (the skeleton file is read now: a bad one fails here); the page passes its
            worker process (:class:`_WorkerEngine`). Either gives the same results.
    """

    def __init__(self, args: argparse.Namespace, mesh: Mesh, *, on_stage=None, engine=None):
        self.args = args
        self.mesh = mesh
        self.on_stage = on_stage
        self.engine = _LocalEngine(args, mesh) if engine is None else engine
        self.voxel_size = float(args.voxel_size)
        self.voxel_length = args.voxel_length
        self.geometric: GeometricSkeleton | None = None
        self.proposal = None
        self.problem: str | None = None
        self.state = PickState(())
        self.extract_seconds = 0.0

    def extract(self, voxel_size: float | None = None) -> None:
        """Extract the skeleton (at ``voxel_size``, a fraction of the model's height, where given) and
        propose limbs; the state restarts from the proposal (end-node ids change with the grid).

        :attr:`extract_seconds` is the time of the extraction and proposal in the engine (not of
        waiting for a worker to start).

        Raises:
            InputError, SkeletonError: As for :func:`rigwarp.extract.extract_skeleton` (and, with a
                worker, for a bad skeleton file).
        """
        if voxel_size is not None:
            if not voxel_size > 0:
                raise InputError(f"voxel size must be positive, got {voxel_size}")
            self.voxel_size, self.voxel_length = float(voxel_size), None
        geometric, proposal, problem, seconds = self.engine.extract(
            self.voxel_size, self.voxel_length, on_stage=self.on_stage
        )
        self.geometric, self.proposal, self.problem = geometric, proposal, problem
        labels = None if proposal is None else proposal.labels
        confidence = None if proposal is None else proposal.confidence
        self.state = PickState.from_proposal(geometric.end_nodes, labels, confidence)
        self.extract_seconds = seconds

    def select_point(self, point: Sequence[float]) -> int:
        """Select the end node of the limb a point on the mesh lies on (by region, through the body).

        Raises:
            InputError: If the point lies off the body.
        """
        from .limb_picks import resolve_limb_nodes

        try:
            node = resolve_limb_nodes(self.geometric, {"head": tuple(point)}, partial=True)["head"]
        except InputError as exc:  # the message names the limb it was asked for; here no limb is meant yet
            raise InputError("that point " + str(exc).split(": the point ", 1)[-1]) from None
        self.state.select(node, source="mesh", point=point)
        return node

    def hip_and_chest(self) -> tuple[int, int] | None:
        """The rig's root (hip node) and chest node for the five assignments, ``None`` until all five are set."""
        from .fit import assign_root

        if not self.state.complete:
            return None
        try:
            return assign_root(self.geometric, self.state.limbs())
        except RigwarpError:  # a half-made choice (two limbs on one branch) has no root yet
            return None

    @property
    def output(self) -> Path:
        return Path(self.args.output) if self.args.output else Path(f"{Path(self.args.mesh).stem}_rig.usda")

    def rig_argv(self) -> list[str]:
        """``rigwarp rig``'s arguments for the assignments: the mesh, skeleton, output, ``--limbs`` and
        every other ``rig`` option this session was given (or the page changed) that differs from its default.

        Raises:
            InputError: If a limb has no end node yet.
        """
        if not self.state.complete:
            missing = ", ".join(tag for tag in LIMBS if tag not in self.state.assignments)
            raise InputError(f"assign every limb before rigging; missing: {missing}")
        argv = ["rig", str(self.args.mesh), "--skeleton", str(self.args.skeleton), "-o", str(self.output)]
        argv += ["--limbs", *self.state.limbs_items()]
        values = {**vars(self.args), "voxel_size": self.voxel_size, "voxel_length": self.voxel_length}
        for action in _rig_subparser()._actions:
            if not action.option_strings or action.dest in _NOT_REPRODUCED:
                continue
            value = values.get(action.dest, action.default)
            if value == action.default:
                continue
            flag = max(action.option_strings, key=len)
            if action.nargs == 0:
                argv.append(flag)
            elif isinstance(value, (list, tuple)):
                argv += [flag, *map(str, value)]
            else:
                argv += [flag, str(value)]
        return argv

    def command_line(self) -> str:
        """The ``rigwarp rig ... --limbs ...`` command that writes the same file, quoted for a POSIX shell."""
        return "rigwarp " + shlex.join(self.rig_argv())

    def rig(self, *, on_stage=None):
        """Rig with the assignments as ``rigwarp rig`` would with :meth:`rig_argv` (its own parser and
        :func:`rigwarp.cli.rig_keywords`), writing :attr:`output`, in the session's engine.

        Returns:
            The :class:`rigwarp.pipeline.RigResult`.
        """
        return self.engine.rig(self.rig_argv(), on_stage=on_stage)


def _extract(mesh: Mesh, logic, args: argparse.Namespace, voxel_size: float, voxel_length, on_stage, surface):
    """The geometric skeleton of ``mesh`` with ``args``' grid options, the automatic proposal for
    ``logic`` (``None`` with the reason where it cannot be made), and their time [s].

    ``surface`` is the mesh's :class:`~rigwarp.surface_distance.SurfaceDistance`, kept by the caller
    across the voxel-size slider's re-extractions (it keeps its path lengths from earlier ones).
    """
    from .auto_limbs import propose_limbs
    from .errors import SkeletonError
    from .extract import extract_skeleton

    start = time.perf_counter()
    geometric = extract_skeleton(
        mesh,
        voxel_size=voxel_size,
        voxel_length=voxel_length,
        max_voxels=args.max_voxels,
        device=args.device,
        on_stage=on_stage,
    )
    proposal, problem = None, None
    try:
        proposal = propose_limbs(geometric, logic=logic, surface=surface)
    except SkeletonError as exc:  # fewer than five ends: the user can still pick at a finer size
        problem = str(exc)
    return geometric, proposal, problem, time.perf_counter() - start


def _rig_from_argv(mesh: Mesh, argv: list[str], on_stage):
    """What ``rigwarp rig ARGV`` runs, on the mesh already read: ``rig``'s parser, then
    :func:`rigwarp.pipeline.rig_to_usd` with :func:`rigwarp.cli_args.rig_keywords`."""
    from .cli_args import build_parser, rig_keywords
    from .limb_args import parse_limbs
    from .pipeline import rig_to_usd

    args = build_parser().parse_args(argv)
    return rig_to_usd(
        mesh,
        args.skeleton,
        args.output,
        limbs=parse_limbs(args.limbs),
        **rig_keywords(args),
        on_stage=on_stage,
    )


class _LocalEngine:
    """Extraction, proposal and rigging in the calling thread (:class:`PickSession`'s default)."""

    def __init__(self, args: argparse.Namespace, mesh: Mesh):
        from .skeleton_io import load_skeleton

        self.args, self.mesh = args, mesh
        self.logic = load_skeleton(args.skeleton)
        self.surface = None

    def extract(self, voxel_size: float, voxel_length, *, on_stage=None):
        from .surface_distance import SurfaceDistance

        self.surface = self.surface or SurfaceDistance(self.mesh)
        return _extract(self.mesh, self.logic, self.args, voxel_size, voxel_length, on_stage, self.surface)

    def rig(self, argv: list[str], *, on_stage=None):
        return _rig_from_argv(self.mesh, argv, on_stage)

    def close(self) -> None:
        pass


def _start_method() -> str:
    """``fork`` on Linux while this process has one thread (and so, here, has not touched Warp or a
    GPU): the worker then starts without a fresh interpreter, numpy and rigwarp (~0.3 s). ``spawn``
    elsewhere: macOS's system libraries and Windows do not survive a fork."""
    return "fork" if sys.platform.startswith("linux") and threading.active_count() == 1 else "spawn"


class _WorkerEngine:
    """Extraction and rigging in a worker process that owns Warp; the page's process never imports it.

    Why a process and not a thread: importing Warp and scipy, reading the skeleton file and Warp's
    kernel hashing are Python that holds the GIL (~2.5 s of CPU before the first extraction of the
    27K-triangle MakeHuman body); on a thread they would take turns with viser's start and the
    mesh's sending, in a process they run on another core while the page is served. Re-extraction
    and the Rig button run there too, with Warp warm, so the page's process imports neither Warp
    nor scipy. The worker computes exactly what :class:`_LocalEngine` does, on a pickled copy of
    the mesh (the same arrays); its stage lines go to the same stderr.

    Protocol (one request, one reply, in order): ``("mesh", Mesh)`` (no reply), ``("extract",
    voxel_size, voxel_length)`` -> ``(GeometricSkeleton, LimbProposal | None, problem, seconds)``,
    ``("rig", argv)`` -> RigResult, ``("quit",)``. A :class:`RigwarpError` in the worker (a bad
    skeleton file among them) is raised again here, with its message.
    """

    def __init__(self, args: argparse.Namespace, say):
        import multiprocessing

        context = multiprocessing.get_context(_start_method())
        self._conn, child = context.Pipe()
        self._process = context.Process(
            target=_worker_main, args=(child, self._conn, args, say), name="rigwarp pick worker", daemon=True
        )
        self._process.start()
        child.close()
        self._pending: tuple | None = None  # the extraction asked for and not yet received

    def send_mesh(self, mesh: Mesh) -> None:
        self._conn.send(("mesh", mesh))

    def prefetch(self, voxel_size: float, voxel_length) -> None:
        """Ask for an extraction now; :meth:`extract` with the same sizes receives it."""
        if self._pending is None:
            self._pending = ("extract", voxel_size, voxel_length)
            self._conn.send(self._pending)

    def extract(self, voxel_size: float, voxel_length, *, on_stage=None):
        request = ("extract", voxel_size, voxel_length)
        if self._pending is not None and self._pending != request:
            self._pending = None
            with contextlib.suppress(RigwarpError):
                self._receive()  # an extraction nobody waits for any more
        if self._pending is None:
            self._conn.send(request)
        self._pending = None
        return self._receive()

    def rig(self, argv: list[str], *, on_stage=None):
        if self._pending is not None:
            self.extract(*self._pending[1:])
        self._conn.send(("rig", list(argv)))
        return self._receive()

    def _receive(self):
        try:
            status, value = self._conn.recv()
        except (EOFError, OSError):
            self._process.join(1.0)
            raise RuntimeError(f"rigwarp pick's worker process stopped (exit code {self._process.exitcode})") from None
        if status == "error":
            raise value
        if status == "crash":
            raise RuntimeError(f"rigwarp pick's worker process failed:\n{value}")
        return value

    def close(self) -> None:
        with contextlib.suppress(OSError, ValueError):
            self._conn.send(("quit",))
        # A worker still starting Warp (the page stopped on a bad mesh, say) reads the quit only
        # after its imports; it holds nothing worth waiting for.
        self._process.join(1.0)
        if self._process.is_alive():
            self._process.terminate()
            self._process.join(5.0)
        self._conn.close()


def _worker_main(conn, parent_end, args: argparse.Namespace, say) -> None:
    """The worker process of :class:`_WorkerEngine`: starts Warp, then answers requests until
    ``quit`` or until the page's process is gone (its end of the pipe closes)."""
    import queue
    import traceback
    import warnings

    parent_end.close()  # a forked worker holds a copy; the page's end must close when that process ends
    # Requests are read as they come, on a thread: the page's process must not wait on a full pipe
    # (the mesh is ~2 MB) while this one starts Warp.
    requests: queue.Queue = queue.Queue()

    def read() -> None:
        while True:
            try:
                requests.put(conn.recv())
            except (EOFError, OSError):  # the page's process is gone
                requests.put(("quit",))
                return

    threading.Thread(target=read, name="rigwarp pick requests", daemon=True).start()
    try:
        with warnings.catch_warnings():
            from .console import init_warp, show_warnings_once

            show_warnings_once()
            failure = None
            try:
                init_warp(verbose=args.verbose)
                if getattr(args, "strict_device", False) and args.device is not None:
                    from .device import resolve_device

                    resolve_device(args.device, strict=True)
                # Everything the first extraction needs, before the mesh arrives: Warp's kernels, scipy.
                from . import auto_limbs, extract  # noqa: F401
                from .skeleton_io import load_skeleton

                logic = load_skeleton(args.skeleton)
            except RigwarpError as exc:
                failure = exc
            mesh = surface = None
            while True:
                request = requests.get()
                kind = request[0]
                if kind == "quit":
                    return
                if kind == "mesh":
                    mesh, surface = request[1], None
                    continue
                try:
                    if failure is not None:
                        raise failure
                    if kind == "extract":
                        from .surface_distance import SurfaceDistance

                        surface = surface or SurfaceDistance(mesh)
                        reply = ("ok", _extract(mesh, logic, args, request[1], request[2], say.stage, surface))
                    else:
                        reply = ("ok", _rig_from_argv(mesh, request[1], say.stage))
                except RigwarpError as exc:
                    reply = ("error", exc)
                except Exception:
                    reply = ("crash", traceback.format_exc())
                conn.send(reply)
    except KeyboardInterrupt:  # Ctrl+C reaches the whole process group; the page's process reports it
        return


# --------------------------------------------------------------------------------------------------
# The page (viser)
# --------------------------------------------------------------------------------------------------

_MESH_COLOR = (200, 190, 175)
_FREE_END_COLOR = (235, 235, 240)
_SELECTED_COLOR = (40, 120, 255)
_FLOW_COLOR = (90, 90, 100)
_CONNECTION_COLOR = (200, 60, 200)
_ROOT_COLOR = (255, 140, 0)
_HIP_COLOR = (0, 200, 220)


def _box(size: float) -> tuple[np.ndarray, np.ndarray]:
    """A cube's vertices (8, 3) and triangles (12, 3), edge ``size``, centred at the origin."""
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=np.float32) * size / 2
    faces = np.array(
        [[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1], [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4],
         [1, 5, 7], [1, 7, 3]],
        dtype=np.uint32,
    )  # fmt: skip
    return corners, faces


class _Page:
    """The viser scene and controls of one :class:`PickSession`; callbacks run on viser's threads."""

    def __init__(self, server, session: PickSession, say):
        self.server = server
        self.session = session
        self.say = say
        self.lock = threading.RLock()
        self.ends: dict[int, tuple] = {}  # end node -> (sphere handle, label handle)
        self.skeleton_nodes: list = []
        self.result = None
        self.skinned = None
        self.world = None
        self._pending_voxel: float | None = None
        self._build_controls()

    # -- controls ----------------------------------------------------------------------------------
    def _build_controls(self) -> None:
        gui = self.server.gui
        gui.add_markdown("**rigwarp pick**: click a sphere (an end node) or a point on the mesh, then a limb.")
        self.status = gui.add_markdown("Extracting the skeleton...")
        with gui.add_folder("Limbs"):
            self.limb_buttons = {}
            for tag in LIMBS:
                button = gui.add_button(tag)
                button.on_click(lambda _event, tag=tag: self._on_limb(tag))
                self.limb_buttons[tag] = button
            self.undo_button = gui.add_button("Undo")
            self.undo_button.on_click(lambda _event: self._on_undo())
            self.table = gui.add_markdown("")
        self.voxel_slider = gui.add_slider(
            "voxel size [%]", min=0.2, max=2.0, step=0.05, initial_value=round(100 * self.session.voxel_size, 4)
        )
        self.voxel_slider.on_update(lambda _event: self._on_voxel(self.voxel_slider.value))
        self.rig_button = gui.add_button("Rig")
        self.rig_button.on_click(lambda _event: self._on_rig())
        self.command = gui.add_markdown("")
        self.frame_slider = None

    # -- scene -------------------------------------------------------------------------------------
    def show_mesh(self) -> None:
        mesh = self.session.mesh
        scene = self.server.scene
        scene.set_up_direction("+z" if mesh.up_axis == "Z" else "+y")
        # No shadow pass: it doubles the drawing, and a browser without a GPU draws in software.
        scene.configure_default_lights(cast_shadow=False)
        camera = front_view(mesh.vertices, mesh.up_axis)
        initial = self.server.initial_camera
        initial.position, initial.look_at, initial.up = camera.position, camera.look_at, camera.up
        initial.fov = camera.fov
        self.mesh_handle = scene.add_mesh_simple(
            "/mesh",
            vertices=mesh.vertices.astype(np.float32),
            faces=mesh.faces.astype(np.uint32),
            color=_MESH_COLOR,
            opacity=0.35,
            cast_shadow=False,
            receive_shadow=False,
        )
        self.mesh_handle.on_click(self._on_mesh_click)

    def show_skeleton(self) -> None:
        """(Re)draw the curve skeleton and its nodes for the session's current extraction."""
        scene = self.server.scene
        geometric = self.session.geometric
        for handle in self.skeleton_nodes:
            handle.remove()
        self.skeleton_nodes, self.ends = [], {}
        positions = geometric.positions.astype(np.float32)
        child = np.flatnonzero(geometric.parents >= 0)
        segments = np.stack([positions[child], positions[geometric.parents[child]]], axis=1)
        self.skeleton_nodes.append(
            scene.add_line_segments(
                "/skeleton/curve", segments, colors=(40, 40, 40), thickness=2.5, thickness_units="screen"
            )
        )
        voxel = float(geometric.voxel_length)
        extent = float(np.ptp(self.session.mesh.vertices, axis=0).max())
        for name, kind, size, color in (
            ("flow", NodeKind.FLOW, 1.0 * voxel, _FLOW_COLOR),
            ("connection", NodeKind.CONNECTION, 2.5 * voxel, _CONNECTION_COLOR),
        ):
            nodes = np.flatnonzero(geometric.kinds == kind)
            if len(nodes):
                corners, faces = _box(size)
                self.skeleton_nodes.append(
                    scene.add_batched_meshes_simple(
                        f"/skeleton/{name}",
                        corners,
                        faces,
                        batched_wxyzs=np.tile([1.0, 0.0, 0.0, 0.0], (len(nodes), 1)),
                        batched_positions=positions[nodes],
                        batched_colors=color,
                        lod="off",
                    )
                )
        root = positions[geometric.root]
        corners, faces = _box(4.0 * voxel)
        self.skeleton_nodes.append(
            scene.add_mesh_simple("/skeleton/root", corners, faces, color=_ROOT_COLOR, position=root)
        )
        self.skeleton_nodes.append(
            scene.add_label("/skeleton/root_label", "root", position=root, anchor="bottom-right")
        )
        self.hip = scene.add_icosphere("/skeleton/hip", radius=3.0 * voxel, color=_HIP_COLOR, visible=False)
        self.hip_label = scene.add_label("/skeleton/hip_label", "hip (rig root)", anchor="top-right", visible=False)
        self.skeleton_nodes += [self.hip, self.hip_label]
        radius = max(2.0 * voxel, 0.008 * extent)
        for node in geometric.end_nodes.tolist():
            sphere = scene.add_icosphere(
                f"/ends/{node}", radius=radius, color=_FREE_END_COLOR, position=positions[node]
            )
            sphere.on_click(lambda _event, node=node: self._on_sphere(node))
            label = scene.add_label(f"/ends/{node}_label", str(node), position=positions[node], anchor="bottom-left")
            self.ends[node] = (sphere, label)
            self.skeleton_nodes += [sphere, label]
        self.refresh()

    def refresh(self) -> None:
        """Colour the spheres and rewrite the assignment table, the root and the command line."""
        session, state = self.session, self.session.state
        with self.server.atomic():
            for node, (sphere, label) in self.ends.items():
                tag = state.tag_of(node)
                if node == state.selected:
                    sphere.color, text = _SELECTED_COLOR, f"{node} (selected)"
                elif tag is not None:
                    pick = state.assignments[tag]
                    sphere.color, text = confidence_color(pick.confidence), f"{node} {tag}"
                else:
                    sphere.color, text = _FREE_END_COLOR, str(node)
                label.text = text
            rows = ["| limb | end | from | confidence |", "|---|---|---|---|"]
            for tag in LIMBS:
                pick = state.assignments.get(tag)
                if pick is None:
                    rows.append(f"| {tag} | - | | |")
                else:
                    rows.append(f"| {tag} | {pick.node} | {pick.source} | {pick.confidence:.2f} |")
            root = session.hip_and_chest()
            geometric = session.geometric
            rows.append("")
            rows.append(
                f"tree root: node {geometric.root}; rig root (hip): " + ("-" if root is None else f"node {root[0]}")
            )
            self.table.content = "\n".join(rows)
            if root is not None:
                self.hip.position = geometric.positions[root[0]]
                self.hip_label.position = geometric.positions[root[0]]
            self.hip.visible = self.hip_label.visible = root is not None
            self.undo_button.disabled = not state.can_undo
            self.rig_button.disabled = not state.complete
            self.command.content = f"```\n{session.command_line()}\n```" if state.complete else ""

    def _say(self, text: str) -> None:
        self.status.content = text

    def ready_text(self) -> str:
        session = self.session
        geometric = session.geometric
        text = (
            f"Ready: {len(geometric.end_nodes)} end nodes at a voxel edge of {geometric.voxel_length:.4g} "
            f"(extracted in {session.extract_seconds:.2f} s)."
        )
        if session.problem:
            text += f" {session.problem}"
        elif session.proposal is not None and not session.proposal.confident():
            text += " The automatic labels are unsure (red/yellow): check and fix them."
        return text

    # -- callbacks ---------------------------------------------------------------------------------
    def _on_sphere(self, node: int) -> None:
        with self.lock:
            if self.session.geometric is None or node not in self.ends:
                return
            self.session.state.select(node)
            self._say(f"Selected end {node}: press a limb button.")
            self.refresh()

    def _on_mesh_click(self, event) -> None:
        mesh = self.session.mesh
        point = intersect_ray(mesh.vertices, mesh.faces, event.ray_origin, event.ray_direction)
        with self.lock:
            if point is None or self.session.geometric is None:
                return
            try:
                node = self.session.select_point(point)
            except InputError as exc:
                self._say(str(exc))
                return
            coords = ", ".join(f"{c:.3g}" for c in point)
            self._say(f"Point ({coords}) on the mesh lies on the limb of end {node}: press a limb button.")
            self.refresh()

    def _on_limb(self, tag: str) -> None:
        with self.lock:
            try:
                pick = self.session.state.assign(tag)
            except InputError as exc:
                self._say(str(exc))
                return
            self._say(f"{tag} = end {pick.node} ({pick.source}).")
            self.refresh()

    def _on_undo(self) -> None:
        with self.lock:
            self._say("Undone." if self.session.state.undo() else "Nothing to undo.")
            self.refresh()

    def _on_voxel(self, percent: float) -> None:
        # Slider updates arrive while it is dragged: the latest value wins, one extraction at a time.
        self._pending_voxel = round(float(percent) / 100.0, 6)
        if not self.lock.acquire(blocking=False):
            return
        try:
            while self._pending_voxel is not None:
                voxel, self._pending_voxel = self._pending_voxel, None
                if voxel == self.session.voxel_size and self.session.voxel_length is None:
                    continue
                self._say(f"Re-extracting at {100 * voxel:.3g}% ...")
                try:
                    self.session.extract(voxel)
                except InputError as exc:
                    self._say(str(exc))
                    continue
                self.show_skeleton()
                self._say(self.ready_text())
                self.say(f"  re-extracted at {100 * voxel:.3g}% in {self.session.extract_seconds:.2f} s")
        finally:
            self.lock.release()

    def _on_rig(self) -> None:
        with self.lock:
            if not self.session.state.complete:
                self._say("Assign all five limbs first.")
                return
            self._say("Rigging (fit, skin weights, motion, write) ...")
            self.rig_button.disabled = True
            start = time.perf_counter()
            try:
                result = self.session.rig(on_stage=self.say.stage)
            except RigwarpError as exc:  # shown on the page; the server stays up for another try
                self._say(f"Rig failed: {exc}")
                self.rig_button.disabled = False
                return
            self.result = result
            self._show_rig(result)
            seconds = time.perf_counter() - start
            self._say(f"Rigged in {seconds:.1f} s: wrote {result.path}")
            self.say(f"wrote {result.path}")
            self.rig_button.disabled = False

    def _show_rig(self, result) -> None:
        from .retarget import world_animation
        from .transforms import decompose, quaternions

        rig, mesh = result.rig, result.mesh
        scene = self.server.scene
        weights = np.zeros((len(mesh.vertices), rig.joint_count), dtype=np.float32)
        np.put_along_axis(weights, result.joint_indices.astype(np.int64), result.joint_weights.astype(np.float32), 1)
        translations, rotations, _ = decompose(rig.bind_transforms)
        xyzw = quaternions(rotations)
        if self.skinned is not None:
            self.skinned.remove()
        self.mesh_handle.visible = False
        for handle in self.skeleton_nodes:
            handle.visible = False
        self.skinned = scene.add_mesh_skinned(
            "/rigged",
            mesh.vertices.astype(np.float32),
            mesh.faces.astype(np.uint32),
            bone_wxyzs=np.roll(xyzw, 1, axis=1),
            bone_positions=translations,
            skin_weights=weights,
            color=_MESH_COLOR,
        )
        self.world = None if result.animation is None else world_animation(result.animation, rig.parents)
        if self.frame_slider is not None:
            self.frame_slider.remove()
            self.frame_slider = None
        if self.world is not None:
            self.frame_slider = self.server.gui.add_slider(
                "frame", min=0, max=len(self.world) - 1, step=1, initial_value=0
            )
            self.frame_slider.on_update(lambda _event: self._pose(int(self.frame_slider.value)))
            self._pose(0)
        self.command.content = f"```\n{self.session.command_line()}\n```"

    def _pose(self, frame: int) -> None:
        from .transforms import decompose, quaternions

        translations, rotations, _ = decompose(self.world[frame])
        wxyz = np.roll(quaternions(rotations), 1, axis=1)
        with self.server.atomic():
            for j, bone in enumerate(self.skinned.bones):
                bone.wxyz, bone.position = wxyz[j], translations[j]


def _require_viser() -> None:
    """Fail with the install line where viser is missing, before anything else starts."""
    import importlib.util

    try:
        found = importlib.util.find_spec("viser") is not None
    except (ImportError, ValueError):  # ValueError: sys.modules holds None for it (as where blocked)
        found = False
    if not found:
        raise InputError(_UI_MISSING)


def serve_pick(args: argparse.Namespace, say: Callable, *, ready: Callable[[object], None] | None = None) -> int:
    """Serve the picking page for ``args`` (``rigwarp pick``'s options) until interrupted.

    The page comes first, Warp after: a worker process (:class:`_WorkerEngine`) starts Warp and
    scipy and reads the skeleton file while this one imports viser, serves the page, reads the mesh
    and sends it to the page and the worker; the worker extracts the skeleton and proposes the
    limbs, and this process sends them to the page. Each step's time since the call is printed
    (``page served``, ``mesh on the page``, ``first view ready``).

    Args:
        args: As parsed by :func:`rigwarp.cli.build_parser` for ``pick``.
        say: Progress printer (``rigwarp.cli``'s, with ``stage``).
        ready: Called with the page once the skeleton is on it (for tests and timing); ``None``
            serves forever.

    Raises:
        InputError: If viser is not installed, or for a bad mesh, skeleton or port (the page may
            have been up for a moment: it stops).
    """
    start = time.perf_counter()
    _require_viser()
    engine = _WorkerEngine(args, say)  # from here Warp starts on the other core
    server = None
    try:
        import viser

        from .mesh_io import load_mesh

        try:
            server = viser.ViserServer(host=args.host, port=args.port, verbose=False)
        except OSError as exc:
            raise InputError(
                f"cannot serve on {args.host}:{args.port} ({exc.strerror}); choose another --port"
            ) from None
        url = f"http://{args.host}:{server.get_port()}"
        say(f"serving {url} (Ctrl+C stops)")
        say(f"  page served {time.perf_counter() - start:.2f} s after start")
        if not args.no_browser:
            webbrowser.open(url)  # the browser loads viser's client while the mesh is read
        mesh = load_mesh(args.mesh, groups=args.groups, exclude_groups=args.exclude_groups)
        engine.send_mesh(mesh)
        engine.prefetch(float(args.voxel_size), args.voxel_length)
        session = PickSession(args, mesh, on_stage=say.stage, engine=engine)
        page = _Page(server, session, say)
        page.show_mesh()
        say(f"  mesh on the page {time.perf_counter() - start:.2f} s after start ({len(mesh.faces)} triangles)")
        with page.lock:
            session.extract()  # the worker's: the skeleton file is read there
            page.show_skeleton()
            page._say(page.ready_text())
        say(f"  first view ready {time.perf_counter() - start:.2f} s after start (extracted in the worker)")
        if ready is not None:
            ready(page)
            return 0
        while True:
            time.sleep(1.0)
    finally:
        if server is not None:
            server.stop()
        engine.close()
