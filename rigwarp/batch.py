"""Rigging many meshes in one run: ``rigwarp batch MANIFEST.(csv|json) -j N [--executor local|dask|ray]``.

A manifest lists one mesh per row. CSV columns (header row required; only ``mesh`` is required)::

    mesh,output,skeleton,limbs,voxel_size
    people/anna.obj,out/anna.usda,,"head=12;left_hand=0.4,1.1,0;right_hand=7;left_foot=3;right_foot=5",
    people/ben.ply,out/ben.glb,motions/walk.bvh,,0.008

``limbs`` is ``tag=ID`` or ``tag=X,Y,Z`` items separated by ``;`` (as ``--limbs`` takes them; a
cell with a point has commas, so it is quoted), or a JSON object (``{"head": 12, "left_hand":
[0.4, 1.1, 0]}``); left empty, the limbs are proposed by :func:`rigwarp.auto_limbs.auto_limbs`
(the row fails with its message where it is not confident). A JSON manifest is a list of objects
with the same keys (``limbs`` may be an object). Relative paths are relative to the manifest's
folder (outputs to ``output_dir`` where one is given); a row without ``output`` writes
``<mesh stem>.usda``; the output's suffix picks the format (USD or ``.glb`` / ``.gltf``).
``skeleton`` falls back to the batch's default skeleton.

Where the rows run (``executor``), one task per row:

* ``local``: worker processes of this machine (``concurrent.futures.ProcessPoolExecutor``, spawn
  context: no CUDA state is forked); with ``device="cuda"`` on a machine with several GPUs worker
  ``k`` takes ``cuda:(k mod gpu_count)``.
* ``dask``: a ``dask.distributed`` cluster (``address`` of its scheduler, or a ``LocalCluster`` of
  ``jobs`` single-threaded worker processes). For GPUs run one worker per GPU (dask-cuda's
  ``dask-cuda-worker``), each seeing its GPU as Warp's default device.
* ``ray``: a Ray cluster (``address``, or a local one of ``jobs`` CPUs); with a CUDA device each
  task asks for one GPU (``num_gpus=1``) and Ray makes that one visible to it.

Paths must be visible to every worker (a shared file system). A row's error (a
:class:`~rigwarp.errors.RigwarpError`, or anything else, reported as an internal error) fails that
row only. A row whose worker dies under it (killed, out of memory) runs again, up to ``attempts``
times in all. Outputs are written to a temporary file and renamed when complete, so a killed
row leaves no half-written file that a resumed run would take as done; with ``resume``, rows whose
output exists and is newer than their mesh and skeleton are skipped.

The pieces work on any other scheduler too: :func:`rig_task` is a plain top-level function of a
picklable :class:`BatchJob`::

    from rigwarp.batch import format_summary, is_up_to_date, read_manifest, rig_task

    jobs = [job for job in read_manifest("manifest.csv", skeleton="walk.bvh") if not is_up_to_date(job)]
    rows = [rig_task(job) for job in jobs]  # or submit rig_task(job) to any task queue
    print(format_summary(rows))
"""

from __future__ import annotations

import csv
import json
import multiprocessing
import os
import time
from collections.abc import Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field, replace
from pathlib import Path

from .errors import InputError, RigwarpError, is_integer
from .limb_args import parse_limbs_cell

__all__ = [
    "EXECUTORS",
    "MANIFEST_COLUMNS",
    "BatchJob",
    "BatchRow",
    "format_summary",
    "is_up_to_date",
    "read_manifest",
    "rig_one",
    "rig_task",
    "run_batch",
]

MANIFEST_COLUMNS = ("mesh", "output", "skeleton", "limbs", "voxel_size")
"""Columns (CSV) or keys (JSON) a manifest row may have; ``mesh`` is required."""


def _output_suffixes() -> tuple[str, ...]:
    # Imported here, not at the top: the writers pull in pxr and pygltflib (seconds), which a
    # worker process pays for only when it rigs, and a test's stand-in worker never.
    from .gltf import GLTF_SUFFIXES
    from .usdskel import USD_SUFFIXES

    return USD_SUFFIXES + GLTF_SUFFIXES


