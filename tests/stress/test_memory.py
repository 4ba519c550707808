"""The ``--max-memory`` budget: a clear error instead of an OOM kill, and an estimate
that is an upper bound of the measured peak (checked on a child process sampling a map).
"""

from __future__ import annotations

import importlib.util
import sys

import numpy as np
import pytest

from pipeline.core.errors import EnvstrataError
from pipeline.core.memory import GIB, MIB, check_memory_budget, estimate_peak_bytes, parse_bytes
from tests.conftest import REPO
from tests.stress import CASES, case_counter
from tests.stress.corpus import large_map

LABEL = "memory"
_report = case_counter(LABEL)


@pytest.mark.parametrize(
    "text, expected",
    [
        ("2G", 2 * GIB),
        ("2GiB", 2 * GIB),
        ("1.5g", int(1.5 * GIB)),
        ("512M", 512 * MIB),
        ("512 mb", 512 * MIB),
        ("1000", 1000),
        ("64k", 65536),
        (" 3 T ", 3 * 1024 * GIB),
    ],
)
def test_parse_bytes(text, expected):
    CASES[LABEL] += 1
    assert parse_bytes(text) == expected


@pytest.mark.parametrize("text", ["", "G", "2X", "-1G", "0", "0.0M", "1e9", "two gigs", "2G2"])
def test_parse_bytes_rejects_nonsense(text):
    CASES[LABEL] += 1
    with pytest.raises(EnvstrataError, match="--max-memory"):
        parse_bytes(text)


def test_estimate_grows_with_pixels_and_frames():
    CASES[LABEL] += 1
    small, big = estimate_peak_bytes(512, 1024), estimate_peak_bytes(2048, 4096)
    assert small < big
    per_frame = estimate_peak_bytes(512, 1024, frames=2) - estimate_peak_bytes(512, 1024, frames=1)
    assert per_frame == estimate_peak_bytes(512, 1024, frames=3) - estimate_peak_bytes(512, 1024, frames=2) > 0


def test_budget_refuses_what_cannot_fit():
    CASES[LABEL] += 1
    with pytest.raises(EnvstrataError) as info:
        check_memory_budget(2048, 4096, 2 * GIB)
    message = str(info.value)
    assert "4096x2048" in message and "--max-memory" in message and "2.00 GiB" in message and "\n" not in message
    CASES[LABEL] += 1
    with pytest.raises(EnvstrataError, match="8 frames of 1024x512"):
        check_memory_budget(512, 1024, estimate_peak_bytes(512, 1024), frames=8)


def test_budget_accepts_what_fits():
    CASES[LABEL] += 1
    need = check_memory_budget(512, 1024, 2 * GIB)
    assert need == estimate_peak_bytes(512, 1024) <= 2 * GIB
    CASES[LABEL] += 1
    assert check_memory_budget(1024, 2048, estimate_peak_bytes(1024, 2048)) == estimate_peak_bytes(1024, 2048)


@pytest.mark.parametrize("budget", [0, -5])
def test_budget_must_be_positive(budget):
    CASES[LABEL] += 1
    with pytest.raises(EnvstrataError, match="positive"):
        check_memory_budget(8, 16, budget)


def _bench_module():
    spec = importlib.util.spec_from_file_location("bench_memory", REPO / "benchmarks" / "bench_memory.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads the child's VmHWM from /proc")
@pytest.mark.parametrize("height", [256, 512])
def test_estimate_bounds_a_measured_peak(tmp_path, height):
    """Sample a 512x256 and a 1024x512 map with tmms in a child process; its own peak RSS
    (VmHWM — the parent's size cannot inflate it) must not exceed the estimate the budget
    check uses. (2048x1024 and 4096x2048, which the README also bounds, are
    ``benchmarks/bench_memory.py``'s: too slow for a test on two cores.)"""
    CASES[LABEL] += 1
    path = tmp_path / "map.npy"
    np.save(path, large_map(height).numpy(), allow_pickle=False)
    result = _bench_module().measure(path, "tmms", 300, True, timeout=600)
    assert result["exit"] == 0, result
    measured, model = result["vmhwm_bytes"], result["model_bytes"]
    assert model == estimate_peak_bytes(height, 2 * height)
    assert measured <= model, (
        f"tmms at {2 * height}x{height} peaked at {measured / MIB:.0f} MiB, over the {model / MIB:.0f} MiB estimate"
    )
