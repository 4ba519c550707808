"""Median cut (Debevec 2006): cuts at half energy, one light per rectangle at its energy centroid."""

import math

import pytest
import torch

from pipeline.core.envmap import EnvMapBatch, directions, row_solid_angles, total_power
from pipeline.core.synthetic import sky_with_sun
from pipeline.samplers import sample
from pipeline.samplers.median_cut import median_cut_regions


def test_one_bright_pixel_gets_a_light_on_it():
    x = torch.full((3, 32, 64), 1e-3)
    x[:, 9, 41] = 1e5
    lights = sample(x, 16, method="median_cut")[0]
    target = directions(32, 64, dtype=torch.float64)[9, 41]
    angles = torch.acos((lights.directions @ target).clamp(-1, 1))
    k = int(torch.argmin(angles))
    assert float(angles[k]) < 1e-3  # well inside the pixel (~0.1 rad across)
    pixel_power = 1e5 * float(row_solid_angles(32, 64)[9])
    assert float(lights.power[k, 0]) >= pixel_power


@pytest.mark.parametrize("n", [2, 4, 8])
def test_constant_map_regions_have_equal_power_when_cuts_are_exact(n):
    # H = 96: the equal-solid-angle cuts of the first three levels (φ = π, the equator,
    # θ = 60°) all fall on pixel boundaries, so the halves are exactly equal.
    x = torch.ones(3, 96, 192)
    lights = sample(x, n, method="median_cut")[0]
    p = lights.power[:, 0]
    assert torch.allclose(p, torch.full_like(p, 4 * math.pi / n), rtol=1e-6, atol=0)


def test_constant_map_regions_are_close_to_equal_solid_angle():
    h = 64
    lights = sample(torch.ones(3, h, 2 * h), 64, method="median_cut")[0]
    area = lights.power[:, 0]  # radiance 1: power = solid angle
    # Cuts sit on pixel boundaries: each region can be off by about one row/column of
    # its own size, here a few percent.
    assert float(area.max() / area.min()) < 1.25
    assert math.isclose(float(area.sum()), 4 * math.pi, rel_tol=1e-12)


def test_regions_tile_the_map_and_n_need_not_be_a_power_of_two():
    energy = torch.rand(16, 32, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    regions = median_cut_regions(energy, 11)
    cover = torch.zeros(16, 32, dtype=torch.int64)
    for r0, r1, c0, c1 in regions:
        cover[r0:r1, c0:c1] += 1
    assert len(regions) == 11 and bool((cover == 1).all())


def test_highest_energy_region_is_cut_next():
    # Column 0 holds 800 of 920 units: the first cut isolates it (closest to half), and
    # with n = 3 the second cut must split column 0 again, not the dim rest.
    energy = torch.ones(8, 16, dtype=torch.float64)
    energy[:, 0] = 100.0
    regions = median_cut_regions(energy, 3)
    assert (0, 8, 1, 16) in regions
    assert sorted(r for r in regions if r[3] == 1) == [(0, 4, 0, 1), (4, 8, 0, 1)]


def test_power_conserved_and_exact_count_on_a_sky():
    x = sky_with_sun(32)
    for n in (1, 3, 80, 300, 2048):
        lights = sample(EnvMapBatch(x), n, method="median_cut")[0]
        assert len(lights) == n
        assert torch.allclose(lights.total_power(), total_power(x), rtol=1e-9, atol=0)
