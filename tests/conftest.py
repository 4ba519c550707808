"""Shared fixtures and helpers: the devices, real maps (skipped with a reason when ENVSTRATA_DATA is
unset), the CLI in a subprocess, seeded lights."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from pipeline.core import data

REPO = Path(__file__).resolve().parent.parent
#: The devices a test taking ``device`` runs on: the CPU, and CUDA where this machine has it.
DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])


@pytest.fixture(params=DEVICES)
def device(request) -> torch.device:
    return torch.device(request.param)


def real_map_names(resolution=None) -> list[str]:
    return data.names(resolution)


def require_data() -> Path:
    root = data.data_root()
    if root is None:
        pytest.skip(f"real maps need {data.ENV_VAR} (e.g. ENVSTRATA_DATA=../shared/data)")
    return root


@pytest.fixture
def data_root() -> Path:
    return require_data()


def run_cli(*args: str, cwd=None, env=None, timeout=600) -> subprocess.CompletedProcess:
    """Run ``python -m cli ARGS`` in a subprocess, as a user would."""
    full_env = dict(os.environ)
    full_env["PYTHONPATH"] = str(REPO) + os.pathsep + full_env.get("PYTHONPATH", "")
    if env:
        full_env.update(env)
    return subprocess.run(
        [sys.executable, "-m", "cli", *args],
        cwd=cwd or REPO,
        env=full_env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def run_python(code: str, *args: str, timeout=300) -> subprocess.CompletedProcess:
    """Run ``python -c CODE ARGS`` in a fresh interpreter, this checkout first on the path."""
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run(
        [sys.executable, "-c", code, *args], cwd=REPO, env=env, capture_output=True, text=True, timeout=timeout
    )


def repeating_flame(folder: Path) -> Path:
    """Three 32×16 flame frames in ``folder`` (created), the second an exact repeat of the first."""
    from pipeline.core import hdr_io
    from pipeline.core.synthetic import flame_frame

    folder.mkdir(parents=True, exist_ok=True)
    a, b = flame_frame(16, 0.0), flame_frame(16, 0.5)
    for k, x in enumerate((a, a, b)):
        hdr_io.save(folder / f"frame_{k:04d}.exr", x)
    return folder


def random_lights(n: int, seed: int, zero_every: int = 0):
    """``n`` seeded lights: directions uniform on the sphere, RGB powers uniform in [0, 1),
    every ``zero_every``-th one zero (0: none)."""
    from pipeline.core.lights import LightSet

    g = torch.Generator().manual_seed(seed)
    d = torch.randn(n, 3, generator=g, dtype=torch.float64)
    p = torch.rand(n, 3, generator=g, dtype=torch.float64)
    if zero_every:
        p[::zero_every] = 0.0
    return LightSet(d / d.norm(dim=1, keepdim=True), p)
