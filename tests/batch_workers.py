"""Stand-in batch workers for tests/test_batch.py, in a module light enough for every spawned worker to import."""

from __future__ import annotations

import os

from rigwarp.batch import BatchJob, BatchRow


def die_once_then_pretend(job: BatchJob) -> BatchRow:
    """Kill the worker process at row 1 (once, where RIGWARP_TEST_DIE_ONCE names a marker file, else
    every time); other rows succeed without rigging."""
    marker = os.environ.get("RIGWARP_TEST_DIE_ONCE", "")
    if job.index == 1 and not (marker and os.path.exists(marker)):
        if marker:
            open(marker, "w").close()
        os._exit(9)  # as a SIGKILL or the OOM killer ends it: no cleanup, no result
    return BatchRow(job.index, job.mesh, job.output, "ok", 0.1, "pretend")
