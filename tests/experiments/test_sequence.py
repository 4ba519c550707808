"""``envstrata sequence``: complete, reproducible, resumable after a kill, robust to bad frames."""

import csv
import os
import signal
import subprocess
import sys
import time

import pytest
import torch

from cli.main import main
from pipeline.core import hdr_io
from pipeline.core.synthetic import flame_frame
from tests.conftest import REPO, repeating_flame, run_cli


class _Result:
    def __init__(self, code, err):
        self.returncode, self.stderr = code, err


def run_inproc(capsys, *args):
    """The CLI in this process (no interpreter start-up): exit code and stderr."""
    code = main(list(args))
    return _Result(code, capsys.readouterr().err)


TIMING = ("sample_s", "render_s")
SMALL = [
    "--scene",
    "ball",
    "-n",
    "8",
    "--width",
    "24",
    "--height",
    "24",
    "--gt-resolution",
    "32x16",
    "--no-jod",
    "--no-progress",
    "--batch",
    "2",
]


def _methods():
    from pipeline.samplers import methods

    wanted = [m for m in ("tmms", "median_cut", "mcis") if m in methods()]
    return ",".join(wanted)


def _write_flame(folder, frames=5, height=16):
    folder.mkdir()
    for k in range(frames):
        hdr_io.save(folder / f"frame_{k:04d}.exr", flame_frame(height, k / (frames - 1)))


def _rows(path, drop=TIMING):
    with open(path, newline="") as fh:
        return [{k: v for k, v in row.items() if k not in drop} for row in csv.DictReader(fh)]


def test_sequence_writes_complete_results_and_reproduces(tmp_path, capsys):
    frames = tmp_path / "frames"
    _write_flame(frames)
    args = [str(frames), *SMALL, "--methods", _methods(), "--cache-dir", str(tmp_path / "gt")]
    first = run_cli("sequence", *args, "--out", str(tmp_path / "a"))
    assert first.returncode == 0, first.stderr
    rows = _rows(tmp_path / "a" / "metrics.csv", drop=())
    methods = _methods().split(",")
    assert len(rows) == 5 * len(methods)
    assert list(rows[0]) == [
        "frame",
        "method",
        "n",
        "ssim",
        "ssim_paper",
        "rmse",
        "rel_rmse",
        "jod",
        "sample_s",
        "render_s",
        "flicker",
    ]
    for row in rows:
        assert row["n"] == "8" and 0 < float(row["ssim"]) <= 1 and float(row["rmse"]) >= 0
        assert 0 < float(row["ssim_paper"]) <= 1
        assert (tmp_path / "a" / "lights" / row["method"] / f"{row['frame']}.json").is_file()
    assert (tmp_path / "a" / "report.html").is_file()
    second = run_inproc(capsys, "sequence", *args, "--out", str(tmp_path / "b"))
    assert second.returncode == 0, second.stderr
    assert _rows(tmp_path / "a" / "metrics.csv") == _rows(tmp_path / "b" / "metrics.csv")


