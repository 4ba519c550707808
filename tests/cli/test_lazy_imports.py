"""``envstrata --version`` and ``--help`` load no torch or warp; a subcommand loads only its own module."""

import json
import os
import subprocess
import sys

from cli.main import SUBCOMMANDS
from tests.conftest import REPO, run_cli

HEAVY = ("torch", "warp", "numpy", "pipeline", "renderers")

PROBE = """
import json, sys
from cli.main import main
try:
    main(sys.argv[1:])
except SystemExit:
    pass
print(json.dumps(sorted(m for m in sys.modules if m.split(".")[0] in {heavy} or m.startswith("cli."))))
"""


def loaded(*args: str) -> list[str]:
    """The heavy and cli modules a fresh interpreter holds after ``envstrata ARGS``."""
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.run(
        [sys.executable, "-c", PROBE.format(heavy=set(HEAVY)), *args],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.splitlines()[-1])


def test_version_and_help_import_no_torch_warp_or_subcommand():
    for args in (["--version"], ["--help"]):
        assert loaded(*args) == ["cli.main"], args


def test_a_subcommand_imports_its_own_module_only():
    modules = loaded("report", "--help")
    assert "cli.report" in modules
    assert not {f"cli.{name}" for name in SUBCOMMANDS if name != "report"} & set(modules), modules


def test_help_lists_every_subcommand_with_its_line_and_subcommand_help_still_works():
    text = run_cli("--help", env={"COLUMNS": "250"}).stdout  # wide: argparse keeps each help on one line
    for name, line in SUBCOMMANDS.items():
        assert name in text and line in text, (name, text)
    proc = run_cli("bench", "--help")
    assert proc.returncode == 0 and "--gt-resolution" in proc.stdout and "example:\n  envstrata bench" in proc.stdout
