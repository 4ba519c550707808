"""``--param [METHOD.]KEY=VALUE``: a sampler's parameters from the command line, the same lights as the
library call with those parameters, recorded in run.json (a resume with other ones is refused)."""

from __future__ import annotations

import json

import pytest
import torch

from cli.common import parse_params
from cli.main import main
from pipeline.core.errors import EnvstrataError
from pipeline.core.lights import read_lights
from pipeline.core.synthetic import flame_frame, sky_with_sun
from pipeline.samplers import sample
from tests.conftest import run_cli


def _same(a, b) -> bool:
    return torch.equal(a.directions, b.directions) and torch.equal(a.power, b.power)


def test_the_rule_method_key_for_one_method_key_for_every_method_run_that_has_it():
    methods = ["tmms", "tmms_temporal", "median_cut"]
    assert parse_params(["h_r=0.1"], methods) == {"tmms": {"h_r": 0.1}, "tmms_temporal": {"h_r": 0.1}}
    # METHOD.KEY wins over KEY whatever their order; a later one wins over an earlier one.
    both = parse_params(["tmms.h_r=0.3", "h_r=0.1", "tmms_temporal.cache=no", "tmms_temporal.cache=yes"], methods)
    assert both == {"tmms": {"h_r": 0.3}, "tmms_temporal": {"h_r": 0.1, "cache": True}}
    assert parse_params(["lightcuts.levels=none", "grid=1"], ["lightcuts", "tmms"]) == {
        "lightcuts": {"levels": None},
        "tmms": {"grid": 1},
    }
    assert parse_params([], methods) == {}


@pytest.mark.parametrize(
    "assignment, says",
    [
        ("h_r", "use METHOD.KEY=VALUE"),
        ("nope=1", "none of the methods run (tmms, median_cut) has a parameter nope"),
        ("median_cut.h_r=1", "median_cut: unknown parameter 'h_r'"),
        ("hsw.seed=1", "hsw is not among the methods run"),
        ("nosuch.h_r=1", "unknown method 'nosuch'"),
        ("tmms.h_r=abc", "tmms parameter h_r must be a number, got 'abc'"),
        ("tmms.h_r=-1", "tmms parameter h_r must be a positive number"),
        ("tmms.grid=1.5", "tmms parameter grid must be an integer"),
        ("tmms.placement=middle", "placement must be 'centre' or 'energy'"),
        ("tmms.cache=maybe", "cache must be true or false"),
    ],
)
def test_a_bad_assignment_is_one_clear_error(assignment, says):
    with pytest.raises(EnvstrataError) as caught:
        parse_params([assignment], ["tmms", "median_cut"])
    assert says in str(caught.value)


def test_sample_param_and_the_h_r_alias_give_the_library_lights(tmp_path):
    out = tmp_path / "l.json"
    done = run_cli(
        "sample", "synthetic:sky:16", "-n", "8", "--param", "placement=centre", "--h-r", "0.1", "--out", str(out)
    )
    assert done.returncode == 0, done.stderr
    x = sky_with_sun(16)
    wanted = sample(x, 8, method="tmms", placement="centre", h_r=0.1)[0]
    assert _same(read_lights(out), wanted)
    assert not _same(wanted, sample(x, 8, method="tmms")[0])  # the parameters change the lights


def test_sequence_records_the_params_and_refuses_a_resume_with_others(tmp_path, capsys):
    out = tmp_path / "o"
    args = ["synthetic:flame:8", "--frames", "1", "--scene", "ball", "-n", "4", "--width", "8", "--height", "8"]
    args += ["--methods", "tmms,median_cut", "--no-jod", "--no-progress", "--out", str(out)]
    done = run_cli("sequence", *args, "--param", "tmms.placement=centre")
    assert done.returncode == 0, done.stderr
    assert json.loads((out / "run.json").read_text())["sampler_params"] == {"tmms": {"placement": "centre"}}
    wanted = sample(flame_frame(8, 0.0), 4, method="tmms", placement="centre")[0]
    assert _same(read_lights(out / "lights" / "tmms" / "flame_0000.json"), wanted)
    before = sorted(p.relative_to(out) for p in out.rglob("*"))
    assert main(["sequence", *args, "--param", "tmms.placement=energy"]) == 2
    assert "other settings (sampler_params)" in capsys.readouterr().err
    assert sorted(p.relative_to(out) for p in out.rglob("*")) == before
