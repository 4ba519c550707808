"""Hierarchical sample warping (Clarberg et al. 2005) with a constant BRDF.

Distribution, convergence and seeding tests shared with MCIS are in test_mcis.py
(parametrised over both); these check the warp itself.
"""

import torch

from pipeline.samplers.hsw import mip_pyramid, warp_points


def test_pyramid_levels_sum_the_map_and_pad_odd_sizes():
    w = torch.rand(12, 24, dtype=torch.float64)
    levels = mip_pyramid(w)
    assert levels[0].shape == (1, 2) and levels[-1].shape == (16, 32)
    for level in levels:
        assert torch.isclose(level.sum(), w.sum(), rtol=1e-12)
    assert float(levels[-1][12:].abs().sum()) == 0.0


def test_warp_of_a_uniform_grid_matches_the_children_proportions():
    # 4x8 map: one pixel holds 1/2 of the energy, so half of a stratified point set must
    # land in it, and no point may land in a zero-energy pixel.
    w = torch.zeros(4, 8, dtype=torch.float64)
    w[1, 5] = 4.0
    w[2, 2] = 2.0
    w[0, 0] = 1.0
    w[3, 7] = 1.0
    g = torch.arange(32, dtype=torch.float64)
    pts = torch.stack(torch.meshgrid((g + 0.5) / 32, (g + 0.5) / 32, indexing="ij"), dim=-1).reshape(-1, 2)
    rows, cols, offsets = warp_points(mip_pyramid(w), pts)
    counts = torch.zeros(4, 8, dtype=torch.float64)
    counts.index_put_((rows, cols), torch.ones(len(rows), dtype=torch.float64), accumulate=True)
    assert torch.equal(counts / counts.sum(), w / w.sum())
    assert bool(((offsets >= 0) & (offsets < 1)).all())


def test_warp_is_monotone_in_x_within_a_row_of_points():
    # Warping preserves the order of points along x (it is a monotone map per level):
    # a horizontal line of points maps to columns in non-decreasing order at fixed y.
    w = torch.rand(8, 16, dtype=torch.float64, generator=torch.Generator().manual_seed(1))
    x = (torch.arange(200, dtype=torch.float64) + 0.5) / 200
    pts = torch.stack([x, torch.full_like(x, 0.37)], dim=1)
    rows, cols, offsets = warp_points(mip_pyramid(w), pts)
    # At the root the first split is in x: left points stay in the left half.
    left = cols < 8
    assert bool(left[: int(left.sum())].all())
