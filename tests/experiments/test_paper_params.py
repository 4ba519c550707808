"""``envstrata paper --param``: the sampler parameters reach every experiment that runs the method, and the
renderer-free ones (the ablation) sample with them; recorded in each run.json."""

from __future__ import annotations

import json

import pytest
import torch

from pipeline.core.errors import EnvstrataError
from pipeline.core.synthetic import sky_with_sun
from pipeline.experiments.paper import ABLATIONS, PaperConfig, experiments
from pipeline.experiments.paper_direct import run_ablation
from pipeline.experiments.spec import Frame
from pipeline.metrics import lighting_error
from pipeline.samplers import sample


def test_every_experiment_gets_the_params_of_the_methods_it_runs():
    config = PaperConfig.for_mode(quick=True)
    config.sampler_params = {"tmms": {"h_r": 0.1}, "tmms_temporal": {"h_r": 0.1, "hysteresis": 0.5}}
    x = sky_with_sun(8)
    maps = {key: [("sky", x)] for key in ("seven", "all", "views")}
    runs = experiments(config, maps, [Frame("f", lambda: x)])
    for run in runs:
        wanted = {m: p for m, p in config.sampler_params.items() if m in run.settings.methods}
        assert run.settings.sampler_params == wanted, run.name
    assert [r.name for r in runs if "tmms_temporal" in r.settings.sampler_params] == ["sequence"]
    assert all("tmms" in r.settings.sampler_params for r in runs)


def test_the_ablation_changes_tmms_with_the_params_given(tmp_path):
    x = sky_with_sun(16)
    variants = {key: ABLATIONS[key] for key in ("tmms", "placement=centre")}
    rows = run_ablation(tmp_path / "ablation", [("sky", x)], variants, 12, 0, torch.device("cpu"), {"h_r": 0.05})
    for row, params in zip(rows, variants.values()):
        error = lighting_error(sample(x, 12, method="tmms", h_r=0.05, **params)[0], x, lobes=(1, 20))
        assert float(row["lighting_diffuse"]) == float(f"{error[1]:.6g}"), row
    assert json.loads((tmp_path / "ablation" / "run.json").read_text())["tmms_params"] == {"h_r": 0.05}
    with pytest.raises(EnvstrataError, match="other settings \\(tmms_params\\)"):  # a resume with other params
        run_ablation(tmp_path / "ablation", [("sky", x)], variants, 12, 0, torch.device("cpu"), {"h_r": 0.1})
    # Without --param the run.json is as before (no key), so an older result folder resumes.
    run_ablation(tmp_path / "plain", [("sky", x)], variants, 12, 0, torch.device("cpu"))
    assert "tmms_params" not in json.loads((tmp_path / "plain" / "run.json").read_text())
