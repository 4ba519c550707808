"""``envstrata sequence --target-error``: every frame and method its own N, checked against a scan; resumes and refusals."""

from __future__ import annotations

import csv

import pytest

from cli.common import frame_sources
from cli.main import main
from pipeline.core.lights import LightSet
from pipeline.experiments.target_error import sample_to_target
from pipeline.metrics import lighting_error
from pipeline.samplers import sample

E = 0.05
ARGS = ["sequence", "synthetic:flame:16", "--frames", "2", "--methods", "median_cut,tmms_temporal"]
ARGS += ["--width", "16", "--height", "16", "--gt-resolution", "32x16", "--no-jod", "--no-progress"]


def test_each_frame_and_method_gets_the_fewest_lights_that_meet_the_target(tmp_path, capsys):
    out, cache = tmp_path / "run", ["--cache-dir", str(tmp_path / "gt")]
    assert main([*ARGS, *cache, "--target-error", str(E), "--out", str(out)]) == 0
    with open(out / "metrics.csv", newline="") as fh:
        rows = {(r["frame"], r["method"]): r for r in csv.DictReader(fh)}
    frames = [(f.name, f.load()) for f in frame_sources("synthetic:flame:16")[:2]]
    previous = None
    for name, x in frames:
        # median cut: a scan of every N from 1, independent of the search
        scan = next(n for n in range(1, 200) if lighting_error(sample(x, n, "median_cut")[0], x, lobes=(1,))[1] <= E)
        # tmms_temporal: its N chained on the previous frame's lights, whatever their count
        chained = sample_to_target(x, E, "tmms_temporal", previous=previous)
        previous = (x, chained.lights)
        for method, want in (("median_cut", scan), ("tmms_temporal", chained.n)):
            row = rows[(name, method)]
            lights = LightSet.from_json(out / "lights" / method / f"{name}.json")
            assert int(row["n"]) == len(lights) == want
            reached = float(row["target_reached"])
            assert reached <= E and reached == pytest.approx(lighting_error(lights, x, lobes=(1,))[1], rel=1e-5)
    assert len({rows[(name, "tmms_temporal")]["n"] for name, _ in frames}) == 2  # N changed between the frames
    capsys.readouterr()
    assert main([*ARGS, *cache, "--target-error", str(E), "--out", str(out)]) == 0  # the same target resumes
    assert main([*ARGS, *cache, "--target-error", "0.04", "--out", str(out)]) == 2  # another is another run
    assert "target_error" in capsys.readouterr().err
    assert main([*ARGS, *cache, "-n", "12", "--out", str(out)]) == 2


@pytest.mark.parametrize(
    "args,words",
    [
        (["--target-error", "0"], "positive number"),
        (["--target-error", "nan"], "positive number"),
        (["--target-error", "-1"], "positive number"),
        (["--target-error", "0.1", "-n", "8"], "either -n N or --target-error E"),
        (["--max-n", "8"], "go with --target-error"),
        (["--target-error", "0.1", "--lobe", "3"], "--lobe must be one of"),
        (["--target-error", "0.1", "--methods", "tmms,ground_truth"], "ground_truth cannot honour a target"),
    ],
)
def test_refusals_write_nothing(tmp_path, capsys, args, words):
    out = tmp_path / "bad"
    assert main([*ARGS, *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("envstrata: error:") and words in err[0]
    assert not out.exists()
