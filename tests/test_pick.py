"""rigwarp pick: the page's state machine, its command line, and the page driven in headless Chromium."""

from __future__ import annotations

import contextlib
import os
import shlex
import shutil
import socket
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from rigwarp.cli import build_parser, main
from rigwarp.errors import InputError
from rigwarp.limb_args import parse_limbs
from rigwarp.limb_tags import LIMBS
from rigwarp.pick import (
    PickSession,
    PickState,
    confidence_color,
    front_view,
    intersect_ray,
    project_to_screen,
)

# --------------------------------------------------------------------------------------------------
# The state machine (plain Python)
# --------------------------------------------------------------------------------------------------

_PROPOSAL = {"head": 1, "left_hand": 2, "right_hand": 3, "left_foot": 4, "right_foot": 5}
_CONFIDENCE = {"head": 0.9, "left_hand": 0.5, "right_hand": 0.5, "left_foot": 1.0, "right_foot": 1.0}


def test_state_starts_from_the_proposal_with_its_confidence():
    """Fill the five limbs from the proposal, each with its confidence, and nothing to undo."""
    state = PickState.from_proposal([1, 2, 3, 4, 5, 6], _PROPOSAL, _CONFIDENCE)
    assert state.limbs() == _PROPOSAL and state.complete and not state.can_undo
    assert state.assignments["left_hand"].confidence == 0.5
    assert state.assignments["left_hand"].source == "proposal"
    assert PickState.from_proposal([1, 2], None, None).limbs() == {}


def test_assign_takes_the_node_from_another_limb_and_undo_restores():
    """Move an end node to a second limb (the first loses it), then undo back to the proposal."""
    state = PickState.from_proposal([1, 2, 3, 4, 5, 6], _PROPOSAL, _CONFIDENCE)
    state.select(6)
    state.assign("left_hand")
    assert state.limbs()["left_hand"] == 6 and state.assignments["left_hand"].source == "sphere"
    assert state.selected is None
    state.select(3, source="mesh", point=(0.1, 0.2, 0.3))
    state.assign("left_hand")  # 3 was the right hand's: it now has none
    assert state.limbs() == {"head": 1, "left_hand": 3, "left_foot": 4, "right_foot": 5}
    assert not state.complete and state.tag_of(3) == "left_hand" and state.tag_of(6) is None
    assert state.assignments["left_hand"].point == (0.1, 0.2, 0.3)
    assert state.undo() and state.limbs()["left_hand"] == 6 and state.limbs()["right_hand"] == 3
    assert state.undo() and state.limbs() == _PROPOSAL
    assert not state.undo()
    assert state.limbs_items() == [f"{tag}={node}" for tag, node in _PROPOSAL.items()]


def test_assign_rejects_bad_input():
    """Refuse a limb button with nothing selected, an unknown limb and a node that is not an end."""
    state = PickState.from_proposal([1, 2, 3, 4, 5], None, None)
    with pytest.raises(InputError, match="click an end node"):
        state.assign("head")
    with pytest.raises(InputError, match="not an end node"):
        state.select(9)
    state.select(1)
    with pytest.raises(InputError, match="unknown limb 'tail'"):
        state.assign("tail")


def test_confidence_colors_run_red_to_green():
    """Colour confidence 0 red, 0.5 yellow and 1 green."""
    assert confidence_color(0.0) == (220, 0, 40)
    assert confidence_color(0.5) == (220, 200, 40)
    assert confidence_color(1.0) == (0, 200, 40)


def test_projection_and_ray_agree():
    """Project the target to the canvas centre, and hit a triangle where its ray says."""
    vertices = np.array([[-1.0, -1.0, 0.0], [1.0, -1.0, 0.0], [0.0, 1.0, 0.0]])
    faces = np.array([[0, 1, 2]])
    camera = front_view(vertices, "Y")
    assert np.allclose(project_to_screen(camera.look_at[None], camera, 800, 600), [[400, 300]])
    # A point right of and above the target lands right of and above the centre.
    ((u, v),) = project_to_screen(np.array([[0.5, 0.25, 0.0]]), camera, 800, 600)
    assert u > 400 and v < 300
    target = np.array([0.2, -0.3, 0.0])
    hit = intersect_ray(vertices, faces, camera.position, target - camera.position)
    assert np.allclose(hit, target)
    assert intersect_ray(vertices, faces, camera.position, camera.position - target) is None


