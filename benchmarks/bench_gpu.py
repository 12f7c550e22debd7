"""GPU benchmark: per-stage times on CUDA beside the CPU, and CPU == CUDA checks, in one run.

Run on a machine with a CUDA device, after an install (``pip install -e .``), the start-up timing
(``rigwarp warmup --device cuda``, cold then warm) and the CUDA tests (``pytest tests -k cuda``),
whose results the section's notes quote:

    python benchmarks/bench_gpu.py --data DATA_DIR --json results.json --repeat 2

then, wherever BENCHMARKS.md lives, regenerate its ``gpu`` section from the saved results:

    python benchmarks/bench_gpu.py --from-json results.json

Every mesh of the shared data is extracted at 0.65%, 0.4%, 0.25% and 0.15% of its height on
both devices; the voxel grids, thinned curves and trees are compared (they must be identical),
and voxelize / thin / tree / skin / whole-pipeline times are reported (warm, best of
``--repeat``). A 1M-triangle mesh (the armadillo, subdivided) is timed end to end at 0.65%.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
import traceback
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.report import best_time as _best

SIZES = (0.0065, 0.004, 0.0025, 0.0015)


def _meshes(data: Path):
    """(name, Mesh) of every shared mesh present, loaded as bench_pipeline's stage table loads them."""
    from benchmarks.bench_pipeline import _loaders

    return [(name, load()) for name, load in _loaders(data)]


GPU_MAX_VOXELS = 800**3
"""Grid limit of the CUDA rows: above the library's default (512**3) so the armadillo fits at 0.15 %."""


def _resident(mesh, size: float, device: str, loop: str):
    """Voxelize and thin on ``device`` with the occupancy kept there: (solid, curve) on the device, synchronized."""
    import warp as wp

    from rigwarp.thin import thin_device
    from rigwarp.voxelize import voxelize_mesh_device

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        occupancy, _, _ = voxelize_mesh_device(mesh, voxel_size=size, max_voxels=GPU_MAX_VOXELS, device=device)
    curve, _ = thin_device(occupancy, loop=loop if wp.get_device(device).is_cuda else "exact", device=device)
    wp.synchronize_device(device)
    return occupancy, curve


def _read_back(solid, curve):
    """The grids on the host as the pipeline gets them (``rigwarp.extract.grids_to_host``) and the curve's voxels."""
    from rigwarp.extract import grids_to_host

    solid_grid, curve_grid, curve_voxels = grids_to_host(solid, curve, np.zeros(3), 1.0)
    return solid_grid.occupancy, curve_grid.occupancy, curve_voxels


def _loop_name(device: str) -> str:
    import warp as wp

    from rigwarp.thin import _loop_mode

    return _loop_mode("auto", wp.get_device(device))


