"""GPU read-back probe, run by ``device_run.sh`` beside ``bench_gpu.py`` (numbers in the notes of its section).

On the finest grids: voxelize + thin on the device, then the ways of getting the grids to the host
(``.numpy()``, a pinned buffer, a fresh numpy array), the tree's voxel lists made on the device or on
the host, and the tree fed from either (which must be the same tree). One JSON row per mesh is
printed and all rows are written to ``$OUT/read_back_probe.json``.

    RIGWARP_DATA=../shared/data python benchmarks/gpu_read_back_probe.py   (CU=cpu: a dry run on a small mesh)
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

CASES = {"makehuman": (0.0065,), "armadillo_odedstein": (0.0015,), "DancingGirl_statue": (0.0015,)}
DRY_RUN_CASES = {"Fox": (0.0065,)}


def main() -> int:
    import warp as wp

    from benchmarks.bench_gpu import GPU_MAX_VOXELS, _meshes
    from rigwarp.thin import thin_device
    from rigwarp.tree import build_skeleton_tree
    from rigwarp.types import VoxelGrid
    from rigwarp.voxel_lists import object_voxels, surface_layers
    from rigwarp.voxelize import voxelize_mesh_device

    wp.config.quiet = True
    wp.init()
    device = os.environ.get("CU", "cuda:0")
    cases = DRY_RUN_CASES if device == "cpu" else CASES

    def timed(work, repeat=3):
        best, out = float("inf"), None
        for _ in range(repeat):
            wp.synchronize_device(device)
            start = time.perf_counter()
            out = work()
            wp.synchronize_device(device)
            best = min(best, time.perf_counter() - start)
        return best, out

    rows = []
    for name, mesh in _meshes(Path(os.environ["RIGWARP_DATA"])):
        for size in cases.get(name, ()):

            def extract(size=size, mesh=mesh):
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    occupancy, origin, length = voxelize_mesh_device(
                        mesh, voxel_size=size, max_voxels=GPU_MAX_VOXELS, device=device
                    )
                curve, _ = thin_device(occupancy, device=device)
                return occupancy, curve, origin, length

            def pinned(occupancy, curve):
                out = []
                for array in (occupancy, curve):
                    host = wp.empty(array.shape, dtype=wp.uint8, device="cpu", pinned=True)
                    wp.copy(host, array)
                    out.append(host)
                wp.synchronize_device(device)
                return [host.numpy() for host in out]

            def into_numpy(occupancy, curve):
                out = []
                for array in (occupancy, curve):
                    host = np.empty(array.shape, np.uint8)
                    wp.copy(wp.array(host, dtype=wp.uint8, device="cpu", copy=False), array)
                    out.append(host)
                wp.synchronize_device(device)
                return out

            t_extract, (occupancy, curve, origin, length) = timed(extract)
            row = {"mesh": name, "size": size, "grid": list(occupancy.shape), "vox_thin": t_extract}
            row["readback_numpy"] = timed(lambda: (occupancy.numpy(), curve.numpy()))[0]
            try:
                row["readback_pinned"] = timed(lambda: pinned(occupancy, curve))[0]
            except RuntimeError as exc:  # no pinned memory without a CUDA driver (the dry run)
                row["readback_pinned"] = repr(exc)[:80]
            row["readback_into_numpy"] = timed(lambda: into_numpy(occupancy, curve))[0]
            host_solid, host_curve = occupancy.numpy(), curve.numpy()
            row["layers_device"], device_layers = timed(lambda: surface_layers(occupancy))
            row["curve_list_device"], device_curve = timed(lambda: object_voxels(curve))
            row["layers_host"], host_layers = timed(lambda: surface_layers(host_solid), 1)
            row["same_lists"] = bool(
                all(np.array_equal(a, b) for a, b in zip(device_layers, host_layers, strict=True))
                and np.array_equal(device_curve, object_voxels(host_curve))
            )
            solid_grid, curve_grid = VoxelGrid(host_solid, origin, length), VoxelGrid(host_curve, origin.copy(), length)
            row["tree_host_lists"], host_tree = timed(lambda: build_skeleton_tree(curve_grid, solid_grid), 1)
            row["tree_device_lists"], device_tree = timed(
                lambda: build_skeleton_tree(
                    curve_grid, solid_grid, curve_voxels=object_voxels(curve), solid_device=occupancy
                ),
                2,
            )
            row["same_tree"] = all(
                np.array_equal(getattr(host_tree, k), getattr(device_tree, k))
                for k in ("positions", "parents", "kinds", "thickness")
            )
            row["curve_sha1"] = hashlib.sha1(host_curve.tobytes()).hexdigest()[:12]
            print(json.dumps(row), flush=True)
            rows.append(row)
    if os.environ.get("OUT"):
        Path(os.environ["OUT"], "read_back_probe.json").write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
