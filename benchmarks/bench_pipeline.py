"""CPU pipeline benchmark: per-stage times, peers on the same grids, scaling, cold/warm start, host share.

    python benchmarks/bench_pipeline.py [--data DATA_DIR] [--json out.json] [--budget 240]

Writes the ``pipeline-cpu`` section of BENCHMARKS.md. Everything runs on Warp's CPU device (one
thread) with a warm kernel cache, except the cold-start row, which runs ``rigwarp``'s kernel loading
in a subprocess with an empty ``WARP_CACHE_PATH``.

* Stages: every mesh of the shared data at 0.65 %, 0.4 %, 0.25 % and 0.15 % of its height, the
  whole ``rig_to_usd`` (auto limbs, the demo BVH, weights and a .usdc write) with each stage's time;
  load is the file's load. A size is skipped for a mesh once a smaller size took longer than
  ``--budget-per-run`` seconds (the table says so), and the whole table stops at ``--budget``.
* A 1M-triangle mesh (the armadillo subdivided) at 0.65 %.
* Peers on the same grid: scikit-image ``skeletonize`` (Lee 1994) on rigwarp's solid, kimimaro
  (TEASAR) on it, trimesh voxelization (surface voxels then ``fill``) at the same pitch, and the
  ratios rigwarp / peer (< 1: rigwarp faster).
* Scaling: time and peak memory against triangle count (subdivided armadillo, 0.65 %) and against
  grid voxels (MakeHuman at decreasing sizes), each point in a fresh subprocess so ``ru_maxrss`` is
  its own peak, with log-log slopes.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
import traceback
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

SIZES = (0.0065, 0.004, 0.0025, 0.0015)
STAGES = ("load", "voxelize", "thin", "tree", "fit", "skin", "write")
MESH_FILES = (
    ("makehuman", "characters/makehuman/base.obj"),
    ("quaternius", "characters/quaternius/Superhero_Male_FullBody.gltf"),
    ("cesiumman", "characters/khronos/CesiumMan.glb"),
    ("DancingGirl_statue", "meshes/DancingGirl_statue.ply"),
    ("armadillo_odedstein", "meshes/armadillo_odedstein.obj"),
    ("Fox", "characters/nonhuman/Fox.glb"),
)


def _init_warp():
    import warp as wp

    wp.config.quiet = True
    wp.init()
    return wp


def _loaders(data: Path):
    """(name, callable returning a Mesh) for every shared mesh present; characters use their body loaders."""
    from groundtruth.characters import load_cesiumman, load_makehuman, load_quaternius
    from rigwarp.mesh_io import load_mesh

    character_loaders = {"makehuman": load_makehuman, "quaternius": load_quaternius, "cesiumman": load_cesiumman}
    out = []
    for name, rel in MESH_FILES:
        if not (data / rel).is_file():
            continue
        if name in character_loaders:
            out.append((name, lambda f=character_loaders[name]: f(data).mesh))
        else:
            out.append((name, lambda p=data / rel: load_mesh(p)))
    return out


def subdivided(mesh, face_count: int):
    """``mesh`` subdivided (each triangle into four) until it has at least ``face_count`` triangles."""
    import trimesh

    from rigwarp.mesh_io import as_mesh

    tm = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
    while len(tm.faces) < face_count:
        tm = tm.subdivide()
    return as_mesh(tm.vertices, tm.faces, name=f"{mesh.name}_{len(tm.faces)}")


def rig_stages(
    mesh, load_seconds: float, size: float, out_dir: str, *, device: str = "cpu", max_voxels: int = 512**3
) -> dict:
    """One warm ``rig_to_usd`` run with auto limbs and the demo BVH; stage times [s], total and errors.

    The tree's own parts (``tree.surface``, ``tree.thickness``, ``tree.extension``, see
    :func:`rigwarp.tree.build_skeleton_tree`) are reported beside the stages.
    """
    from rigwarp.pipeline import rig_to_usd
    from rigwarp.scenes.mannequin import DEMO_BVH_PATH

    timings: dict[str, float] = {"load": load_seconds}
    row: dict = {"size": size}
    start = time.perf_counter()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            result = rig_to_usd(
                mesh,
                DEMO_BVH_PATH,
                f"{out_dir}/bench.usdc",
                voxel_size=size,
                max_voxels=max_voxels,
                device=device,
                # rig_to_usd's own "load" only passes the Mesh through; the file's load was timed before.
                on_stage=lambda name, seconds: None if name == "load" else timings.__setitem__(name, seconds),
            )
        row.update({k: v for k, v in result.rig.geometric.timings.items() if k.startswith("tree.")})
    except Exception as exc:  # a mesh that cannot be rigged (e.g. no five limbs) still reports its stages
        row["error"] = f"{type(exc).__name__}: {exc}"[:120]
    row["total"] = time.perf_counter() - start + load_seconds
    if "voxelize" not in timings and "error" in row:
        # Refused before any stage (the grid or the rig's memory estimate is too large for this machine):
        # measure the extraction alone, on a grid up to the GPU benchmark's limit, so the table has the
        # stages this machine can run.
        timings.update(_extract_stages(mesh, size))
        row["error"] = "rig refused, extraction measured alone: " + row["error"]
        row["total"] = load_seconds + sum(v for k, v in timings.items() if k in STAGES and k != "load")
    row.update({k: timings.get(k) for k in STAGES})
    row["rig_total"] = sum(v for k, v in timings.items() if k in STAGES)
    return row


EXTRACT_MAX_VOXELS = 800**3
"""Grid limit of the extraction-only rows and of the peers (bench_gpu's limit; the library's is 512**3)."""


def _extract_stages(mesh, size: float) -> dict[str, float]:
    """voxelize / thin / tree [s] run one after the other on the CPU, without the pipeline's memory check."""
    from rigwarp.thin import thin_voxels
    from rigwarp.tree import build_skeleton_tree
    from rigwarp.voxelize import voxelize_mesh

    out = {}
    t = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        solid = voxelize_mesh(mesh, voxel_size=size, max_voxels=EXTRACT_MAX_VOXELS, device="cpu")
    out["voxelize"] = time.perf_counter() - t
    t = time.perf_counter()
    curve = thin_voxels(solid, device="cpu")
    out["thin"] = time.perf_counter() - t
    t = time.perf_counter()
    build_skeleton_tree(curve, solid)
    out["tree"] = time.perf_counter() - t
    return out


