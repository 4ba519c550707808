"""Synthetic maps: seeded, resolution-independent, with the light sources they promise."""

import math

import torch

from pipeline.core import envmap
from pipeline.core.synthetic import flame_sequence, sky_with_sun, studio


def test_generators_are_deterministic_per_seed():
    assert torch.equal(sky_with_sun(16, seed=4), sky_with_sun(16, seed=4))
    assert not torch.equal(studio(16, seed=1), studio(16, seed=2))
    assert torch.equal(flame_sequence(3, 16, seed=5), flame_sequence(3, 16, seed=5))


def test_sun_power_is_resolution_independent_and_analytic():
    # Only the disc differs between radiance 0 and 1e5: its power is L · 2π(1 − cos r).
    r = math.radians(0.53 / 2)
    expected = 1e5 * 2 * math.pi * (1 - math.cos(r))
    for h in (16, 64, 256):
        with_sun = envmap.total_power(sky_with_sun(h, sun_radiance=1e5))
        without = envmap.total_power(sky_with_sun(h, sun_radiance=0.0))
        assert abs(float(with_sun[0] - without[0]) - expected) < 1e-4 * expected


def test_sun_is_at_the_requested_direction():
    x = sky_with_sun(128, sun_elevation=30.0, sun_azimuth=200.0)
    row, col = divmod(int(torch.argmax(envmap.luminance(x))), 256)
    theta, phi = envmap.pixel_angles(128, 256)
    assert abs(math.degrees(theta[row]) - 60.0) < 1.0 and abs(math.degrees(phi[col]) - 200.0) < 1.5


def test_studio_is_black_but_for_boxes_and_floor():
    x = studio(64, boxes=3, seed=0)
    lum = envmap.luminance(x)
    assert (lum == 0).float().mean() > 0.3 and lum.max() > 100


def test_flame_flickers_and_drifts():
    seq = flame_sequence(24, 64)
    assert seq.shape == (24, 3, 64, 128)
    powers = envmap.total_power(seq)[:, 0]
    assert float(powers.max() / powers.min()) > 1.3  # brightness flickers
    peaks = [int(torch.argmax(envmap.luminance(f))) % 128 for f in seq]
    assert peaks[0] != peaks[-1]  # the flame drifts in azimuth
