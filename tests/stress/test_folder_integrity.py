"""A result folder that cannot be mixed, dropped or left hanging (issue 24): one run at a time
on a folder, results independent of the batch layout and of where a run stopped, every input
fingerprinted, frames complete only when all their files are valid."""

from __future__ import annotations

import subprocess
import sys
import textwrap
import time

from cli.main import main
from tests.stress import CASES, case_counter
from tests.stress.test_cli import error_line
from tests.stress.test_resume import TINY

LABEL = "folder integrity"
_report = case_counter(LABEL)


def _sequence(tmp_path, *extra: str) -> list[str]:
    return [
        "sequence",
        "synthetic:flame:8",
        *TINY,
        "--frames",
        "2",
        "--out",
        str(tmp_path / "o"),
        "--cache-dir",
        str(tmp_path / "gt"),
        *extra,
    ]


def test_a_second_run_on_a_held_folder_is_refused_at_once_naming_the_holder(tmp_path, capsys):
    CASES[LABEL] += 1
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            textwrap.dedent(
                f"""
                import sys, time
                from pipeline.experiments.result_folder import ResultFolder
                with ResultFolder({str(tmp_path / "o")!r}).lock():
                    print("held", flush=True)
                    time.sleep(60)
                """
            ),
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        capsys.readouterr()
        start = time.monotonic()
        code = main(_sequence(tmp_path))
        seconds = time.monotonic() - start
        line = error_line(capsys.readouterr().err)
        assert code == 2, line
        assert seconds < 1.0
        assert "in use by another run" in line and f"pid {holder.pid} " in line, line
        assert not (tmp_path / "o" / "metrics.csv").exists()  # nothing of the second run was written
    finally:
        holder.kill()
        holder.wait()
    # The holder died without releasing anything by hand: its lock file is stale, and is taken over.
    assert (tmp_path / "o" / ".envstrata.lock").exists()
    assert main(_sequence(tmp_path)) == 0
    assert (tmp_path / "o" / "metrics.csv").exists()
