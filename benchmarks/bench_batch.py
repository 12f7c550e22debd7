"""Batch throughput: rows per second of ``rigwarp batch`` with local processes and on a Dask cluster.

A manifest of shared meshes x skeletons x output formats (24 rows by default) is rigged from
scratch (no resume) by each executor with the same number of workers: ``--executor local -j N``
and ``--executor dask`` on a ``LocalCluster`` of N single-threaded worker processes (and Ray with
``--ray`` where it is installed). The wall time includes starting the workers (and the cluster),
as a user of ``rigwarp batch`` waits for it. Writes the ``batch`` section of BENCHMARKS.md.

Usage::

    python -m benchmarks.bench_batch [--workers 2] [--voxel-size 0.01] [--ray] [--no-write]

Needs ``../shared/data`` (MANIFEST.md there) and, for the Dask column, ``pip install "rigwarp[dask]"``.
"""

from __future__ import annotations

import argparse
import itertools
import tempfile
import time
from pathlib import Path

from benchmarks.report import machine_description, markdown_table, update_section
from rigwarp.batch import format_summary, run_batch
from rigwarp.console import init_warp

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
MESHES = (
    "characters/mesh2motion/m2m_kenney_zombie.glb",
    "characters/khronos/CesiumMan.glb",
    "characters/mesh2motion/m2m_quaternius_mannequin_male.glb",
    "characters/quaternius/more/quaternius_UAL2_Mannequin_F.glb",
)
SKELETONS = ("bvh/makehuman/walk1.bvh", "bvh/misc/test_mocapbank.bvh", "bvh/cmu2/cmu_131_01_scaled.bvh")
FORMATS = (".usdc", ".glb")


def write_manifest(folder: Path, voxel_size: float) -> Path:
    """meshes x skeletons x formats, one row each; outputs named after all three."""
    lines = ["mesh,skeleton,output,voxel_size"]
    for mesh, skeleton, suffix in itertools.product(MESHES, SKELETONS, FORMATS):
        name = f"{Path(mesh).stem}__{Path(skeleton).stem}{suffix}"
        lines.append(f"{DATA / mesh},{DATA / skeleton},{name},{voxel_size}")
    manifest = folder / "bench.csv"
    manifest.write_text("\n".join(lines) + "\n")
    return manifest


def time_executor(manifest: Path, executor: str, workers: int, out: Path) -> tuple[float, list]:
    start = time.perf_counter()
    rows = run_batch(manifest, executor=executor, jobs=workers, output_dir=out, resume=False, device="cpu")
    return time.perf_counter() - start, rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--workers", type=int, default=2, help="worker processes of each executor")
    parser.add_argument("--voxel-size", type=float, default=0.01, help="voxel size of every row")
    parser.add_argument("--ray", action="store_true", help="also time --executor ray")
    parser.add_argument("--no-write", action="store_true", help="print the table only")
    args = parser.parse_args(argv)
    if not DATA.is_dir():
        raise SystemExit(f"shared data not found at {DATA}")
    executors = ["local", "dask"] + (["ray"] if args.ray else [])
    results, failed = [], set()
    init_warp()  # quiet, before machine_description's wp.init()
    with tempfile.TemporaryDirectory() as folder:
        manifest = write_manifest(Path(folder), args.voxel_size)
        for executor in executors:
            try:
                seconds, rows = time_executor(manifest, executor, args.workers, Path(folder) / executor)
            except Exception as exc:  # an executor not installed: say so in the table
                print(f"{executor}: {exc}")
                continue
            print(format_summary(rows).splitlines()[-1 - sum(r.status == "failed" for r in rows)])
            ok = sum(r.status == "ok" for r in rows)
            work = sum(r.seconds for r in rows)
            # What the executor adds: wall time beyond the rows' own work spread over the workers.
            overhead = seconds - work / args.workers
            results.append(
                [
                    executor,
                    args.workers,
                    len(rows),
                    ok,
                    round(seconds, 1),
                    round(work, 1),
                    round(overhead, 1),
                    len(rows) / seconds,
                ]
            )
            failed.update(r.output.stem.replace("__", " + ") for r in rows if r.status == "failed")
    header = ["executor", "workers", "rows", "ok", "wall s", "work s (sum of rows)", "overhead s", "rows/s"]
    table = markdown_table(header, results)
    local = next((r[-1] for r in results if r[0] == "local"), None)
    lines = [
        f"{len(MESHES)} shared meshes x {len(SKELETONS)} skeletons x {len(FORMATS)} formats, voxel size "
        f"{args.voxel_size}, rigged from scratch; wall time includes starting the workers. {machine_description()}.",
        "Overhead = wall - work / workers. On a shared, loaded machine the rows' own work varies from run to run "
        "(other processes); compare the overhead column, which is the executor's share.",
        "",
        table,
    ]
    if failed:
        lines += ["", "Rows that failed (their own message, with every executor): " + ", ".join(sorted(failed))]
    if local:
        lines += ["", "rows/s relative to local: " + ", ".join(f"{r[0]} {r[-1] / local:.2f}" for r in results)]
    text = "## Batch throughput (`python -m benchmarks.bench_batch`)\n\n" + "\n".join(lines)
    print(text)
    if not args.no_write:
        update_section("batch", text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
