"""Real-world inputs under attack: broken meshes, bad files, wrong user input, kills and memory limits."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import textwrap
import warnings

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

from rigwarp import diagnose, memory
from rigwarp.auto_limbs import LimbLabelError, propose_limbs
from rigwarp.cli import main
from rigwarp.device import resolve_device
from rigwarp.errors import InputError, RigwarpError, SkeletonError
from rigwarp.fit import resolve_limb_nodes
from rigwarp.mesh_io import as_mesh, load_mesh
from rigwarp.mesh_topology import orient_faces
from rigwarp.pipeline import extract_skeleton
from rigwarp.scenes.mannequin import DEMO_BVH_PATH, build_mannequin
from rigwarp.thin import thin_voxels
from rigwarp.types import Mesh, VoxelGrid
from rigwarp.voxelize import voxelize_mesh

LIMB_COUNT = 5


@pytest.fixture(scope="module")
def mannequin() -> Mesh:
    return build_mannequin(pose="demo").mesh


@pytest.fixture(scope="module")
def reference(mannequin):
    """Occupancy and skeleton of the clean mannequin at the default voxel size."""
    return voxelize_mesh(mannequin, device="cpu").occupancy, extract_skeleton(mannequin, device="cpu")


def _quiet(fn, *args, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fn(*args, **kwargs)


# ------------------------------------------------------------------------------------ broken meshes


def test_mesh_with_holes_keeps_five_ends(mannequin):
    """Cut 40 holes into the mannequin: voxelized by winding number with a warning, five ends remain."""
    rng = np.random.default_rng(1)
    keep = np.ones(len(mannequin.faces), bool)
    keep[rng.choice(len(keep), 40, replace=False)] = False
    holed = as_mesh(mannequin.vertices, mannequin.faces[keep])
    with pytest.warns(UserWarning, match="boundary edges"):
        skeleton = extract_skeleton(holed, device="cpu")
    assert len(skeleton.end_nodes) == LIMB_COUNT


def test_inverted_and_inconsistent_winding_give_the_same_solid(mannequin, reference):
    """Flip every triangle, then a random 30 %: both voxelize to the clean mannequin's solid."""
    occupancy, _ = reference
    inverted = as_mesh(mannequin.vertices, mannequin.faces[:, [0, 2, 1]])
    faces = mannequin.faces.copy()
    flip = np.random.default_rng(2).random(len(faces)) < 0.3
    faces[flip] = faces[flip][:, [0, 2, 1]]
    with pytest.warns(UserWarning, match="negative"):
        assert np.array_equal(voxelize_mesh(inverted, device="cpu").occupancy, occupancy)
    with pytest.warns(UserWarning, match="wound against their neighbours"):
        assert np.array_equal(voxelize_mesh(as_mesh(mannequin.vertices, faces), device="cpu").occupancy, occupancy)


def test_orient_faces_fixes_each_piece_and_leaves_consistent_meshes():
    """Two boxes with scrambled winding come back outward; a clean mesh is returned as it was."""
    box = trimesh.creation.box()
    vertices = np.concatenate([box.vertices, box.vertices + np.array([3.0, 0.0, 0.0])])
    clean = np.concatenate([box.faces, box.faces + 8])
    scrambled = clean.copy()
    scrambled[[0, 3, 5, 12, 20]] = scrambled[[0, 3, 5, 12, 20]][:, [0, 2, 1]]
    scrambled[12:] = scrambled[12:][:, [0, 2, 1]]  # the second box mostly inside out
    oriented, flipped = orient_faces(vertices, scrambled)
    assert flipped > 0
    assert np.array_equal(np.sort(oriented, axis=1), np.sort(clean, axis=1))
    assert trimesh.Trimesh(vertices, oriented).volume == pytest.approx(2.0)
    same, none_flipped = orient_faces(vertices, clean)
    assert none_flipped == 0 and same is not None and np.array_equal(same, clean)


def test_duplicate_vertices_and_degenerate_triangles_change_nothing(mannequin, reference):
    """A triangle soup (no shared vertices) plus zero-area triangles voxelizes like the clean mesh."""
    occupancy, _ = reference
    soup_vertices = mannequin.vertices[mannequin.faces.reshape(-1)]
    soup_faces = np.arange(len(soup_vertices)).reshape(-1, 3)
    degenerate = np.array([[0, 0, 1], [2, 2, 2], [3, 4, 3]])
    mesh = as_mesh(soup_vertices, np.concatenate([soup_faces, degenerate]))
    assert np.array_equal(voxelize_mesh(mesh, device="cpu").occupancy, occupancy)