def peers(mesh, size: float, skip: set[str]) -> dict:
    """rigwarp voxelize/thin and each peer on the same grid [s]; peers in ``skip`` are not run."""
    from rigwarp.thin import thin_voxels
    from rigwarp.voxelize import voxelize_mesh

    out: dict = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t = time.perf_counter()
        solid = voxelize_mesh(mesh, voxel_size=size, max_voxels=EXTRACT_MAX_VOXELS, device="cpu")
        out["rigwarp_voxelize"] = time.perf_counter() - t
    t = time.perf_counter()
    thin_voxels(solid, device="cpu")
    out["rigwarp_thin"] = time.perf_counter() - t
    out["grid"] = list(solid.shape)
    out["grid_voxels"] = int(np.prod(solid.shape))
    out["solid_voxels"] = solid.voxel_count
    if "skimage" not in skip:
        from skimage.morphology import skeletonize

        t = time.perf_counter()
        skeletonize(solid.occupancy.astype(bool), method="lee")
        out["skimage_skeletonize"] = time.perf_counter() - t
    if "kimimaro" not in skip:
        try:
            import kimimaro

            t = time.perf_counter()
            kimimaro.skeletonize(
                solid.occupancy.astype(np.uint32), anisotropy=(1, 1, 1), dust_threshold=0, parallel=1, progress=False
            )
            out["kimimaro_teasar"] = time.perf_counter() - t
        except ImportError:
            out["kimimaro_teasar"] = None
    if "trimesh" not in skip:
        import trimesh
        from trimesh.voxel import creation

        tm = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
        t = time.perf_counter()
        creation.voxelize(tm, pitch=solid.voxel_length).fill()
        out["trimesh_voxelize"] = time.perf_counter() - t
    return out


