"""The --out lock over every phase of a run (issue 24, item 1): a second run is refused in one line
not only while frames run but while the ground truth's adequacy and the report are written, and in
every phase of ``paper`` (its timings, its ablations, its tables); a run killed in those phases leaves
no half-written file, and its rerun gives what an unbroken run gives.

A second run is started in-process while the first holds the folder: the lock is an OS lock on an
open file, so a second ResultFolder of the same folder conflicts even within one process."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

import cli.paper
from benchmarks import resume_identity
from cli.main import main
from pipeline.core import atomic
from pipeline.experiments import experiment, gt_adequacy
from tests.stress import CASES, case_counter
from tests.stress.test_cli import error_line
from tests.stress.test_resume import TINY

LABEL = "locks"
_report = case_counter(LABEL)


def _sequence(tmp_path, out: str = "o") -> list[str]:
    return ["sequence", "synthetic:flame:8", *TINY, "--frames", "2", "--out", str(tmp_path / out)]


def _second_run_is_refused(argv: list[str], capsys) -> str:
    """Run ``argv`` while the first run holds its folder: exit 2 and one line naming the holder."""
    CASES[LABEL] += 1
    before = capsys.readouterr()
    code = main(argv)
    line = error_line(capsys.readouterr().err)
    print(before.out, end="")
    assert code == 2, line
    assert "in use by another run (pid" in line
    return line


@pytest.mark.parametrize("phase", ["gt_adequacy", "report"])
def test_a_second_run_is_refused_while_the_first_writes_its_adequacy_or_report(tmp_path, capsys, monkeypatch, phase):
    seen = []
    if phase == "gt_adequacy":
        real = gt_adequacy.record

        def hooked(*args, **kwargs):
            seen.append(_second_run_is_refused(_sequence(tmp_path), capsys))
            return real(*args, **kwargs)

        monkeypatch.setattr(gt_adequacy, "record", hooked)
    else:
        real = experiment.write_report

        def hooked(*args, **kwargs):
            seen.append(_second_run_is_refused(_sequence(tmp_path), capsys))
            seen.append(_second_run_is_refused(["report", str(tmp_path / "o")], capsys))
            return real(*args, **kwargs)

        monkeypatch.setattr(experiment, "write_report", hooked)
    assert main(_sequence(tmp_path)) == 0
    assert seen, "the phase was not reached"
    assert (tmp_path / "o" / "report.html").is_file()
    CASES[LABEL] += 1
    capsys.readouterr()
    assert main(["report", str(tmp_path / "o")]) == 0  # released at the end


@pytest.mark.parametrize("phase", ["run_timing", "run_ablation", "build"])
def test_a_second_paper_run_is_refused_in_its_timing_ablation_and_report_phases(tmp_path, capsys, monkeypatch, phase):
    argv = ["paper", "--quick", "--only", "timing,ablation", "--maps", "synthetic:sky:16", "--out", str(tmp_path / "p")]
    seen = []

    def hooked(folder, *args, **kwargs):
        seen.append(_second_run_is_refused(argv, capsys))
        if phase != "build":  # the experiment's own folder is held too, against any other command
            seen.append(_second_run_is_refused(["report", str(folder)], capsys))
        return tmp_path / "p" / "report.html" if phase == "build" else []

    for name in ("run_timing", "run_ablation", "build"):  # the phases themselves are not what is tested
        monkeypatch.setattr(cli.paper, name, hooked if name == phase else lambda *a, **k: tmp_path / "x")
    assert main(argv) == 0
    assert seen, "the phase was not reached"


def _kill_on_rename(monkeypatch, name: str) -> list[str]:
    """Make the atomic write of the file ``name`` die at its rename, as a SIGKILL there would leave it."""
    real = os.replace
    killed = []

    def replace(src, dst):
        if Path(dst).name == name and not killed:
            killed.append(str(dst))
            raise KeyboardInterrupt
        return real(src, dst)

    monkeypatch.setattr(atomic.os, "replace", replace)
    return killed


@pytest.fixture(scope="module")
def whole(tmp_path_factory) -> Path:
    """An unbroken run of :func:`_sequence`."""
    root = tmp_path_factory.mktemp("whole")
    assert main(_sequence(root, "whole")) == 0
    return root / "whole"


@pytest.mark.parametrize("name", ["gt_adequacy.json", "report.html"])
def test_a_run_killed_while_writing_its_adequacy_or_report_leaves_no_half_file_and_resumes(
    tmp_path, capsys, monkeypatch, whole, name
):
    CASES[LABEL] += 1
    killed = _kill_on_rename(monkeypatch, name)
    assert main(_sequence(tmp_path)) == 130  # interrupted there
    assert killed
    out = tmp_path / "o"
    assert not (out / name).exists()
    assert not list(out.rglob(".*.tmp")), "a temp file was left behind"
    monkeypatch.undo()
    assert main(_sequence(tmp_path)) == 0  # the lock died with the interrupted run
    assert json.loads((out / "gt_adequacy.json").read_text()) == json.loads((whole / "gt_adequacy.json").read_text())
    assert resume_identity.results(out) == resume_identity.results(whole)
    assert (out / "report.html").is_file()


def test_a_paper_ablation_killed_at_its_commit_gives_the_unbroken_rows_on_rerun(tmp_path, capsys, monkeypatch):
    CASES[LABEL] += 1
    argv = ["paper", "--quick", "--only", "ablation", "--maps", "synthetic:sky:16", "--no-progress"]
    monkeypatch.setattr(cli.paper, "build", lambda out, **kw: out / "report.html")  # the tables are not tested here
    monkeypatch.setattr(cli.paper, "ABLATIONS", dict(list(cli.paper.ABLATIONS.items())[:2]))  # two variants suffice
    assert main([*argv, "--out", str(tmp_path / "whole")]) == 0
    killed = _kill_on_rename(monkeypatch, "sky.csv")
    assert main([*argv, "--out", str(tmp_path / "p")]) == 130
    assert killed and not (tmp_path / "p" / "ablation" / "maps" / "sky.csv").exists()
    assert not [p for p in (tmp_path / "p").rglob(".*.tmp")]
    monkeypatch.setattr(atomic.os, "replace", os.replace)
    assert main([*argv, "--out", str(tmp_path / "p")]) == 0
    rows = (tmp_path / "p" / "ablation" / "maps" / "sky.csv").read_text()
    assert rows == (tmp_path / "whole" / "ablation" / "maps" / "sky.csv").read_text()


def test_a_resume_removes_the_temp_files_a_killed_run_left(tmp_path, whole):
    import shutil

    from pipeline.experiments.result_folder import ResultFolder

    CASES[LABEL] += 1
    out = tmp_path / "o"
    shutil.copytree(whole, out)
    stale = [
        out / ".metrics.csv.k1.tmp",
        out / "frames" / ".flame_0001.manifest.json.k2.tmp",
        out / "lights" / "median_cut" / ".flame_0000.json.k3.tmp",
        out / "images" / "median_cut" / ".flame_0000.k4.exr",
    ]
    for path in stale:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(b"half")
    kept = _tree(out)
    with ResultFolder(out).lock() as folder:
        assert sorted(folder.remove_stale_temps()) == sorted(stale)
    assert _tree(out) == {k: v for k, v in kept.items() if out / k not in stale}  # nothing else touched


def _tree(root: Path) -> dict[str, bytes]:
    """Every file under ``root`` and its bytes, the lock file (its holder) aside."""
    return {
        p.relative_to(root).as_posix(): p.read_bytes()
        for p in root.rglob("*")
        if p.is_file() and p.name != ".envstrata.lock"
    }