def test_extra_components_and_self_intersections_keep_the_body(mannequin, reference):
    """Add eyes in the head, a floating sphere and a shell crossing the belly's surface: still five limbs."""
    _, skeleton = reference
    head = skeleton.positions[skeleton.end_nodes[np.argmax(skeleton.positions[skeleton.end_nodes, 1])]]
    parts = [trimesh.Trimesh(mannequin.vertices, mannequin.faces, process=False)]
    for offset in ([0.03, -0.05, 0.06], [-0.03, -0.05, 0.06]):
        parts.append(trimesh.creation.icosphere(1, radius=0.015).apply_translation(head + offset))
    parts.append(trimesh.creation.icosphere(2, radius=0.05).apply_translation([0.8, 1.0, 0.0]))
    belly = skeleton.positions[skeleton.root] + [0.0, 0.0, skeleton.thickness[skeleton.root] * 0.6]
    parts.append(trimesh.creation.icosphere(2, radius=0.5 * skeleton.thickness[skeleton.root]).apply_translation(belly))
    merged = trimesh.util.concatenate(parts)
    result = extract_skeleton(as_mesh(merged.vertices, merged.faces), device="cpu")
    # The sphere moves the grid's phase, which may add a short spur end; the limbs must not move.
    assert len(result.end_nodes) >= LIMB_COUNT
    clean, proposal = propose_limbs(skeleton), propose_limbs(result)
    assert min(proposal.confidence.values()) > 0.8
    for tag, node in clean.labels.items():
        moved = np.linalg.norm(result.positions[proposal.labels[tag]] - skeleton.positions[node])
        assert moved < 0.05 * mannequin.extent, tag


def test_300k_triangles_run_in_seconds(tmp_path, mannequin):
    """Subdivide the mannequin to 330K triangles, save and load it as binary PLY, and extract five ends."""
    vertices, faces = trimesh.remesh.subdivide(mannequin.vertices, mannequin.faces)
    vertices, faces = trimesh.remesh.subdivide(vertices, faces)
    assert len(faces) > 300_000
    path = tmp_path / "dense.ply"
    trimesh.Trimesh(vertices, faces, process=False).export(path)
    mesh = load_mesh(path)
    skeleton = extract_skeleton(mesh, device="cpu")
    assert len(mesh.faces) == len(faces) and len(skeleton.end_nodes) == LIMB_COUNT


def test_pedestal_statue_stops_with_a_limbs_message(shared_data):
    """The Dancing Girl on her pedestal either labels five limbs or names the --limbs line to complete,
    on rig's own path (every voxel size it tries: at 0.65% alone her pedestal makes her body plan
    look not human)."""
    from rigwarp.pipeline import extract_labelled

    mesh = load_mesh(shared_data / "meshes" / "DancingGirl_statue.ply")
    skeleton = extract_skeleton(mesh, device="cpu")
    assert len(skeleton.end_nodes) >= LIMB_COUNT
    try:
        labels = extract_labelled(mesh, None, device="cpu").limb_nodes
    except LimbLabelError as exc:
        assert "--limbs head=" in str(exc) and "\n" not in str(exc)
        assert set(exc.proposal.labels) == {"head", "left_hand", "right_hand", "left_foot", "right_foot"}
    else:
        assert len(set(labels.values())) == LIMB_COUNT


def test_armadillo_tail_is_not_a_limb(shared_data):
    """The armadillo's tail is a long unlabelled branch: the five labels go to head, hands and feet."""
    mesh = load_mesh(shared_data / "meshes" / "armadillo_odedstein.obj")
    skeleton = extract_skeleton(mesh, device="cpu")
    proposal = propose_limbs(skeleton)
    assert min(proposal.confidence.values()) > 0.8
    segments = {s.end: s for s in skeleton.segments}
    unlabelled = [e for e in skeleton.end_nodes if int(e) not in proposal.labels.values()]
    longest = max(unlabelled, key=lambda e: segments[int(e)].length if int(e) in segments else 0.0)
    # The tail leaves the trunk at the hip, not at the chest, and is longer than a finger or an ear.
    assert segments[int(longest)].length > 0.15 * mesh.extent
    hip = skeleton.positions[proposal.hip_node]
    chest = skeleton.positions[proposal.chest_node]
    start = skeleton.positions[segments[int(longest)].start]
    assert np.linalg.norm(start - hip) < np.linalg.norm(start - chest)


