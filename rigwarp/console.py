"""What a rigwarp process prints besides its result: Warp's start-up output, warnings, progress.

Shared by the command line and the batch workers (local processes, Dask or Ray workers), so every
process that rigs prints the same way: warnings once each as ``warning: ...`` lines on stderr, and
Warp's banner and driver notes only when asked for (``-v``). Glue: no stage imports it.
"""

from __future__ import annotations

import os
import sys
import warnings

__all__ = ["init_warp", "show_warnings_once"]


def init_warp(*, verbose: bool = False) -> None:
    """Initialise Warp, silent unless ``verbose``.

    ``warp.config.quiet`` only reaches the Python banner: the ``Warp CUDA warning: Could not find or
    load the NVIDIA CUDA driver`` line on a machine without a GPU is printed by Warp's native library
    straight to file descriptor 2 while it looks for the driver. So the descriptor itself points at
    /dev/null for the duration of ``wp.init()`` (a no-op once Warp is initialised). The device
    fallback that matters to the user is still said, once, by :func:`rigwarp.device.resolve_device`.

    Args:
        verbose: Show Warp's banner, driver notes and module load lines (``rigwarp -v``).
    """
    import warp as wp

    wp.config.quiet = not verbose
    # Per-module "Module ... load on device" lines only with -v: the CLI prints its own stage times.
    wp.config.log_level = wp.LOG_INFO if verbose else wp.LOG_WARNING
    if verbose:
        wp.init()
        return
    sys.stderr.flush()
    try:
        saved = os.dup(2)
    except OSError:  # no real descriptor 2 (an embedded interpreter): nothing to redirect
        wp.init()
        return
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 2)
            wp.init()
    finally:
        os.dup2(saved, 2)
        os.close(saved)


def show_warnings_once(*, stream=None) -> None:
    """Print each distinct warning once, as one ``warning: MESSAGE`` line (stderr by default).

    Python's own ``"default"`` action shows a warning once per place that raised it, so the CUDA
    fallback that several stages check (each resolving the device) came out three times. Here
    every warning reaches a printer that remembers the texts it has printed: once per text, per
    call of this function (each ``rigwarp`` command starts afresh). Call it inside
    ``warnings.catch_warnings()`` to keep the change local.
    """
    seen: set[str] = set()
    warnings.simplefilter("always")

    def show(message, category, filename, lineno, file=None, line=None) -> None:
        text = str(message)
        if text not in seen:
            seen.add(text)
            print(f"warning: {text}", file=stream if stream is not None else sys.stderr, flush=True)

    warnings.showwarning = show
