"""Keep libraries' start-up chatter off the user's stderr, where one line per error is promised.

On a machine without a GPU, warp's native code prints "Warp CUDA warning: Could not find or
load the NVIDIA CUDA driver" when it initialises, and torch's C++-extension helper logs "No
CUDA runtime is found": neither says anything a CPU-only user can act on. Warp is started with
that one native line filtered out (anything else it prints still reaches stderr) when
:mod:`pipeline.core.warp_runtime` is imported, which every module of the project that calls warp
does; :func:`quiet_libraries` (the CLI, Dask workers) also raises the torch helper's log level.
A machine with CUDA prints neither.
"""

from __future__ import annotations

import contextlib
import logging
import os
import sys
import tempfile

#: Lines of native output that are dropped, by their start.
KNOWN_NOISE = ("Warp CUDA warning: Could not find or load the NVIDIA CUDA driver",)


def quiet_libraries() -> None:
    """Initialise warp quietly and silence torch's missing-CUDA-runtime warning (idempotent)."""
    logging.getLogger("torch.utils.cpp_extension").setLevel(logging.ERROR)
    init_warp()


def init_warp() -> None:
    """Warp's one set-up and its start (:mod:`pipeline.core.warp_runtime`: no banner, no CUDA-driver line)."""
    from . import warp_runtime

    warp_runtime.init()


@contextlib.contextmanager
def filtered_native_stderr(drop: tuple[str, ...]):
    """Capture what native code writes to file descriptor 2 meanwhile; pass on all but ``drop``."""
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError):  # no usable descriptor 2: nothing to filter
        yield
        return
    with tempfile.TemporaryFile() as captured:
        os.dup2(captured.fileno(), 2)
        try:
            yield
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            captured.seek(0)
            kept = [
                line
                for line in captured.read().decode(errors="replace").splitlines(keepends=True)
                if not line.startswith(drop)
            ]
            if kept:
                sys.stderr.write("".join(kept))
                sys.stderr.flush()