def test_killed_run_resumes_to_the_same_metrics(tmp_path, capsys):
    frames = tmp_path / "frames"
    _write_flame(frames, frames=6)
    args = [str(frames), *SMALL, "--methods", _methods(), "--batch", "1", "--cache-dir", str(tmp_path / "gt")]
    reference = run_inproc(capsys, "sequence", *args, "--out", str(tmp_path / "ref"))
    assert reference.returncode == 0, reference.stderr
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.Popen(
        [sys.executable, "-m", "cli", "sequence", *args, "--out", str(tmp_path / "run")],
        cwd=REPO,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    marker = tmp_path / "run" / "frames" / "frame_0001.csv"
    deadline = time.time() + 300
    while not marker.exists() and proc.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done = sorted(p.name for p in (tmp_path / "run" / "frames").glob("*.csv"))
    assert len(done) < 6, "the run finished before it could be killed; the test proves nothing"
    resumed = run_inproc(capsys, "sequence", *args, "--out", str(tmp_path / "run"))
    assert resumed.returncode == 0, resumed.stderr
    final = _rows(tmp_path / "run" / "metrics.csv")
    assert final == _rows(tmp_path / "ref" / "metrics.csv")
    keys = [(r["frame"], r["method"]) for r in final]
    assert len(keys) == len(set(keys))  # no frame duplicated
    assert not list((tmp_path / "run").rglob(".*.tmp"))


def test_half_written_frame_is_redone_and_complete_frames_are_skipped(tmp_path, capsys):
    frames = tmp_path / "frames"
    _write_flame(frames, frames=3)
    args = [
        str(frames),
        *SMALL,
        "--methods",
        _methods(),
        "--cache-dir",
        str(tmp_path / "gt"),
        "--out",
        str(tmp_path / "o"),
    ]
    assert run_inproc(capsys, "sequence", *args).returncode == 0
    before = _rows(tmp_path / "o" / "metrics.csv")
    kept = (tmp_path / "o" / "frames" / "frame_0000.csv").stat().st_mtime_ns
    (tmp_path / "o" / "frames" / "frame_0002.csv").unlink()  # as if killed before the marker
    assert run_inproc(capsys, "sequence", *args).returncode == 0
    assert _rows(tmp_path / "o" / "metrics.csv") == before
    assert (tmp_path / "o" / "frames" / "frame_0000.csv").stat().st_mtime_ns == kept


def test_other_settings_in_the_same_folder_are_refused(tmp_path, capsys):
    frames = tmp_path / "frames"
    _write_flame(frames, frames=2)
    base = [
        str(frames),
        *SMALL,
        "--methods",
        _methods(),
        "--cache-dir",
        str(tmp_path / "gt"),
        "--out",
        str(tmp_path / "o"),
    ]
    assert run_inproc(capsys, "sequence", *base).returncode == 0
    other = run_inproc(capsys, "sequence", *[a if a != "8" else "9" for a in base])
    assert other.returncode == 2 and "other settings (n)" in other.stderr


def test_a_corrupt_frame_is_reported_and_the_others_are_processed(tmp_path, capsys):
    frames = tmp_path / "frames"
    _write_flame(frames, frames=4)
    (frames / "frame_0002.exr").write_bytes(b"not an exr")
    result = run_inproc(
        capsys,
        "sequence",
        str(frames),
        *SMALL,
        "--methods",
        _methods(),
        "--cache-dir",
        str(tmp_path / "gt"),
        "--out",
        str(tmp_path / "o"),
    )
    assert result.returncode == 2
    assert "1 of 4 frame(s) could not be processed (first: frame_0002)" in result.stderr
    done = {r["frame"] for r in _rows(tmp_path / "o" / "metrics.csv")}
    assert done == {"frame_0000", "frame_0001", "frame_0003"}
    assert "frame_0002" in (tmp_path / "o" / "errors.log").read_text()


def test_unknown_method_and_scene_fail_before_work(tmp_path, capsys):
    result = run_inproc(capsys, "sequence", "synthetic:flame:8", "--methods", "nope", "--out", str(tmp_path / "o"))
    assert result.returncode == 2 and "unknown method 'nope'" in result.stderr
    result = run_inproc(capsys, "sequence", "synthetic:flame:8", "--out", str(tmp_path / "missing" / "o"))
    assert result.returncode == 2 and "does not exist" in result.stderr


def test_flicker_column_and_unchanged_frames_are_reused(tmp_path, capsys):
    frames = repeating_flame(tmp_path / "frames")  # frame 1 repeats frame 0 exactly
    result = run_inproc(
        capsys,
        "sequence",
        str(frames),
        *SMALL,
        "--methods",
        _methods(),
        "--cache-dir",
        str(tmp_path / "gt"),
        "--out",
        str(tmp_path / "o"),
    )
    assert result.returncode == 0, result.stderr
    rows = _rows(tmp_path / "o" / "metrics.csv", drop=())
    by_frame = {}
    for row in rows:
        by_frame.setdefault(row["frame"], []).append(row)
    assert all(r["flicker"] == "" for r in by_frame["frame_0000"])  # no previous frame
    for r0, r1 in zip(by_frame["frame_0000"], by_frame["frame_0001"]):
        assert r1["reused_from"] == "frame_0000" and r1["sample_s"] == "0.0000"
        assert (r1["ssim"], r1["rmse"], r1["jod"]) == (r0["ssim"], r0["rmse"], r0["jod"])
        assert float(r1["flicker"]) == 0.0
    assert all(float(r["flicker"]) >= 0 and r["reused_from"] == "" for r in by_frame["frame_0002"])
    lights = tmp_path / "o" / "lights" / _methods().split(",")[0]
    assert (lights / "frame_0001.json").read_text() == (lights / "frame_0000.json").read_text()


def test_flicker_is_zero_when_render_changes_like_the_ground_truth():
    from pipeline.metrics import flicker

    g = torch.Generator().manual_seed(0)
    gt0, gt1 = torch.rand((3, 8, 8), generator=g), torch.rand((3, 8, 8), generator=g)
    mask = torch.ones(8, 8, dtype=torch.bool)
    offset = 0.1  # a constant bias in every frame does not flicker
    assert flicker((gt1 + offset)[None], (gt0 + offset)[None], gt1, gt0, mask).item() == pytest.approx(0.0, abs=1e-6)
    frozen = flicker(gt0[None], gt0[None], gt1, gt0, mask).item()  # a render that does not move at all
    assert frozen == pytest.approx((gt1 - gt0).abs().double().mean().item() / gt1.double().mean().item())


def test_light_model_reaches_the_renders(tmp_path, capsys):
    """--light-model lobe: recorded in run.json; a stratifying method's glossy renders change,
    a point sampler's (mcis: no strata, no lobes) stay those of delta lights."""
    import json

    frames = tmp_path / "frames"
    _write_flame(frames, frames=2)
    rows = {}
    for model in ("delta", "lobe"):
        out = tmp_path / model
        args = [str(frames), "--out", str(out), "--methods", "median_cut,mcis", "--material", "phong"]
        result = run_inproc(capsys, "sequence", *args, "--ns", "100", "--light-model", model, *SMALL)
        assert result.returncode == 0, result.stderr
        assert json.loads((out / "run.json").read_text())["light_model"] == model
        with open(out / "metrics.csv") as fh:
            rows[model] = {(r["frame"], r["method"]): r["rmse"] for r in csv.DictReader(fh)}
    for (frame, method), rmse in rows["delta"].items():
        if method == "mcis":
            assert rows["lobe"][frame, method] == rmse
        else:
            assert rows["lobe"][frame, method] != rmse
