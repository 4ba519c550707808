"""pipeline/experiments/experiment.py: one run, then its GT adequacy, its report and its exit status."""

from __future__ import annotations

import csv

import pytest
import torch

from pipeline.core.errors import EnvstrataError
from pipeline.core.synthetic import sky_with_sun
from pipeline.experiments.executor import InProcess
from pipeline.experiments.experiment import Experiment
from pipeline.experiments.spec import Frame, RunSettings


def _settings(**changes) -> RunSettings:
    small = dict(scene="ball", n=4, methods=["median_cut"], width=8, height=8, gt_resolution=(16, 8), jod=False)
    return RunSettings(**{**small, **changes})


def _broken():
    raise EnvstrataError("frame_b.exr: truncated")


def test_a_run_leaves_metrics_adequacy_and_report_and_says_what_failed(tmp_path):
    frames = [Frame("frame_a", lambda: sky_with_sun(8)), Frame("frame_b", _broken)]
    job = Experiment("", _settings(), frames, title="two frames", unit="frame").open(
        tmp_path / "o", device=torch.device("cpu"), cache_dir=tmp_path / "gt"
    )
    outcome = job.run(InProcess(), progress=False)
    with open(outcome.metrics, newline="") as fh:
        assert [r["frame"] for r in csv.DictReader(fh)] == ["frame_a"]
    assert outcome.failed == ["frame_b"] and "frame_b" in outcome.errors_log.read_text()
    assert "two frames" in outcome.report.read_text()
    assert (tmp_path / "o" / "gt_adequacy.json").is_file()
    with pytest.raises(EnvstrataError, match=r"^1 of 2 frame\(s\) could not be processed \(first: frame_b\)"):
        outcome.check()


def test_no_title_no_report_and_a_clean_run_passes_its_check(tmp_path):
    job = Experiment("maps", _settings(), [Frame("a", lambda: sky_with_sun(8))]).open(
        tmp_path / "o", device=torch.device("cpu"), cache_dir=tmp_path / "gt"
    )
    outcome = job.run(InProcess(), progress=False)
    assert outcome.report is None and not (tmp_path / "o" / "report.html").exists()
    outcome.check()


def test_open_refuses_a_folder_of_other_settings_and_writes_nothing(tmp_path):
    Experiment("", _settings(), [Frame("a", lambda: sky_with_sun(8))]).open(
        tmp_path / "o", device=torch.device("cpu"), cache_dir=tmp_path / "gt"
    ).run(InProcess(), progress=False)
    before = sorted(tmp_path.rglob("*"))
    with pytest.raises(EnvstrataError, match="other settings \\(n\\)"):
        Experiment("", _settings(n=5), []).open(tmp_path / "o", device=torch.device("cpu"), cache_dir=None)
    assert sorted(tmp_path.rglob("*")) == before