# ------------------------------------------------------------------------------------ voxel sizes


def test_coarse_voxel_size_names_missing_limbs_and_a_size_that_works(mannequin):
    """At 8 % of the height arms fuse: the error names the missing limbs and a size that separates five."""
    coarse = extract_skeleton(mannequin, voxel_size=0.08, device="cpu")
    assert len(coarse.end_nodes) < LIMB_COUNT
    with pytest.raises(SkeletonError) as info:
        diagnose.check_usable_ends(mannequin, coarse, device="cpu")
    diagnosis = diagnose.diagnose_ends(mannequin, coarse, device="cpu")
    message = str(info.value)
    assert diagnosis.missing and all(tag.split("_")[-1] in message for tag in diagnosis.missing)
    assert f"--voxel-size {diagnosis.suggestion.voxel_size:.4g}" in message
    assert diagnosis.suggestion.voxel_size < 0.08
    retry = extract_skeleton(mannequin, voxel_size=diagnosis.suggestion.voxel_size, device="cpu")
    assert len(retry.end_nodes) >= LIMB_COUNT and len(propose_limbs(retry).labels) == LIMB_COUNT


def test_check_usable_ends_is_silent_with_five_ends(mannequin, reference):
    """A skeleton with five ends passes without trying anything."""
    diagnose.check_usable_ends(mannequin, reference[1], device="cpu", factors=(2.0,))  # bad factor never read


def test_suggest_voxel_size_reports_failure_when_nothing_separates(mannequin):
    """A budget of zero seconds tries nothing, and the diagnosis says so with a height guess."""
    coarse = extract_skeleton(mannequin, voxel_size=0.12, device="cpu")
    diagnosis = diagnose.diagnose_ends(mannequin, coarse, device="cpu", time_budget=-1.0)
    assert diagnosis.suggestion.voxel_size is None
    assert all(t.end_count == -1 for t in diagnosis.suggestion.trials)
    assert "none separated five limbs" in diagnosis.message and "heights" in diagnosis.message
    with pytest.raises(InputError, match="factors"):
        diagnose.suggest_voxel_size(mannequin, coarse, factors=(1.5,))


def test_fine_voxel_size_is_refused_before_allocating(mannequin):
    """A grid beyond max_voxels or the free memory is refused with a size that fits, which then passes."""
    with pytest.raises(InputError, match=r"max_voxels.*use voxel_size >="):
        voxelize_mesh(mannequin, voxel_size=0.0005, device="cpu")
    free = 40_000_000
    original = memory.available_memory_bytes
    try:
        memory.available_memory_bytes = lambda device=None: free
        with pytest.raises(InputError, match=r"GiB is free on cpu; use voxel_size >= ([0-9.]+)") as info:
            voxelize_mesh(mannequin, voxel_size=0.002, device="cpu")
        fit = float(info.value.args[0].split("use voxel_size >= ")[1].split()[0])
        assert fit > 0.002
        assert voxelize_mesh(mannequin, voxel_size=fit, device="cpu").voxel_count > 0
    finally:
        memory.available_memory_bytes = original


