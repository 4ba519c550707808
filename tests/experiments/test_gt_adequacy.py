"""Ground-truth adequacy: every run records its GT resolution and error estimate, and warns when a
coarse GT is about as wrong as the methods it scores."""

from __future__ import annotations

import json
import logging

import renderers
from cli.main import main
from pipeline.core.envmap import downsample
from pipeline.core.synthetic import sky_with_sun
from pipeline.experiments import gt_adequacy
from pipeline.experiments.result_folder import ResultFolder

BENCH = [
    "bench",
    "synthetic:sky:32",
    "--n",
    "64,128",
    "--methods",
    "median_cut,fhis",
    "--scene",
    "girl",
    "--width",
    "20",
    "--height",
    "20",
    "--no-jod",
    "--no-progress",
]


def test_half_resolution():
    assert gt_adequacy.half_resolution("full", (3, 32, 64)) == (32, 16)
    assert gt_adequacy.half_resolution((16, 8), (3, 32, 64)) == (8, 4)
    assert gt_adequacy.half_resolution((2, 1), (3, 32, 64)) is None


def test_gt_error_is_the_relative_rmse_against_half_the_resolution():
    env = sky_with_sun(16)  # 32x16
    kw = dict(width=16, height=16, cache=False)
    got = gt_adequacy.gt_error("girl", env, "full", **kw)
    fine, mask = renderers.ground_truth("girl", env, resolution="full", **kw)
    coarse, _ = renderers.ground_truth("girl", env, resolution=(16, 8), **kw)
    diff = (coarse - fine)[mask].double()
    expected = float(diff.pow(2).mean().sqrt() / fine[mask].double().mean())
    assert abs(got - expected) <= 1e-5 * expected  # the exact half equals the downsampled GT to float32
    assert 0 < got < 1
    twice = gt_adequacy.gt_error("girl", downsample(env, 2), "full", **kw)
    assert twice is not None and twice != got


def test_a_coarse_gt_warns_in_log_file_and_report(tmp_path, caplog):
    out = tmp_path / "coarse"
    with caplog.at_level(logging.WARNING, logger="envstrata"):
        code = main([*BENCH, "--gt-resolution", "8x4", "--out", str(out), "--cache-dir", str(tmp_path / "gt")])
    assert code == 0
    data = json.loads(ResultFolder(out).gt_adequacy_json.read_text())
    assert data["gt_resolution"] == [8, 4] and data["coarser_than_map"] and data["map"] == [64, 32]
    assert data["gt_error"] > gt_adequacy.RATIO * data["best_rel_rmse"] and data["warning"]
    assert any("ground truth" in r.getMessage() and "--gt-resolution full" in r.getMessage() for r in caplog.records)
    assert "Warning:" in (out / "report.html").read_text()


def test_a_full_gt_records_its_error_without_warning(tmp_path):
    out = tmp_path / "full"
    assert main([*BENCH, "--gt-resolution", "full", "--out", str(out), "--cache-dir", str(tmp_path / "gt")]) == 0
    data = json.loads(ResultFolder(out).gt_adequacy_json.read_text())
    assert data["gt_resolution"] == "full" and not data["coarser_than_map"] and data["warning"] is None
    assert data["gt_error"] > 0 and data["best_method"] in ("median_cut", "fhis")
    report = (out / "report.html").read_text()
    assert "Ground truth: exact: every map pixel a light (64x32 map)" in report and "Warning:" not in report
    assert "resolution sensitivity (relative RMSE against the GT at half its resolution)" in report