def measure(
    data: Path,
    repeat: int,
    sizes,
    cpu_max_voxels: int,
    cuda: str = "cuda:0",
    big_faces: int = 1_000_000,
    budget: float = 240.0,
    save: Path | None = None,
    stages_budget: float = 180.0,
) -> dict:
    """Run every measurement; with ``save``, the results so far are rewritten there after each row.

    A device lease can end mid-run, so nothing measured should live only in memory until the end.
    """
    import tempfile

    import warp as wp

    from rigwarp.mesh_io import as_mesh
    from rigwarp.pipeline import rig_to_usd
    from rigwarp.scenes.mannequin import DEMO_BVH_PATH, build_mannequin, load_demo_limbs
    from rigwarp.skin import skin_weights
    from rigwarp.thin import thin_voxels_with_stats
    from rigwarp.tree import build_skeleton_tree
    from rigwarp.voxelize import voxelize_mesh

    wp.config.quiet = True
    wp.init()
    results = {
        "machine": platform.node(),
        "gpu": wp.get_device(cuda).name,
        "warp": wp.config.version,
        "extract": [],
        "skin": [],
        "pipeline": [],
        "usd_save": [],
        "stages": [],
        "cpu_count": os.cpu_count(),
    }

    def report(section: str, row: dict) -> None:
        results[section].append(row)
        print(json.dumps(row), flush=True)
        if save is not None:
            save.write_text(json.dumps(results, indent=1))

    meshes = _meshes(data)
    warm = meshes[-1][1]
    for dev in ("cpu", cuda):  # compile every kernel outside the timings
        thin_voxels_with_stats(voxelize_mesh(warm, device=dev), device=dev)
    began = time.perf_counter()
    for name, mesh in meshes:
        for size in sizes:
            row = {"mesh": name, "tris": len(mesh.faces), "size": size}
            if time.perf_counter() - began > budget:
                row["error"] = f"skipped: the extract table's budget of {budget:.0f} s is spent"
                report("extract", row)
                continue
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    t_vox, solid = _best(
                        lambda: voxelize_mesh(mesh, voxel_size=size, max_voxels=GPU_MAX_VOXELS, device=cuda), repeat
                    )
                t_thin, (curve, stats) = _best(lambda: thin_voxels_with_stats(solid, device=cuda), repeat)
                t_tree, tree = _best(lambda: build_skeleton_tree(curve, solid), 1)
                # Device-resident voxelize + thin: nothing of grid size crosses to the host in between.
                t_res, (solid_dev, curve_dev) = _best(lambda: _resident(mesh, size, cuda, "auto"), repeat)
                t_read, (res_solid, res_curve, curve_voxels) = _best(lambda: _read_back(solid_dev, curve_dev), repeat)
                # The pipeline's tree: voxel lists made on the device, from the grids still there.
                t_tree_dev, tree_dev = _best(
                    lambda: build_skeleton_tree(curve, solid, curve_voxels=curve_voxels, solid_device=solid_dev), 1
                )
                solid_dev = curve_dev = None  # free the grids before the next run
                t_bounded, (_, bounded_dev) = _best(lambda: _resident(mesh, size, cuda, "bounded"), repeat)
                bounded_curve = bounded_dev.numpy()
                bounded_dev = None
                row.update(
                    grid=list(solid.shape),
                    solid_voxels=solid.voxel_count,
                    iterations=stats.iterations,
                    cuda_voxelize=t_vox,
                    cuda_thin=t_thin,
                    cuda_resident_vox_thin=t_res,
                    cuda_read_back=t_read,
                    cuda_resident_bounded=t_bounded,
                    thin_loop=_loop_name(cuda),
                    same_resident=bool(
                        np.array_equal(res_solid, solid.occupancy) and np.array_equal(res_curve, curve.occupancy)
                    ),
                    same_bounded=bool(np.array_equal(bounded_curve, curve.occupancy)),
                    tree=t_tree,
                    tree_device_lists=t_tree_dev,
                    same_tree_device_lists=bool(
                        np.array_equal(tree.parents, tree_dev.parents)
                        and np.array_equal(tree.positions, tree_dev.positions)
                    ),
                    ends=len(tree.end_nodes),
                    **{f"tree_device_lists_{k[5:]}": v for k, v in tree_dev.timings.items() if k.startswith("tree.")},
                )
                if np.prod(solid.shape) <= cpu_max_voxels:
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore")
                        t_cvox, solid_cpu = _best(lambda: voxelize_mesh(mesh, voxel_size=size, device="cpu"), 1)
                    t_cthin, (curve_cpu, _) = _best(lambda: thin_voxels_with_stats(solid_cpu, device="cpu"), 1)
                    tree_cpu = build_skeleton_tree(curve_cpu, solid_cpu)
                    row.update(
                        cpu_voxelize=t_cvox,
                        cpu_thin=t_cthin,
                        same_solid=bool(np.array_equal(solid.occupancy, solid_cpu.occupancy)),
                        same_curve=bool(np.array_equal(curve.occupancy, curve_cpu.occupancy)),
                        same_tree=bool(
                            tree.node_count == tree_cpu.node_count
                            and np.array_equal(tree.parents, tree_cpu.parents)
                            and np.allclose(tree.positions, tree_cpu.positions, atol=0, rtol=0)
                        ),
                    )
            except Exception as exc:
                row["error"] = f"{type(exc).__name__}: {exc}"
                traceback.print_exc()
            report("extract", row)

    # Skin weights on the MakeHuman body with a rigwarp rig of its own skeleton.
    try:
        from groundtruth.characters import extremities, load_makehuman
        from rigwarp.fit import fit
        from rigwarp.pipeline import extract_skeleton
        from rigwarp.types import LogicSkeleton

        character = load_makehuman(data)
        rest = np.tile(np.eye(4), (character.joint_count, 1, 1))
        positions = character.joint_positions
        rest[:, :3, 3] = np.where(
            (character.parents >= 0)[:, None], positions - positions[np.maximum(character.parents, 0)], positions
        )
        logic = LogicSkeleton(
            list(character.joint_names), character.parents, rest, np.zeros(character.joint_count, bool), None, "own"
        )
        for size in (0.0065, 0.004):
            geometric = extract_skeleton(character.mesh, voxel_size=size, device=cuda)
            rig = fit(logic, geometric, limbs={k: tuple(v) for k, v in extremities(character).items()})
            t_gpu, (gi, gw) = _best(lambda: skin_weights(rig, character.mesh, geometric.solid, device=cuda), repeat)
            t_cpu, (ci, cw) = _best(lambda: skin_weights(rig, character.mesh, geometric.solid, device="cpu"), 1)
            row = {
                "mesh": character.name,
                "size": size,
                "cuda_skin": t_gpu,
                "cpu_skin": t_cpu,
                "same_indices": bool(np.array_equal(gi, ci)),
                "max_weight_diff": float(np.abs(gw - cw).max()),
            }
            report("skin", row)
    except Exception as exc:
        results["skin"].append({"error": f"{type(exc).__name__}: {exc}"})
        traceback.print_exc()

    # Whole pipeline (write included) on the demo mannequin and a 1M-triangle mesh.
    try:
        mannequin = build_mannequin(pose="demo")
        limbs = {k: tuple(v) for k, v in load_demo_limbs().items()}
        with tempfile.TemporaryDirectory() as tmp:
            for dev in (cuda, "cpu"):
                rig_to_usd(mannequin.mesh, DEMO_BVH_PATH, f"{tmp}/w.usdc", limbs=limbs, device=dev)
                t, result = _best(
                    lambda dev=dev: rig_to_usd(mannequin.mesh, DEMO_BVH_PATH, f"{tmp}/d.usdc", limbs=limbs, device=dev),
                    repeat,
                )
                row = {"mesh": "mannequin", "tris": len(mannequin.mesh.faces), "device": dev, "total": t}
                row.update({f"stage_{k}": v for k, v in result.timings.items()})
                report("pipeline", row)
        import trimesh

        from rigwarp.mesh_io import load_mesh
        from rigwarp.pipeline import extract_skeleton

        big = load_mesh(data / "meshes/armadillo_odedstein.obj")
        tm = trimesh.Trimesh(big.vertices, big.faces, process=False)
        while len(tm.faces) < big_faces:
            tm = tm.subdivide()
        big = as_mesh(tm.vertices, tm.faces, name="armadillo_1M")
        extract_skeleton(big, device=cuda)
        t, skeleton = _best(lambda: extract_skeleton(big, device=cuda), repeat)
        row = {"mesh": "armadillo subdivided", "tris": len(big.faces), "device": cuda, "extract_total": t}
        row.update({f"stage_{k}": v for k, v in skeleton.timings.items()})
        t_res, _ = _best(lambda: _resident(big, 0.0065, cuda, "auto"), repeat)
        row["resident_vox_thin"] = t_res
        report("pipeline", row)
        # End to end (auto limbs, weights, .usdc write) on the 1M mesh, and on the same mesh with its
        # vertices numbered in order of first use: USD's crate writer encodes faceVertexIndices through
        # a hash of index deltas that degrades on the subdivided order.
        renumbered = first_use_order(big)
        with tempfile.TemporaryDirectory() as tmp:
            for label, variant in (
                ("armadillo subdivided", big),
                ("armadillo subdivided, vertices by first use", renumbered),
            ):
                output = f"{tmp}/{variant.name}.usdc"
                try:
                    rig_to_usd(variant, DEMO_BVH_PATH, output, device=cuda)
                    t, result = _best(
                        lambda variant=variant, output=output: rig_to_usd(variant, DEMO_BVH_PATH, output, device=cuda),
                        repeat,
                    )
                    row = {"mesh": label, "tris": len(variant.faces), "device": cuda, "total": t}
                    row.update({f"stage_{k}": v for k, v in result.timings.items()})
                except Exception as exc:
                    row = {"mesh": f"{label} rig", "error": f"{type(exc).__name__}: {exc}"[:200]}
                report("pipeline", row)
            report("usd_save", {"order": "as subdivided", **usd_index_save_seconds(big.faces, f"{tmp}/i.usdc")})
            report("usd_save", {"order": "first use", **usd_index_save_seconds(renumbered.faces, f"{tmp}/j.usdc")})
    except Exception as exc:
        results["pipeline"].append({"error": f"{type(exc).__name__}: {exc}"})
        traceback.print_exc()

    # The whole rig per stage on CUDA, every mesh at every size (bench_pipeline's table, on this device).
    from benchmarks.bench_pipeline import _loaders, rig_stages

    began = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        for name, loader in _loaders(data):
            start = time.perf_counter()
            mesh = loader()
            load_seconds = time.perf_counter() - start
            for size in sizes:
                if time.perf_counter() - began > stages_budget:
                    report("stages", {"mesh": name, "size": size, "skipped": "the stage table's budget is spent"})
                    continue
                row = rig_stages(mesh, load_seconds, size, tmp, device=cuda, max_voxels=GPU_MAX_VOXELS)
                report("stages", {"mesh": name, "tris": len(mesh.faces), "device": cuda, **row})
    return results