# --------------------------------------------------------------------------------------------------
# The session on the bundled mannequin: point picks, root, command line, rig (no browser)
# --------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def mannequin_file(tmp_path_factory) -> Path:
    import trimesh

    from rigwarp.scenes.mannequin import build_mannequin

    mesh = build_mannequin(pose="demo").mesh
    path = tmp_path_factory.mktemp("pick") / "mannequin.ply"
    trimesh.Trimesh(mesh.vertices, mesh.faces, process=False).export(path)
    return path


def _session(path: Path, *extra: str) -> PickSession:
    from rigwarp.mesh_io import load_mesh
    from rigwarp.scenes.mannequin import DEMO_BVH_PATH

    args = build_parser().parse_args(["pick", str(path), "--skeleton", str(DEMO_BVH_PATH), "--device", "cpu", *extra])
    session = PickSession(args, load_mesh(path))
    session.extract()
    return session


def test_command_line_is_what_rig_accepts(mannequin_file, tmp_path):
    """Give a command that `rigwarp rig`'s own parser reads back to the same limbs and options."""
    out = tmp_path / "out dir" / "rig.usda"  # a space: the command must quote it
    session = _session(mannequin_file, "-o", str(out), "--frames", "0:4", "--influences", "3", "--skinning", "dqs")
    assert session.proposal is not None and session.state.complete
    proposed = session.state.limbs()
    for a, b in (("left_hand", "right_hand"), ("right_hand", "left_hand")):  # swap the hands by two picks
        session.state.select(proposed[b])
        session.state.assign(a)
    assert session.state.limbs() == {
        **proposed,
        "left_hand": proposed["right_hand"],
        "right_hand": proposed["left_hand"],
    }
    session.voxel_size = 0.008  # as the page's slider sets it
    line = session.command_line()
    assert line.startswith("rigwarp rig ")
    args = build_parser().parse_args(shlex.split(line)[1:])
    assert args.command == "rig" and Path(args.output) == out and Path(args.mesh) == mannequin_file
    assert parse_limbs(args.limbs) == session.state.limbs()
    assert args.voxel_size == 0.008 and args.frames == "0:4" and args.influences == 3 and args.skinning == "dqs"
    assert args.device == "cpu" and args.max_voxels == 512**3  # a default stays out of the line


def test_incomplete_assignments_have_no_command_or_root(mannequin_file):
    """Refuse the command line and show no rig root until all five limbs are assigned."""
    session = _session(mannequin_file)
    assert session.hip_and_chest() is not None
    session.state = PickState.from_proposal(session.geometric.end_nodes, None, None)
    assert session.hip_and_chest() is None
    with pytest.raises(InputError, match="missing: head, left_hand"):
        session.command_line()


def test_root_shown_is_the_rigs_hip(mannequin_file):
    """Show as the rig root the hip node that fitting the five assignments takes."""
    from rigwarp.fit import assign_root

    session = _session(mannequin_file)
    hip, chest = session.hip_and_chest()
    assert (hip, chest) == assign_root(session.geometric, session.state.limbs())


def test_mesh_point_selects_the_end_of_its_limb(mannequin_file):
    """Select, for a point on the mesh near a hand's tip, that hand's end node; refuse a point off the body."""
    session = _session(mannequin_file)
    mesh, geometric = session.mesh, session.geometric
    node = session.state.limbs()["left_hand"]
    tip = geometric.positions[node]
    # The mesh vertex nearest the end node, a little way back along the limb: a click on the hand.
    back = geometric.positions[geometric.parents[node]]
    near = mesh.vertices[np.argsort(np.linalg.norm(mesh.vertices - (tip + 2 * (back - tip)), axis=1))[0]]
    assert session.select_point(near) == node
    assert session.state.selected == node and session.state.selected_source == "mesh"
    with pytest.raises(InputError, match=r"^that point is .* away from the body"):
        session.select_point(tip + 10.0 * np.ptp(mesh.vertices, axis=0))


def test_session_rig_writes_what_rig_writes(mannequin_file, tmp_path):
    """Write, from the Rig button's path, the same file byte for byte as `rigwarp rig` with its command line."""
    session = _session(mannequin_file, "-o", str(tmp_path / "page" / "rig.usda"), "--frames", "0:3")
    (tmp_path / "page").mkdir()
    result = session.rig()
    argv = shlex.split(session.command_line())[1:]
    argv[argv.index("-o") + 1] = str(tmp_path / "rig.usda")
    assert main(["-q", *argv]) == 0
    assert result.path.read_bytes() == (tmp_path / "rig.usda").read_bytes()


