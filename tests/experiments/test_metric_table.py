"""The metric table: a metric registered at run time is computed by the units, written to metrics.csv
and shown by the report and the paper's tables, with no other edit."""

import csv

import pytest

from cli.main import main
from pipeline.experiments import metric_table, paper_tables
from pipeline.experiments.report import write_report
from pipeline.experiments.report_tables import summary_metrics
from pipeline.experiments.result_folder import COLUMNS, ResultFolder


@pytest.fixture
def peak():
    """A made-up metric: the brightest pixel of each render."""
    metric = metric_table.Metric(
        "peak", "brightest pixel", "radiance", "higher", ".6g", "image", lambda c: c.ours.amax(dim=(1, 2, 3))
    )
    metric_table.register(metric)
    yield metric
    metric_table.unregister("peak")


def test_a_registered_metric_is_computed_written_and_reported(peak, tmp_path):
    out = tmp_path / "run"
    code = main(
        [
            "sequence",
            "synthetic:flame:16",
            "--frames",
            "2",
            "--scene",
            "ball",
            "-n",
            "8",
            "--width",
            "16",
            "--height",
            "16",
            "--gt-resolution",
            "32x16",
            "--methods",
            "median_cut,mcis",
            "--no-jod",
            "--no-progress",
            "--cache-dir",
            str(tmp_path / "gt"),
            "--out",
            str(out),
        ]
    )
    assert code == 0
    with open(out / "metrics.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert "peak" in rows[0] and list(rows[0])[: len(COLUMNS)] == list(COLUMNS)
    folder = ResultFolder(out)
    assert len({r["frame"] for r in rows}) == 2 and not any(r.get("runs") for r in rows)
    for frame in {r["frame"] for r in rows}:
        methods, renders, _, _ = folder.read_renders(frame)  # (M, H, W, 3), one run per method here
        for row in (r for r in rows if r["frame"] == frame):
            expected = float(renders[methods.index(row["method"])].max())
            assert float(row["peak"]) == pytest.approx(expected, rel=1e-5)
    page = write_report(out).read_text()
    assert "<th>brightest pixel (radiance)</th>" in page
    assert "peak" in paper_tables.present(rows)


def test_the_table_gives_every_reader_its_columns():
    names = [m.name for m in metric_table.table()]
    assert list(COLUMNS[3:]) == [n for n in names if metric_table.get(n).standard]
    # The summary: image scores, flicker, lighting error, sampling time (not the render time).
    assert [m.name for m in summary_metrics()] == [
        "ssim",
        "ssim_paper",
        "rmse",
        "rel_rmse",
        "jod",
        "flicker",
        "lighting_diffuse",
        "lighting_cos20",
        "sample_s",
    ]
    assert paper_tables.IMAGE_METRICS == ("ssim", "rmse", "jod")


def test_one_value_reader_for_every_table():
    assert metric_table.value({"a": "0.5"}, "a") == 0.5
    assert metric_table.value({"a": ""}, "a") is None and metric_table.value({}, "a") is None
    assert metric_table.value({"a": "n/a"}, "a") is None
    assert paper_tables.present([{"ssim": "1", "jod": ""}]) == ["ssim"]


def test_direction_and_duplicates_are_checked():
    with pytest.raises(ValueError):
        metric_table.Metric("x", "x", "", "up", ".3f", "image")
    with pytest.raises(ValueError):
        metric_table.register(metric_table.get("ssim"))