@dataclass(frozen=True)
class BatchJob:
    """One manifest row, resolved: what :func:`rig_one` needs (picklable, absolute paths).

    Attributes:
        index: Row number in the manifest, from 1.
        mesh: Mesh file.
        output: Output file; its suffix picks USD (``.usda``/``.usdc``/``.usd``) or glTF (``.glb``/``.gltf``).
        skeleton: BVH or USD skeleton file (with the motion to retarget).
        limbs: Tag -> end-node id or point [mesh units]; ``None`` proposes them automatically.
        voxel_size: Voxel edge as a fraction of the model's largest extent; ``None`` for the default.
        device: Warp device for this row; ``None`` for the worker's default.
        max_voxels: Largest grid allowed, as for :func:`rigwarp.pipeline.rig_to_usd`.
    """

    index: int
    mesh: Path
    output: Path
    skeleton: Path | None
    limbs: dict[str, int | tuple[float, float, float]] | None = None
    voxel_size: float | None = None
    device: str | None = None
    max_voxels: int = 512**3


@dataclass
class BatchRow:
    """The outcome of one manifest row.

    Attributes:
        index: Row number in the manifest, from 1.
        mesh: Mesh file.
        output: Output file.
        status: ``"ok"`` (written), ``"skipped"`` (up to date) or ``"failed"``.
        seconds [s]: Wall time of the row in its worker (0 when skipped).
        message: The error for a failed row, else a short note (limbs used, frames written).
        timings [s]: Stage times of a row that ran.
    """

    index: int
    mesh: Path
    output: Path
    status: str
    seconds: float = 0.0
    message: str = ""
    timings: dict[str, float] = field(default_factory=dict)


# ---------------------------------------------------------------------------------------------- manifest


def _read_rows(path: Path) -> list[dict]:
    suffix = path.suffix.lower()
    if suffix == ".json":
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError) as exc:
            raise InputError(f"{path}: cannot read the manifest: {exc}") from None
        except json.JSONDecodeError as exc:
            raise InputError(f"{path}: not valid JSON (line {exc.lineno}: {exc.msg})") from None
        if not isinstance(data, list) or not all(isinstance(row, Mapping) for row in data):
            raise InputError(f'{path}: a JSON manifest must be a list of objects like {{"mesh": "a.obj"}}')
        return [dict(row) for row in data]
    if suffix == ".csv":
        try:
            with path.open(newline="", encoding="utf-8-sig") as stream:
                reader = csv.DictReader(stream)
                rows = list(reader)
                header = reader.fieldnames or []
        except (OSError, UnicodeDecodeError, csv.Error) as exc:
            raise InputError(f"{path}: cannot read the CSV manifest: {exc}") from None
        if rows and "mesh" not in header:
            raise InputError(
                f"{path}: the CSV header {header} has no 'mesh' column; columns: {', '.join(MANIFEST_COLUMNS)}"
            )
        for row in rows:
            if None in row:
                raise InputError(f"{path}: a row has more cells than the header: {row[None]} (quote cells with commas)")
        return [{k: v for k, v in row.items() if v not in (None, "")} for row in rows]
    raise InputError(f"{path}: a manifest must be .csv or .json, got {path.suffix or '(no suffix)'!r}")


