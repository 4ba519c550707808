"""Eq. 4 against an independent float64 numpy evaluation, plus its edge cases."""

import numpy as np
import pytest
import torch

from pipeline.core import hdr_io
from pipeline.core.synthetic import sky_with_sun, studio
from pipeline.core.tonemap import tone_map, tone_map_curve, tone_map_params
from tests.conftest import real_map_names, require_data


def reference_tone_map(image: np.ndarray, rho: float = -2.0) -> np.ndarray:
    """Eq. 4 written from the paper and Ferradans et al., channel by channel, in numpy."""
    out = np.empty(image.shape, dtype=np.float64)
    for c, eta in enumerate((100 / 1.85, 100 / 1.85, 100 / 8.7)):
        i = np.maximum(image[c].astype(np.float64), 0) + 1e-6
        mu = np.sqrt(np.mean(i) * np.median(i))
        z = -0.37 * (np.log10(mu) + 4 - rho) + 1.9
        i_s = mu * 10**z
        i_m = 100 * i_s
        m = i_s / 10**1.2
        n = 0.74
        s0 = i_m**n / (i_m**n + i_s**n) - eta * np.log10(i_m + m)
        y = np.where(i <= i_m, eta * np.log10(i + m) + s0, i**n / (i**n + i_s**n))
        span = y.max() - y.min()
        out[c] = (y - y.min()) / span if span > 0 else 0.0
    return out


def test_matches_numpy_reference_on_synthetic_maps():
    for x in (sky_with_sun(32), studio(32, seed=2)):
        ours = tone_map(x).double().numpy()
        assert np.abs(ours - reference_tone_map(x.numpy())).max() < 1e-6


def test_matches_numpy_reference_on_real_maps():
    require_data()
    from pipeline.core import data

    for name in real_map_names():
        x = hdr_io.load(data.resolve(name))
        if x.shape[1] > 128:
            x = x[:, ::4, ::4].contiguous()  # keep the test fast; the formula is pointwise + global stats
        err = np.abs(tone_map(x).double().numpy() - reference_tone_map(x.numpy())).max()
        assert err < 1e-6, name


def test_rho_changes_the_curve_as_in_the_reference():
    x = sky_with_sun(16)
    for rho in (-3.0, 0.0, 1.5):
        assert np.abs(tone_map(x, rho=rho).double().numpy() - reference_tone_map(x.numpy(), rho)).max() < 1e-6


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
