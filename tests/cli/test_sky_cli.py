"""``envstrata sky`` and ``sunsky:`` FRAMES in a subprocess: EXR frames with the time and the sun
in their headers, one-line refusals with exit code 2 and nothing written."""

from __future__ import annotations

import csv

import numpy as np
import pytest
import torch

from pipeline.core import hdr_io, sunsky
from tests.conftest import run_cli, run_python

DAY = "sunsky:48.14,11.58,2026-06-21,120:tz=2"


def _one_line_error(result, fragment):
    assert result.returncode == 2, (result.stdout, result.stderr)
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("envstrata: error: ") and fragment in lines[0], result.stderr


def test_sky_writes_exr_frames_with_time_and_sun_in_the_header(tmp_path):
    pytest.importorskip("mitsuba")
    out = tmp_path / "day"
    result = run_cli("sky", DAY, "--out", str(out), "--height", "16", "--frames", "2:4")
    assert result.returncode == 0, result.stderr
    spec = sunsky.parse_spec(DAY)
    day = sunsky.frames(spec)
    names = ["sunsky_2026-06-21T10:00", "sunsky_2026-06-21T12:00"]
    assert [f.name for f in day[2:4]] == names
    assert sorted(p.name for p in out.iterdir()) == ["sky.csv"] + [f"{n}.exr" for n in names]
    for frame in day[2:4]:
        path = out / f"{frame.name}.exr"
        header = hdr_io.read_attributes(path)
        assert header["envstrata:time"] == frame.time.isoformat() == "2026-06-21T" + frame.name[-5:] + ":00+02:00"
        assert header["capDate"] == frame.time.strftime("%Y:%m:%d %H:%M:%S") and header["utcOffset"] == -7200.0
        assert np.allclose(header["envstrata:sunDirection"], frame.direction, atol=1e-7)
        assert abs(header["envstrata:sunElevationDeg"] - frame.elevation) < 1e-4
        assert "Mitsuba" in header["envstrata:model"]
        radiance = hdr_io.load(path)
        assert torch.equal(radiance, sunsky.render_frame(spec, frame, 16).radiance)
    rows = list(csv.DictReader((out / "sky.csv").open()))
    assert [r["frame"] for r in rows] == names and float(rows[0]["sun_elevation_deg"]) > 10
    # the folder reads back as a sequence with the same frame names
    info = run_cli("info", str(out))
    assert info.returncode == 0 and all(f"{n}: 32x16" in info.stdout for n in names), info.stderr


@pytest.mark.parametrize(
    "spec, fragment",
    [
        ("sunsky:91,11.58,2026-06-21", "latitude 91 is out of range [-90, 90]"),
        ("sunsky:48,-181,2026-06-21", "longitude -181 is out of range [-180, 180]"),
        ("sunsky:48,11,2026-06-31", "does not parse"),
        ("sunsky:78.2,15.6,2026-12-21", "polar night"),
        ("sunsky:48,11,2026-06-21,0", "STEP_MINUTES must be > 0"),
        ("sunsky:48,11,2026-06-21,-5", "STEP_MINUTES must be > 0"),
        ("sunsky:48,11,2026-06-21,10,0.5", "turbidity 0.5 is out of range [1, 10]"),
    ],
)
def test_bad_days_are_one_line_exit_2_and_write_nothing(tmp_path, spec, fragment):
    out = tmp_path / "never"
    _one_line_error(run_cli("sky", spec, "--out", str(out)), fragment)
    assert not out.exists()


def test_bad_sizes_and_ranges_are_refused(tmp_path):
    out = tmp_path / "never"
    _one_line_error(run_cli("sky", DAY, "--out", str(out), "--width", "30", "--height", "16"), "twice --height")
    _one_line_error(run_cli("sky", DAY, "--out", str(out), "--frames", "50:60"), "picks no frame")
    _one_line_error(run_cli("sky", DAY, "--out", str(out), "--albedo", "1.5"), "albedo 1.5 is out of range")
    assert not out.exists()


HIDE_MITSUBA = """
import sys
sys.modules["mitsuba"] = None  # as if not installed
from cli.main import main
sys.exit(main(sys.argv[1:]))
"""


def test_without_mitsuba_one_line(tmp_path):
    for args in (["sky", DAY, "--out", str(tmp_path / "x")], ["info", DAY]):
        result = run_python(HIDE_MITSUBA, *args)
        _one_line_error(result, "sunsky: needs Mitsuba 3 (pip install 'envstrata[sky]')")
    assert not (tmp_path / "x").exists()


def test_sequence_takes_a_sunsky_day(tmp_path):
    pytest.importorskip("mitsuba")
    out = tmp_path / "seq"
    result = run_cli(
        "sequence",
        "sunsky:48.14,11.58,2026-06-21,180:8:tz=2",
        "--frames",
        "2",
        "--methods",
        "tmms,median_cut",
        "-n",
        "8",
        "--width",
        "16",
        "--height",
        "16",
        "--gt-resolution",
        "full",
        "--no-jod",
        "--no-progress",
        "--out",
        str(out),
    )
    assert result.returncode == 0, result.stderr
    rows = list(csv.DictReader((out / "metrics.csv").open()))
    assert {r["frame"] for r in rows} == {"sunsky_2026-06-21T06:00", "sunsky_2026-06-21T09:00"}
