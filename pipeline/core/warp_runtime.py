"""Warp's set-up and the one launcher of the project's warp kernels.

Every module that defines or launches warp kernels imports this one, so warp's global
settings are made in one place (no start-up banner, warnings only); :func:`init` starts
warp, once, when this module is imported: before any warp call of the project, so that warp's
native "could not load the CUDA driver" line of a CPU machine is filtered out of stderr
(:mod:`pipeline.core.quiet`) for library users as for the CLI; :func:`cpu_workers` is the one rule for how many threads a CPU launch may use; and
:func:`launch_parts` runs a kernel's launches: warp runs a CPU launch on one thread, so on
the CPU the parts run concurrently from one thread pool (warp's CPU call releases the GIL),
and on a GPU one after another on the device's stream. :func:`launch_tiled` cuts one index
range into such parts.

Splitting a launch is safe only for kernels whose threads each depend on their own index
alone (and write disjoint outputs): then the result is bit-identical for any split.

The options of the generated code (``fast_math``, ``enable_backward``) are per Python
module in warp: each module that defines kernels keeps its own ``wp.set_module_options``.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import torch
import warp as wp

from .quiet import KNOWN_NOISE, filtered_native_stderr

# Keep warp's start-up banner and per-module load lines off the CLI's stdout.
wp.config.quiet = True
if hasattr(wp, "LOG_WARNING"):  # warp >= 1.19 prints a start-up banner otherwise
    wp.config.log_level = wp.LOG_WARNING

#: Tiles per CPU worker in :func:`launch_tiled`: many, so that uneven tiles balance.
TILES_PER_CORE = 16
#: Fewest threads of a tile: smaller ranges are not worth a task of the pool.
MIN_TILE = 64

_POOL: ThreadPoolExecutor | None = None
_STARTED = False


def init() -> None:
    """Start warp without its known CUDA-driver line on stderr (once; later calls return at once)."""
    global _STARTED
    if not _STARTED:
        with filtered_native_stderr(KNOWN_NOISE):
            wp.init()
        _STARTED = True


def cpu_workers(device=None) -> int:
    """Parallel parts of one launch on ``device`` (1 on a GPU, where one launch fills it).

    On the CPU: the usable cores, capped by ``torch.get_num_threads()`` (so that
    ``torch.set_num_threads`` rules warp's threads as it rules torch's) and by
    ``OMP_NUM_THREADS`` when that is set (as a Dask nanny sets it to 1 in each worker, so
    that workers sharing a machine don't oversubscribe it).

    Args:
        device: a warp or torch device, or its name; None is the CPU.

    Returns:
        The number of parts, at least 1.
    """
    if device is not None and _warp_device(device).is_cuda:
        return 1
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    workers = min(max(1, cores), max(1, torch.get_num_threads()))
    limit = os.environ.get("OMP_NUM_THREADS", "")
    return min(workers, int(limit)) if limit.isdigit() and int(limit) >= 1 else workers


def launch_parts(kernel, parts: list[tuple[int | tuple, list, list]], device) -> None:
    """Launch ``kernel`` once per part and wait for all of them.

    Args:
        kernel: a ``wp.kernel``.
        parts: (dim, inputs, outputs) of each launch; on the CPU they run concurrently,
            so their outputs must not overlap.
        device: a warp or torch device, or its name.
    """
    wp_device = _warp_device(device)
    if wp_device.is_cuda:
        # Warp and torch use different CUDA streams: order the launches after torch's writes
        # of the inputs and before torch's reads of the outputs.
        torch.cuda.synchronize(wp_device.alias)
        for dim, inputs, outputs in parts:
            wp.launch(kernel, dim=dim, inputs=inputs, outputs=outputs, device=wp_device)
    elif len(parts) == 1:
        ((dim, inputs, outputs),) = parts
        wp.launch(kernel, dim=dim, inputs=inputs, outputs=outputs, device=wp_device)
    elif parts:
        wp.load_module(kernel.module, device=wp_device)  # compile / load once, before the threads race for it
        futures = [
            _pool().submit(wp.launch, kernel, dim=dim, inputs=inputs, outputs=outputs, device=wp_device)
            for dim, inputs, outputs in parts
        ]
        for future in futures:
            future.result()
    wp.synchronize_device(wp_device)


def launch_tiled(kernel, count: int, inputs_before: list, inputs_after: list, device, start: int = 0) -> None:
    """Launch ``kernel`` over ``count`` threads, cut into tiles on the CPU.

    The kernel's arguments are ``inputs_before + [start, count] + inputs_after``: a tile's
    thread i does the work of index ``start + i`` and returns when that is ≥ ``count``.

    Args:
        kernel: a ``wp.kernel`` taking the arguments above.
        count: the number of indices; nothing is launched when it is ≤ 0.
        inputs_before: the arguments before the tile's start and the count.
        inputs_after: the arguments after them (outputs included).
        device: a warp or torch device, or its name.
        start: the first index (the launch covers ``start`` to ``count``; 0: all of them).
    """
    if count - start <= 0:
        return
    wp_device = _warp_device(device)
    tiles = 1 if wp_device.is_cuda else max(1, min(cpu_workers() * TILES_PER_CORE, (count - start) // MIN_TILE))
    size = -(-(count - start) // tiles)
    launch_parts(
        kernel,
        [(size, inputs_before + [start + t * size, count] + inputs_after, []) for t in range(tiles)],
        wp_device,
    )


def _warp_device(device) -> wp.Device:
    init()  # warp maps torch's devices once started
    if isinstance(device, torch.device):
        if device.type == "cuda" and device.index is None:  # torch's current GPU
            device = torch.device("cuda", torch.cuda.current_device())
        return wp.device_from_torch(device)
    return wp.get_device(device)


def _pool() -> ThreadPoolExecutor:
    """The launches' thread pool, one thread per :func:`cpu_workers` (remade when that changes)."""
    global _POOL
    workers = cpu_workers()
    pool = _POOL
    if pool is None or pool._max_workers != workers:  # an old pool's idle threads end with it
        pool = _POOL = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="envstrata-warp")
    return pool


# At import, before any module of the project calls warp: its first call would start warp unfiltered.
init()
