"""Monte Carlo importance sampling: pdf ∝ luminance × Δω, power L/(N pdf), unbiased."""

import math

import pytest
import torch
from scipy import stats

from pipeline.core.envmap import directions_to_pixels, total_power, weighted_luminance
from pipeline.samplers import sample
from pipeline.samplers._points import frame_generator
from pipeline.samplers.hsw import hsw_lights
from pipeline.samplers.mcis import mcis_lights


def _draw(method, x, n, seed):
    """Lights from the method's core function (no n ≤ pixels cap, for statistics)."""
    if method == "mcis":
        return mcis_lights(x, n, frame_generator(seed, x, "mcis"))
    return hsw_lights(x, n, seed)


def _coloured_map(h=16, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.rand(3, h, 2 * h, generator=g) ** 3 * 10


@pytest.mark.parametrize("method", ["mcis", "hsw"])
def test_samples_follow_the_weighted_luminance(method):
    x = _coloured_map(8)
    n = 40000
    lights = _draw(method, x, n, 3)
    rows, cols = directions_to_pixels(lights.directions, 8, 16)
    counts = torch.bincount(rows * 16 + cols, minlength=128).double()
    expected = weighted_luminance(x).reshape(-1)
    expected = expected / expected.sum() * n
    # Chi-square against the target pdf; hsw is stratified (less spread than i.i.d.),
    # so it passes more easily still.
    p = stats.chisquare(counts.numpy(), expected.numpy()).pvalue
    assert p > 1e-4


@pytest.mark.parametrize("method", ["mcis", "hsw"])
def test_total_power_converges_as_n_grows(method):
    """Red-channel total over 24 seeds: unbiased (mean within 4 standard errors of the truth)
    and spread shrinking at least 4x from N = 16 to N = 1024 (1/sqrt(N) predicts 8x)."""
    x = _coloured_map(16)
    truth = float(total_power(x)[0])
    spread = {}
    for n in (16, 1024):
        rel = torch.tensor([float(_draw(method, x, n, s).total_power()[0]) / truth - 1 for s in range(24)])
        se = float(rel.std()) / math.sqrt(len(rel))
        assert abs(float(rel.mean())) < 4 * se + 1e-12
        spread[n] = float(rel.std())
    assert spread[1024] < spread[16] / 4
    assert spread[1024] < 0.05


@pytest.mark.parametrize("method", ["mcis", "hsw"])
def test_every_light_carries_an_equal_share_of_luminance(method):
    # pdf ∝ luminance, so each estimate's luminance is Σ(Y Δω)/N exactly.
    x = _coloured_map(16)
    lights = sample(x, 50, method=method, seed=1)[0]
    lum = lights.power @ torch.tensor([0.2126, 0.7152, 0.0722], dtype=torch.float64)
    assert torch.allclose(lum, torch.full_like(lum, float(weighted_luminance(x).sum()) / 50), rtol=1e-9)


@pytest.mark.parametrize("method", ["mcis", "hsw"])
def test_same_seed_same_lights_other_seed_other_lights(method):
    x = _coloured_map(16)
    a = sample(x, 30, method=method, seed=5)[0]
    b = sample(x, 30, method=method, seed=5)[0]
    c = sample(x, 30, method=method, seed=6)[0]
    assert torch.equal(a.directions, b.directions) and torch.equal(a.power, b.power)
    assert not torch.equal(a.directions, c.directions)


@pytest.mark.parametrize("method", ["mcis", "hsw"])
def test_black_map_gives_zero_power_not_nan(method):
    lights = sample(torch.zeros(3, 8, 16), 10, method=method)[0]
    assert len(lights) == 10 and bool(torch.isfinite(lights.directions).all())
    assert float(lights.power.abs().sum()) == 0.0


@pytest.mark.parametrize("method", ["mcis", "hsw", "lightcuts"])
def test_a_frame_draws_the_same_lights_wherever_it_sits_in_a_batch(method):
    """Seeded by (seed, frame content, method), not by the batch position: a resumed or
    re-batched run draws what an unbroken one drew (issue 24)."""
    x, y = _coloured_map(16, 0), _coloured_map(16, 1)
    alone = sample(x, 20, method=method, seed=0)[0]
    batched = sample(torch.stack([y, x]), 20, method=method, seed=0)
    assert torch.equal(batched[1].directions, alone.directions) and torch.equal(batched[1].power, alone.power)
    assert not torch.equal(sample(x, 20, method=method, seed=1)[0].directions, alone.directions)