def read_manifest(
    manifest_path: str | os.PathLike,
    *,
    skeleton: str | os.PathLike | None = None,
    output_dir: str | os.PathLike | None = None,
    device: str | None = None,
    max_voxels: int = 512**3,
) -> list[BatchJob]:
    """Read and resolve a batch manifest (see the module docstring for its columns).

    Args:
        manifest_path: ``.csv`` (header row) or ``.json`` (list of objects).
        skeleton: Skeleton file for rows that name none (relative to the working folder).
        output_dir: Folder for relative and default outputs; ``None`` uses the manifest's folder.
        device: Warp device of every job (``None``: each worker's default).
        max_voxels: Largest grid of every job (see :func:`rigwarp.pipeline.rig_to_usd`).

    Returns:
        One job per row, in manifest order.

    Raises:
        InputError: If the manifest is missing or malformed, a row has an unknown column, no mesh,
            no skeleton (and no default), a bad ``limbs`` or ``voxel_size``, or two rows share an output.
    """
    if not is_integer(max_voxels) or max_voxels < 1:
        raise InputError(f"--max-voxels must be a whole number >= 1, got {max_voxels!r}")
    path = Path(manifest_path)
    if not path.is_file():
        raise InputError(f"{path}: no such manifest file")
    folder = path.resolve().parent
    out_folder = folder if output_dir is None else Path(output_dir).resolve()
    default_skeleton = None if skeleton is None else Path(skeleton).resolve()
    suffixes = _output_suffixes()
    jobs: list[BatchJob] = []
    seen: dict[Path, int] = {}
    for index, row in enumerate(_read_rows(path), start=1):
        where = f"{path} row {index}"
        unknown = sorted(set(row) - set(MANIFEST_COLUMNS))
        if unknown:
            raise InputError(f"{where}: unknown column(s) {unknown}; use {', '.join(MANIFEST_COLUMNS)}")
        mesh = row.get("mesh")
        if not isinstance(mesh, str) or not mesh.strip():
            raise InputError(f"{where}: no mesh given")
        mesh_path = folder / mesh.strip()
        output = row.get("output")
        if output is not None and not isinstance(output, str):
            raise InputError(f"{where}: output must be a file name, got {output!r}")
        output_path = out_folder / (output.strip() if output else f"{Path(mesh).stem}.usda")
        if output_path.suffix.lower() not in suffixes:
            raise InputError(f"{where}: output {output_path.name!r} must end in one of {', '.join(suffixes)}")
        output_path = output_path.resolve()
        if output_path in seen:
            raise InputError(f"{where}: output {output_path} is also the output of row {seen[output_path]}")
        seen[output_path] = index
        skeleton_cell = row.get("skeleton")
        if skeleton_cell is not None and not isinstance(skeleton_cell, str):
            raise InputError(f"{where}: skeleton must be a file name, got {skeleton_cell!r}")
        skeleton_path = (folder / skeleton_cell.strip()) if skeleton_cell else default_skeleton
        if skeleton_path is None:
            raise InputError(f"{where}: no skeleton: add a 'skeleton' column or give a default skeleton (--skeleton)")
        voxel_size = row.get("voxel_size")
        if voxel_size is not None:
            try:
                voxel_size = float(voxel_size)
            except (TypeError, ValueError):
                raise InputError(f"{where}: voxel_size {voxel_size!r} is not a number") from None
            if not voxel_size > 0:
                raise InputError(f"{where}: voxel_size must be positive, got {voxel_size}")
        jobs.append(
            BatchJob(
                index=index,
                mesh=mesh_path,
                output=output_path,
                skeleton=skeleton_path,
                limbs=parse_limbs_cell(row.get("limbs"), where),
                voxel_size=voxel_size,
                device=device,
                max_voxels=max_voxels,
            )
        )
    return jobs


def is_up_to_date(job: BatchJob) -> bool:
    """Whether the job's output exists and is newer than its mesh and skeleton files."""
    try:
        written = job.output.stat().st_mtime
    except OSError:
        return False
    inputs = [job.mesh] + ([job.skeleton] if job.skeleton is not None else [])
    try:
        return all(written >= p.stat().st_mtime for p in inputs)
    except OSError:  # a missing input: let the row run and report it
        return False


# ---------------------------------------------------------------------------------------------- one row


