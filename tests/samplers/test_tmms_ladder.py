"""samplers.ladder: tmms's lights for many N from one run of its N-independent work, bit-identical to sample."""

from __future__ import annotations

import pytest
import torch

from pipeline.core.synthetic import sky_with_sun, studio
from pipeline.numerics import strata
from pipeline.samplers import ladder, sample
from pipeline.samplers import tmms as tmms_module


def _same(a, b) -> bool:
    return all(torch.equal(getattr(a, k), getattr(b, k)) for k in ("directions", "power", "labels", "sharpness"))


@pytest.mark.parametrize("which", ["sky", "studio", "received"])
def test_every_n_is_the_lights_of_sample(which):
    x = studio(32) if which == "studio" else sky_with_sun(32, sun_elevation=30.0)
    v = None
    if which == "received":
        v = torch.ones(x.shape[-2:], dtype=torch.float64)
        v[22:] = 0  # lower rows not received
    at = ladder(x, receptance=v)
    r = tmms_module.MergeLadder(x if v is None else x * (v > 0)).count
    # below, at and above Algorithm 1's count R, the large N first (the splits are then replayed)
    for n in (150, 1, 2, r - 1, r, r + 1, r + 9, 40):
        got, want = at(n), sample(x, n, receptance=v)[0]
        assert len(got) == n and _same(got, want)
        if v is not None:
            assert torch.equal(got.power_dropped, want.power_dropped) and got.power_dropped.sum() > 0


def test_the_n_independent_work_runs_once(monkeypatch):
    calls = {"segment": 0, "adaptive_split": 0}
    for module, name in ((tmms_module, "segment"), (strata, "adaptive_split")):
        real = getattr(module, name)

        def counted(*args, _real=real, _name=name, **kwargs):
            calls[_name] += 1
            return _real(*args, **kwargs)

        monkeypatch.setattr(module, name, counted)
    at = ladder(sky_with_sun(32), cache=False)
    for n in (3, 30, 12, 60):
        at(n)
    assert calls == {"segment": 1, "adaptive_split": 1}
