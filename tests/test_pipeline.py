"""End-to-end tests: the bundled demo scene through the whole pipeline and the command line."""

from __future__ import annotations

import json

import numpy as np
import pytest
from pxr import Usd, UsdSkel

from rigwarp.cli import main
from rigwarp.errors import InputError
from rigwarp.limb_args import parse_limbs
from rigwarp.pipeline import _attempt_threshold, extract_skeleton, rig_to_usd
from rigwarp.scenes.mannequin import DEMO_BVH_PATH, build_mannequin, load_demo_limbs
from rigwarp.skeleton_io import load_skeleton

# Demo BVH joint -> mannequin true joint.
DEMO_TRUTH = {
    "Hips": "hips",
    "Chest": "chest",
    "Neck": "neck",
    "Head": "head",
    "LeftForeArm": "left_elbow",
    "LeftHand": "left_wrist",
    "RightForeArm": "right_elbow",
    "RightHand": "right_wrist",
    "LeftLeg": "left_knee",
    "LeftFoot": "left_ankle",
    "RightLeg": "right_knee",
    "RightFoot": "right_ankle",
}


@pytest.fixture(scope="module")
def mannequin():
    return build_mannequin(pose="demo")


@pytest.fixture(scope="module")
def demo_result(mannequin, tmp_path_factory):
    out = tmp_path_factory.mktemp("demo") / "demo.usda"
    limbs = {tag: tuple(p) for tag, p in load_demo_limbs().items()}
    return rig_to_usd(mannequin.mesh, DEMO_BVH_PATH, out, limbs=limbs, device="cpu")


def test_extract_skeleton_finds_the_five_limbs_of_the_mannequin(mannequin):
    """Give the mannequin exactly five end nodes, each near one of its true limb tips."""
    skeleton = extract_skeleton(mannequin.mesh, device="cpu")
    assert len(skeleton.end_nodes) == 5
    ends = skeleton.positions[skeleton.end_nodes]
    for tag, point in load_demo_limbs().items():
        distance = np.linalg.norm(ends - point, axis=1).min()
        assert distance < 0.03 * mannequin.mesh.extent, tag


def test_finer_grids_must_clear_a_stricter_bar():
    """Each finer voxel size tried shares the allowed doubt: 0.8, 0.9, 0.933 at the default threshold."""
    assert [round(_attempt_threshold(0.8, k), 4) for k in range(3)] == [0.8, 0.9, 0.9333]
    assert _attempt_threshold(1.0, 2) == 1.0 and _attempt_threshold(0.0, 1) == 0.5


def test_demo_rig_places_joints_near_the_truth(demo_result, mannequin):
    """Place the demo BVH's major joints within 4% of the mannequin's height of the true joints."""
    rig = demo_result.rig
    height = mannequin.mesh.extent
    errors = {
        name: np.linalg.norm(rig.positions[rig.joint_names.index(name)] - mannequin.joints[truth]) / height
        for name, truth in DEMO_TRUTH.items()
    }
    assert max(errors.values()) < 0.04, errors
    assert np.mean(list(errors.values())) < 0.025, errors


def test_demo_output_is_a_valid_skinned_animated_stage(demo_result):
    """Write a stage whose skeleton is valid, whose skinning is identity at bind and moves with the motion."""
    stage = Usd.Stage.Open(str(demo_result.path))
    cache = UsdSkel.Cache()
    root = UsdSkel.Root(stage.GetDefaultPrim())
    cache.Populate(root, Usd.TraverseInstanceProxies())
    skeleton = UsdSkel.Skeleton(stage.GetDefaultPrim().GetChild("Skeleton"))
    query = cache.GetSkelQuery(skeleton)
    assert query.GetTopology().Validate()[0]
    bind = np.array(query.GetJointWorldBindTransforms())
    assert np.allclose(bind.transpose(0, 2, 1), demo_result.rig.bind_transforms, atol=1e-5)
    assert query.GetAnimQuery()
    assert stage.GetEndTimeCode() - stage.GetStartTimeCode() + 1 == demo_result.animation.frame_count
    skinning = np.array(query.ComputeSkinningTransforms(stage.GetStartTimeCode() + 10))
    assert not np.allclose(skinning, np.eye(4), atol=1e-3)


