"""Benchmark of ``rigwarp pick``'s start-up, seen from a client of its page.

Runs ``rigwarp pick MESH --skeleton BVH --no-browser --port N`` as a subprocess and, as a browser
would, polls the page over HTTP and then listens on viser's websocket (the same messages a browser
gets: the scene backlog on connecting, then every later update). It records, in seconds after the
command was started:

- ``http``: the page answers HTTP (the browser could load it);
- ``mesh``: the mesh's scene message has arrived;
- ``skeleton``: the first end-node sphere has arrived;
- ``ready``: the status line says ``Ready:`` (skeleton, nodes and the proposal's table are all sent);
- ``reextract``: after that, the voxel-size slider is moved (a client update message, as the
  browser sends one) and the time until ``Ready:`` again.

Nothing is drawn: headless Chromium's software WebGL adds its own seconds (see the README). Median
and all runs are printed, with the load average before the first run.

    python benchmarks/bench_pick.py [--mesh MESH] [--skeleton BVH] [--runs 3] [--device cpu] [--write]

``--write`` regenerates the ``pick`` section of BENCHMARKS.md (medians, every run, the load).
"""

from __future__ import annotations

import argparse
import os
import socket
import statistics
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

_DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
_EVENTS = ("http", "mesh", "skeleton", "ready", "reextract")
# The camera message a browser sends on loading the page (any pose: the page's own camera is not needed).
_CAMERA = {
    "type": "ViewerCameraMessage",
    "wxyz": (1.0, 0.0, 0.0, 0.0),
    "position": (0.0, 0.0, 10.0),
    "fov": 0.7,
    "near": 0.01,
    "far": 1000.0,
    "image_height": 650,
    "image_width": 1200,
    "look_at": (0.0, 0.0, 0.0),
    "up_direction": (0.0, 1.0, 0.0),
}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _decode(raw: bytes, zstd) -> list[dict]:
    """The messages of one server frame (viser's layout: two uint64 sizes, zstd msgpack, raw buffers)."""
    import msgspec

    size = int.from_bytes(raw[:8], "little")
    compressed = int.from_bytes(raw[8:16], "little")
    return msgspec.msgpack.decode(zstd.decompress(raw[16 : 16 + compressed], max_output_size=size))["messages"]


def _is_ready(message: dict) -> bool:
    text = (message.get("updates") or {}).get("_markdown")
    return message["type"] == "GuiUpdateMessage" and isinstance(text, str) and text.startswith("Ready:")