def first_use_order(mesh):
    """The same mesh with vertex ids renumbered in the order triangles first use them (faces keep their order)."""
    from rigwarp.mesh_io import as_mesh

    flat = np.asarray(mesh.faces).reshape(-1)
    ids, first = np.unique(flat, return_index=True)
    used = ids[np.argsort(first)]  # old ids, first used first
    new_id = np.full(len(mesh.vertices), -1, dtype=np.int64)
    new_id[used] = np.arange(len(used))
    return as_mesh(mesh.vertices[used], new_id[mesh.faces], name=f"{mesh.name}_first_use")


def usd_index_save_seconds(faces: np.ndarray, path: str) -> dict:
    """Seconds USD's crate writer takes to save ``faces`` (F, 3) as one int array, and the file size [bytes]."""
    from pxr import Sdf, Usd, Vt

    stage = Usd.Stage.CreateNew(path)
    prim = stage.DefinePrim("/Mesh")
    values = Vt.IntArray.FromNumpy(np.ascontiguousarray(np.asarray(faces).reshape(-1), dtype=np.int32))
    prim.CreateAttribute("faceVertexIndices", Sdf.ValueTypeNames.IntArray).Set(values)
    start = time.perf_counter()
    stage.GetRootLayer().Save()
    return {"save_s": time.perf_counter() - start, "bytes": os.path.getsize(path), "indices": int(np.size(faces))}


