"""Tests of ``rigwarp batch``: manifests, parallel workers, resuming and per-row failures."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
import trimesh
from pxr import Usd, UsdSkel

from rigwarp.batch import BatchRow, format_summary, read_manifest, rig_one, run_batch
from rigwarp.errors import InputError
from rigwarp.gltf import read_gltf
from rigwarp.scenes.mannequin import DEMO_BVH_PATH, build_mannequin, load_demo_limbs


@pytest.fixture(scope="module")
def meshes(tmp_path_factory):
    """A folder with two OBJ copies of the demo mannequin and the limb picks as manifest text."""
    folder = tmp_path_factory.mktemp("batch")
    mesh = build_mannequin(pose="demo").mesh
    for name in ("anna", "ben"):
        trimesh.Trimesh(mesh.vertices, mesh.faces, process=False).export(folder / f"{name}.obj")
    picks = load_demo_limbs()
    text = ";".join(f"{tag}={','.join(f'{c:.6f}' for c in point)}" for tag, point in picks.items())
    return folder, text, {tag: [float(c) for c in point] for tag, point in picks.items()}


def _write_csv(path, rows: list[str]) -> None:
    path.write_text("mesh,output,limbs\n" + "\n".join(rows) + "\n")


def test_batch_runs_two_workers_resumes_and_reports_failures(meshes, tmp_path):
    """Rig two meshes with -j 2 (USD and GLB), fail the missing mesh alone, then skip finished rows."""
    folder, limbs, _ = meshes
    manifest = folder / "manifest.csv"
    outputs = ("anna.obj", "anna.usda"), ("ben.obj", "ben.glb"), ("gone.obj", "gone.usda")
    _write_csv(manifest, [f'{mesh},{tmp_path / output},"{limbs}"' for mesh, output in outputs])
    rows = run_batch(manifest, jobs=2, skeleton=DEMO_BVH_PATH, device="cpu")
    assert [r.status for r in rows] == ["ok", "ok", "failed"], format_summary(rows)
    assert "no such mesh file" in rows[2].message and rows[2].index == 3
    stage = Usd.Stage.Open(str(tmp_path / "anna.usda"))
    skeleton = UsdSkel.Skeleton(stage.GetDefaultPrim().GetChild("Skeleton"))
    assert len(skeleton.GetJointsAttr().Get()) == 24
    assert len(read_gltf(tmp_path / "ben.glb").skins[0].joints) == 24
    assert all(r.seconds > 0 and "write" in r.timings for r in rows[:2])

    again = run_batch(manifest, jobs=2, skeleton=DEMO_BVH_PATH, device="cpu")
    assert [r.status for r in again] == ["skipped", "skipped", "failed"]
    written = (tmp_path / "anna.usda").stat().st_mtime
    os.utime(folder / "anna.obj", (written + 10, written + 10))  # a newer mesh makes its row stale
    third = run_batch(manifest, jobs=1, skeleton=DEMO_BVH_PATH, device="cpu")
    assert [r.status for r in third] == ["ok", "skipped", "failed"]
    summary = format_summary(third)
    assert "3 rows: 1 ok, 1 skipped, 1 failed" in summary and "gone.obj" in summary


def test_json_manifest_with_limb_objects_and_automatic_limbs(meshes, tmp_path):
    """Read a JSON manifest (limbs as an object, or none: proposed automatically), outputs by default name."""
    folder, _, picks = meshes
    manifest = folder / "manifest.json"
    manifest.write_text(
        json.dumps([{"mesh": "anna.obj", "limbs": picks, "skeleton": str(DEMO_BVH_PATH)}, {"mesh": "ben.obj"}])
    )
    rows = run_batch(manifest, skeleton=DEMO_BVH_PATH, output_dir=tmp_path / "new", device="cpu")
    assert [r.status for r in rows] == ["ok", "ok"], format_summary(rows)
    assert [r.output for r in rows] == [(tmp_path / "new" / n).resolve() for n in ("anna.usda", "ben.usda")]
    assert rows[1].message.startswith("auto ")
    stages = [Usd.Stage.Open(str(r.output)) for r in rows]
    limb_nodes = [stage.GetRootLayer().customLayerData["rigwarp:limbNodes"] for stage in stages]
    assert limb_nodes[0] == limb_nodes[1]  # the proposal finds the hand-picked ends of the same mesh


def test_read_manifest_resolves_paths_and_rejects_bad_rows(meshes, tmp_path):
    """Resolve paths against the manifest's folder; raise InputError naming the row for bad cells."""
    folder, limbs, _ = meshes
    manifest = tmp_path / "m.csv"
    manifest.write_text(f'mesh,skeleton,limbs,voxel_size\n{folder}/anna.obj,x.bvh,"{limbs}",0.01\n')
    (job,) = read_manifest(manifest)
    assert job.mesh == folder / "anna.obj" and job.skeleton == tmp_path / "x.bvh"
    assert job.output == (tmp_path / "anna.usda").resolve() and job.voxel_size == 0.01
    assert set(job.limbs) == {"head", "left_hand", "right_hand", "left_foot", "right_foot"}
    assert all(len(p) == 3 for p in job.limbs.values())
    bad = {
        "mesh,colour\na.obj,red\n": "unknown column",
        "mesh,output\na.obj,x.usda\nb.obj,x.usda\n": "also the output of row 1",
        "mesh,voxel_size\na.obj,-1\n": "voxel_size must be positive",
        "mesh,limbs\na.obj,head=1;left_hand\n": "row 1",
        "mesh,output\na.obj,a.fbx\n": "must end in",
        "output\na.usda\n": "no 'mesh' column",
    }
    for text, message in bad.items():
        manifest.write_text(text)
        with pytest.raises(InputError, match=message):
            read_manifest(manifest, skeleton=DEMO_BVH_PATH)
    manifest.write_text("mesh\na.obj\n")
    with pytest.raises(InputError, match="no skeleton"):
        read_manifest(manifest)
    with pytest.raises(InputError, match="no such manifest"):
        read_manifest(tmp_path / "none.csv")
    (tmp_path / "m.json").write_text('{"mesh": "a.obj"}')
    with pytest.raises(InputError, match="list of objects"):
        read_manifest(tmp_path / "m.json")
    with pytest.raises(InputError, match="jobs"):
        run_batch(manifest, jobs=0, skeleton=DEMO_BVH_PATH)