def rig_one(job: BatchJob, *, device: str | None = None) -> BatchRow:
    """Rig one manifest row and write its output; never raises for a row's own problems.

    The output is written to a hidden temporary file beside it and renamed onto it when complete
    (:func:`rigwarp.writing.replace_atomically`), so a worker killed mid-row leaves the old output
    or none, never half a file; such a killed row's leftover temporary files are removed when the
    row runs again.

    Args:
        job: The row.
        device: Warp device overriding ``job.device`` (``None``: the job's, else Warp's default).

    Returns:
        The row's outcome: ``"ok"`` with stage timings, or ``"failed"`` with the error message
        (a :class:`~rigwarp.errors.RigwarpError`'s own message; other exceptions, which are bugs,
        as ``internal error (Type: message)``).
    """
    start = time.perf_counter()
    try:
        message, timings = _rig_and_write(job, device if device is not None else job.device)
    except RigwarpError as exc:
        return BatchRow(job.index, job.mesh, job.output, "failed", time.perf_counter() - start, str(exc))
    except Exception as exc:  # a bug must not take the other rows down; say it is one
        text = f"internal error ({type(exc).__name__}: {exc}); rerun this mesh alone with `rigwarp --debug rig`"
        return BatchRow(job.index, job.mesh, job.output, "failed", time.perf_counter() - start, text)
    return BatchRow(job.index, job.mesh, job.output, "ok", time.perf_counter() - start, message, timings)


def _remove_leftovers(output: Path) -> None:
    """Delete temporary files that an earlier, killed attempt at this output left beside it.

    Only this row writes to this output (:func:`read_manifest` refuses two rows with one output),
    so any ``.NAME.tmp-*`` file beside it is a dead attempt's.
    """
    for leftover in output.parent.glob(f".{output.stem}.tmp-*{output.suffix}"):
        try:
            leftover.unlink()
        except OSError:  # gone already, or not ours to delete: it is never read
            pass


def _rig_and_write(job: BatchJob, device: str | None) -> tuple[str, dict[str, float]]:
    from .console import init_warp

    init_warp()  # a no-op where the process (CLI, worker initializer) has initialised Warp already
    from .mesh_io import load_mesh
    from .pipeline import rig_to_usd
    from .skeleton_io import load_skeleton

    if job.skeleton is None:
        raise InputError(f"{job.mesh}: no skeleton file for this row")
    mesh = load_mesh(job.mesh)
    logic = load_skeleton(job.skeleton)
    voxel = {} if job.voxel_size is None else {"voxel_size": job.voxel_size}
    job.output.parent.mkdir(parents=True, exist_ok=True)
    _remove_leftovers(job.output)
    # One extraction: rig_to_usd labels missing limbs itself and picks USD or glTF by the suffix.
    limbs = "auto" if job.limbs is None else job.limbs
    result = rig_to_usd(mesh, logic, job.output, limbs=limbs, max_voxels=job.max_voxels, device=device, **voxel)
    timings = dict(result.timings)
    frames = 0 if result.animation is None else result.animation.frame_count
    picks = ", ".join(f"{tag}={node}" for tag, node in result.rig.limb_nodes.items())
    note = f"{result.rig.joint_count} joints, {frames} frame{'s' if frames != 1 else ''}; limbs {picks}"
    return ("auto " + note) if job.limbs is None else note, timings


def rig_task(job: BatchJob, verbose: bool = False) -> BatchRow:
    """:func:`rig_one` as a cluster task: Warp initialised quietly, each warning printed once.

    A plain top-level function of picklable arguments, so Dask, Ray or any process pool can ship
    it to a worker. The row uses ``job.device``, else Warp's default device on the worker, which is
    the GPU the scheduler made visible to it (Ray's ``num_gpus=1``, one dask-cuda worker per GPU).
    """
    import warnings

    from .console import init_warp, show_warnings_once

    init_warp(verbose=verbose)
    with warnings.catch_warnings():
        show_warnings_once()
        return rig_one(job)


# ---------------------------------------------------------------------------------------------- the batch

EXECUTORS = ("local", "dask", "ray")
"""Where :func:`run_batch` runs the rows: this machine's processes, a Dask cluster or a Ray cluster."""

