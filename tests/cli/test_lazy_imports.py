"""``envstrata --version`` and ``--help`` load no torch or warp; a subcommand loads only its own module."""

import json

from cli.main import SUBCOMMANDS
from tests.conftest import run_cli, run_python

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
    proc = run_python(PROBE.format(heavy=set(HEAVY)), *args)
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