# -- scaling points, each in its own process -------------------------------------------------------


class _PeakRss:
    """Samples this process's resident set size [MiB] every few milliseconds in a thread; ``peak`` is its maximum.

    Warp's CPU arrays come from its own native allocator, which tracemalloc does not see, and
    ``ru_maxrss`` keeps the peak of start-up; sampling RSS around the measured work sees both.
    """

    def __init__(self, period: float = 0.002):
        import threading

        self.period, self.peak, self._stop = period, self.current(), threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    @staticmethod
    def current() -> float:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20

    def _run(self):
        while not self._stop.wait(self.period):
            self.peak = max(self.peak, self.current())

    def __enter__(self):
        self.start = self.current()
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()
        self.peak = max(self.peak, self.current())


def scaling_point(kind: str, data: Path, value: float) -> dict:
    """Run one scaling point here (called in a subprocess): voxelize + thin, time and peak RSS above the start."""
    _init_warp()
    from rigwarp.thin import thin_voxels
    from rigwarp.voxelize import voxelize_mesh
    from rigwarp.warmup import load_kernels

    load_kernels("cpu")
    if kind == "tris":
        from rigwarp.mesh_io import load_mesh

        mesh = subdivided(load_mesh(data / "meshes/armadillo_odedstein.obj"), int(value))  # 4x per level
        size = 0.0065
    else:
        from groundtruth.characters import load_makehuman

        mesh = load_makehuman(data).mesh
        size = value
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        voxelize_mesh(mesh, voxel_size=0.02, device="cpu")  # first-call overheads outside the timing
    with _PeakRss() as rss, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t = time.perf_counter()
        solid = voxelize_mesh(mesh, voxel_size=size, device="cpu")
        t_vox = time.perf_counter() - t
        t = time.perf_counter()
        thin_voxels(solid, device="cpu")
        t_thin = time.perf_counter() - t
    return {
        "kind": kind,
        "tris": len(mesh.faces),
        "size": size,
        "grid_voxels": int(np.prod(solid.shape)),
        "voxelize": t_vox,
        "thin": t_thin,
        "peak_mib": rss.peak,
        "peak_above_start_mib": rss.peak - rss.start,
    }


def _run_child(args: list[str], env: dict | None = None, timeout: float = 300) -> dict:
    out = subprocess.run(
        [sys.executable, str(Path(__file__).resolve()), *args],
        capture_output=True,
        text=True,
        env=env,
        timeout=timeout,
        cwd=ROOT,
    )
    lines = [line for line in out.stdout.splitlines() if line.startswith("{")]
    if out.returncode != 0 or not lines:
        return {"error": (out.stderr or out.stdout)[-300:]}
    return json.loads(lines[-1])


def cold_warm_child() -> dict:
    """Called in a subprocess: import, kernel loading and a tiny rig, each timed [s]."""
    t = time.perf_counter()
    _init_warp()
    from rigwarp.warmup import load_kernels

    t_import = time.perf_counter() - t
    t = time.perf_counter()
    per_module = load_kernels("cpu")
    t_kernels = time.perf_counter() - t
    from rigwarp.pipeline import rig_to_usd
    from rigwarp.scenes.mannequin import DEMO_BVH_PATH, build_mannequin, load_demo_limbs

    mannequin = build_mannequin(pose="demo")
    limbs = {k: tuple(v) for k, v in load_demo_limbs().items()}
    with tempfile.TemporaryDirectory() as tmp, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t = time.perf_counter()
        rig_to_usd(mannequin.mesh, DEMO_BVH_PATH, f"{tmp}/m.usdc", limbs=limbs, device="cpu")
        t_first = time.perf_counter() - t
        t = time.perf_counter()
        rig_to_usd(mannequin.mesh, DEMO_BVH_PATH, f"{tmp}/m.usdc", limbs=limbs, device="cpu")
        t_second = time.perf_counter() - t
    return {
        "import": t_import,
        "kernels": t_kernels,
        "per_module": per_module,
        "first_rig": t_first,
        "second_rig": t_second,
    }


