"""Resuming a result folder (issue 17, items 1, 7 and 8): a rerun never mixes results from
another input, a failed command leaves no folder behind, and a rerun over fewer frames keeps
the rows of the frames already done."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest
import torch

from cli.main import main
from pipeline.core import hdr_io
from pipeline.experiments import executor as executor_module
from tests.stress import CASES, case_counter
from tests.stress.test_cli import error_line

LABEL = "resume"
_report = case_counter(LABEL)

TINY = [
    "--scene",
    "ball",
    "-n",
    "6",
    "--width",
    "16",
    "--height",
    "16",
    "--gt-resolution",
    "16x8",
    "--methods",
    "median_cut",
    "--no-jod",
    "--no-progress",
]


def _frames(path: Path) -> list[str]:
    with open(path / "metrics.csv", newline="") as fh:
        return list(dict.fromkeys(row["frame"] for row in csv.DictReader(fh)))


def _refused(capsys, argv: list[str], *needles: str) -> str:
    CASES[LABEL] += 1
    capsys.readouterr()
    code = main(argv)
    line = error_line(capsys.readouterr().err)
    assert code == 2, line
    for needle in needles:
        assert needle in line, line
    return line


def test_a_resume_with_another_synthetic_size_is_refused(tmp_path, capsys):
    out = str(tmp_path / "o")
    assert (
        main(
            ["sequence", "synthetic:flame:8", *TINY, "--out", out, "--frames", "2", "--cache-dir", str(tmp_path / "gt")]
        )
        == 0
    )
    before = (tmp_path / "o" / "metrics.csv").read_text()
    line = _refused(
        capsys,
        ["sequence", "synthetic:flame:16", *TINY, "--out", out, "--frames", "3", "--cache-dir", str(tmp_path / "gt")],
        "frame flame_0000",
        "another input",
        "16x8 map then, 32x16 now",
    )
    assert "use a new --out folder" in line
    assert (tmp_path / "o" / "metrics.csv").read_text() == before  # nothing of the other input was added
    # The same input resumes as before.
    assert (
        main(
            ["sequence", "synthetic:flame:8", *TINY, "--out", out, "--frames", "3", "--cache-dir", str(tmp_path / "gt")]
        )
        == 0
    )
    assert _frames(tmp_path / "o") == ["flame_0000", "flame_0001", "flame_0002"]


def test_a_sweep_over_another_file_of_the_same_name_is_refused(tmp_path, capsys):
    g = torch.Generator().manual_seed(3)
    for folder in ("a", "b"):
        (tmp_path / folder).mkdir()
        hdr_io.save(tmp_path / folder / "good.exr", torch.rand((3, 8, 16), generator=g) * 4)
    args = ["--angles", "2", *TINY, "--out", str(tmp_path / "o"), "--cache-dir", str(tmp_path / "gt")]
    assert main(["sweep", "rotation", str(tmp_path / "a" / "good.exr"), *args]) == 0
    _refused(
        capsys,
        ["sweep", "rotation", str(tmp_path / "b" / "good.exr"), *args],
        "frame good__rot000",
        "map content sha256",
    )


def test_a_frame_file_rewritten_between_runs_is_refused(tmp_path, capsys):
    """The fingerprint is of the map as sampled (after --sanitize), so a frame whose file changed
    is refused even when its name, size and folder are the same."""
    frames = tmp_path / "frames"
    frames.mkdir()
    x = torch.rand((3, 8, 16), generator=torch.Generator().manual_seed(4))
    for k in range(2):
        hdr_io.save(frames / f"f_{k}.exr", x * (k + 1))
    args = ["sequence", str(frames), *TINY, "--out", str(tmp_path / "o"), "--cache-dir", str(tmp_path / "gt")]
    assert main(args) == 0
    x[:, 2, 3] = -1.0
    hdr_io.save(frames / "f_1.exr", x)  # a negative pixel, which --sanitize sets to 0: another map than before
    _refused(capsys, [*args, "--sanitize"], "frame f_1", "another input")


def test_a_rerun_with_fewer_frames_keeps_the_rows_already_done(tmp_path):
    args = ["sequence", "synthetic:flame:8", *TINY, "--out", str(tmp_path / "o"), "--cache-dir", str(tmp_path / "gt")]
    assert main([*args, "--frames", "3"]) == 0
    full = (tmp_path / "o" / "metrics.csv").read_text()
    CASES[LABEL] += 1
    assert main([*args, "--frames", "2"]) == 0
    assert (tmp_path / "o" / "metrics.csv").read_text() == full
    assert _frames(tmp_path / "o") == ["flame_0000", "flame_0001", "flame_0002"]


@pytest.mark.parametrize(
    "extra, needle",
    [
        (["--batch", "0"], "--batch must be at least 1"),
        (["--scheduler", "tcp://127.0.0.1:1"], "cannot reach a Dask scheduler"),
    ],
)
def test_a_refused_sequence_leaves_no_output_and_a_correct_rerun_works(tmp_path, capsys, monkeypatch, extra, needle):
    monkeypatch.setattr(executor_module, "CONNECT_TIMEOUT_S", 1.0)
    args = [
        "sequence",
        "synthetic:flame:8",
        *TINY,
        "--frames",
        "1",
        "--out",
        str(tmp_path / "o"),
        "--cache-dir",
        str(tmp_path / "gt"),
    ]
    _refused(capsys, [*args, *extra], needle)
    assert not (tmp_path / "o").exists()
    assert main(args) == 0


def test_a_setting_only_the_stored_run_has_is_named(tmp_path, capsys):
    import json

    out = tmp_path / "o"
    args = [
        "sequence",
        "synthetic:flame:8",
        *TINY,
        "--frames",
        "1",
        "--out",
        str(out),
        "--cache-dir",
        str(tmp_path / "gt"),
    ]
    assert main(args) == 0
    stored = json.loads((out / "run.json").read_text())
    (out / "run.json").write_text(json.dumps({**stored, "a_newer_setting": True}))  # written by another version
    _refused(capsys, args, "other settings (a_newer_setting)")