def _same(r: dict) -> str:
    """'yes' when CPU and CUDA (and the resident and bounded-loop CUDA runs) agreed; 'n/a' without a CPU twin."""
    cuda_paths = all(r.get(k, True) for k in ("same_resident", "same_bounded", "same_tree_device_lists"))
    if "same_curve" not in r:
        return "n/a (CPU twin skipped)" if cuda_paths else "NO (CUDA paths differ)"
    return "yes" if r["same_solid"] and r["same_curve"] and r["same_tree"] and cuda_paths else "NO"


def write_section(results: dict) -> None:
    from benchmarks.report import markdown_table, update_section

    rows = []
    for r in results["extract"]:
        if "error" in r:
            rows.append([r["mesh"], r["tris"], 100 * r["size"], "error", r["error"][:60], *[""] * 9])
            continue
        cpu_vt = r.get("cpu_voxelize", float("nan")) + r.get("cpu_thin", float("nan"))
        gpu_vt = r["cuda_resident_vox_thin"]
        rows.append(
            [
                r["mesh"],
                r["tris"],
                100 * r["size"],
                "x".join(map(str, r["grid"])),
                r["iterations"],
                1000 * gpu_vt,
                1000 * r.get("cuda_read_back", float("nan")),
                1000 * r.get("tree_device_lists", float("nan")),
                1000 * r["tree"],
                1000 * cpu_vt,
                cpu_vt / gpu_vt,
                _same(r),
                r.get("thin_loop", ""),
                1000 * r.get("cuda_resident_bounded", float("nan")),
            ]
        )
    header = [
        "mesh",
        "tris",
        "size %",
        "grid",
        "thin iterations",
        "vox+thin ms (GPU)",
        "read back ms",
        "tree ms (GPU lists)",
        "tree ms (host lists)",
        "CPU vox+thin ms",
        "CPU/GPU",
        "CPU == CUDA",
        "thin loop",
        "vox+thin ms, bounded loop",
    ]
    text = (
        "## GPU (`benchmarks/bench_gpu.py`)\n\n"
        f"Device: {results['gpu']} (Warp {results['warp']}), host `{results['machine']}`; CPU columns are "
        "Warp's one-threaded CPU backend on that host, same run. Warm, best of the repeats. "
        "vox+thin (GPU) is `voxelize_mesh_device` + `thin_device` with the occupancy kept on the GPU, timed "
        "to a device synchronization; read back is getting both grids to the host as the pipeline does "
        "for the tree: the solid copied into pinned memory (`rigwarp.device.to_host`), the curve rebuilt from "
        "its voxel list. tree (GPU lists) is the pipeline's "
        "tree: the curve voxels and the solid's inside surface layer listed on the GPU "
        "(`rigwarp.voxel_lists`) and the curve voxels' thickness computed there (`rigwarp.distance`), the "
        "rest on the host; tree (host lists) does it all on the host (numpy lists, k-d tree thickness). "
        "CPU == CUDA also checks the resident run, the host-driven bounded thinning loop and the two "
        "trees.\n\n" + markdown_table(header, rows)
    )
    if results["skin"]:
        skin_rows = [
            [
                r.get("mesh"),
                100 * r.get("size", float("nan")),
                1000 * r.get("cuda_skin", float("nan")),
                1000 * r.get("cpu_skin", float("nan")),
                r.get("same_indices"),
                r.get("max_weight_diff"),
            ]
            for r in results["skin"]
            if "error" not in r
        ]
        text += "\n\nSkin weights:\n\n" + markdown_table(
            ["mesh", "size %", "CUDA ms", "CPU ms", "same indices", "max weight diff"], skin_rows
        )
    if results["pipeline"]:
        stages = ["voxelize", "thin", "tree", "fit", "skin", "retarget", "write"]
        pipe_rows = []
        for r in results["pipeline"]:
            if "error" in r:
                pipe_rows.append([r.get("mesh"), "", "", *([""] * len(stages)), "", r["error"][:80]])
                continue
            total = r.get("total", r.get("extract_total"))
            what = "rig_to_usd (auto limbs, .usdc)" if "total" in r else "extract_skeleton only"
            pipe_rows.append(
                [
                    r["mesh"],
                    r["tris"],
                    r["device"],
                    *[1000 * r.get(f"stage_{k}", float("nan")) for k in stages],
                    1000 * total,
                    what,
                ]
            )
        text += "\n\nWhole pipeline at 0.65 % (warm, best of the repeats):\n\n" + markdown_table(
            ["mesh", "tris", "device", *[f"{k} ms" for k in stages], "total ms", "what"], pipe_rows
        )
    if results.get("stages"):
        text += _stage_table(results)
    if results.get("usd_save"):
        save_rows = [
            [r["order"], r["indices"], 1000 * r["save_s"], r["bytes"] / 1e6]
            for r in results["usd_save"]
            if "error" not in r
        ]
        text += (
            "\n\nUSD crate save of the subdivided mesh's faceVertexIndices alone (`Usd.Stage.Save`, one int array):\n\n"
        )
        text += markdown_table(["vertex order", "indices", "save ms", "file MB"], save_rows)
    text += _targets(results)
    for note in results.get("notes", []):
        text += f"\n\n{note}"
    update_section("gpu", text)
    print(text)


