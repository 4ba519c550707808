"""``envstrata sample --for-scene`` / ``--target-error`` and ``sequence --scene-aware``: results and refusals."""

from __future__ import annotations

import csv

import pytest
import torch

from cli.main import main
from pipeline.core.lights import LightSet
from pipeline.core.synthetic import sky_with_sun
from pipeline.experiments.scene_aware import sample_for_scene
from pipeline.experiments.target_error import sample_to_target
from pipeline.metrics import lighting_error
from pipeline.samplers import sample
from renderers.receptance import receptance

SIZE = ["--width", "24", "--height", "24"]


def test_sample_for_scene_matches_python(tmp_path, capsys):
    out = tmp_path / "l.json"
    assert (
        main(["sample", "synthetic:sky:32", "-n", "30", "--for-scene", "girl", "--view", "1", *SIZE, "--out", str(out)])
        == 0
    )
    assert "of the power where girl receives nothing" in capsys.readouterr().out
    x = sky_with_sun(32)
    want = sample_for_scene(x, 30, scene="girl", view=1, width=24, height=24)[0]
    assert torch.equal(want.directions, sample(x, 30, receptance=receptance("girl", 1, 24, 24, 32, 64))[0].directions)
    got = LightSet.from_json(out)
    assert torch.allclose(got.directions, want.directions) and torch.allclose(got.power_dropped, want.power_dropped)
    assert got.power_dropped.sum() > 0


def test_sample_target_error(tmp_path, capsys):
    out = tmp_path / "t.json"
    assert (
        main(["sample", "synthetic:sky:32", "--target-error", "0.02", "--method", "median_cut", "--out", str(out)]) == 0
    )
    assert "<= 0.02 (lobe 1)" in capsys.readouterr().out
    assert len(LightSet.from_json(out)) == sample_to_target(sky_with_sun(32), 0.02, "median_cut").n


@pytest.mark.parametrize(
    "args,words",
    [
        (["-n", "4", "--for-scene", "nowhere"], "unknown scene 'nowhere'"),
        (["-n", "4", "--for-scene", "girl", "--view", "-3"], "--view must be 0"),
        (["-n", "4", "--view", "2"], "--view goes with --for-scene"),
        (["--target-error", "0"], "positive number"),
        (["--target-error", "nan"], "positive number"),
        (["--target-error", "1e-9", "--max-n", "4"], "not reached within --max-n 4: best error"),
        (["--target-error", "0.01", "--method", "ground_truth"], "cannot honour a target"),
        (["-n", "4", "--target-error", "0.1"], "either -n N or --target-error E"),
        (["-n", "4", "--max-n", "9"], "go with --target-error"),
    ],
)
def test_refusals_write_nothing(tmp_path, capsys, args, words):
    out = tmp_path / "bad.json"
    assert main(["sample", "synthetic:sky:16", *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("envstrata: error:") and words in err[0]
    assert not out.exists()


def test_sequence_scene_aware(tmp_path, capsys):
    common = ["sequence", "synthetic:sky:16", "--scene", "girl", "-n", "12", "--methods", "tmms,median_cut"]
    common += [*SIZE, "--gt-resolution", "32x16", "--no-jod", "--no-progress"]
    assert main([*common, "--out", str(tmp_path / "blind")]) == 0
    assert main([*common, "--scene-aware", "--out", str(tmp_path / "aware")]) == 0
    capsys.readouterr()
    rows = {}
    for kind in ("blind", "aware"):
        with open(tmp_path / kind / "metrics.csv", newline="") as fh:
            rows[kind] = list(csv.DictReader(fh))
    assert "power_dropped" not in rows["blind"][0]
    assert all(float(r["power_dropped"]) > 0 for r in rows["aware"])
    assert [r["rel_rmse"] for r in rows["aware"]] != [r["rel_rmse"] for r in rows["blind"]]
    # A rerun of the scene-blind folder with --scene-aware is another run: refused.
    assert main([*common, "--scene-aware", "--out", str(tmp_path / "blind")]) == 2
    assert "scene_aware" in capsys.readouterr().err


def test_bench_scene_aware_lighting_error_leaves_blocked_directions_out(tmp_path, capsys):
    out = tmp_path / "bench"
    args = [
        "bench",
        "synthetic:sky:16",
        "-n",
        "12",
        "--methods",
        "median_cut",
        "--scene",
        "girl",
        "--width",
        "12",
        "--height",
        "12",
    ]
    assert (
        main(
            [
                *args,
                "--gt-resolution",
                "32x16",
                "--no-jod",
                "--no-progress",
                "--scene-aware",
                "--cache-dir",
                str(tmp_path / "gt"),
                "--out",
                str(out),
            ]
        )
        == 0
    )
    capsys.readouterr()
    with open(out / "metrics.csv", newline="") as fh:
        row = next(csv.DictReader(fh))
    lights = LightSet.from_json(out / "lights" / "median_cut" / f"{row['frame']}.json")
    x = sky_with_sun(16)
    seen = x * (receptance("girl", 0, 12, 12, 16, 32) > 0)
    assert float(row["lighting_diffuse"]) == pytest.approx(lighting_error(lights, seen, lobes=(1,))[1], rel=1e-5)
    assert float(row["lighting_diffuse"]) != pytest.approx(lighting_error(lights, x, lobes=(1,))[1], rel=1e-3)
