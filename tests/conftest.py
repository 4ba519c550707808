"""Shared fixtures: real maps (skipped with a reason when ENVSTRATA_DATA is unset)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from pipeline.core import data

REPO = Path(__file__).resolve().parent.parent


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
    return subprocess.run([sys.executable, "-m", "cli", *args], cwd=cwd or REPO, env=full_env,
                          capture_output=True, text=True, timeout=timeout)


def repeating_flame(folder: Path) -> Path:
    """Three 32×16 flame frames in ``folder`` (created), the second an exact repeat of the first."""
    from pipeline.core import hdr_io
    from pipeline.core.synthetic import flame_frame

    folder.mkdir(parents=True, exist_ok=True)
    a, b = flame_frame(16, 0.0), flame_frame(16, 0.5)
    for k, x in enumerate((a, a, b)):
        hdr_io.save(folder / f"frame_{k:04d}.exr", x)
    return folder
