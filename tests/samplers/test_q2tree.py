"""Spherical Q²-tree on a HEALPix NESTED hierarchy."""

import math

import pytest
import torch
from scipy import stats

from pipeline.core.envmap import EnvMapBatch, directions, total_power
from pipeline.core.synthetic import sky_with_sun
from pipeline.samplers import sample
from pipeline.samplers._healpix import ang2pix_nest, pix2ang_nest


def test_healpix_matches_astropy_healpix():
    ahp = pytest.importorskip("astropy_healpix.healpy")
    g = torch.Generator().manual_seed(0)
    theta = torch.acos(torch.rand(5000, generator=g, dtype=torch.float64) * 2 - 1)
    phi = torch.rand(5000, generator=g, dtype=torch.float64) * 2 * math.pi
    for order in (0, 1, 4, 8):
        ref = ahp.ang2pix(1 << order, theta.numpy(), phi.numpy(), nest=True)
        assert (ang2pix_nest(order, theta, phi).numpy() == ref).all()


def test_cell_centres_map_back_to_their_cells():
    for order in range(4):
        p = torch.arange(12 * 4**order)
        assert torch.equal(ang2pix_nest(order, *pix2ang_nest(order, p)), p)


def test_cells_are_equal_area():
    # Uniform directions on the sphere fall equally often in every cell of a level.
    g = torch.Generator().manual_seed(1)
    m = 96000
    theta = torch.acos(torch.rand(m, generator=g, dtype=torch.float64) * 2 - 1)
    phi = torch.rand(m, generator=g, dtype=torch.float64) * 2 * math.pi
    counts = torch.bincount(ang2pix_nest(2, theta, phi), minlength=192).numpy()
    assert stats.chisquare(counts).pvalue > 1e-4


def test_nested_children_are_inside_their_parent():
    g = torch.Generator().manual_seed(2)
    theta = torch.acos(torch.rand(2000, generator=g, dtype=torch.float64) * 2 - 1)
    phi = torch.rand(2000, generator=g, dtype=torch.float64) * 2 * math.pi
    assert torch.equal(ang2pix_nest(5, theta, phi) >> 4, ang2pix_nest(3, theta, phi))


def test_leaves_of_one_level_are_equal_area_on_a_constant_map():
    # Constant radiance: every node has the same energy per area, so N = 48 = 12 + 3·12
    # refines all 12 base cells once: 48 level-1 leaves of solid angle 4π/48 each,
    # measured on the pixel grid (pixel-centre membership: ~1% quantisation).
    lights = sample(torch.ones(3, 128, 256), 48, method="q2tree")[0]
    assert set(lights.params["levels"]) == {1}
    assert torch.allclose(lights.power[:, 0], torch.full((48,), 4 * math.pi / 48, dtype=torch.float64), rtol=0.02)


def test_two_way_splits_hit_n_exactly():
    lights = sample(sky_with_sun(32), 14, method="q2tree")[0]
    levels = lights.params["levels"]
    assert len(lights) == 14 and levels.count(0.5) == 4  # two nodes halved: 12 - 2 + 4


def test_brightest_node_is_refined():
    x = torch.full((3, 64, 128), 1e-3)
    x[:, 20, 30] = 1e6
    lights = sample(x, 80, method="q2tree")[0]
    target = directions(64, 128, dtype=torch.float64)[20, 30]
    angles = torch.acos((lights.directions @ target).clamp(-1, 1))
    assert float(angles.min()) < 1e-3
    # The light at the bright pixel sits in a deep (small) leaf.
    assert lights.params["levels"][int(torch.argmin(angles))] >= 4


@pytest.mark.parametrize("n", [1, 2, 5, 11, 12, 13, 80, 300])
def test_exact_count_and_power(n):
    x = sky_with_sun(32)
    lights = sample(EnvMapBatch(x), n, method="q2tree")[0]
    assert len(lights) == n
    assert torch.allclose(lights.total_power(), total_power(x), rtol=1e-9, atol=0)
    assert torch.allclose(torch.linalg.norm(lights.directions, dim=1), torch.ones(n, dtype=torch.float64))
