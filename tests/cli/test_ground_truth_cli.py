"""``--gt-resolution full`` on the command line: render, sequence and sweep use the exact ground truth."""

from __future__ import annotations

import csv
import json

import OpenImageIO as oiio
import torch

import renderers
from cli.main import main
from pipeline.core.synthetic import sky_with_sun


def test_render_full_ground_truth_is_the_exact_one(tmp_path):
    from renderers import visibility_store

    visibility_store.forget()  # an earlier test of this view would leave its visibility in memory, not on disk
    out = tmp_path / "gt.exr"
    code = main(
        [
            "render",
            "--scene",
            "girl",
            "--ground-truth",
            "synthetic:sky:16",
            "--gt-resolution",
            "full",
            "--width",
            "16",
            "--height",
            "16",
            "--out",
            str(out),
            "--cache-dir",
            str(tmp_path / "cache"),
        ]
    )
    assert code == 0
    image = torch.from_numpy(oiio.ImageBuf(str(out)).get_pixels(oiio.FLOAT).copy())[..., :3]
    expected, _ = renderers.ground_truth("girl", sky_with_sun(16), resolution="full", width=16, height=16, cache=False)
    torch.testing.assert_close(image, expected, rtol=1e-3, atol=1e-6)  # EXR: half floats
    assert any((tmp_path / "cache" / "visibility").glob("*.npz"))


def test_sweep_with_a_full_ground_truth_records_it(tmp_path):
    out = tmp_path / "rot"
    code = main(
        [
            "sweep",
            "rotation",
            "synthetic:sky:16",
            "-n",
            "6",
            "--scene",
            "girl",
            "--width",
            "16",
            "--height",
            "16",
            "--gt-resolution",
            "full",
            "--no-jod",
            "--no-progress",
            "--methods",
            "median_cut",
            "--angles",
            "2",
            "--cache-dir",
            str(tmp_path / "gt"),
            "--out",
            str(out),
        ]
    )
    assert code == 0
    assert json.loads((out / "run.json").read_text())["gt_resolution"] == "full"
    with open(out / "metrics.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 2 and all(float(r["rel_rmse"]) > 0 for r in rows)


def test_a_bad_gt_resolution_is_one_clear_line(tmp_path, capsys):
    code = main(
        [
            "render",
            "--scene",
            "ball",
            "--ground-truth",
            "synthetic:sky:16",
            "--gt-resolution",
            "fulll",
            "--out",
            str(tmp_path / "x.exr"),
        ]
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "--gt-resolution must be full or" in err[0]


def test_every_rendering_command_shares_one_size_and_ground_truth_default():
    import argparse

    from cli.main import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    defaults = {}
    for command in ("render", "sequence", "sweep", "bench"):
        actions = {a.dest: a.default for a in sub.choices[command]._actions}
        defaults[command] = (actions["width"], actions["height"], actions["gt_resolution"])
    assert set(defaults.values()) == {(256, 256, "full")}, defaults
