"""pipeline/core/envmap.py against analytic values and brute force."""

import math

import numpy as np
import pytest
import torch

from pipeline.core import envmap
from pipeline.core.synthetic import sky_with_sun, studio


@pytest.mark.parametrize("h", [1, 2, 7, 64, 512])
def test_solid_angles_sum_to_four_pi(h):
    total = float(envmap.solid_angles(h, 2 * h).sum())
    assert abs(total - 4 * math.pi) < 1e-6 * 4 * math.pi


def test_solid_angle_matches_numerical_integral_of_sin_theta():
    h, w = 16, 32
    omega = envmap.row_solid_angles(h, w).numpy()
    for i in range(h):
        t = np.linspace(math.pi * i / h, math.pi * (i + 1) / h, 2001)
        integral = np.trapezoid(np.sin(t), t) * 2 * math.pi / w
        assert omega[i] == pytest.approx(integral, rel=1e-6)


def test_directions_follow_the_convention():
    h, w = 4, 8
    d = envmap.directions(h, w, dtype=torch.float64)
    i, j = 1, 3
    theta, phi = math.pi * (i + 0.5) / h, 2 * math.pi * (j + 0.5) / w
    expected = [math.sin(theta) * math.sin(phi), math.cos(theta), -math.sin(theta) * math.cos(phi)]
    assert torch.allclose(d[i, j], torch.tensor(expected, dtype=torch.float64), atol=1e-12)
    assert torch.allclose(d.norm(dim=-1), torch.ones(h, w, dtype=torch.float64), atol=1e-12)
    assert d[0, :, 1].min() > 0.9  # row 0 at the zenith (+Y)


def test_directions_to_pixels_inverts_pixel_centres():
    h, w = 32, 64
    rows, cols = envmap.directions_to_pixels(envmap.directions(h, w, dtype=torch.float64), h, w)
    assert torch.equal(rows, torch.arange(h)[:, None].expand(h, w))
    assert torch.equal(cols, torch.arange(w)[None, :].expand(h, w))


def test_luminance_uses_rec709_weights():
    x = torch.zeros(3, 1, 2)
    x[0, 0, 0], x[1, 0, 1] = 1.0, 1.0
    lum = envmap.luminance(x)
    assert lum[0, 0] == pytest.approx(0.2126) and lum[0, 1] == pytest.approx(0.7152)


def test_total_power_matches_brute_force_sum():
    x = studio(16, seed=3).double()
    omega = envmap.solid_angles(16, 32)
    expected = torch.stack([(x[c] * omega).sum() for c in range(3)])
    assert torch.allclose(envmap.total_power(x), expected, rtol=1e-12)
    assert envmap.total_power(x[None]).shape == (1, 3)
    assert envmap.total_power(x).dtype == torch.float64


def test_constant_map_power_is_radiance_times_four_pi():
    x = torch.full((3, 32, 64), 2.5)
    assert torch.allclose(envmap.total_power(x), torch.full((3,), 2.5 * 4 * math.pi, dtype=torch.float64), rtol=1e-9)


def test_rotation_by_360_and_by_minus_theta_after_theta_is_identity():
    x = sky_with_sun(32)
    assert torch.equal(envmap.rotate(x, 360.0), x)
    whole = envmap.rotate(envmap.rotate(x, 45.0), -45.0)  # 45° = 8 pixels at W = 64: exact roll
    assert torch.equal(whole, x)
    frac = envmap.rotate(envmap.rotate(x, 10.0), -10.0)
    # A fractional rotation blends neighbours, so −θ∘θ is a low-pass filter: the same map
    # up to blur, and exactly the same power.
    assert torch.allclose(envmap.total_power(frac), envmap.total_power(x), rtol=1e-6)


def test_rotation_preserves_power_for_any_angle():
    x = studio(32, seed=1)
    p0 = envmap.total_power(x)
    for degrees in (0.3, 17.0, 90.0, 181.7, -33.3):
        assert torch.allclose(envmap.total_power(envmap.rotate(x, degrees)), p0, rtol=1e-6)