def test_rig_one_reports_errors_instead_of_raising(meshes, tmp_path):
    """Return a failed row with the specific message for a bad skeleton file; format an empty batch."""
    folder, limbs, _ = meshes
    manifest = tmp_path / "m.csv"
    _write_csv(manifest, [f'{folder}/anna.obj,out.usda,"{limbs}"'])
    (tmp_path / "broken.bvh").write_text("HIERARCHY\nROOT Hips\n{\n")
    (job,) = read_manifest(manifest, skeleton=tmp_path / "broken.bvh")
    row = rig_one(job, device="cpu")
    assert isinstance(row, BatchRow) and row.status == "failed" and "broken.bvh" in row.message
    assert not (tmp_path / "out.usda").exists()
    assert format_summary([]) == "batch: the manifest has no rows"
    assert np.isfinite(row.seconds)


def test_max_voxels_reaches_every_row_and_is_checked(meshes, tmp_path):
    """``max_voxels`` (``rigwarp batch --max-voxels``) applies to every row: a limit under the grid fails
    the row with the grid check's message and writes nothing; a bad limit is refused up front."""
    from rigwarp.cli import main

    folder, limbs, _ = meshes
    manifest = folder / "small.csv"
    _write_csv(manifest, [f'anna.obj,{tmp_path / "anna.usda"},"{limbs}"'])
    assert all(job.max_voxels == 512**3 for job in read_manifest(manifest, skeleton=DEMO_BVH_PATH))
    rows = run_batch(manifest, skeleton=DEMO_BVH_PATH, device="cpu", max_voxels=50_000)
    assert rows[0].status == "failed" and "max_voxels=50,000" in rows[0].message
    assert not (tmp_path / "anna.usda").exists()
    with pytest.raises(InputError, match="--max-voxels"):
        read_manifest(manifest, skeleton=DEMO_BVH_PATH, max_voxels=0)
    status = main(["-q", "batch", str(manifest), "--skeleton", str(DEMO_BVH_PATH), "--max-voxels", "3000000"])
    assert status == 0 and (tmp_path / "anna.usda").is_file()
