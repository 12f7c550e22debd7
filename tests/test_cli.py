"""Tests of the command line's conventions: stdout is the result alone, messages say what went wrong."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh
import warp as wp
from pxr import Usd

from rigwarp import __version__
from rigwarp.batch import read_manifest
from rigwarp.cli import build_parser, main
from rigwarp.scenes.mannequin import DEMO_BVH_PATH, build_mannequin

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def mannequin_obj(tmp_path_factory) -> Path:
    """The demo mannequin as an OBJ file (a mesh on disk for `rig` and `inspect`)."""
    path = tmp_path_factory.mktemp("cli") / "mannequin.obj"
    mesh = build_mannequin(pose="demo").mesh
    trimesh.Trimesh(mesh.vertices, mesh.faces, process=False).export(path)
    return path


@pytest.fixture(scope="module")
def demo_glb(tmp_path_factory):
    """`rigwarp demo -o demo.glb --json`: the captured stdout and stderr, and the written file."""
    folder = tmp_path_factory.mktemp("demo")
    out = folder / "demo.glb"
    command = [sys.executable, "-m", "rigwarp.cli", "demo", "-o", str(out), "--json", "--stride", "8"]
    done = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return done, out


def test_version_and_help_list_every_command_with_defaults(capsys):
    """Print `rigwarp VERSION`; list all six commands without reST markup; show option defaults."""
    with pytest.raises(SystemExit) as exit_info:
        main(["--version"])
    assert exit_info.value.code == 0 and capsys.readouterr().out.strip() == f"rigwarp {__version__}"
    top = build_parser().format_help()
    for command in ("inspect", "rig", "demo", "render", "batch", "warmup"):
        assert re.search(rf"^\s+{command}\s+\w", top, flags=re.MULTILINE), command
    assert "``" not in top
    with pytest.raises(SystemExit):
        main(["rig", "--help"])
    rig_help = " ".join(capsys.readouterr().out.split())  # argparse wraps lines
    for default in ("(default: 0.0065)", "(default: 4)", "(default: refined)", "(default: 512^3)"):
        assert default in rig_help
    assert "mesh file:" in rig_help  # the positional argument is explained too
    assert "(default: None)" not in rig_help and "(default: False)" not in rig_help


def test_demo_json_is_the_whole_stdout_and_progress_goes_to_stderr(demo_glb):
    """Print one JSON document on stdout under --json (no -q needed); stage times and notes on stderr."""
    done, out = demo_glb
    summary = json.loads(done.stdout)
    assert summary["output"] == str(out) and out.is_file()
    assert set(summary["limbs"]) == {"head", "left_hand", "right_hand", "left_foot", "right_foot"}
    assert summary["frame_count"] == 6 and summary["frames_per_second"] == pytest.approx(3.0)
    assert "voxelize" in done.stderr and "limbs:" in done.stderr and "wrote" in done.stderr


def test_warp_is_silent_unless_verbose(demo_glb):
    """Keep Warp's banner and the CUDA driver note out of stderr; -v lets the banner through."""
    done, _ = demo_glb
    assert not re.search(r"Warp \d+\.\d+", done.stderr) and "CUDA driver" not in done.stderr
    loud = subprocess.run(
        [sys.executable, "-m", "rigwarp.cli", "-v", "warmup", "--device", "cpu"], capture_output=True, text=True
    )
    assert loud.returncode == 0 and re.search(r"Warp \d+\.\d+", loud.stdout + loud.stderr)


def test_quiet_after_the_command_and_rig_json(mannequin_obj, tmp_path, capsys):
    """Accept -q after the command: nothing on stderr, stdout one JSON document; '1 frame', not '1 frames'."""
    out = tmp_path / "m.usda"
    argv = ["rig", str(mannequin_obj), "--skeleton", str(DEMO_BVH_PATH), "-o", str(out), "--frames", "0:1"]
    assert main([*argv, "--json", "-q"]) == 0
    captured = capsys.readouterr()
    assert captured.err == ""
    summary = json.loads(captured.out)
    assert summary["frame_count"] == 1 and Path(summary["output"]) == out
    assert main([*argv, "-q"]) == 0  # without --json the summary is the result: on stdout
    printed = capsys.readouterr().out
    assert "motion: 1 frame at 24 fps" in printed and "1 frames" not in printed


