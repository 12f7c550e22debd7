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

from .batch_workers import die_once_then_pretend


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


# ------------------------------------------------------------------------------------ on a cluster

_CLUSTER_ROWS = (  # mesh, skeleton, output: shared meshes x skeletons x formats, one non-human row
    ("mesh2motion/m2m_kenney_zombie.glb", "makehuman/walk1.bvh", "zombie_walk.usda"),
    ("mesh2motion/m2m_kenney_zombie.glb", "misc/test_mocapbank.bvh", "zombie_bank.glb"),
    ("khronos/CesiumMan.glb", "makehuman/walk1.bvh", "cesium_walk.glb"),
    ("khronos/CesiumMan.glb", "misc/test_mocapbank.bvh", "cesium_bank.usda"),
    ("nonhuman/Fox.glb", "makehuman/walk1.bvh", "fox.usda"),
    ("mesh2motion/m2m_quaternius_mannequin_male.glb", "misc/test_mocapbank.bvh", "mannequin_bank.usdc"),
)


def _cluster_manifest(shared_data, folder):
    manifest = folder / "cluster.csv"
    lines = ["mesh,skeleton,output,voxel_size"]
    for mesh, skeleton, output in _CLUSTER_ROWS:
        mesh_path, skeleton_path = shared_data / "characters" / mesh, shared_data / "bvh" / skeleton
        if not mesh_path.is_file() or not skeleton_path.is_file():
            pytest.skip(f"shared data file missing: {mesh_path if not mesh_path.is_file() else skeleton_path}")
        # 1 % voxels (the default is 0.65 %): the same stages in a third of the time, for CI.
        lines.append(f"{mesh_path},{skeleton_path},{output},0.01")
    manifest.write_text("\n".join(lines) + "\n")
    return manifest


def _check_cluster_rows(rows, folder) -> None:
    """Every row done or failed with its own message, every output whole, no temporary file left."""
    assert [r.status for r in rows] == ["ok", "ok", "ok", "ok", "failed", "ok"], format_summary(rows)
    assert "does not look like a human" in rows[4].message
    for row in rows:
        if row.output.suffix in (".glb", ".gltf"):
            if row.status == "ok":
                assert len(read_gltf(row.output).skins[0].joints) > 0
        elif row.status == "ok":
            stage = Usd.Stage.Open(str(row.output))
            assert UsdSkel.Skeleton(stage.GetDefaultPrim().GetChild("Skeleton")).GetJointsAttr().Get()
    assert not (folder / "fox.usda").exists()
    assert not list(folder.glob(".*.tmp-*")), list(folder.glob(".*.tmp-*"))


@pytest.mark.slow
def test_dask_batch_survives_a_killed_worker(shared_data, tmp_path):
    """Rig 6 shared rows on a Dask LocalCluster of 2 workers, SIGKILL one mid-row: the row is redone, none lost."""
    import signal

    distributed = pytest.importorskip("dask.distributed")
    manifest = _cluster_manifest(shared_data, tmp_path)
    with (
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None, silence_logs=50
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        killed: list[tuple[str, list]] = []

        def kill_a_busy_worker(row) -> None:
            if killed:
                return
            busy = {addr: keys for addr, keys in client.processing().items() if keys}
            if busy:  # a worker in the middle of a row
                address, keys = next(iter(busy.items()))
                pid = client.run(os.getpid, workers=[address])[address]
                os.kill(pid, signal.SIGKILL)
                killed.append((address, list(keys)))

        rows = run_batch(manifest, executor="dask", address=cluster.scheduler_address, on_row=kill_a_busy_worker)
    assert killed, "no worker was busy to kill"
    lost_row = int(str(killed[0][1][0]).split("-")[2])
    assert rows[lost_row - 1].status in ("ok", "failed") and "worker died" not in rows[lost_row - 1].message
    _check_cluster_rows(rows, tmp_path)
    again = run_batch(manifest)  # resumed (here, in this process): only the failed row runs again
    assert [r.status for r in again] == ["skipped"] * 4 + ["failed", "skipped"]


def _busy_ray_workers() -> list[int]:
    """Pids of Ray worker processes running a task now (Ray titles them ``ray::<task>``; idle ones ``ray::IDLE``)."""
    pids = []
    for entry in os.scandir("/proc"):
        if not entry.name.isdigit():
            continue
        try:
            with open(os.path.join(entry.path, "cmdline"), "rb") as handle:
                title = handle.read().split(b"\0")[0]
        except OSError:
            continue
        if title.startswith(b"ray::") and title != b"ray::IDLE" and b"rig_task" in title:
            pids.append(int(entry.name))
    return pids


@pytest.mark.slow
@pytest.mark.skipif(not os.path.isdir("/proc"), reason="finds Ray's workers through /proc")
def test_ray_batch_survives_a_killed_worker(shared_data, tmp_path):
    """Rig 6 shared rows on a local Ray cluster of 2 CPUs, SIGKILL a worker mid-row: Ray's retry redoes it."""
    import signal

    ray = pytest.importorskip("ray")
    manifest = _cluster_manifest(shared_data, tmp_path)
    ray.init(num_cpus=2, include_dashboard=False, configure_logging=False, log_to_driver=False)
    killed: list[int] = []
    try:

        def kill_a_busy_worker(row) -> None:
            if not killed:
                busy = _busy_ray_workers()
                if busy:
                    os.kill(busy[0], signal.SIGKILL)
                    killed.append(busy[0])

        rows = run_batch(manifest, executor="ray", jobs=2, on_row=kill_a_busy_worker)
    finally:
        ray.shutdown()
    assert killed, "no Ray worker was busy to kill"
    assert not any("worker died" in r.message for r in rows), format_summary(rows)
    _check_cluster_rows(rows, tmp_path)


@pytest.mark.slow
def test_local_batch_redoes_a_row_whose_worker_died(tmp_path, monkeypatch):
    """Rerun a row lost with its local worker process (BrokenProcessPool) alone in a fresh pool; fail it
    after 3 tries when it kills every worker, while the rows lost with it finish."""
    import rigwarp.batch as batch

    manifest = tmp_path / "die.csv"
    manifest.write_text("mesh,output\n" + "".join(f"m{i}.obj,m{i}.usda\n" for i in range(1, 4)))
    marker = tmp_path / "died-once"
    monkeypatch.setenv("RIGWARP_TEST_DIE_ONCE", str(marker))
    # The stand-in lives in a light module: every spawned worker imports it.
    monkeypatch.setattr(batch, "_rig_in_worker", die_once_then_pretend)
    rows = run_batch(manifest, jobs=2, skeleton=DEMO_BVH_PATH)
    assert marker.is_file() and [r.status for r in rows] == ["ok"] * 3, format_summary(rows)
    monkeypatch.setenv("RIGWARP_TEST_DIE_ONCE", "")  # now every try of row 1 dies
    rows = run_batch(manifest, jobs=2, skeleton=DEMO_BVH_PATH, attempts=2)
    assert [r.status for r in rows] == ["failed", "ok", "ok"], format_summary(rows)
    assert "worker died while rigging this row, 2 times" in rows[0].message
