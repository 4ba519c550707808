"""pipeline.core.warp_runtime: the CPU worker rule and the launcher's splits."""

from __future__ import annotations

import os

import pytest
import torch
import warp as wp

from pipeline.core import warp_runtime

warp_runtime.init()  # before the tests' wp.from_torch


@wp.kernel
def _square(values: wp.array(dtype=wp.float32), start: int, count: int, out: wp.array(dtype=wp.float32)):
    i = wp.tid() + start
    if i >= count:
        return
    out[i] = values[i] * values[i] + float(i)


def test_cpu_workers_honour_omp_num_threads_and_torch(monkeypatch):
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    usable = min(len(os.sched_getaffinity(0)), torch.get_num_threads())
    assert warp_runtime.cpu_workers() == usable
    monkeypatch.setenv("OMP_NUM_THREADS", "1")  # what a Dask nanny sets in each worker
    assert warp_runtime.cpu_workers() == 1
    monkeypatch.setenv("OMP_NUM_THREADS", "not a number")
    assert warp_runtime.cpu_workers() == usable
    threads = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        assert warp_runtime.cpu_workers() == 1
    finally:
        torch.set_num_threads(threads)


def test_a_gpu_launch_is_one_part():
    if not torch.cuda.is_available():
        pytest.skip("no CUDA device")
    assert warp_runtime.cpu_workers("cuda:0") == 1 and warp_runtime.cpu_workers(torch.device("cuda")) == 1


@pytest.mark.parametrize("count", [0, 1, 63, 1000])
def test_tiles_cover_the_range_once_for_any_split(monkeypatch, device, count):
    values = torch.rand(max(count, 1), generator=torch.Generator().manual_seed(count)).to(device)
    want = values[:count] ** 2 + torch.arange(count, dtype=torch.float32, device=device)
    for workers, tiles_per_core in ((1, 1), (3, 16)):
        monkeypatch.setattr(warp_runtime, "cpu_workers", lambda device=None, n=workers: n)
        monkeypatch.setattr(warp_runtime, "TILES_PER_CORE", tiles_per_core)
        out = torch.full_like(values, -1.0)
        warp_runtime.launch_tiled(_square, count, [wp.from_torch(values)], [wp.from_torch(out)], device)
        assert torch.equal(out[:count], want)
        assert bool((out[count:] == -1.0).all())


def test_parts_run_concurrently_into_disjoint_outputs(device):
    values = torch.arange(10, dtype=torch.float32, device=device)
    out = torch.zeros(10, device=device)
    parts = [(hi - lo, [wp.from_torch(values), lo, hi], [wp.from_torch(out)]) for lo, hi in ((0, 4), (4, 7), (7, 10))]
    warp_runtime.launch_parts(_square, parts, device)
    assert torch.equal(out, values * values + torch.arange(10, dtype=torch.float32, device=device))
