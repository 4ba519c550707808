"""Every command of the README's ```sh blocks runs, at a tiny size (``ENVSTRATA_TINY=1``: cli/tiny.py's
``apply_tiny`` caps renders, lights, frames, sweep cells and the GT), so no example can rot.

The commands run in README order in one working folder, which holds ``frames/`` (three tiny flame
frames) and ``lights.json`` (8 lights of a built-in map) for the examples that read them. A command
naming a real map (a data_manifest.yaml name), or failing because it needs one, is skipped unless
``ENVSTRATA_DATA`` is set. The few others that cannot run here are skipped by :data:`SKIPPED`, with
the reason: to allow-list another, add a (prefix or test, reason) entry there.
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from pipeline.core import data
from tests.conftest import REPO

README = REPO / "README.md"
#: A subprocess per command: part of `make test`, not of `make test-fast`.
pytestmark = pytest.mark.slow

#: Commands that do not run here: (a test on the command's words, why).
SKIPPED = [
    (lambda w: w[0] == "make", "a make target (the whole job or the suite: make run's figures are in the README)"),
    (lambda w: w[0] == "dask", "starts a Dask cluster's scheduler or workers"),
    (lambda w: "--scheduler" in w, "runs on Dask (tests/experiments/test_executor.py runs --scheduler local)"),
    (
        lambda w: w[:2] == ["envstrata", "paper"],
        "the paper's suite: hours (tests/experiments/test_paper.py runs --quick)",
    ),
    (lambda w: "..." in w or "…" in w, "placeholder arguments (…) stand for the other options"),
    (
        lambda w: w[0] == "mitsuba" or "mitsuba.exr" in w,
        "Mitsuba's own renderer and its output (tests/cli/test_score_cli.py renders and scores the same scene)",
    ),
]


def readme_commands(text: str) -> list[str]:
    """Every command line of the ```sh blocks of ``text``, comments and blank lines left out."""
    commands = []
    for block in re.findall(r"^```sh\n(.*?)^```", text, flags=re.S | re.M):
        for line in block.splitlines():
            words = shlex.split(line, comments=True)
            if words:
                commands.append(shlex.join(words))
    return commands


COMMANDS = readme_commands(README.read_text(encoding="utf-8"))


def _split_env(words: list[str]) -> tuple[dict, list[str]]:
    env = {}
    while words and re.fullmatch(r"[A-Z_][A-Z0-9_]*=.*", words[0]):
        key, value = words.pop(0).split("=", 1)
        env[key] = value
    return env, words


def _needs_data(words: list[str]) -> bool:
    names = set(data.names())
    return any(w in names for w in words)


@pytest.fixture(scope="module")
def workdir(tmp_path_factory) -> Path:
    """The folder the commands run in, with the inputs the README's examples read."""
    from pipeline.core import hdr_io
    from pipeline.core.synthetic import flame_frame, studio
    from pipeline.samplers import sample

    root = tmp_path_factory.mktemp("readme")
    (root / "out").mkdir()  # made by `make run`, which the day-sequence command follows
    (root / "frames").mkdir()
    for k in range(3):
        hdr_io.save(root / "frames" / f"frame_{k:04d}.exr", flame_frame(16, k / 3))
    sample(studio(16), 8, method="median_cut")[0].to_json(root / "lights.json")
    return root


def test_the_readme_has_commands_to_run():
    assert len(COMMANDS) >= 20 and any(c.startswith("envstrata sequence") for c in COMMANDS)


def test_tiny_caps_the_sizes():
    import argparse

    from cli.tiny import apply_tiny

    args = argparse.Namespace(width=256, height=8, n=300, max_frames=None, gt_resolution="128x64", no_jod=False)
    apply_tiny(args)
    assert (args.width, args.height, args.n, args.max_frames, args.gt_resolution, args.no_jod) == (
        16,
        8,
        8,
        3,
        "32x16",
        True,
    )


@pytest.mark.parametrize("command", COMMANDS)
def test_readme_command_runs(command, workdir):
    env_words, words = _split_env(shlex.split(command))
    for test, reason in SKIPPED:
        if test(words):
            pytest.skip(reason)
    has_data = data.data_root() is not None
    if _needs_data(words) and not has_data:
        pytest.skip(f"names a real map: needs {data.ENV_VAR}")
    if words[0] == "envstrata" or words[0].endswith("/envstrata"):  # also .venv/bin/envstrata
        argv = [sys.executable, "-m", "cli", *words[1:]]
    elif words[0] == "python":
        argv = [sys.executable, *words[1:]]
    else:
        pytest.fail(f"a README command this test does not know how to run: {command!r} (allow-list it in SKIPPED)")
    env = dict(os.environ, **env_words, ENVSTRATA_TINY="1", ENVSTRATA_CACHE=str(workdir / "cache"))
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    if "ENVSTRATA_DATA" in env_words:  # a README path such as ../shared/data: the real one, where set
        if not has_data:
            pytest.skip(f"needs {data.ENV_VAR}")
        env["ENVSTRATA_DATA"] = str(data.data_root())
    done = subprocess.run(argv, cwd=workdir, env=env, capture_output=True, text=True, timeout=600)
    if done.returncode != 0 and not has_data and data.ENV_VAR in done.stderr:
        pytest.skip(f"needs the real maps ({data.ENV_VAR}): {done.stderr.strip().splitlines()[-1]}")
    assert done.returncode == 0, f"{command}\n{done.stdout[-2000:]}\n{done.stderr[-3000:]}"