def test_pipeline_memory_estimate_and_refusal(mannequin):
    """The estimate grows with the grid; a run over the free memory is refused with a fitting size."""
    small = memory.estimate_pipeline_bytes((100, 100, 100))
    large = memory.estimate_pipeline_bytes((200, 200, 200))
    assert 7.5 * small < large < 8.5 * small
    stages = memory.estimate_stage_bytes((64, 64, 64), solid_count=1000, bone_count=10)
    assert set(stages) == {"voxelize", "thin", "tree", "skin"}
    assert memory.estimate_stage_bytes((0, 0, 0))["skin"] == (0, 0)
    with pytest.raises(InputError, match="shape"):
        memory.estimate_pipeline_bytes((10, 10))
    need = memory.check_pipeline_memory(mannequin, device="cpu", available=2**40)
    with pytest.raises(InputError, match=r"needs about .* GiB.*--voxel-size ([0-9.]+) or larger") as info:
        memory.check_pipeline_memory(mannequin, device="cpu", available=need // 4)
    fit = float(str(info.value).split("--voxel-size ")[1].split()[0])
    assert memory.check_pipeline_memory(mannequin, voxel_size=fit, device="cpu", available=need // 4) > 0
    assert memory.available_memory_bytes("cpu") is None or memory.available_memory_bytes("cpu") > 0


# ------------------------------------------------------------------------------------ wrong user input


def test_wrong_limb_picks_get_specific_messages(reference):
    """Unknown names, ids that are not end nodes, one end for two limbs and far points are refused."""
    _, skeleton = reference
    ends = [int(e) for e in skeleton.end_nodes]
    good = dict(zip(("head", "left_hand", "right_hand", "left_foot", "right_foot"), ends, strict=True))
    assert resolve_limb_nodes(skeleton, good) == good
    flow = int(np.flatnonzero(skeleton.kinds == 2)[0])
    cases = [
        ({**good, "tail": ends[0]}, r"unknown limb name\(s\) tail"),
        ({**good, "head": 10**6}, r"node 1000000 is not an end node"),
        ({**good, "head": flow}, rf"node {flow} is not an end node"),
        ({**good, "head": good["left_hand"]}, r"both got end node"),
        ({**good, "head": (100.0, 100.0, 100.0)}, r"the point is .* away from the body"),
        ({k: v for k, v in good.items() if k != "head"}, r"missing for head"),
    ]
    for picks, pattern in cases:
        with pytest.raises(InputError, match=pattern):
            resolve_limb_nodes(skeleton, picks)


def test_cuda_without_a_gpu_falls_back_or_fails_when_insisted():
    """Ask for CUDA on a machine without one: a warning and the CPU, or an InputError when strict."""
    import warp as wp

    if wp.is_cuda_available():
        pytest.skip("a CUDA device is present")
    with pytest.warns(UserWarning, match="running on the CPU"):
        assert resolve_device("cuda").is_cpu
    with pytest.raises(InputError, match="no CUDA device"):
        resolve_device("cuda:0", strict=True)
    with pytest.raises(InputError, match="unknown device"):
        resolve_device("tpu")


# ------------------------------------------------------------------------------------ the command line


def _bvh(tmp_path, name: str, text: str):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text).lstrip())
    return path


BAD_FILES = {
    "truncated.bvh": "HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 3 Xrotation Yrotation Zrotation\n",
    "no_motion_rows.bvh": "HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 1 Xrotation\n}\nMOTION\nFrames: 2\n"
    "Frame Time: 0.1\n0\n",
    "channels.bvh": "HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 3 Xrotation Yrotation\n}\n",
    "values.bvh": "HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 1 Xrotation\n}\nMOTION\nFrames: 1\n"
    "Frame Time: 0.1\nabc\n",
    "nested_root.bvh": "HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n ROOT Again\n {\n OFFSET 0 0 0\n }\n}\n",
    "garbled.bvh": "\x00\x01binary junk\xff",
    "badindex.obj": "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n",
    "zeroindex.obj": "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n",
    "badindex.ply": "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
    "element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n",
    "empty.usda": "#usda 1.0\n",
    "mesh.fbx": "Kaydara FBX Binary",
}


@pytest.mark.parametrize("name", sorted(BAD_FILES))
def test_cli_bad_files_exit_2_with_one_line(tmp_path, capsys, name):
    """Every malformed file makes `rigwarp rig` exit 2 with one stderr line naming the file; --debug adds the trace."""
    path = tmp_path / name
    path.write_bytes(BAD_FILES[name].encode("latin-1"))
    is_skeleton = path.suffix == ".bvh"
    mesh = str(path) if not is_skeleton else str(tmp_path / "unused.obj")
    if is_skeleton:
        box = trimesh.creation.box()
        box.export(mesh)
    skeleton = str(path) if is_skeleton else str(DEMO_BVH_PATH)
    argv = ["-q", "rig", mesh, "--skeleton", skeleton, "-o", str(tmp_path / "out.usda")]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and name in err[0] and "Traceback" not in err[0]
    assert main(["--debug", *argv]) == 2
    assert "Traceback" in capsys.readouterr().err
    assert not (tmp_path / "out.usda").exists()