_worker_device: str | None = None


def _init_worker(counter, device: str | None, verbose: bool) -> None:
    """Give each local worker process its slot and its device (``cuda`` spread over the GPUs)."""
    global _worker_device
    with counter.get_lock():
        slot = counter.value
        counter.value += 1
    import warp as wp

    from .console import init_warp, show_warnings_once

    init_warp(verbose=verbose)  # no banner or driver note from every worker
    show_warnings_once()  # the process is the batch's alone: its warnings once each, on stderr
    if device == "cuda" and wp.get_cuda_device_count() > 1:
        device = f"cuda:{slot % wp.get_cuda_device_count()}"
    _worker_device = device


def _rig_in_worker(job: BatchJob) -> BatchRow:
    return rig_one(job, device=_worker_device if job.device in (None, "cuda") else job.device)


def _died(job: BatchJob, attempts: int, detail: str) -> BatchRow:
    tries = f"{attempts} time{'s' if attempts != 1 else ''}"
    text = f"the worker died while rigging this row, {tries} ({detail}); its output was not written"
    return BatchRow(job.index, job.mesh, job.output, "failed", 0.0, text)


def _run_local(pending: list[BatchJob], finish, *, jobs: int, device: str | None, attempts: int, verbose: bool):
    """Rows in ``jobs`` spawned processes; rows lost with a dead worker run again, each in a pool of its own.

    One dead worker breaks a whole ``ProcessPoolExecutor``: every unfinished row comes back with
    ``BrokenProcessPool``, the culprit among them and not told apart. So each such row is tried
    again alone in a fresh one-process pool (up to ``attempts`` tries in all): the innocent ones
    finish there, and only a row that kills its worker by itself fails.
    """
    if jobs == 1 or len(pending) <= 1:
        for job in pending:
            finish(rig_one(job))
        return
    context = multiprocessing.get_context("spawn")  # no CUDA state is forked

    def pool(size: int) -> ProcessPoolExecutor:
        initargs = (context.Value("i", 0), device, verbose)
        return ProcessPoolExecutor(size, mp_context=context, initializer=_init_worker, initargs=initargs)

    lost: list[tuple[BatchJob, str]] = []
    with pool(min(jobs, len(pending))) as workers:
        futures = {workers.submit(_rig_in_worker, replace(job, device=device)): job for job in pending}
        for future in as_completed(futures):
            try:
                finish(future.result())
            except BrokenProcessPool as exc:
                lost.append((futures[future], str(exc) or "process pool broken"))
    for job, detail in sorted(lost, key=lambda item: item[0].index):
        for _attempt in range(2, attempts + 1):
            try:
                with pool(1) as alone:
                    finish(alone.submit(_rig_in_worker, replace(job, device=device)).result())
                break
            except BrokenProcessPool as exc:
                detail = str(exc) or detail
        else:  # every try died (or attempts == 1: none after the first)
            finish(_died(job, attempts, detail))


