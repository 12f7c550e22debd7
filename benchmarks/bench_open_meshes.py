"""Benchmark of voxelizing meshes with holes: the voted winding fill against sampling every run, beside a closed body.

Meshes with boundary edges are voxelized by generalized winding number. The voted fill
(:func:`rigwarp.voxelize._fill`) decides most voxels from signed crossings along x, y and z and
from the mesh closed by cap fans, and queries winding numbers only where those leave a run
open; the reference samples every z run from winding numbers (the fill before the votes, kept
behind ``rigwarp.voxelize._SAMPLE_EVERY_RUN``). Both must give the same solid: the table counts
the voxels that differ. The closed MakeHuman body (signed crossings) at the same voxel size is
the speed to reach. Warm kernels, best of ``--repeat`` runs, wall and CPU time
(``time.process_time``: on a shared, loaded machine the CPU time is the steadier). Writes the
``open-meshes`` section of BENCHMARKS.md.

    python benchmarks/bench_open_meshes.py [--repeat 5] [--no-write]
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import warp as wp

from benchmarks.report import machine_description, markdown_table, update_section
from groundtruth.characters import default_data_dir, load_makehuman, load_quaternius, load_quaternius_more
from rigwarp import voxelize as voxelize_module
from rigwarp.mesh_io import load_mesh
from rigwarp.mesh_topology import mesh_topology
from rigwarp.voxelize import voxelize_mesh

# (label, loader, voxel sizes): base.obj with every group as it ships (helpers and joint cubes:
# 784 boundary edges), Superhero Male as shipped (body, eyes, open eyebrows: 120), zombie-chubby
# at the broad benchmark's sizes, and the two other open characters of the broad benchmark.
CASES = [
    ("base.obj (all groups)", lambda d: load_mesh(d / "characters/makehuman/base.obj", groups=["*"]), [0.0065]),
    ("superhero (Quaternius Male)", lambda d: load_quaternius(d, as_shipped=True).mesh, [0.0065]),
    ("zombie-chubby", lambda d: load_quaternius_more("zombie-chubby", d).mesh, [0.0065, 0.005, 0.004]),
    ("witch", lambda d: load_quaternius_more("witch", d).mesh, [0.0065]),
    ("spacesuit", lambda d: load_quaternius_more("spacesuit", d).mesh, [0.0065]),
]


def best_times(work, repeat: int):
    """The shortest wall and CPU time [s] of ``repeat`` calls of ``work()`` (each its own best), and the last result."""
    wall, cpu, result = float("inf"), float("inf"), None
    for _ in range(repeat):
        start, start_cpu = time.perf_counter(), time.process_time()
        result = work()
        wall = min(wall, time.perf_counter() - start)
        cpu = min(cpu, time.process_time() - start_cpu)
    return wall, cpu, result


def voxelize_timed(mesh, voxel_size: float, repeat: int, device, *, every_run: bool = False):
    """(wall s, CPU s, grid) of voxelizing ``mesh``, warm; ``every_run`` takes the reference winding fill."""
    voxelize_module._SAMPLE_EVERY_RUN = every_run
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the holes' warning, once per call
            voxelize_mesh(mesh, voxel_size=voxel_size, device=device)  # compile / warm
            return best_times(lambda: voxelize_mesh(mesh, voxel_size=voxel_size, device=device), repeat)
    finally:
        voxelize_module._SAMPLE_EVERY_RUN = False


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--data", type=Path, default=default_data_dir())
    parser.add_argument("--no-write", action="store_true", help="print only; leave BENCHMARKS.md alone")
    args = parser.parse_args()
    wp.config.quiet = True
    wp.init()
    device = wp.get_device(args.device)
    if not (args.data / "characters").is_dir():
        print(f"shared data not found at {args.data}", file=sys.stderr)
        return 1
    body = load_makehuman(args.data).mesh
    closed = {}
    rows, ratios, mismatches = [], [], 0
    for label, loader, sizes in CASES:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # loaders' notes on textures and helper groups
            mesh = loader(args.data)
        edges = mesh_topology(np.asarray(mesh.faces), mesh.vertices).boundary_edge_count
        for size in sizes:
            if size not in closed:
                closed[size] = voxelize_timed(body, size, args.repeat, device)
            _, body_cpu, _ = closed[size]
            ref_wall, ref_cpu, ref = voxelize_timed(mesh, size, args.repeat, device, every_run=True)
            new_wall, new_cpu, grid = voxelize_timed(mesh, size, args.repeat, device)
            differ = int(np.count_nonzero(grid.occupancy != ref.occupancy))
            mismatches += differ
            ratios.append(new_cpu / body_cpu)
            rows.append(
                [
                    label,
                    len(mesh.faces),
                    edges,
                    f"{100 * size:g}",
                    "x".join(map(str, grid.shape)),
                    grid.voxel_count,
                    differ,
                    round(1000 * ref_wall, 1),
                    round(1000 * ref_cpu, 1),
                    round(1000 * new_wall, 1),
                    round(1000 * new_cpu, 1),
                    round(ref_cpu / new_cpu, 1),
                    round(1000 * body_cpu, 1),
                    round(new_cpu / body_cpu, 1),
                ]
            )
            print(rows[-1], flush=True)
    header = [
        "mesh",
        "tris",
        "boundary edges",
        "size %",
        "grid",
        "voxels",
        "voxels differing",
        "every run wall ms",
        "every run CPU ms",
        "voted wall ms",
        "voted CPU ms",
        "speed-up (CPU)",
        "closed body CPU ms",
        "voted / closed (CPU)",
    ]
    summary = (
        f"Voted winding fill {min(r[11] for r in rows):g}-{max(r[11] for r in rows):g}x faster (CPU time) than "
        f"sampling every run, {min(ratios):.1f}-{max(ratios):.1f}x the closed body's time at the same voxel size; "
        f"{mismatches} voxels differ in all."
    )
    text = "\n".join(
        [
            "## Open meshes: winding-number voxelize (`python benchmarks/bench_open_meshes.py`)",
            "",
            summary,
            "",
            f"Machine: {machine_description(args.device)}; shared with other jobs, so best of {args.repeat} "
            "warm runs, wall and CPU (`time.process_time`) each; the CPU column is the steadier.",
            "'every run' samples every z run from winding numbers (the fill before the votes); 'voted' is the "
            "library's fill; 'closed body' is the MakeHuman body (signed crossings, no winding numbers) at the "
            "same voxel size. 'voxels differing' compares voted against every run.",
            'base.obj is read with every group (`groups=["*"]`: helpers and joint cubes, 784 boundary edges); '
            "as `load_mesh` reads it by default (helper groups left out) it is the closed body.",
            "",
            markdown_table(header, rows),
        ]
    )
    print(text)
    if not args.no_write:
        update_section("open-meshes", text)
    return 0 if mismatches == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