def _worker_session(path: Path, *extra: str) -> PickSession:
    """A session whose extraction, proposal and rig run in the page's worker process."""
    from rigwarp.cli import _Printer
    from rigwarp.mesh_io import load_mesh
    from rigwarp.pick import _WorkerEngine
    from rigwarp.scenes.mannequin import DEMO_BVH_PATH

    args = build_parser().parse_args(["pick", str(path), "--skeleton", str(DEMO_BVH_PATH), "--device", "cpu", *extra])
    mesh = load_mesh(path)
    engine = _WorkerEngine(args, _Printer(True))
    engine.send_mesh(mesh)
    return PickSession(args, mesh, engine=engine)


def test_worker_extracts_proposes_and_rigs_as_in_process(mannequin_file, tmp_path):
    """Give, from the worker process, the same skeleton, proposal and rig file (byte for byte) as in process."""
    local = _session(mannequin_file, "-o", str(tmp_path / "local" / "rig.usda"), "--frames", "0:3")
    worker = _worker_session(mannequin_file, "-o", str(tmp_path / "worker" / "rig.usda"), "--frames", "0:3")
    try:
        worker.engine.prefetch(worker.voxel_size, worker.voxel_length)  # as the page asks, then receives
        worker.extract()
        for name in ("positions", "parents", "kinds", "end_nodes"):
            np.testing.assert_array_equal(getattr(worker.geometric, name), getattr(local.geometric, name))
        assert worker.geometric.root == local.geometric.root
        assert worker.proposal.labels == local.proposal.labels
        assert worker.proposal.confidence == local.proposal.confidence
        assert worker.state.limbs() == local.state.limbs()
        # A re-extraction at another size, as the slider asks: the same as in process too.
        worker.extract(0.01)
        local.extract(0.01)
        np.testing.assert_array_equal(worker.geometric.positions, local.geometric.positions)
        assert worker.proposal.labels == local.proposal.labels
        (tmp_path / "local").mkdir()
        (tmp_path / "worker").mkdir()
        results = [local.rig(), worker.rig()]
    finally:
        worker.engine.close()
    assert results[0].path.read_bytes() == results[1].path.read_bytes()
    assert not worker.engine._process.is_alive()


def test_worker_reports_a_bad_skeleton_file_as_one_line(mannequin_file, tmp_path):
    """Raise the worker's InputError for a bad skeleton file here, with its message, and stop the worker."""
    from rigwarp.cli import _Printer
    from rigwarp.mesh_io import load_mesh
    from rigwarp.pick import _WorkerEngine

    bad = tmp_path / "broken.bvh"
    bad.write_text("HIERARCHY\nROOT Hips\n{\n")
    args = build_parser().parse_args(["pick", str(mannequin_file), "--skeleton", str(bad), "--device", "cpu"])
    mesh = load_mesh(mannequin_file)
    engine = _WorkerEngine(args, _Printer(True))
    try:
        engine.send_mesh(mesh)
        session = PickSession(args, mesh, engine=engine)
        with pytest.raises(InputError, match=r"broken\.bvh") as raised:
            session.extract()
        assert "\n" not in str(raised.value)
    finally:
        engine.close()
    assert not engine._process.is_alive()


# --------------------------------------------------------------------------------------------------
# The command line: lazy viser, one-line error without it
# --------------------------------------------------------------------------------------------------