def _run_dask(pending: list[BatchJob], finish, *, jobs: int, address: str | None, attempts: int, verbose: bool):
    """One Dask task per row; the scheduler reruns a row whose worker died, up to ``attempts`` times."""
    try:
        import dask
        from dask.distributed import Client, LocalCluster
        from dask.distributed import as_completed as dask_completed
        from distributed.scheduler import KilledWorker
    except ImportError:
        raise InputError("--executor dask needs dask.distributed: pip install 'rigwarp[dask]'") from None
    cluster = None
    # A task is retried on another worker while its workers keep dying, up to allowed-failures
    # times; this setting reaches a scheduler started here (a remote one keeps its own).
    with dask.config.set({"distributed.scheduler.allowed-failures": attempts - 1}):
        try:
            if address is None:
                cluster = LocalCluster(
                    n_workers=jobs, threads_per_worker=1, processes=True, dashboard_address=None, silence_logs=40
                )
                client = Client(cluster)
            else:
                client = Client(address, timeout=30)
        except OSError as exc:
            raise InputError(f"--address {address}: cannot reach the Dask scheduler ({exc})") from None
    try:
        # threads_per_worker=1 above, and one row at a time per worker here too: the stages keep
        # their own caches and Warp's CPU kernels run on the calling thread.
        futures = {client.submit(rig_task, job, verbose, pure=False, key=_task_key(job)): job for job in pending}
        for future in dask_completed(futures):
            job = futures[future]
            try:
                finish(future.result())
            except KilledWorker as exc:
                finish(_died(job, attempts, f"Dask: {exc}"))
            except Exception as exc:  # lost connection, a cancelled task: the row's own fault or not, say so
                finish(_failed_remotely(job, exc))
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _run_ray(
    pending: list[BatchJob],
    finish,
    *,
    jobs: int,
    address: str | None,
    device: str | None,
    attempts: int,
    verbose: bool,
):
    """One Ray task per row (one GPU each with a CUDA device); Ray reruns a row whose worker died."""
    try:
        import ray
    except ImportError:
        raise InputError("--executor ray needs Ray: pip install 'rigwarp[ray]'") from None
    started = not ray.is_initialized()
    if started:
        try:
            if address is None:
                ray.init(num_cpus=jobs, include_dashboard=False, log_to_driver=verbose, configure_logging=False)
            else:
                ray.init(address=address, log_to_driver=verbose)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            raise InputError(f"--address {address}: cannot join the Ray cluster ({exc})") from None
    try:
        gpus = 1 if device is not None and device.startswith("cuda") else 0
        task = ray.remote(num_cpus=1, num_gpus=gpus, max_retries=attempts - 1)(rig_task)
        refs = {task.remote(job, verbose): job for job in pending}
        while refs:
            (ref,), _ = ray.wait(list(refs), num_returns=1)
            job = refs.pop(ref)
            try:
                finish(ray.get(ref))
            except (ray.exceptions.WorkerCrashedError, ray.exceptions.NodeDiedError) as exc:
                finish(_died(job, attempts, f"Ray: {type(exc).__name__}"))
            except Exception as exc:
                finish(_failed_remotely(job, exc))
    finally:
        if started:
            ray.shutdown()


def _task_key(job: BatchJob) -> str:
    # Unique per run (a resumed batch must not be answered from an earlier run's finished task).
    return f"rigwarp-row-{job.index}-{os.getpid()}-{time.time_ns()}"


def _failed_remotely(job: BatchJob, exc: Exception) -> BatchRow:
    first = str(exc).splitlines()[0] if str(exc) else ""
    text = f"the cluster could not run this row ({type(exc).__name__}: {first})"
    return BatchRow(job.index, job.mesh, job.output, "failed", 0.0, text)