# ------------------------------------------------------------------------------------ fuzzed readers

# Inputs per format: a few seconds each (a crate file claiming a huge value can take pxr seconds to
# refuse, so USDC gets fewer). benchmarks/fuzz_readers.py runs the same fuzzer for 100,000 per format.
FUZZ_INPUTS = {"stl": 300, "off": 300, "gltf": 200, "glb": 200, "usda": 300, "usdc": 40}


@pytest.mark.parametrize("name", sorted(FUZZ_INPUTS))
def test_fuzzed_files_load_or_fail_with_one_line(name):
    """Feed a few hundred mutated files of each format to its readers: each loads or fails with one line naming it."""
    from benchmarks.fuzz_readers import fuzz

    results = _quiet(fuzz, [name], inputs=FUZZ_INPUTS[name], seconds=None, seed=11, input_limit=60.0)
    for reader, stats in results[name].items():
        counts = stats.counts
        assert sum(counts.values()) == FUZZ_INPUTS[name], reader
        assert counts["crash"] == counts["bad message"] == counts["hang"] == 0, (reader, counts, stats.crashes[:3])
        assert counts["ok"] > 0 and counts["error"] > 0, (reader, counts)  # mutations both keep and break files


def test_gltf_missing_texture_warns_and_missing_buffer_fails(tmp_path):
    """A glTF whose image file is absent loads with a warning naming it; with its .bin absent it fails in one line."""
    import json
    import re

    from benchmarks.fuzz_readers import GLTF_BIN, GLTF_IMAGE, gltf_seed
    from rigwarp.skeleton_io import load_skeleton

    document, blob = gltf_seed()
    path = tmp_path / "seed.gltf"
    path.write_text(json.dumps(document))
    (tmp_path / GLTF_BIN).write_bytes(blob)
    image = tmp_path / GLTF_IMAGE
    with pytest.warns(UserWarning, match=re.escape(f"texture {image} is missing")):
        mesh = load_mesh(path)
    (material,) = mesh.materials
    assert material.base_color_texture is None  # the missing file
    assert material.normal_texture is not None and material.normal_texture.data[:4] == b"\x89PNG"  # the embedded one
    image.write_bytes(material.normal_texture.data)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        (material,) = load_mesh(path).materials
    assert material.base_color_texture.path == image
    (tmp_path / GLTF_BIN).unlink()
    for load in (load_mesh, load_skeleton):
        with pytest.raises(InputError) as caught:
            _quiet(load, path)
        assert str(path) in str(caught.value) and "\n" not in str(caught.value)


def test_usd_fuzz_findings_are_one_line_errors(tmp_path):
    """A stage with upAxis 'Y ' and one whose bind transform is singular only as 4x4 fail with one line naming them."""
    from benchmarks.fuzz_readers import usd_seeds
    from rigwarp.skeleton_io import load_skeleton

    text = usd_seeds()[0].decode()
    cases = {
        "axis.usda": text.replace('upAxis = "Y"', 'upAxis = "Y "'),
        # No restTransforms, so the rest pose comes from inverting the bind transforms; one has a zero last row.
        "bind.usda": re.sub(r"uniform matrix4d\[\] restTransforms = \[.*?\]\n", "", text, flags=re.S).replace(
            "( (1, 0, 0, 0), (0, 1, 0, 0), (0, 0, 1, 0), (0, 0.5, 0, 1) )",
            "( (1, 0, 0, 0), (0, 1, 0, 0), (0, 0, 1, 0), (0, 0, 0, 0) )",
            1,
        ),
    }
    for name, content in cases.items():
        assert content != text, name
        path = tmp_path / name
        path.write_text(content)
        with pytest.raises(InputError) as caught:
            _quiet(load_skeleton, path)
        assert str(path) in str(caught.value) and "\n" not in str(caught.value), name


