"""``envstrata sweep``: each kind at a tiny size, with the swept column and its report."""

import csv

import pytest

from cli.main import main

SMALL = [
    "--scene",
    "ball",
    "--width",
    "20",
    "--height",
    "20",
    "--gt-resolution",
    "16x8",
    "--no-jod",
    "--no-progress",
    "--methods",
    "median_cut,mcis",
]


def _rows(folder):
    with open(folder / "metrics.csv", newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture
def run(tmp_path):
    def go(kind, *extra):
        out = tmp_path / kind
        code = main(
            [
                "sweep",
                kind,
                "synthetic:sky:16",
                "-n",
                "6",
                *SMALL,
                "--cache-dir",
                str(tmp_path / "gt"),
                "--out",
                str(out),
                *extra,
            ]
        )
        assert code == 0
        assert (out / "report.html").is_file()
        return _rows(out)

    return go


def test_rotation_sweep_records_the_exact_whole_pixel_angle(run):
    rows = run("rotation", "--angles", "3")
    assert len(rows) == 3 * 2
    # W = 32: a pixel is 11.25°, so 120° and 240° become rolls of 11 and 21 pixels.
    assert sorted({float(r["angle"]) for r in rows}) == pytest.approx([0.0, 123.75, 236.25])
    assert {r["map"] for r in rows} == {"sky"}


def test_viewpoint_sweep_renders_each_view(run):
    rows = run("viewpoint", "--views", "2")
    assert sorted({r["view"] for r in rows}) == ["1", "2"]
    by_view = {r["view"]: r["ssim"] for r in rows if r["method"] == "median_cut"}
    assert by_view["1"] != by_view["2"]  # a different camera sees a different image


def test_samples_sweep_varies_n_and_averages_randomised_runs(run):
    rows = run("samples", "--n-range", "4:8:4", "--runs", "3")
    assert sorted({int(r["n"]) for r in rows}) == [4, 8]
    assert {r["runs"] for r in rows if r["method"] == "mcis"} == {"3"}
    assert {r["runs"] for r in rows if r["method"] == "median_cut"} == {""}  # deterministic: one run


def test_materials_sweep_covers_table_1(run):
    rows = run("materials")
    labels = {r["material"] for r in rows}
    assert len(labels) == 13 and "diffuse" in labels and "phong ks=0.6 ns=10" in labels


def test_bad_n_range_is_a_clear_error(tmp_path, capsys):
    code = main(["sweep", "samples", "synthetic:sky:16", "--n-range", "9:3", "--out", str(tmp_path / "o")])
    assert code == 2 and "--n-range" in capsys.readouterr().err


def test_a_resumed_run_keeps_the_earlier_runs_timings(tmp_path):
    """timing.json's top is the last run on the folder; a resumption must not drop the units the
    earlier run computed (they live on under ``earlier``), nor a damaged file stop the run."""
    import json

    out = tmp_path / "rot"
    args = ["sweep", "rotation", "synthetic:sky:16", "-n", "6", *SMALL, "--angles", "2", "--out", str(out)]
    assert main([*args, "--cache-dir", str(tmp_path / "gt")]) == 0
    first = json.loads((out / "timing.json").read_text())
    assert first["units"] == 2 and first["earlier"] == []
    assert main([*args, "--cache-dir", str(tmp_path / "gt")]) == 0  # everything already complete
    second = json.loads((out / "timing.json").read_text())
    assert second["units"] == 0
    assert [r["units"] for r in second["earlier"]] == [2]
    assert second["earlier"][0]["per_unit"] == first["per_unit"]
    (out / "timing.json").write_text("{ damaged")
    assert main([*args, "--cache-dir", str(tmp_path / "gt")]) == 0
    assert json.loads((out / "timing.json").read_text())["earlier"] == []
