"""Eq. 4 against values worked out by hand on a map of known statistics, plus its edge cases."""

import pytest
import torch

from pipeline.core import hdr_io
from pipeline.core.synthetic import sky_with_sun, studio
from pipeline.core.tonemap import tone_map, tone_map_curve, tone_map_params
from tests.conftest import real_map_names, require_data


def _constructed(dtype=torch.float64) -> torch.Tensor:
    """(3, 4, 8): every channel holds 17 pixels of I = 1, 14 of I = 20 and one of I = 2903
    (I = x + 1e-6, as Eq. 4's definition offsets it), so its median is 1 and its mean
    (17 + 14·20 + 2903) / 32 = 100 exactly: μ = √(mean · median) = 10."""
    values = torch.tensor([1.0] * 17 + [20.0] * 14 + [2903.0], dtype=torch.float64) - 1e-6
    return values.reshape(4, 8).expand(3, 4, 8).to(dtype).clone()


def _analytic(rho: float) -> dict:
    """Eq. 4 by hand for :func:`_constructed`: log10 μ = 1, so z = −0.37 (5 − ρ) + 1.9 and
    Is = 10^(1 + z); I_M = 100 Is, m = 10^−1.2 Is; the output of I = 1 (the minimum, on the
    Weber–Fechner branch) normalises to 0, that of I = 2903 (the maximum, on the Naka–Rushton
    branch when 2903 > I_M) to 1, and that of I = 20 to
    η log10((20 + m)/(1 + m)) / (NR(2903) − η log10(1 + m) − s0), where
    s0 = NR(I_M) − η log10(I_M + m) and NR(I_M) = 100^n / (100^n + 1)."""
    import math

    n = 0.74
    i_s = 10 ** (1 + (-0.37 * (5 - rho) + 1.9))
    i_m, m = 100 * i_s, i_s * 10**-1.2
    assert 20 < i_m < 2903
    middle = []
    for eta in (100 / 1.85, 100 / 1.85, 100 / 8.7):
        s0 = 100**n / (100**n + 1) - eta * math.log10(i_m + m)
        low = eta * math.log10(1 + m) + s0
        high = 2903**n / (2903**n + i_s**n)
        middle.append(eta * math.log10((20 + m) / (1 + m)) / (high - low))
    return {"Is": i_s, "middle": middle}


@pytest.mark.parametrize("rho", [-2.0, 0.0])
def test_matches_eq_4_by_hand_on_a_constructed_map(rho):
    x = _constructed()
    params = tone_map_params(x[None], rho=rho)
    want = _analytic(rho)
    assert torch.allclose(params.mu, torch.full((1, 3), 10.0, dtype=torch.float64), rtol=1e-9)
    assert torch.allclose(params.semisaturation, torch.full((1, 3), want["Is"], dtype=torch.float64), rtol=1e-9)
    y = tone_map(x, rho=rho).double()
    flat = y.reshape(3, -1)
    assert (flat[:, :17].abs() < 1e-6).all() and ((flat[:, 31] - 1).abs() < 1e-6).all()
    for c in range(3):
        assert abs(float(flat[c, 17]) - want["middle"][c]) < 1e-6, (c, float(flat[c, 17]), want["middle"][c])


def test_real_maps_keep_each_channels_order_and_span_zero_to_one():
    require_data()
    from pipeline.core import data

    for name in real_map_names():
        x = hdr_io.load(data.resolve(name))
        if x.shape[1] > 128:
            x = x[:, ::4, ::4].contiguous()  # keep the test fast; the formula is pointwise + global stats
        y = tone_map(x).double().reshape(3, -1)
        for c in range(3):
            order = torch.argsort(x[c].reshape(-1).double(), stable=True)
            assert (torch.diff(y[c][order]) >= -1e-12).all(), name  # a monotone map of the radiance
            assert abs(float(y[c].min())) < 1e-12 and abs(float(y[c].max()) - 1) < 1e-12, name


def test_curve_is_continuous_at_the_knee_and_monotonic():
    x = sky_with_sun(16)[None]
    params = tone_map_params(x)
    i_m = params.knee[0]  # (3,)
    ramp = torch.logspace(-8, 8, 20001, dtype=torch.float64)
    probe = ramp.expand(3, -1).reshape(1, 3, 1, -1)
    y = tone_map_curve(probe, params)[0, :, 0]
    assert (torch.diff(y, dim=-1) >= 0).all()
    for c in range(3):
        eps = 1e-9 * float(i_m[c])
        below = torch.tensor([float(i_m[c]) - 1e-6 - eps], dtype=torch.float64)  # I = x + 1e-6 inside the curve
        above = torch.tensor([float(i_m[c]) - 1e-6 + eps], dtype=torch.float64)
        pts = torch.zeros(1, 3, 1, 2, dtype=torch.float64)
        pts[0, c, 0, 0], pts[0, c, 0, 1] = below, above
        vals = tone_map_curve(pts, params)[0, c, 0]
        assert abs(float(vals[1] - vals[0])) < 1e-6


@pytest.mark.parametrize(
    "make",
    [
        lambda: torch.zeros(3, 16, 32),  # all black
        lambda: torch.full((3, 16, 32), 4.0),  # constant
        lambda: torch.zeros(3, 16, 32).index_put_(
            (torch.tensor([1]), torch.tensor([3]), torch.tensor([7])), torch.tensor(1e4)
        ),
        lambda: torch.full((3, 16, 32), 1e30),
        lambda: sky_with_sun(16) * 1e30 / 5e4,
        lambda: sky_with_sun(16).half(),
        lambda: torch.full((3, 16, 32), 65504.0, dtype=torch.float16),
    ],
    ids=["black", "constant", "hot-pixel", "1e30-constant", "1e30-sun", "float16", "float16-max"],
)
def test_edge_cases_stay_finite_and_in_range(make):
    x = make()
    y = tone_map(x)
    assert y.dtype == torch.float32 and y.shape == x.shape
    assert torch.isfinite(y).all()
    assert y.min() >= 0 and y.max() <= 1


def test_constant_channel_maps_to_zero():
    assert torch.equal(tone_map(torch.full((3, 8, 16), 7.0)), torch.zeros(3, 8, 16))


def test_single_hot_pixel_is_the_brightest():
    x = torch.full((3, 16, 32), 0.1)
    x[:, 4, 9] = 1e5
    y = tone_map(x)
    assert torch.equal(y[:, 4, 9], torch.ones(3)) and float(y.sum()) == pytest.approx(3.0)


def test_batches_are_mapped_frame_by_frame():
    a, b = sky_with_sun(16), studio(16)
    batch = tone_map(torch.stack([a, b]))
    assert torch.equal(batch[0], tone_map(a)) and torch.equal(batch[1], tone_map(b))


def test_luminance_semisaturation_shares_one_is_across_channels():
    params = tone_map_params(sky_with_sun(16)[None], semisaturation="luminance")
    assert torch.allclose(params.semisaturation[0], params.semisaturation[0, :1].expand(3))
