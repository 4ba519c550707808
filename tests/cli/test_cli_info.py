"""``envstrata info`` in a subprocess: every real map, and one-line errors with exit code 2."""

import torch

from pipeline.core import data, hdr_io
from tests.conftest import require_data, run_cli


def test_info_on_every_shared_map():
    require_data()
    names = data.names()
    result = run_cli("info", *names)
    assert result.returncode == 0, result.stderr
    summaries = result.stdout.split("equirectangular")
    assert len(summaries) == len(names) + 1
    for name in names:
        assert f"{name}: " in result.stdout
    assert result.stdout.count("total power") == len(names) and result.stdout.count("R: mu=") == len(names)


def test_info_on_synthetic_map_writes_preview(tmp_path):
    result = run_cli("info", "synthetic:sky:32", "--preview", str(tmp_path / "p.png"))
    assert result.returncode == 0, result.stderr
    assert "64x32 equirectangular" in result.stdout
    assert hdr_io.load(tmp_path / "p.png").shape == (3, 32, 64)


def _one_line_error(result, *fragments):
    assert result.returncode == 2, (result.stdout, result.stderr)
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("envstrata: error: "), result.stderr
    for fragment in fragments:
        assert fragment in lines[0]


def test_bad_inputs_give_one_line_and_exit_code_2(tmp_path):
    good = tmp_path / "good.exr"
    hdr_io.save(good, torch.ones(3, 8, 16))
    truncated = tmp_path / "trunc.exr"
    truncated.write_bytes(good.read_bytes()[:100])
    square = tmp_path / "square.exr"
    hdr_io.save(square, torch.ones(3, 8, 8))
    nan = tmp_path / "nan.exr"
    bad = torch.ones(3, 8, 16)
    bad[0, 0, 0] = float("nan")
    hdr_io.save(nan, bad)
    (tmp_path / "empty").mkdir()
    (tmp_path / "mixed").mkdir()
    hdr_io.save(tmp_path / "mixed" / "a.exr", torch.ones(3, 8, 16))
    hdr_io.save(tmp_path / "mixed" / "b.exr", torch.ones(3, 4, 8))
    _one_line_error(run_cli("info", str(tmp_path / "missing.exr")), "missing.exr", "no such file")
    _one_line_error(run_cli("info", str(truncated)), "trunc.exr", "not a readable OpenEXR file")
    _one_line_error(run_cli("info", str(square)), "square.exr", "8x8")
    _one_line_error(run_cli("info", str(nan)), "nan.exr", "1 non-finite")
    _one_line_error(run_cli("info", str(tmp_path / "empty")), "empty", "no frames")
    _one_line_error(run_cli("info", str(tmp_path / "mixed")), "b.exr", "8x4")
    _one_line_error(run_cli("info", "synthetic:nothing"), "unknown built-in map")


def test_sanitize_flag_reports_changed_pixels(tmp_path):
    bad = torch.ones(3, 8, 16)
    bad[:, 2, 3] = -1.0
    bad[1, 4, 4] = float("inf")
    hdr_io.save(tmp_path / "bad.exr", bad)
    result = run_cli("info", str(tmp_path / "bad.exr"), "--sanitize")
    assert result.returncode == 0, result.stderr
    assert "2 pixel(s)" in result.stderr