def test_cli_start_up_does_not_import_viser():
    """Build the CLI and its help without importing viser (it is loaded by `pick` only)."""
    code = "import sys, rigwarp.cli as c; c.build_parser().format_help(); print('viser' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_pick_without_viser_says_how_to_install(monkeypatch, capsys, mannequin_file):
    """Exit with a one-line error naming `pip install rigwarp[ui]` where viser is missing."""
    from rigwarp.scenes.mannequin import DEMO_BVH_PATH

    monkeypatch.setitem(sys.modules, "viser", None)  # import viser now raises ImportError
    assert main(["-q", "pick", str(mannequin_file), "--skeleton", str(DEMO_BVH_PATH), "--no-browser"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "pip install 'rigwarp[ui]'" in err and err.startswith("rigwarp pick: error:")


# --------------------------------------------------------------------------------------------------
# The page in headless Chromium
# --------------------------------------------------------------------------------------------------
# What this drives: real pixel clicks (Selenium ActionChains on viser's three.js canvas) at the
# screen position of each sphere or mesh point, projected with the camera the page opens with
# (rigwarp.pick.front_view, set through viser's initial_camera) and the canvas's size; then clicks
# on the page's limb, Undo and Rig buttons. viser's client turns each canvas click into its own
# scene-click message (ray and target node), exactly as for a user's mouse.


def _chromium() -> tuple[str, str] | None:
    browser = shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")
    driver = shutil.which("chromedriver")
    return (browser, driver) if browser and driver else None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class _Page:
    """A `rigwarp pick` process and a headless Chromium on its page."""

    def __init__(self, mesh: Path, skeleton: Path, output: Path, *extra: str):
        pytest.importorskip("viser")
        webdriver = pytest.importorskip("selenium.webdriver")
        found = _chromium()
        if found is None:
            pytest.skip("chromium / chromedriver not installed")
        from selenium.webdriver.chrome.service import Service

        self.port = _free_port()
        self.started = time.perf_counter()
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        command = [sys.executable, "-m", "rigwarp.cli", "pick", str(mesh), "--skeleton", str(skeleton)]
        command += ["-o", str(output), "--port", str(self.port), "--no-browser", "--device", "cpu", *extra]
        self.log = output.with_suffix(".log")
        self.process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=self.log.open("w"), env=env)
        options = webdriver.ChromeOptions()
        options.binary_location = found[0]
        for flag in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage", "--window-size=1200,650"):
            options.add_argument(flag)
        options.add_argument("--enable-unsafe-swiftshader")  # WebGL in software: no GPU in CI
        self.driver = webdriver.Chrome(options=options, service=Service(found[1]))
        self.url = f"http://127.0.0.1:{self.port}"
        deadline = time.monotonic() + 60
        while True:  # the server comes up while Chromium starts
            try:
                self.driver.get(self.url)
                if "viser" in self.driver.title.lower() or self.driver.find_elements("tag name", "canvas"):
                    break
            except Exception:
                pass
            if self.process.poll() is not None or time.monotonic() > deadline:
                raise AssertionError(f"the pick server did not come up: {self.log.read_text()}")
            time.sleep(0.3)
        self.first_view = self.wait_text("Ready:", timeout=90) - self.started

    def text(self) -> str:
        return self.driver.find_element("tag name", "body").text

    def wait_text(self, needle: str, *, timeout: float = 30) -> float:
        deadline = time.monotonic() + timeout
        while needle not in self.text():
            if time.monotonic() > deadline or self.process.poll() is not None:
                raise AssertionError(f"{needle!r} not on the page; it says: {self.text()[-2000:]}")
            time.sleep(0.1)
        return time.perf_counter()

    def canvas(self):
        canvases = [c for c in self.driver.find_elements("tag name", "canvas") if c.size["width"] > 100]
        return max(canvases, key=lambda c: c.size["width"] * c.size["height"])

    def click_at(self, point: np.ndarray, camera) -> None:
        """Click the canvas where ``point`` [mesh units] appears."""
        from selenium.webdriver.common.action_chains import ActionChains

        canvas = self.canvas()
        width, height = canvas.size["width"], canvas.size["height"]
        ((u, v),) = project_to_screen(point[None], camera, width, height)
        assert 0 <= u < width and 0 <= v < height, (u, v, width, height)
        dx, dy = round(u - width / 2), round(v - height / 2)
        # The click must land on the canvas itself, not on the control panel or a label over it.
        found = self.driver.execute_script(
            "const r = arguments[0].getBoundingClientRect();"
            "return document.elementFromPoint(r.left + arguments[1], r.top + arguments[2]).tagName;",
            canvas,
            width / 2 + dx,
            height / 2 + dy,
        )
        assert found == "CANVAS", f"({u:.0f}, {v:.0f}) on the page is covered by a {found}"
        ActionChains(self.driver).move_to_element_with_offset(canvas, dx, dy).click().perform()

    def button(self, label: str) -> None:
        for button in self.driver.find_elements("tag name", "button"):
            if button.text.strip() == label:
                button.click()
                return
        raise AssertionError(f"no button {label!r} on the page")

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.driver.quit()
        self.process.terminate()
        try:
            self.process.wait(10)
        except subprocess.TimeoutExpired:
            self.process.kill()


def _extracted(path: Path):
    """The mesh and the skeleton the page shows (the same extraction: deterministic)."""
    from rigwarp.mesh_io import load_mesh
    from rigwarp.pipeline import extract_skeleton

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        mesh = load_mesh(path)
    return mesh, extract_skeleton(mesh, device="cpu")


def _visible(mesh, geometric, node: int, camera) -> bool:
    """Whether the sphere of end ``node`` shows in front of the mesh: the ray from the camera to the end
    meets no surface before the sphere's front (its radius as the page draws it, see rigwarp.pick)."""
    target = geometric.positions[node]
    radius = max(2.0 * geometric.voxel_length, 0.008 * float(np.ptp(mesh.vertices, axis=0).max()))
    hit = intersect_ray(mesh.vertices, mesh.faces, camera.position, target - camera.position)
    distance = np.linalg.norm(target - camera.position)
    return hit is None or np.linalg.norm(hit - camera.position) > distance - 0.7 * radius


def _mesh_point_for(mesh, geometric, node: int, camera) -> np.ndarray:
    """A point on the mesh facing the camera, on the limb of end ``node`` and off its sphere: a click on the limb."""
    from rigwarp.limb_picks import resolve_limb_nodes

    tip = geometric.positions[node]
    extent = float(np.ptp(mesh.vertices, axis=0).max())
    distance = np.linalg.norm(mesh.vertices - tip, axis=1)
    for index in np.flatnonzero((distance > 0.03 * extent) & (distance < 0.06 * extent)):
        point = mesh.vertices[index]
        hit = intersect_ray(mesh.vertices, mesh.faces, camera.position, point - camera.position)
        if hit is None or np.linalg.norm(hit - point) > 1e-6 * extent:
            continue  # hidden behind another part
        if resolve_limb_nodes(geometric, {"head": hit}, partial=True)["head"] == node:
            return hit
    raise AssertionError(f"no visible mesh point on the limb of end {node}")


def _compare_rigs(page_file: Path, cli_file: Path) -> None:
    if page_file.read_bytes() == cli_file.read_bytes():
        return
    from pxr import Usd, UsdSkel

    a, b = (Usd.Stage.Open(str(p)) for p in (page_file, cli_file))
    for stage_a, stage_b in [(a, b)]:
        skel_a = next(UsdSkel.Skeleton(p) for p in stage_a.Traverse() if p.IsA(UsdSkel.Skeleton))
        skel_b = next(UsdSkel.Skeleton(p) for p in stage_b.Traverse() if p.IsA(UsdSkel.Skeleton))
        assert list(skel_a.GetJointsAttr().Get()) == list(skel_b.GetJointsAttr().Get())
        np.testing.assert_array_equal(
            np.array(skel_a.GetBindTransformsAttr().Get()), np.array(skel_b.GetBindTransformsAttr().Get())
        )
    raise AssertionError(f"{page_file} and {cli_file} differ in bytes but not in joints: look at the difference")


def _drive(shared_data, tmp_path, mesh_path: Path, choose, *, mesh_click: str) -> tuple[_Page, dict[str, int]]:
    """Open the page, assign the five limbs ``choose(mesh, geometric, proposal)`` gives by clicks (the
    ``mesh_click`` limb by a point on the mesh, the others by their spheres), press Rig, compare with `rig`."""
    from rigwarp.auto_limbs import propose_limbs
    from rigwarp.skeleton_io import load_skeleton

    skeleton = shared_data / "bvh" / "cmu" / "01_01.bvh"
    if not mesh_path.is_file() or not skeleton.is_file():
        pytest.skip("shared data absent")
    mesh, geometric = _extracted(mesh_path)
    proposal = propose_limbs(geometric, logic=load_skeleton(skeleton))
    limbs = choose(mesh, geometric, proposal)
    camera = front_view(mesh.vertices, mesh.up_axis)
    output = tmp_path / "page.usda"
    page = _Page(mesh_path, skeleton, output, "--frames", "0:30")
    try:
        assert f"{len(geometric.end_nodes)} end nodes" in page.text()
        # A wrong assignment, undone with one click.
        first = next(tag for tag in LIMBS if tag != mesh_click)
        other = next(tag for tag in LIMBS if tag not in (first, mesh_click))
        page.click_at(geometric.positions[limbs[first]], camera)
        page.wait_text(f"Selected end {limbs[first]}")
        page.button(other)
        page.wait_text(f"{other} = end {limbs[first]} (sphere)")
        page.button("Undo")
        page.wait_text("Undone.")
        for tag in LIMBS:
            node = limbs[tag]
            if tag == mesh_click:
                page.click_at(_mesh_point_for(mesh, geometric, node, camera), camera)
                page.wait_text(f"lies on the limb of end {node}")
                page.button(tag)
                page.wait_text(f"{tag} = end {node} (mesh)")
            else:
                assert _visible(mesh, geometric, node, camera), f"end {node} ({tag}) is hidden from the front"
                page.click_at(geometric.positions[node], camera)
                page.wait_text(f"Selected end {node}")
                page.button(tag)
                page.wait_text(f"{tag} = end {node} (sphere)")
        line = next(ln for ln in page.text().splitlines() if ln.startswith("rigwarp rig "))
        assert "--limbs " + " ".join(f"{t}={limbs[t]}" for t in LIMBS) in line
        page.button("Rig")
        page.wait_text("Rigged in", timeout=180)
        assert "frame" in page.text()  # the timeline slider
    finally:
        page.close()
    cli_file = tmp_path / "cli" / "page.usda"  # the same file name: the stage's name comes from it
    cli_file.parent.mkdir()
    argv = shlex.split(line)[1:]
    argv[argv.index("-o") + 1] = str(cli_file)
    assert "--frames" in argv and "--device" in argv  # pick's own options carried into the command
    assert main(["-q", *argv]) == 0
    _compare_rigs(output, cli_file)
    return page, limbs


@pytest.mark.slow
def test_page_rigs_makehuman_by_clicks(shared_data, tmp_path):
    """Assign MakeHuman's five limbs by clicks on the page (one by a point on the foot), rig, equal `rig`."""

    def choose(mesh, geometric, proposal):
        assert proposal.confident()  # MakeHuman's automatic labels are right: click them in
        return dict(proposal.labels)

    path = shared_data / "characters" / "makehuman" / "base.obj"
    page, _ = _drive(shared_data, tmp_path, path, choose, mesh_click="right_foot")
    print(f"first view (Ready on the page) {page.first_view:.2f} s after the command")


@pytest.mark.slow
def test_page_rigs_the_statue_the_automatic_labels_refuse(shared_data, tmp_path):
    """Rig the Dancing Girl statue, which `rig` refuses to label, by clicks on the page."""
    from rigwarp.auto_limbs import DEFAULT_THRESHOLD

    def choose(mesh, geometric, proposal):
        assert not proposal.confident(DEFAULT_THRESHOLD)  # `rig` without --limbs stops here
        # A labelling by plain geometric rules over the ends seen from the front (not judged
        # anatomically: the point is that the page rigs what `rig` refuses): the head is the highest
        # end, each hand the highest end on its side of the statue's middle, each foot the lowest end
        # on its side above the pedestal (the lowest 5% of the height).
        camera = front_view(mesh.vertices, mesh.up_axis)
        ends = np.array([n for n in geometric.end_nodes if _visible(mesh, geometric, n, camera)])
        x, y = geometric.positions[ends, 0], geometric.positions[ends, 1]
        middle = float(np.median(mesh.vertices[:, 0]))
        low, high = mesh.vertices[:, 1].min(), mesh.vertices[:, 1].max()
        head = int(ends[np.argmax(y)])
        sides = {"left": (x > middle) & (ends != head), "right": (x <= middle) & (ends != head)}
        above = y > low + 0.05 * (high - low)
        hands = {side: int(ends[m][np.argmax(y[m])]) for side, m in sides.items()}
        feet = {side: int(ends[m & above][np.argmin(y[m & above])]) for side, m in sides.items()}
        left_hand, right_hand, left_foot, right_foot = hands["left"], hands["right"], feet["left"], feet["right"]
        return {"head": head, "left_hand": left_hand, "right_hand": right_hand, "left_foot": left_foot,
                "right_foot": right_foot}  # fmt: skip

    path = shared_data / "meshes" / "DancingGirl_statue.ply"
    _drive(shared_data, tmp_path, path, choose, mesh_click="head")