def test_demo_weights_are_normalised(demo_result):
    """Give every vertex weights that sum to one over at most four joints."""
    assert demo_result.joint_weights.shape == (len(demo_result.mesh.vertices), 4)
    assert np.allclose(demo_result.joint_weights.sum(axis=1), 1, atol=1e-5)


def test_cli_demo_writes_the_output(tmp_path, capsys):
    """Run `rigwarp demo -o`: the stages on stderr (progress), the limbs and the output path on stdout."""
    out = tmp_path / "demo.usda"
    assert main(["demo", "-o", str(out), "--stride", "4"]) == 0
    printed = capsys.readouterr()
    assert out.is_file()
    for word in ("voxelize", "thin", "tree", "fit", "skin", "write"):
        assert f"  {word} " in printed.err
    assert " ms" not in printed.out  # stage times are progress
    for word in ("limbs:", "root:", str(out)):
        assert word in printed.out


def test_cli_json_summary(tmp_path, capsys):
    """Print a JSON summary with limbs, root, joint positions and timings for scripts."""
    assert main(["-q", "demo", "-o", str(tmp_path / "d.usdc"), "--json", "--no-motion"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert set(summary["limbs"]) == {"head", "left_hand", "right_hand", "left_foot", "right_foot"}
    assert "Hips" in summary["joints"] and "voxelize" in summary["timings"]


def test_cli_errors_are_one_line_without_traceback(tmp_path, capsys):
    """Exit with status 2 and a one-line message naming the missing file (-q: stderr without progress)."""
    missing = tmp_path / "nope.obj"
    status = main(
        [
            "-q",
            "rig",
            str(missing),
            "--skeleton",
            str(DEMO_BVH_PATH),
            "--limbs",
            "head=1",
            "-o",
            str(tmp_path / "o.usda"),
        ]
    )
    err = capsys.readouterr().err
    assert status == 2
    assert "nope.obj" in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1


def test_cli_rig_without_limbs_labels_them_automatically(tmp_path, capsys, mannequin):
    """Label the limbs automatically when no --limbs are given, as the stored demo picks would."""
    import trimesh

    mesh_path = tmp_path / "m.obj"
    trimesh.Trimesh(mannequin.mesh.vertices, mannequin.mesh.faces).export(mesh_path)
    out = tmp_path / "o.usda"
    status = main(["-q", "rig", str(mesh_path), "--skeleton", str(DEMO_BVH_PATH), "-o", str(out), "--json"])
    assert status == 0 and out.is_file()
    summary = json.loads(capsys.readouterr().out)
    ends = {int(k): np.array(v) for k, v in summary["end_nodes"].items()}
    for tag, point in load_demo_limbs().items():
        nearest = min(ends, key=lambda n: np.linalg.norm(ends[n] - point))
        assert summary["limbs"][tag] == nearest, tag


def test_cli_inspect_lists_end_nodes(tmp_path, capsys, mannequin):
    """List the five end nodes of the mannequin and write the inspection stage."""
    import trimesh

    mesh_path = tmp_path / "m.ply"
    trimesh.Trimesh(mannequin.mesh.vertices, mannequin.mesh.faces).export(mesh_path)
    out = tmp_path / "inspect.usda"
    assert main(["inspect", str(mesh_path), "-o", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "5 end nodes" in printed
    stage = Usd.Stage.Open(str(out))
    assert sum(1 for p in stage.Traverse() if p.GetName().startswith("end_")) == 5


def test_parse_limbs():
    """Read ids and x,y,z points, and reject anything else with a specific message."""
    assert parse_limbs(["head=12", "left_hand=0.5,1,-2"]) == {"head": 12, "left_hand": (0.5, 1.0, -2.0)}
    for bad in ("head", "head=", "head=1,2", "head=a"):
        with pytest.raises(InputError, match="--limbs"):
            parse_limbs([bad])


def test_demo_bvh_is_the_logic_skeleton_with_five_ends():
    """Ship a BVH with five end effectors and a short motion."""
    logic = load_skeleton(DEMO_BVH_PATH)
    assert int(logic.is_end_site.sum()) == 5
    assert logic.motion is not None and logic.motion.frame_count >= 24


@pytest.mark.parametrize("name", ["rig.fbx", "missing_folder/rig.usda"])
def test_rig_to_usd_rejects_a_bad_output_path_before_any_stage(mannequin, tmp_path, name):
    """An unwritable output path is one InputError before loading or extracting, and nothing is written."""
    ran = []
    with pytest.raises(InputError, match=r"\.glb|does not exist"):
        rig_to_usd(mannequin.mesh, DEMO_BVH_PATH, tmp_path / name, device="cpu", on_stage=lambda s, t: ran.append(s))
    assert ran == [] and list(tmp_path.iterdir()) == []


def test_max_voxels_reaches_the_grid_check_from_the_cli_and_rig_to_usd(tmp_path, capsys, mannequin):
    """The grid limit that the too-large-grid error tells users to raise can be raised (and lowered)
    from ``rig_to_usd`` and ``--max-voxels``; the refusal comes before any output is written."""
    with pytest.raises(InputError, match=r"more than max_voxels=50,000"):
        rig_to_usd(mannequin.mesh, DEMO_BVH_PATH, tmp_path / "r.usda", max_voxels=50_000, device="cpu")
    out = tmp_path / "c.usda"
    status = main(["demo", "-o", str(out), "--max-voxels", "50000"])
    err = capsys.readouterr().err
    assert status == 2 and "max_voxels=50,000" in err and not out.exists()
    # The demo's grid at 0.65 % is about 1.5M voxels: a limit just above it rigs.
    assert main(["-q", "demo", "-o", str(out), "--no-motion", "--max-voxels", "3000000"]) == 0 and out.is_file()


def test_cli_inspect_and_rig_propose_the_same_limbs(tmp_path, capsys):
    """Print in `inspect --skeleton` the limbs `rig` labels, where only a finer grid makes them sure."""
    from groundtruth.characters import default_data_dir

    data = default_data_dir()
    mesh = data / "characters" / "mesh2motion" / "m2m_quaternius_mannequin_male.glb"
    skeleton = data / "bvh" / "cmu2" / "cmu_131_01_scaled.bvh"
    if not mesh.is_file() or not skeleton.is_file():
        pytest.skip("../shared/data is absent")
    assert main(["inspect", str(mesh), "--skeleton", str(skeleton)]) == 0
    printed = capsys.readouterr().out
    line = next(row for row in printed.splitlines() if row.startswith("to rig with these"))
    proposed = {k: int(v) for k, v in (item.split("=") for item in line.split("--limbs ")[1].split())}
    out = tmp_path / "o.usda"
    assert main(["-q", "rig", str(mesh), "--skeleton", str(skeleton), "-o", str(out), "--json", "--no-motion"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["limbs"] == proposed


def test_rig_to_usd_reports_each_stage_start_and_end_in_order(mannequin, tmp_path):
    """Report every stage's start then its end, one stage at a time, in the documented order."""
    events = []
    limbs = {tag: tuple(p) for tag, p in load_demo_limbs().items()}
    result = rig_to_usd(
        mannequin.mesh,
        DEMO_BVH_PATH,
        tmp_path / "demo.usdc",
        limbs=limbs,
        device="cpu",
        on_stage=lambda name, seconds: events.append(("end", name, seconds)),
        on_stage_start=lambda name: events.append(("start", name)),
    )
    starts = [e[1] for e in events if e[0] == "start"]
    assert starts == ["load", "load skeleton", "voxelize", "thin", "tree", "fit", "skin", "retarget", "write"]
    for k, name in enumerate(starts):  # no stage starts before the previous one has ended
        assert events[2 * k] == ("start", name)
        assert events[2 * k + 1][:2] == ("end", name) and events[2 * k + 1][2] >= 0
    assert {e[1]: e[2] for e in events if e[0] == "end"} == {k: result.timings[k] for k in starts}


def test_rig_to_usd_without_callbacks_is_silent(mannequin, tmp_path, capfd):
    """Print nothing from the library itself when no callback is given."""
    limbs = {tag: tuple(p) for tag, p in load_demo_limbs().items()}
    rig_to_usd(mannequin.mesh, DEMO_BVH_PATH, tmp_path / "demo.usda", limbs=limbs, device="cpu", animate=False)
    captured = capfd.readouterr()
    assert captured.out == "" and captured.err == ""