def test_inspect_json_lists_the_end_nodes_and_proposal(mannequin_obj, capsys):
    """Print the end nodes and the proposal of `inspect --json` as one JSON document."""
    assert main(["inspect", str(mannequin_obj), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert len(summary["end_nodes"]) == 5
    ids = {row["id"] for row in summary["end_nodes"]}
    assert set(summary["proposal"]["limbs"].values()) == ids
    assert summary["proposal"]["limbs_line"].startswith("--limbs ")
    assert all(row["thickness"] > 0 and len(row["position"]) == 3 for row in summary["end_nodes"])


def test_batch_json_rows(mannequin_obj, tmp_path, capsys):
    """Print the rows of `batch --json` as a JSON list; the per-row progress stays off stdout."""
    manifest = tmp_path / "m.csv"
    manifest.write_text(f"mesh,output\n{mannequin_obj},{tmp_path / 'a.usda'}\n{tmp_path / 'gone.obj'},b.usda\n")
    status = main(["batch", str(manifest), "--skeleton", str(DEMO_BVH_PATH), "--json"])
    captured = capsys.readouterr()
    rows = json.loads(captured.out)
    assert status == 1 and [row["status"] for row in rows] == ["ok", "failed"]
    assert "no such mesh file" in rows[1]["message"] and "gone.obj" in captured.err


def _error(capsys, argv) -> str:
    assert main(["-q", *argv]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    return lines[0]


def test_messages_say_what_is_wrong_in_cli_words(mannequin_obj, tmp_path, capsys):
    """A reversed --frames, a misspelt --limb-joint and a folder as -o each get a message that says so."""
    base = ["rig", str(mannequin_obj), "--skeleton", str(DEMO_BVH_PATH)]
    reversed_range = _error(capsys, [*base, "-o", str(tmp_path / "a.usda"), "--frames", "10:5"])
    assert "reversed" in reversed_range and "outside" not in reversed_range
    misspelt = _error(capsys, [*base, "-o", str(tmp_path / "a.usda"), "--limb-joint", "head=Haed"])
    assert "'Haed'" in misspelt and "close names: Head" in misspelt
    assert "limb_joints[" not in misspelt and "= 'Haed'" not in misspelt  # no Python syntax
    folder = _error(capsys, [*base, "-o", str(tmp_path)])
    assert "is a folder" in folder and "suffix" not in folder


def test_a_120_fps_file_gets_exactly_120_time_codes_per_second(mannequin_obj, tmp_path, capsys):
    """Write timeCodesPerSecond = 120 for a BVH with Frame Time 0.008333 (not 120.0048)."""
    text = DEMO_BVH_PATH.read_text().replace("Frame Time: 0.0416667", "Frame Time: 0.008333")
    assert "0.008333" in text
    bvh = tmp_path / "fast.bvh"
    bvh.write_text(text)
    out = tmp_path / "fast.usda"
    assert main(["-q", "rig", str(mannequin_obj), "--skeleton", str(bvh), "-o", str(out), "--frames", "0:2"]) == 0
    assert Usd.Stage.Open(str(out)).GetTimeCodesPerSecond() == 120.0


def test_file_rate_rounds_printed_rates_only():
    """Snap 1/0.008333 and 1/0.004167 to 120 and 240 fps; keep NTSC 29.97 and an odd 7.5 fps."""
    from rigwarp.retarget import _file_rate

    assert _file_rate(0.008333) == 120.0 and _file_rate(0.004167) == 240.0 and _file_rate(0.0416667) == 24.0
    assert _file_rate(1001 / 30000) == pytest.approx(29.97, abs=1e-3)
    assert _file_rate(1 / 7.5) == 7.5


@pytest.mark.skipif(wp.is_cuda_available(), reason="the fallback warning needs a machine without CUDA")
def test_cuda_fallback_is_warned_once(mannequin_obj, tmp_path, capsys):
    """Say once, not once per stage, that --device cuda runs on the CPU here."""
    out = tmp_path / "d.usda"
    argv = ["rig", str(mannequin_obj), "--skeleton", str(DEMO_BVH_PATH), "-o", str(out), "--no-motion"]
    assert main([*argv, "--device", "cuda"]) == 0
    err = capsys.readouterr().err
    assert err.count("running on the CPU") == 1


def test_coarse_voxels_leak_no_numpy_warnings(shared_data, capsys):
    """Inspect CesiumMan on coarse voxels (thin ends of zero thickness) without numpy's divide warnings."""
    mesh = shared_data / "characters" / "khronos" / "CesiumMan.glb"
    main(["inspect", str(mesh), "--voxel-size", "0.06"])
    err = capsys.readouterr().err
    assert "encountered in" not in err, err


# ------------------------------------------------------------------------------------ documented examples


def _blocks(text: str, language: str) -> list[str]:
    return re.findall(rf"```{language}\n(.*?)```", text, flags=re.DOTALL)


def _docstring_block(doc: str, first_line: str) -> str:
    """The indented literal block of a docstring that starts with ``first_line``."""
    lines = doc.splitlines()
    start = next(i for i, line in enumerate(lines) if line.strip() == first_line)
    block = []
    for line in lines[start:]:
        if line.strip() and not line.startswith("    "):
            break
        block.append(line[4:])
    return "\n".join(block).strip() + "\n"


def _check_manifest(text: str, suffix: str, tmp_path, row_count: int) -> None:
    manifest = tmp_path / f"example{suffix}"
    manifest.write_text(text)
    jobs = read_manifest(manifest, skeleton=DEMO_BVH_PATH)
    assert len(jobs) == row_count
    assert any(job.limbs for job in jobs)  # the example shows limbs, and they parse


def test_readme_and_docstring_manifest_examples_parse(tmp_path):
    """Read every manifest example of the README's Batch manifest section and of rigwarp.batch's docstring."""
    import rigwarp.batch

    readme = (REPO / "README.md").read_text(encoding="utf-8")
    section = readme.split("## Batch manifest", 1)[1].split("\n## ", 1)[0]
    csv_blocks, json_blocks = _blocks(section, "csv"), _blocks(section, "json")
    assert csv_blocks and json_blocks
    for block in csv_blocks:
        _check_manifest(block, ".csv", tmp_path, len(block.strip().splitlines()) - 1)
    for block in json_blocks:
        _check_manifest(block, ".json", tmp_path, len(json.loads(block)))
    doc_csv = _docstring_block(rigwarp.batch.__doc__, "mesh,output,skeleton,limbs,voxel_size")
    _check_manifest(doc_csv, ".csv", tmp_path, 2)


def test_readme_command_lines_parse():
    """Parse every `rigwarp ...` example line of the README's command-line sections."""
    readme = (REPO / "README.md").read_text(encoding="utf-8")
    parser = build_parser()
    lines = [
        line.split("#")[0].strip()
        for block in _blocks(readme, "bash")
        for line in block.splitlines()
        if line.strip().startswith("rigwarp ")
    ]
    assert len(lines) >= 3
    for line in lines:
        parser.parse_args(line.split()[1:])


# ------------------------------------------------------------------------------------ render


def test_render_reads_gltf_output(demo_glb, tmp_path, capsys):
    """Render the glTF that `rig`/`demo` writes; the result path is the whole stdout."""
    _, glb = demo_glb
    png = tmp_path / "glb.png"
    assert main(["-q", "render", str(glb), "-o", str(png), "--views", "front", "top"]) == 0
    assert capsys.readouterr().out.strip() == f"wrote {png}"
    from PIL import Image

    pixels = np.asarray(Image.open(png).convert("RGB"), dtype=np.int16)
    assert pixels.shape == (800, 1200, 3)
    for half in (pixels[:, :600], pixels[:, 600:]):  # both views have the mesh drawn
        assert np.mean(np.any(half < 200, axis=-1)) > 0.02
    assert _error(capsys, ["render", str(glb), "-o", str(png), "--frame", "2"]).count("bind pose") == 1


def test_labels_stay_inside_the_picture():
    """Keep every label's box inside the figure, for points at the panel's edges in all four views."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: F401 (the canvas _compose uses)

    from rigwarp.render import _compose, _Drawing, _Marker

    box = trimesh.creation.box(extents=(1.0, 2.0, 0.5))
    corners = np.array(box.vertices)
    markers = [_Marker(p, f"{i} right_hand", "#17becf") for i, p in enumerate(corners)]
    drawing = _Drawing(np.asarray(box.vertices), np.asarray(box.faces), title="box", markers=markers)
    figure = _compose(drawing, views=("front", "side", "back", "top"), size=(900, 300), max_triangles=1000)
    renderer = figure.canvas.get_renderer()
    frame = figure.bbox
    for axes in figure.axes:
        for text in axes.texts:
            extent = text.get_window_extent(renderer)
            assert frame.x0 <= extent.x0 and extent.x1 <= frame.x1, text.get_text()
            assert frame.y0 <= extent.y0 and extent.y1 <= frame.y1, text.get_text()


def test_a_long_stage_says_it_is_running_and_quiet_says_nothing(monkeypatch, capsys):
    """Print a 'running' line for a stage past the progress delay, then its time; print nothing under -q."""
    import time

    from rigwarp.cli import _Printer

    monkeypatch.setattr(_Printer, "PROGRESS_AFTER_S", 0.05)
    say = _Printer(False)
    say.stage_started("skin")
    seen, deadline = "", time.monotonic() + 10.0
    while "running" not in seen and time.monotonic() < deadline:  # the watch prints from its own thread
        time.sleep(0.02)
        seen += capsys.readouterr().err
    say.stage("skin", 0.25)
    seen += capsys.readouterr().err
    assert re.search(r"skin\s+running, \d+ s so far", seen) and re.search(r"skin\s+250\.0 ms", seen)
    time.sleep(0.2)  # the watch has stopped: nothing more comes
    assert capsys.readouterr().err == ""

    quiet = _Printer(True)
    quiet.stage_started("skin")
    time.sleep(0.2)
    quiet.stage("skin", 0.2)
    assert capsys.readouterr().err == ""


def test_quiet_rig_prints_nothing_even_where_progress_would_show(mannequin_obj, tmp_path, monkeypatch, capsys):
    """Keep stderr empty under -q on success with the progress delay at zero (every stage 'long')."""
    from rigwarp.cli import _Printer

    monkeypatch.setattr(_Printer, "PROGRESS_AFTER_S", 0.0)
    out = tmp_path / "m.usdc"
    assert main(["-q", "rig", str(mannequin_obj), "--skeleton", str(DEMO_BVH_PATH), "-o", str(out)]) == 0
    assert capsys.readouterr().err == "" and out.is_file()


def test_no_hands_reaches_the_fit():
    """--no-hands carries the fingers: rig's keywords say so, and without it the hand fit is on."""
    from rigwarp.cli import build_parser, rig_keywords

    parser = build_parser()
    base = ["rig", "body.obj", "--skeleton", "walk.bvh", "-o", "out.usda"]
    assert rig_keywords(parser.parse_args(base))["hands"] is True
    assert rig_keywords(parser.parse_args([*base, "--no-hands"]))["hands"] is False