def _slope(x, y) -> float:
    x, y = np.log(np.asarray(x, float)), np.log(np.asarray(y, float))
    return float(np.polyfit(x, y, 1)[0]) if len(x) >= 2 else float("nan")


# -- the whole run ----------------------------------------------------------------------------------


def measure(data: Path, sizes, budget: float, budget_per_run: float, big_faces: int, peer_limit: float) -> dict:
    wp = _init_warp()
    from benchmarks.report import machine_description
    from rigwarp.warmup import load_kernels

    load_kernels("cpu")
    results: dict = {"machine": machine_description("cpu"), "warp": wp.config.version, "stages": [], "peers": []}
    began = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        loaders = _loaders(data)
        meshes = []
        for name, loader in loaders:
            t = time.perf_counter()
            mesh = loader()
            meshes.append((name, mesh, time.perf_counter() - t))
        # Warm every code path once (imports, first-call allocations) on the smallest mesh.
        rig_stages(min(meshes, key=lambda m: len(m[1].faces))[1], 0.0, 0.0065, tmp)
        slow: dict[str, set[str]] = {name: set() for name, _, _ in meshes}
        # Sizes outermost: every mesh is measured at the coarse sizes before the budget can run out.
        for size in sizes:
            for name, mesh, load_seconds in meshes:
                slow_peers = slow[name]
                if time.perf_counter() - began > budget:
                    results["stages"].append({"mesh": name, "size": size, "skipped": "total budget spent"})
                    continue
                previous = [r for r in results["stages"] if r.get("mesh") == name and "total" in r]
                if previous and previous[-1]["total"] > budget_per_run:
                    results["stages"].append({"mesh": name, "size": size, "skipped": "previous size over budget"})
                    continue
                row = {"mesh": name, "tris": len(mesh.faces), **rig_stages(mesh, load_seconds, size, tmp)}
                results["stages"].append(row)
                print(json.dumps(row), flush=True)
                try:
                    peer_row = {"mesh": name, "size": size, **peers(mesh, size, slow_peers)}
                except Exception as exc:
                    peer_row = {"mesh": name, "size": size, "error": f"{type(exc).__name__}: {exc}"[:120]}
                    traceback.print_exc()
                for key, peer in (
                    ("skimage_skeletonize", "skimage"),
                    ("kimimaro_teasar", "kimimaro"),
                    ("trimesh_voxelize", "trimesh"),
                ):
                    if (peer_row.get(key) or 0) > peer_limit:
                        slow_peers.add(peer)  # finer grids would take longer still
                results["peers"].append(peer_row)
                print(json.dumps(peer_row), flush=True)

        # 1M triangles at 0.65 %: the armadillo subdivided.
        arm = [m for m in meshes if m[0] == "armadillo_odedstein"]
        if arm:
            t = time.perf_counter()
            big = subdivided(arm[0][1], big_faces)
            t_sub = time.perf_counter() - t
            row = {"mesh": "armadillo subdivided", "tris": len(big.faces), "subdivide_s": t_sub}
            row.update(rig_stages(big, 0.0, 0.0065, tmp))
            results["big"] = row
            print(json.dumps(row), flush=True)

    # Scaling, each point in a fresh process.
    results["scaling_tris"] = [
        {"value": n, **_run_child(["--scaling-point", "tris", str(n), "--data", str(data)])}
        for n in (29_170, 116_680, 466_720, 1_866_880)  # the armadillo subdivided 0-3 times
    ]
    results["scaling_voxels"] = [
        {"value": s, **_run_child(["--scaling-point", "voxels", str(s), "--data", str(data)])}
        for s in (0.01, 0.0065, 0.004, 0.0025)
    ]
    for row in results["scaling_tris"] + results["scaling_voxels"]:
        print(json.dumps(row), flush=True)

    # Cold (empty kernel cache) and warm start.
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "WARP_CACHE_PATH": cache}
        results["cold"] = _run_child(["--cold-warm-child"], env=env, timeout=600)
        results["warm"] = _run_child(["--cold-warm-child"], env=env, timeout=600)
    print(json.dumps({"cold": results["cold"], "warm": results["warm"]}), flush=True)
    return results