def test_rotation_moves_content_by_the_rotation_matrix():
    h, w = 32, 64
    x = torch.zeros(3, h, w)
    x[:, 10, 5] = 1.0
    d = envmap.directions(h, w, dtype=torch.float64)[10, 5]
    for degrees in (45.0, 90.0, -135.0):
        y = envmap.rotate(x, degrees)
        row, col = divmod(int(torch.argmax(y[0])), w)
        moved = envmap.rotation_matrix_y(degrees) @ d
        assert torch.allclose(envmap.directions(h, w, dtype=torch.float64)[row, col], moved, atol=1e-9)


def test_whole_pixel_rotation_is_exact_roll():
    x = sky_with_sun(16)
    assert torch.equal(envmap.rotate(x, 360.0 / 32 * 3), torch.roll(x, -3, dims=-1))
    assert envmap.degrees_for_roll(envmap.roll_pixels_for_degrees(22.5, 32), 32) == pytest.approx(22.5)


@pytest.mark.parametrize("factor", [1, 2, 4, 8])
def test_downsample_preserves_power(factor):
    x = sky_with_sun(64)
    y = envmap.downsample(x, factor)
    assert y.shape == (3, 64 // factor, 128 // factor)
    assert torch.allclose(envmap.total_power(y), envmap.total_power(x), rtol=1e-6)


def test_downsample_of_constant_map_is_constant():
    y = envmap.downsample(torch.full((2, 3, 16, 32), 3.0), 4)
    assert torch.allclose(y, torch.full_like(y, 3.0), rtol=1e-6)


def test_probe_to_equirect_puts_probe_centre_at_plus_z_and_edge_behind():
    s = 65
    probe = torch.zeros(3, s, s)
    yy, xx = torch.meshgrid(torch.linspace(-1, 1, s), torch.linspace(-1, 1, s), indexing="ij")
    r = torch.sqrt(xx**2 + yy**2)
    probe[:, r < 0.1] = 1.0  # a spot at the centre of the probe: direction +Z
    eq = envmap.probe_to_equirect(probe, 32)
    row, col = divmod(int(torch.argmax(eq[0])), 64)
    d = envmap.directions(32, 64, dtype=torch.float64)[row, col]
    assert d[2] > 0.95
    # Up in the probe image is up in the world.
    probe2 = torch.zeros(3, s, s)
    probe2[:, ((yy + 0.5).abs() < 0.05) & (xx.abs() < 0.05)] = 1.0  # above the centre (small row index)
    eq2 = envmap.probe_to_equirect(probe2, 32)
    row2, col2 = divmod(int(torch.argmax(eq2[0])), 64)
    assert envmap.directions(32, 64, dtype=torch.float64)[row2, col2][1] > 0.5
    # The probe's rim (r → 1) is the direction straight behind: −Z.
    probe3 = torch.zeros(3, s, s)
    probe3[:, (r > 0.93) & (r < 1.0)] = 1.0
    eq3 = envmap.probe_to_equirect(probe3, 32)
    behind = envmap.directions(32, 64, dtype=torch.float64)[..., 2] < -0.98
    assert eq3[0][behind].min() > 0.5


def test_batch_type_validates_and_exposes_geometry():
    batch = envmap.EnvMapBatch([sky_with_sun(8), studio(8)])
    assert len(batch) == 2 and batch.height == 8 and batch.width == 16
    assert batch.radiance.dtype == torch.float32
    assert batch.total_power().shape == (2, 3)
    with pytest.raises(envmap.EnvstrataError, match="2:1"):
        envmap.EnvMapBatch(torch.zeros(1, 3, 8, 8))
    with pytest.raises(envmap.EnvstrataError, match="share a size"):
        envmap.EnvMapBatch([sky_with_sun(8), sky_with_sun(4)])


def test_downsample_factor_is_the_one_integer_factor_or_a_clear_error():
    from pipeline.core.envmap import downsample_factor
    from pipeline.core.errors import EnvstrataError

    assert downsample_factor(1024, 512, (256, 128)) == 4
    assert downsample_factor(64, 32, (64, 32)) == 1
    for bad in [(300, 150), (256, 256), (0, 0), (2048, 1024)]:
        with pytest.raises(EnvstrataError, match=f"ground-truth resolution {bad[0]}x{bad[1]} is not the 1024x512"):
            downsample_factor(1024, 512, bad)
    with pytest.raises(EnvstrataError, match="must be \\(W, H\\)"):
        downsample_factor(1024, 512, "256x128")
