"""The ground_truth sampler: every pixel (of an optionally downsampled map) a light."""

import pytest
import torch

from pipeline.core.envmap import total_power
from pipeline.core.errors import EnvstrataError
from pipeline.core.synthetic import sky_with_sun
from pipeline.samplers import sample


def test_every_pixel_is_a_light_with_its_own_power():
    x = sky_with_sun(16)
    lights = sample(x, 1, method="ground_truth")[0]
    assert len(lights) == 16 * 32
    omega = (
        torch.cos(torch.arange(16, dtype=torch.float64) * torch.pi / 16)
        - torch.cos(torch.arange(1, 17, dtype=torch.float64) * torch.pi / 16)
    ) * (2 * torch.pi / 32)
    expected = (x.double() * omega[:, None]).reshape(3, -1).T
    assert torch.allclose(lights.power, expected, rtol=1e-12)


def test_resolution_downsamples_preserving_power():
    x = sky_with_sun(32)
    lights = sample(x, 1, method="ground_truth", resolution=(16, 8))[0]
    assert len(lights) == 128 and lights.params["resolution"] == [16, 8]
    assert torch.allclose(lights.total_power(), total_power(x), rtol=1e-6)


def test_downsampled_ground_truth_conserves_power_to_1e_9():
    """The README's promise for every stratifying sampler; the sum is checked against the map's
    power computed here in float64 from the definition (radiance × exact pixel solid angle)."""
    g = torch.Generator().manual_seed(5)
    x = torch.exp(3 * torch.randn(3, 128, 256, generator=g)).float()  # a wide dynamic range
    h, w = x.shape[1:]
    theta = torch.arange(h + 1, dtype=torch.float64) * torch.pi / h
    omega = (torch.cos(theta[:-1]) - torch.cos(theta[1:])) * (2 * torch.pi / w)
    reference = (x.double() * omega[:, None]).sum(dim=(1, 2))
    lights = sample(x, 2048, method="ground_truth", resolution=(64, 32))[0]
    error = float(((lights.total_power() - reference).abs() / reference).max())
    assert error < 1e-9, error


@pytest.mark.parametrize("resolution", [(20, 10), (16, 16), "big", (0, 0)])
def test_bad_resolution_is_a_clear_error(resolution):
    with pytest.raises(EnvstrataError, match="resolution"):
        sample(sky_with_sun(16), 1, method="ground_truth", resolution=resolution)