def run_once(mesh: Path, skeleton: Path, device: str, *, timeout: float = 120.0) -> dict[str, float]:
    """Start one ``rigwarp pick`` and time what its page receives (see the module docstring)."""
    import msgspec
    import viser
    import zstandard
    from websockets.sync.client import connect

    port = _free_port()
    command = [sys.executable, "-m", "rigwarp.cli", "-q", "pick", str(mesh), "--skeleton", str(skeleton)]
    command += ["--no-browser", "--port", str(port), "--device", device]
    start = time.perf_counter()
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    times: dict[str, float] = {}
    deadline = time.monotonic() + timeout
    try:
        url = f"http://127.0.0.1:{port}"
        while "http" not in times:
            try:
                with urllib.request.urlopen(url, timeout=1) as reply:
                    if reply.status == 200:
                        times["http"] = time.perf_counter() - start
            except OSError:
                if process.poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError(f"rigwarp pick did not serve: {process.stderr.read().decode()}") from None
                time.sleep(0.02)
        zstd = zstandard.ZstdDecompressor()
        slider = None
        with connect(f"ws://127.0.0.1:{port}", subprotocols=[f"viser-v{viser.__version__}"], max_size=None) as ws:
            # viser counts a client as connected (and runs its GUI callbacks) from its first camera message.
            ws.send(msgspec.msgpack.encode(_CAMERA))
            moved = None
            while "reextract" not in times:
                if time.monotonic() > deadline:
                    raise RuntimeError(f"timed out; got {times}")
                try:
                    raw = ws.recv(timeout=1)
                except TimeoutError:
                    continue
                now = time.perf_counter() - start
                for message in _decode(raw, zstd):
                    kind, name = message["type"], message.get("name", "")
                    if kind == "GuiSliderMessage" and message["props"].get("label", "").startswith("voxel size"):
                        slider = message
                    if kind == "MeshMessage" and name == "/mesh":
                        times.setdefault("mesh", now)
                    if kind == "IcosphereMessage" and name.startswith("/ends/"):
                        times.setdefault("skeleton", now)
                    if _is_ready(message):
                        if moved is not None:
                            times["reextract"] = time.perf_counter() - moved
                        elif "ready" not in times:
                            times["ready"] = now
                            # The slider one step finer, as a drag would send it.
                            value = round(slider["value"] - slider["props"]["step"], 6)
                            update = {"type": "GuiUpdateMessage", "uuid": slider["uuid"], "updates": {"value": value}}
                            moved = time.perf_counter()
                            ws.send(msgspec.msgpack.encode(update))
    finally:
        process.terminate()
        try:
            process.wait(10)
        except subprocess.TimeoutExpired:
            process.kill()
    return times


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--mesh", type=Path, default=_DATA / "characters" / "makehuman" / "base.obj")
    parser.add_argument("--skeleton", type=Path, default=_DATA / "bvh" / "cmu" / "01_01.bvh")
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--write", action="store_true", help="regenerate the pick section of BENCHMARKS.md")
    args = parser.parse_args()
    if not args.mesh.is_file() or not args.skeleton.is_file():
        print(f"skipped: {args.mesh} or {args.skeleton} absent", file=sys.stderr)
        return 0
    load_before = os.getloadavg()
    print(f"load average before: {' '.join(f'{x:.2f}' for x in load_before)}")
    runs = []
    for i in range(args.runs):
        times = run_once(args.mesh, args.skeleton, args.device)
        runs.append(times)
        print(f"run {i + 1}: " + "  ".join(f"{k} {times[k]:.2f} s" for k in _EVENTS))
    print("median: " + "  ".join(f"{k} {statistics.median(r[k] for r in runs):.2f} s" for k in _EVENTS))
    load_after = os.getloadavg()
    print(f"load average after: {' '.join(f'{x:.2f}' for x in load_after)}")
    if args.write:
        _write_section(args, runs, load_before[0], load_after[0])
    return 0


def _write_section(args, runs: list[dict[str, float]], load_before: float, load_after: float) -> None:
    """The ``pick`` section of BENCHMARKS.md: the median of every event, then each run."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from benchmarks.report import machine_description, markdown_table, update_section

    words = {
        "http": "page answers HTTP",
        "mesh": "mesh on the page",
        "skeleton": "first end-node sphere",
        "ready": "skeleton and proposal (`Ready:`)",
        "reextract": "re-extraction at a new voxel size",
    }
    median = {k: statistics.median(r[k] for r in runs) for k in _EVENTS}
    summary = (
        f"- `rigwarp pick {args.mesh.name} --skeleton {args.skeleton.name}`, median of {len(runs)}: page "
        f"{median['http']:.2f} s, mesh {median['mesh']:.2f} s, skeleton and proposal {median['ready']:.2f} s "
        f"after the command (aim 3 s); re-extraction {median['reextract']:.2f} s (aim 2 s)"
    )
    rows = [[words[k], f"{median[k]:.2f}", *(f"{r[k]:.2f}" for r in runs)] for k in _EVENTS]
    header = ["after the command [s]", "median", *(f"run {i + 1}" for i in range(len(runs)))]
    markdown = "\n".join(
        [
            "## Picking page start-up (`python benchmarks/bench_pick.py --write`)",
            "",
            summary,
            "",
            f"{machine_description(args.device)}. Load average {load_before:.2f} before, {load_after:.2f} after. "
            "Timed from a client of the page (HTTP, then viser's websocket: the messages a browser gets); "
            "nothing is drawn (a browser's WebGL adds its own time).",
            "",
            markdown_table(header, rows),
        ]
    )
    update_section("pick", markdown)


if __name__ == "__main__":
    sys.exit(main())
