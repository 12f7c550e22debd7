"""Benchmark of geometric-skeleton extraction: voxelize, thin and tree per mesh and voxel size.

Peers in the same run and on the same occupancy grid: scikit-image's ``skeletonize`` (Lee 1994,
3-D) against our thinning, and trimesh's ``voxelized(pitch).fill()`` against our voxelization.
Times are warm (kernels compiled, best of ``--repeat`` runs). Writes the ``extract`` section of
BENCHMARKS.md.

    python benchmarks/bench_extract.py [--device cpu] [--repeat 3] [--sizes 0.0065 0.004 0.0025]
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import warp as wp

from benchmarks.report import best_time, machine_description, markdown_table, update_section
from rigwarp.mesh_io import load_mesh
from rigwarp.thin import thin_voxels
from rigwarp.tree import build_skeleton_tree
from rigwarp.voxelize import voxelize_mesh

TRIMESH_VOXEL_LIMIT = 40_000_000  # trimesh's fill works on dense bool grids: skip it past this size


def shared_meshes(data_dir: Path):
    """(label, Mesh) of every character body and mesh in the shared data."""
    from groundtruth.characters import load_cesiumman, load_makehuman, load_quaternius

    out = []
    for loader in (load_makehuman, load_quaternius, load_cesiumman):
        character = loader(data_dir)
        out.append((f"{character.name} body", character.mesh))
    for path in ("characters/nonhuman/Fox.glb", "meshes/DancingGirl_statue.ply", "meshes/armadillo_odedstein.obj"):
        mesh = load_mesh(data_dir / path)
        out.append((Path(path).stem, mesh))
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--sizes", type=float, nargs="+", default=[0.0065, 0.004, 0.0025])
    parser.add_argument("--data", type=Path, default=Path(__file__).resolve().parents[2] / "shared" / "data")
    parser.add_argument("--no-peers", action="store_true", help="skip scikit-image and trimesh")
    parser.add_argument("--no-write", action="store_true", help="print only; leave BENCHMARKS.md alone")
    args = parser.parse_args()
    wp.config.quiet = True
    wp.init()
    device = wp.get_device(args.device)
    try:
        from skimage.morphology import skeletonize
    except ImportError:
        skeletonize = None
    header = [
        "mesh",
        "tris",
        "size %",
        "grid",
        "voxelize ms",
        "thin ms",
        "tree ms",
        "ends",
        "skimage ms",
        "skimage/thin",
        "trimesh vox ms",
        "trimesh/voxelize",
    ]
    rows = []
    warm = shared_meshes(args.data)[-1][1]
    thin_voxels(voxelize_mesh(warm, device=device), device=device)  # compile kernels outside the timings
    for label, mesh in shared_meshes(args.data):
        for size in args.sizes:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                t_vox, solid = best_time(lambda: voxelize_mesh(mesh, voxel_size=size, device=device), args.repeat)
            t_thin, curve = best_time(lambda: thin_voxels(solid, device=device), args.repeat)
            t_tree, tree = best_time(lambda: build_skeleton_tree(curve, solid), args.repeat)
            t_sk = t_tm = float("nan")
            if skeletonize is not None and not args.no_peers:
                t_sk, _ = best_time(lambda: skeletonize(solid.occupancy.astype(bool)), 1)
            if not args.no_peers and np.prod(solid.shape) <= TRIMESH_VOXEL_LIMIT:
                import trimesh

                tm = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
                t_tm, _ = best_time(lambda: tm.voxelized(solid.voxel_length).fill(), 1)
            row = [
                label,
                len(mesh.faces),
                100 * size,
                "x".join(map(str, solid.shape)),
                1000 * t_vox,
                1000 * t_thin,
                1000 * t_tree,
                len(tree.end_nodes),
                1000 * t_sk,
                t_sk / t_thin,
                1000 * t_tm,
                t_tm / t_vox,
            ]
            rows.append(row)
            print(" | ".join(f"{v:.4g}" if isinstance(v, float) else str(v) for v in row), flush=True)
    table = markdown_table(header, rows)
    text = (
        "## Geometric skeleton extraction (`benchmarks/bench_extract.py`)\n\n"
        f"Machine: {machine_description(args.device)}. Warm kernels, best of {args.repeat} runs; peers "
        "once, on the same grid. `skimage/thin` and `trimesh/voxelize` above 1 mean rigwarp is faster.\n\n" + table
    )
    print(text)
    if not args.no_write:
        update_section(f"extract-{device.alias.split(':')[0]}", text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