def run_batch(
    manifest_path: str | os.PathLike,
    *,
    jobs: int = 1,
    skeleton: str | os.PathLike | None = None,
    output_dir: str | os.PathLike | None = None,
    device: str | None = None,
    resume: bool = True,
    on_row=None,
    max_voxels: int = 512**3,
    executor: str = "local",
    address: str | None = None,
    attempts: int = 3,
    verbose: bool = False,
) -> list[BatchRow]:
    """Rig every row of a manifest, ``jobs`` rows at a time (see the module docstring).

    Args:
        manifest_path: ``.csv`` or ``.json`` manifest.
        jobs: Workers: processes with ``executor="local"`` (1 runs the rows one after another in
            this process), or the size of the local cluster started for ``"dask"`` / ``"ray"``
            where no ``address`` is given.
        skeleton: Default skeleton file for rows without one.
        output_dir: Folder for relative and default outputs (created as needed).
        device: Warp device for every row; ``"cuda"`` spreads local workers over the GPUs and
            asks Ray for one GPU per task.
        resume: Skip rows whose output exists and is newer than their inputs.
        on_row: Called with each finished :class:`BatchRow` (skipped ones first), for progress.
        max_voxels: Largest grid of every row (see :func:`rigwarp.pipeline.rig_to_usd`).
        executor: ``"local"``, ``"dask"`` (needs ``dask.distributed``) or ``"ray"`` (needs ``ray``).
        address: Dask scheduler (``tcp://host:8786``) or Ray cluster (``"auto"``,
            ``ray://host:10001``) to run on; ``None`` starts a local one of ``jobs`` workers.
        attempts: Times a row is tried while its worker dies under it (a killed or crashed
            process, not an error of the row, which fails it at once).
        verbose: Let the workers print Warp's own start-up output.

    Returns:
        One row per manifest row, in manifest order.

    Raises:
        InputError: If ``jobs`` < 1, the executor is unknown or not installed, the cluster cannot
            be reached, or the manifest is invalid (see :func:`read_manifest`). A row's own
            failure is reported in its :class:`BatchRow`, not raised.
    """
    if not is_integer(jobs) or jobs < 1:
        raise InputError(f"-j/--jobs must be a whole number >= 1, got {jobs!r}")
    if executor not in EXECUTORS:
        raise InputError(f"--executor must be one of {', '.join(EXECUTORS)}, got {executor!r}")
    if not is_integer(attempts) or attempts < 1:
        raise InputError(f"attempts must be a whole number >= 1, got {attempts!r}")
    batch = read_manifest(manifest_path, skeleton=skeleton, output_dir=output_dir, device=device, max_voxels=max_voxels)
    rows: dict[int, BatchRow] = {}
    pending: list[BatchJob] = []
    for job in batch:
        if resume and is_up_to_date(job):
            rows[job.index] = BatchRow(job.index, job.mesh, job.output, "skipped", 0.0, "output is up to date")
            if on_row is not None:
                on_row(rows[job.index])
        else:
            pending.append(job)

    def finish(row: BatchRow) -> None:
        rows[row.index] = row
        if on_row is not None:
            on_row(row)

    if pending and executor == "local":
        _run_local(pending, finish, jobs=jobs, device=device, attempts=attempts, verbose=verbose)
    elif pending and executor == "dask":
        _run_dask(pending, finish, jobs=jobs, address=address, attempts=attempts, verbose=verbose)
    elif pending:
        _run_ray(pending, finish, jobs=jobs, address=address, device=device, attempts=attempts, verbose=verbose)
    return [rows[job.index] for job in batch]


def format_summary(rows: Sequence[BatchRow], *, width: int = 160) -> str:
    """A plain-text table of batch rows and a total line, then the full message of each failed row.

    Args:
        rows: Outcomes of :func:`run_batch` (or of :func:`rig_one` calls).
        width: Longest table line; longer notes and errors are cut in the table (failed rows'
            messages follow in full below it).
    """
    if not rows:
        return "batch: the manifest has no rows"
    mesh_width = min(max(len(r.mesh.name) for r in rows), 40)
    lines = [f"{'row':>4}  {'status':<7}  {'seconds':>8}  {'mesh':<{mesh_width}}  output / message"]
    for row in rows:
        if row.status == "failed":
            detail = row.message.splitlines()[0] if row.message else ""
        elif row.status == "ok" and row.message:
            detail = f"{row.output.name}  ({row.message})"
        else:
            detail = row.output.name
        line = (
            f"{row.index:>4}  {row.status:<7}  {row.seconds:8.2f}  {row.mesh.name[:mesh_width]:<{mesh_width}}  {detail}"
        )
        lines.append(line if len(line) <= width else line[: width - 3] + "...")
    counts = {status: sum(r.status == status for r in rows) for status in ("ok", "skipped", "failed")}
    total = sum(r.seconds for r in rows)
    lines.append(
        f"{len(rows)} rows: {counts['ok']} ok, {counts['skipped']} skipped, {counts['failed']} failed; "
        f"{total:.1f} s of work"
    )
    for row in rows:
        if row.status == "failed":
            lines.append(f"row {row.index} ({row.mesh}): {row.message}")
    return "\n".join(lines)