def _stage_table(results: dict) -> str:
    """The whole rig per stage on CUDA, as bench_pipeline's CPU table, with the tree's host share."""
    from benchmarks.bench_pipeline import STAGES, _ms
    from benchmarks.report import markdown_table

    header = ["mesh", "tris", "size %", *[f"{s} ms" for s in STAGES], "total ms", "tree+fit share"]
    header += ["tree: surface lists ms", "tree: thickness ms", "tree: end extension ms", "note"]
    rows = []
    for r in results["stages"]:
        if "skipped" in r:
            rows.append([r["mesh"], "", 100 * r["size"], *[""] * (len(STAGES) + 5), f"skipped: {r['skipped']}"])
            continue
        host = (r.get("tree") or 0) + (r.get("fit") or 0)
        share = f"{100 * host / r['rig_total']:.0f}%" if r.get("rig_total") else ""
        parts = [_ms(r.get(k)) for k in ("tree.surface", "tree.thickness", "tree.extension")]
        rows.append(
            [
                r["mesh"],
                r["tris"],
                100 * r["size"],
                *[_ms(r.get(s)) for s in STAGES],
                _ms(r["total"]),
                share,
                *parts,
                r.get("error", ""),
            ]
        )
    return (
        f"\n\nWhole rig per stage on {results['gpu']}, every mesh and size (`rig_to_usd` as in the CPU table "
        "of `bench_pipeline`: automatic limbs, the demo BVH, 4 influences, a .usdc write; one warm run per "
        "row; grids up to 800^3 voxels). The share is tree + fit (host numpy/scipy) of the stage sum; the "
        "tree's parts are listing the solid's surface layers (on the GPU), the thickness query and the end "
        "extension.\n\n" + markdown_table(header, rows)
    )