def test_cli_wrong_limbs_and_cuda_fallback(tmp_path, capsys, mannequin):
    """Bad --limbs stop `rigwarp rig` with one line each; --device cuda without a GPU warns and runs on the CPU."""
    import warp as wp

    mesh_path = tmp_path / "m.obj"
    trimesh.Trimesh(mannequin.vertices, mannequin.faces, process=False).export(mesh_path)
    argv = ["-q", "rig", str(mesh_path), "--skeleton", str(DEMO_BVH_PATH), "-o", str(tmp_path / "o.usda")]
    for limbs, fragment in ((["head=999999"], "not an end node"), (["hand=3"], "unknown limb"), (["head"], "tag=ID")):
        assert main([*argv, "--limbs", *limbs]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and fragment in err[0]
    if not wp.is_cuda_available():
        assert main(["warmup", "--device", "cuda"]) == 0
        assert "running on the CPU" in capsys.readouterr().err


# ------------------------------------------------------------------------------------ nothing lost

_DRIVER = """
import sys, time
from pathlib import Path
from rigwarp.writing import replace_atomically

target = Path(sys.argv[1])

def slow_write(temporary):
    with open(temporary, "wb") as f:
        for _ in range(400):
            f.write(b"x" * 65536)
            f.flush()
            print("chunk", flush=True)
            time.sleep(0.01)

replace_atomically(target, slow_write)
"""


def test_kill_mid_write_leaves_the_old_file_intact(tmp_path):
    """SIGKILL a writer halfway through a 25 MB file: the target keeps its old bytes, no partial file is it."""
    target = tmp_path / "rig.usda"
    target.write_text("#usda 1.0\n# the old, complete file\n")
    old = target.read_bytes()
    driver = tmp_path / "driver.py"
    driver.write_text(_DRIVER)
    process = subprocess.Popen([sys.executable, str(driver), str(target)], stdout=subprocess.PIPE, text=True)
    for _ in range(20):  # about 1.3 MB written
        assert process.stdout.readline().startswith("chunk")
    os.kill(process.pid, signal.SIGKILL)
    process.wait(timeout=30)
    assert process.returncode == -signal.SIGKILL
    assert target.read_bytes() == old
    leftovers = [p for p in tmp_path.iterdir() if p.name not in ("rig.usda", "driver.py")]
    assert leftovers and all(p.name.startswith(".rig.tmp-") and p.suffix == ".usda" for p in leftovers)


def test_failed_write_removes_the_temporary_and_keeps_the_target(tmp_path):
    """A writer that raises leaves the old target and no temporary file."""
    from rigwarp.writing import replace_atomically

    target = tmp_path / "rig.glb"
    target.write_bytes(b"old")

    def broken(temporary):
        temporary.write_bytes(b"half")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError):
        replace_atomically(target, broken)
    assert target.read_bytes() == b"old" and [p.name for p in tmp_path.iterdir()] == ["rig.glb"]


# ------------------------------------------------------------------------------------ thinning kernel


@st.composite
def _blobs(draw):
    shape = tuple(draw(st.integers(3, 9)) for _ in range(3))
    seed = draw(st.integers(0, 2**31 - 1))
    fill = draw(st.floats(0.2, 0.9))
    return (np.random.default_rng(seed).random(shape) < fill).astype(np.uint8)


@settings(max_examples=25, deadline=None)
@given(_blobs(), st.integers(0, 2), st.integers(0, 2), st.integers(0, 2))
def test_thinning_commutes_with_even_shifts_and_is_idempotent(occupancy, a, b, c):
    """Moving a grid by an even number of voxels moves its curve the same; thinning a curve changes nothing."""
    grid = VoxelGrid(occupancy, np.zeros(3), 1.0)
    curve = thin_voxels(grid, device="cpu").occupancy
    shifted = np.zeros(tuple(n + 6 for n in occupancy.shape), np.uint8)
    offset = (2 * a, 2 * b, 2 * c)
    window = tuple(slice(o, o + n) for o, n in zip(offset, occupancy.shape, strict=True))
    shifted[window] = occupancy
    moved = thin_voxels(VoxelGrid(shifted, np.zeros(3), 1.0), device="cpu").occupancy
    assert np.array_equal(moved[window], curve) and moved.sum() == curve.sum()
    again = thin_voxels(VoxelGrid(curve, np.zeros(3), 1.0), device="cpu").occupancy
    assert np.array_equal(again, curve)


def test_errors_are_rigwarp_errors():
    """InputError and SkeletonError are RigwarpErrors, the type the CLI turns into one line."""
    assert issubclass(InputError, RigwarpError) and issubclass(SkeletonError, RigwarpError)
    assert issubclass(LimbLabelError, SkeletonError)
    with pytest.raises(InputError):
        _quiet(load_mesh, "/nonexistent/mesh.obj")
