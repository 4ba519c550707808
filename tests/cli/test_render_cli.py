"""``envstrata render`` driven through its own parser (the lead wires it into cli/main.py)."""

from __future__ import annotations

import argparse

import numpy as np
import OpenImageIO as oiio
import pytest
import torch

from cli import render as render_cli
from pipeline.core.errors import EnvstrataError
from pipeline.core.lights import LightSet


def _read(path) -> np.ndarray:
    """(H, W, C) pixels of any image (pipeline.core.hdr_io.load insists on 2:1 maps)."""
    buf = oiio.ImageBuf(str(path))
    return buf.get_pixels(oiio.FLOAT)


def _run(*argv: str) -> int:
    parser = argparse.ArgumentParser(prog="envstrata")
    render_cli.add_parser(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["render", *argv])
    return args.func(args)


def _lights_file(tmp_path):
    d = torch.tensor([[0.0, 1.0, 0.0], [0.6, 0.8, 0.0]], dtype=torch.float64)
    path = tmp_path / "lights.json"
    LightSet(d, torch.tensor([[2.0, 2.0, 2.0], [1.0, 0.5, 0.2]], dtype=torch.float64), method="test").to_json(path)
    return path


def test_render_lights_file_to_exr_and_png(tmp_path):
    out = tmp_path / "img.exr"
    assert (
        _run(
            "--scene",
            "ball",
            "--lights",
            str(_lights_file(tmp_path)),
            "--out",
            str(out),
            "--width",
            "24",
            "--height",
            "16",
            "--material",
            "phong",
            "--ks",
            "0.3",
            "--ns",
            "10",
            "--png",
            "--envmap",
            "synthetic:sky:16",
            "--device",
            "cpu",
        )
        == 0
    )
    image = _read(out)
    assert image.shape == (16, 24, 3) and np.isfinite(image).all() and image.max() > 0
    png = _read(out.with_suffix(".png"))
    assert png.shape == (16, 24, 3) and 0 <= png.min() and png.max() <= 1


def test_render_ground_truth_with_convergence_report(tmp_path, capsys):
    out = tmp_path / "gt.exr"
    assert (
        _run(
            "--scene",
            "girl",
            "--ground-truth",
            "synthetic:sky:64",
            "--out",
            str(out),
            "--width",
            "20",
            "--height",
            "20",
            "--convergence",
            "--cache-dir",
            str(tmp_path / "cache"),
        )
        == 0
    )
    report = capsys.readouterr().out
    assert "GT resolution" in report and "64x32" in report and "128x64" in report
    image = _read(out)
    assert image.shape == (20, 20, 3) and float(image.mean()) > 0
    # The default GT resolution is the whole 128x64 map here: the cache now holds that entry.
    assert any((tmp_path / "cache").glob("girl-*.npz"))


@pytest.mark.parametrize(
    "argv,match",
    [
        (["--scene", "teapot", "--ground-truth", "synthetic:sky:16"], "unknown scene"),
        (["--scene", "ball", "--ground-truth", "synthetic:sky:16", "--gt-resolution", "64x32"], "divide"),
        (["--scene", "ball", "--ground-truth", "synthetic:sky:16", "--gt-resolution", "big"], "WIDTHxHEIGHT"),
        (["--scene", "ball", "--lights", "missing.json"], "no such lights file"),
    ],
)
def test_bad_arguments_raise_envstrata_errors(tmp_path, argv, match):
    with pytest.raises(EnvstrataError, match=match):
        _run(*argv, "--out", str(tmp_path / "x.exr"), "--width", "8", "--height", "8")