def _targets(results: dict) -> str:
    """Issue 7's GPU targets against the measured rows (worst mesh per size)."""
    rows = []
    for size, limit in ((0.0065, 20.0), (0.0015, 150.0)):
        times = [
            1000 * r["cuda_resident_vox_thin"]
            for r in results["extract"]
            if "error" not in r and abs(r["size"] - size) < 1e-9
        ]
        if times:
            worst = max(times)
            rows.append([f"voxelize + thin at {100 * size:g} %, worst mesh", f"< {limit:g} ms", worst, worst < limit])
    for r in results["pipeline"]:
        if r.get("mesh") == "mannequin" and r.get("device", "").startswith("cuda") and "total" in r:
            rows.append(
                ["whole rig_to_usd, demo mannequin at 0.65 %", "< 150 ms", 1000 * r["total"], r["total"] < 0.15]
            )
        if r.get("mesh", "").startswith("armadillo subdivided") and "total" in r:
            label = f"{r['tris'] / 1e6:.2f}M triangles at 0.65 %, end to end"
            if "first use" in r["mesh"]:
                label += " (vertices numbered by first use)"
            rows.append([label, "< 500 ms", 1000 * r["total"], r["total"] < 0.5])
    if not rows:
        return ""
    from benchmarks.report import markdown_table

    return "\n\nTargets:\n\n" + markdown_table(["target", "asked", "measured ms", "met"], rows)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", type=Path, default=Path(__file__).resolve().parents[2] / "shared" / "data")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--sizes", type=float, nargs="+", default=list(SIZES))
    parser.add_argument(
        "--cpu-max-voxels",
        type=int,
        default=12_000_000,
        help="skip the CPU twin (one-threaded Warp CPU) past this grid; the comparison then reads n/a",
    )
    parser.add_argument("--budget", type=float, default=240.0, help="seconds for the extract table; later rows skip")
    parser.add_argument("--stages-budget", type=float, default=180.0, help="seconds for the per-stage rig table")
    parser.add_argument("--cuda-device", default="cuda:0", help="the device to compare with the CPU (cpu: a dry run)")
    parser.add_argument("--big-faces", type=int, default=1_000_000, help="triangles of the subdivided mesh")
    parser.add_argument("--json", type=Path, default=None, help="save the raw results here")
    parser.add_argument("--from-json", type=Path, default=None, help="only regenerate BENCHMARKS.md from results")
    args = parser.parse_args()
    if args.from_json:
        write_section(json.loads(args.from_json.read_text()))
        return 0
    results = measure(
        args.data,
        args.repeat,
        args.sizes,
        args.cpu_max_voxels,
        args.cuda_device,
        args.big_faces,
        args.budget,
        save=args.json,
        stages_budget=args.stages_budget,
    )
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