def _ms(v) -> str | float:
    return "" if v is None else 1000.0 * v


def write_section(results: dict) -> str:
    from benchmarks.report import markdown_table, update_section

    header = ["mesh", "tris", "size %", *[f"{s} ms" for s in STAGES], "total ms", "tree+fit share", "note"]
    rows = []
    for r in results["stages"]:
        if "skipped" in r:
            rows.append([r["mesh"], "", 100 * r["size"], *[""] * len(STAGES), "", "", f"skipped: {r['skipped']}"])
            continue
        host = (r.get("tree") or 0) + (r.get("fit") or 0)
        share = host / r["rig_total"] if r.get("rig_total") else float("nan")
        rows.append(
            [
                r["mesh"],
                r["tris"],
                100 * r["size"],
                *[_ms(r.get(s)) for s in STAGES],
                _ms(r["total"]),
                f"{100 * share:.0f}%",
                r.get("error", ""),
            ]
        )
    big = results.get("big")
    if big:
        host = (big.get("tree") or 0) + (big.get("fit") or 0)
        rows.append(
            [
                big["mesh"],
                big["tris"],
                0.65,
                *[_ms(big.get(s)) for s in STAGES],
                _ms(big["total"]),
                f"{100 * host / big['rig_total']:.0f}%" if big.get("rig_total") else "",
                big.get("error", ""),
            ]
        )
    text = (
        "## Pipeline on the CPU (`benchmarks/bench_pipeline.py`)\n\n"
        f"{results['machine']}. Warp's CPU backend (one thread), warm kernel cache, one run per row. "
        "`rig_to_usd` with automatic limbs, the demo BVH, 4 influences and a .usdc write; load is the "
        "mesh file's load (not in the rig total's stages otherwise). The share is tree + fit (host numpy/scipy) "
        "of the stage sum. A failed fit (no five limbs found) leaves fit/skin/write empty.\n\n"
        + markdown_table(header, rows)
    )
    peer_header = [
        "mesh",
        "size %",
        "grid",
        "vox ms",
        "thin ms",
        "skimage Lee ms",
        "kimimaro ms",
        "trimesh vox ms",
        "vox+thin / skimage",
        "thin / kimimaro",
        "vox / trimesh",
    ]
    peer_rows = []
    for r in results["peers"]:
        if "error" in r:
            peer_rows.append([r["mesh"], 100 * r["size"], r["error"], *[""] * 8])
            continue

        def ratio(a, b):
            return a / b if a is not None and b else "skipped"

        vt = r["rigwarp_voxelize"] + r["rigwarp_thin"]
        peer_rows.append(
            [
                r["mesh"],
                100 * r["size"],
                "x".join(map(str, r["grid"])),
                _ms(r["rigwarp_voxelize"]),
                _ms(r["rigwarp_thin"]),
                _ms(r.get("skimage_skeletonize")),
                _ms(r.get("kimimaro_teasar")),
                _ms(r.get("trimesh_voxelize")),
                ratio(vt, r.get("skimage_skeletonize")),
                ratio(r["rigwarp_thin"], r.get("kimimaro_teasar")),
                ratio(r["rigwarp_voxelize"], r.get("trimesh_voxelize")),
            ]
        )
    text += (
        "\n\nPeers on the same grid (rigwarp's solid for the skeletonizers, the same pitch for trimesh); "
        "ratios are rigwarp / peer, below 1 means rigwarp is faster. A peer that took longer than the "
        "limit at one size is skipped at the finer sizes.\n\n" + markdown_table(peer_header, peer_rows)
    )
    for key, label, x in (
        ("scaling_tris", "triangles (armadillo subdivided, 0.65 %)", "tris"),
        ("scaling_voxels", "grid voxels (MakeHuman)", "grid_voxels"),
    ):
        points = [p for p in results.get(key, []) if "error" not in p]
        if not points:
            continue
        srows = [
            [p["tris"], p["grid_voxels"], _ms(p["voxelize"]), _ms(p["thin"]), p["peak_mib"], p["peak_above_start_mib"]]
            for p in points
        ]
        grown = [p for p in points if p["peak_above_start_mib"] > 1.0]
        slopes = (
            f"log-log slopes: voxelize {_slope([p[x] for p in points], [p['voxelize'] for p in points]):.2f}, "
            f"thin {_slope([p[x] for p in points], [p['thin'] for p in points]):.2f}, "
            f"peak memory above start {_slope([p[x] for p in grown], [p['peak_above_start_mib'] for p in grown]):.2f} "
            "(points above 1 MiB only: smaller work fits in memory the process already holds)"
        )
        text += (
            f"\n\nScaling against {label}, voxelize + thin, each point in a fresh process (RSS sampled every 2 ms):\n\n"
            + markdown_table(
                [
                    "tris",
                    "grid voxels",
                    "voxelize ms",
                    "thin ms",
                    "peak MiB",
                    "peak above start MiB",
                ],
                srows,
            )
            + f"\n\n{slopes}"
        )
    cold, warm = results.get("cold", {}), results.get("warm", {})
    if "kernels" in cold and "kernels" in warm:
        text += (
            "\n\nStart-up (fresh process, `WARP_CACHE_PATH` an empty folder, then the same folder again): "
            + markdown_table(
                ["start", "import s", "kernel load s", "first rig s (demo mannequin, .usdc)", "second rig s"],
                [
                    ["cold", cold["import"], cold["kernels"], cold["first_rig"], cold["second_rig"]],
                    ["warm", warm["import"], warm["kernels"], warm["first_rig"], warm["second_rig"]],
                ],
            ).join(["\n\n", ""])
            + "\n\nCold kernel load per module [s]: "
            + json.dumps({k: round(v, 2) for k, v in cold["per_module"].items()})
            + ". `rigwarp warmup` does this once after install."
        )
    update_section("pipeline-cpu", text)
    print(text)
    return text


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data")
    parser.add_argument("--sizes", type=float, nargs="+", default=list(SIZES))
    parser.add_argument("--budget", type=float, default=420.0, help="seconds for the whole stage table")
    parser.add_argument("--budget-per-run", type=float, default=30.0, help="skip finer sizes past this [s]")
    parser.add_argument("--peer-limit", type=float, default=20.0, help="skip a peer at finer sizes past this [s]")
    parser.add_argument("--big-faces", type=int, default=1_000_000)
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--from-json", type=Path, default=None)
    parser.add_argument("--scaling-point", nargs=2, default=None, help=argparse.SUPPRESS)
    parser.add_argument("--cold-warm-child", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.scaling_point:
        print(json.dumps(scaling_point(args.scaling_point[0], args.data, float(args.scaling_point[1]))))
        return 0
    if args.cold_warm_child:
        print(json.dumps(cold_warm_child()))
        return 0
    if args.from_json:
        write_section(json.loads(args.from_json.read_text()))
        return 0
    results = measure(args.data, args.sizes, args.budget, args.budget_per_run, args.big_faces, args.peer_limit)
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))
    write_section(results)
    return 0


if __name__ == "__main__":
    sys.exit(math.floor(main()))
