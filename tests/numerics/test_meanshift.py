"""Mean-shift modes against a brute-force float64 Eq. 2, seam wrap and roll invariance."""

import math

import numpy as np
import pytest
import torch

from pipeline.core.errors import EnvstrataError
from pipeline.numerics.meanshift import mean_shift_modes, mean_shift_segments


def _brute_force_mode(feat, i, j, h_s, h_r, trunc, tol, max_iter):
    """Eq. 2 in float64 over ALL pixels: Gaussian product kernel, truncated at trunc·h,
    columns periodic (the nearest periodic image of each pixel), rows not."""
    _, h, w = feat.shape
    rows, cols = np.mgrid[0:h, 0:w].astype(np.float64)
    colours = feat.reshape(3, -1).T
    y = np.array([float(i), float(j), *feat[:, i, j]])
    for _ in range(max_iter):
        dcol = (cols.ravel() - y[1] + w / 2) % w - w / 2  # nearest image
        ds2 = ((rows.ravel() - y[0]) ** 2 + dcol**2) / h_s**2
        dr2 = ((colours - y[2:]) ** 2).sum(1) / h_r**2
        k = np.exp(-0.5 * (ds2 + dr2)) * (ds2 <= trunc**2) * (dr2 <= trunc**2)
        new = np.concatenate([[np.sum(k * rows.ravel()), np.sum(k * (y[1] + dcol))], k @ colours]) / k.sum()
        shift = math.sqrt(((new[:2] - y[:2]) ** 2).sum() / h_s**2 + ((new[2:] - y[2:]) ** 2).sum() / h_r**2)
        y = new
        if shift < tol:
            break
    return y


def _tiny_image(seed=0):
    g = torch.Generator().manual_seed(seed)
    img = torch.zeros(3, 8, 16)
    img[:, :, :5] = torch.tensor([0.2, 0.3, 0.4])[:, None, None]
    img[:, :, 5:11] = torch.tensor([0.7, 0.6, 0.2])[:, None, None]
    img[:, 2:5, 13:] = 0.95
    img[:, 2:5, :2] = 0.95  # a patch straddling the seam
    return (img + 0.02 * torch.rand(3, 8, 16, generator=g)).clamp(0, 1)


@pytest.mark.parametrize("h_s,h_r", [(1.0, 0.1), (2.0, 0.05)])
def test_modes_match_brute_force_eq2(h_s, h_r):
    img = _tiny_image()
    modes = mean_shift_modes(img, h_s, h_r, truncation=3.0, tolerance=1e-4, max_iter=100)
    feat = img.double().numpy()
    for i in range(8):
        for j in range(16):
            ref = _brute_force_mode(feat, i, j, h_s, h_r, 3.0, 1e-4, 100)
            got = modes.displacement[0, i, j].double().numpy() + [i, j]
            assert np.allclose(got, ref[:2], atol=2e-3), (i, j, got, ref[:2])
            assert np.allclose(modes.colour[0, i, j].double().numpy(), ref[2:], atol=2e-4)


def test_segment_across_the_seam_is_one_segment():
    img = _tiny_image()
    labels, _ = mean_shift_segments(img, 1.0, 0.1, grid=1)
    assert labels.dtype == torch.int32 and labels.shape == (8, 16)
    assert labels[3, 0] == labels[3, 15]  # the bright patch wraps around φ = 0
    assert labels[3, 0] != labels[3, 8]


def test_poles_do_not_wrap():
    img = torch.zeros(3, 4, 8)
    img[:, 0, :4] = 1.0  # top row: two different halves must stay two segments
    labels, _ = mean_shift_segments(img, 1.0, 0.1, grid=1)
    assert labels[0, 0] != labels[0, 4]


def test_rolled_input_gives_bit_identical_modes():
    img = _tiny_image(3)
    a = mean_shift_modes(img, 1.5, 0.05)
    b = mean_shift_modes(torch.roll(img, 5, dims=-1), 1.5, 0.05)
    assert torch.equal(torch.roll(a.displacement, 5, dims=2), b.displacement)
    assert torch.equal(torch.roll(a.colour, 5, dims=2), b.colour)


def test_batch_frames_are_independent():
    x = torch.stack([_tiny_image(1), _tiny_image(2)])
    both = mean_shift_modes(x, 1.0, 0.1)
    one = mean_shift_modes(x[1], 1.0, 0.1)
    assert torch.equal(both.colour[1], one.colour[0])


def test_block_grid_covers_every_pixel():
    img = torch.rand(3, 16, 32, generator=torch.Generator().manual_seed(0))
    labels, _ = mean_shift_segments(img, 2.0, 0.1, grid=2)
    assert labels.shape == (16, 32)
    assert torch.equal(labels[0::2, 0::2], labels[1::2, 1::2])


@pytest.mark.parametrize("kw", [dict(h_s=0), dict(h_r=-1), dict(max_iter=0)])
def test_bad_bandwidths_are_clear_errors(kw):
    with pytest.raises(EnvstrataError, match="mean-shift"):
        mean_shift_modes(torch.rand(3, 4, 8), **kw)


def test_nan_input_is_a_clear_error():
    x = torch.rand(3, 4, 8)
    x[0, 1, 1] = float("nan")
    with pytest.raises(EnvstrataError, match="NaN"):
        mean_shift_modes(x)


def test_modes_do_not_depend_on_the_cpu_thread_split():
    feat = torch.rand(2, 3, 9, 18, generator=torch.Generator().manual_seed(4))
    threads = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        one = mean_shift_modes(feat, h_s=1.5, h_r=0.2)
        torch.set_num_threads(3)
        three = mean_shift_modes(feat, h_s=1.5, h_r=0.2)
    finally:
        torch.set_num_threads(threads)
    assert torch.equal(one.displacement, three.displacement) and torch.equal(one.colour, three.colour)


# ------------------------------------------------------------ segmentation does its job


def _piecewise_constant(h=32, w=64, noise=0.005, seed=1):
    """A map of known 4-connected regions (block-aligned to 2 px, one across the seam),
    colours ≥ 0.25 apart, plus small noise. Returns (map, region id per pixel, K)."""
    g = torch.Generator().manual_seed(seed)
    region = torch.zeros(h, w, dtype=torch.int64)
    region[:, 20:44] = 1
    region[8:16, 24:36] = 2  # an island inside region 1
    region[20:28, 56:] = 3
    region[20:28, :6] = 3  # region 3 straddles φ = 0
    region[h - 4 :, :] = 4  # a band around the lower pole
    colours = torch.tensor([[0.1, 0.1, 0.1], [0.9, 0.8, 0.2], [0.2, 0.5, 0.9], [0.6, 0.1, 0.6], [0.5, 0.9, 0.5]])
    img = colours[region].permute(2, 0, 1) + noise * torch.rand(3, h, w, generator=g)
    return img, region, int(region.max()) + 1


def _same_partition(a, b):
    """True when two label maps partition the pixels identically (up to renumbering)."""
    a, b = np.asarray(a).ravel(), np.asarray(b).ravel()
    pairs = np.unique(np.stack([a, b]), axis=1)
    return len(pairs[0]) == len(np.unique(a)) == len(np.unique(b))


@pytest.mark.parametrize("grid", [1, 2])
@pytest.mark.parametrize("fusion", ["chain", "bounded"])
def test_a_piecewise_constant_map_gives_exactly_its_regions(grid, fusion):
    img, region, k = _piecewise_constant()
    labels, _ = mean_shift_segments(img, 1.5, 0.1, grid=grid, fusion=fusion)
    assert int(labels.max()) + 1 == k  # the first version's grid 2 gave one segment per block
    assert _same_partition(labels, region)


def test_segments_are_exact_on_a_real_sized_map_at_the_defaults():
    img, region, k = _piecewise_constant(128, 256)
    labels, _ = mean_shift_segments(img)  # the defaults: grid 2, h_r 0.2
    assert int(labels.max()) + 1 == k and _same_partition(labels, region)


def _ramp(h=16, w=128, span=0.6):
    """Colour rising linearly with the column from 0.2 to 0.2 + span (a seam-free ramp: up, then down)."""
    t = torch.arange(w, dtype=torch.float32) / (w - 1)
    tri = 1.0 - (2.0 * t - 1.0).abs()  # 0 at both ends, so the seam joins equal colours
    return (0.2 + span * tri)[None, None, :].expand(3, h, w).contiguous()


def test_a_smooth_gradient_chains_into_one_segment():
    labels, _ = mean_shift_segments(_ramp(), 1.5, 0.05, grid=1, fusion="chain")
    assert int(labels.max()) == 0


@pytest.mark.parametrize("h_r", [0.05, 0.1])
def test_bounded_fusion_gives_one_segment_per_h_r_of_a_gradient(h_r):
    span = 0.6
    labels, modes = mean_shift_segments(_ramp(span=span), 1.5, h_r, grid=1, fusion="bounded")
    colour = modes.colour[0].double().numpy().reshape(-1, 3)
    flat = labels.numpy().ravel()
    count = int(flat.max()) + 1
    # Grey, so a colour box of diagonal ≤ h_r spans e = h_r/√3 per channel. The ramp rises,
    # then falls through the same colours, the top and bottom bands shared: each way ≥
    # range/(e + step) bands (a band spans ≤ e, the step between touching pixels lies
    # between two bands), and ≤ 2·range/e + 1 (two touching bands together span more than
    # e, else they would have been joined).
    e = h_r / 3**0.5
    rng = np.ptp(colour[:, 0])
    step = np.abs(np.diff(modes.colour[0, 0, :, 0].double().numpy())).max()
    assert 2 * np.ceil(rng / (e + step)) - 2 <= count <= 2 * (2 * rng / e + 1)
    for s in range(count):  # every pair of a segment within h_r: its colour box has diagonal ≤ h_r
        box = np.ptp(colour[flat == s], axis=0)
        assert np.sqrt((box**2).sum()) <= h_r + 1e-9


def test_the_block_grid_gives_the_pixel_grids_segments_up_to_block_boundaries():
    img, region, _ = _piecewise_constant(noise=0.0)
    one, _ = mean_shift_segments(img, 1.5, 0.1, grid=1)
    two, _ = mean_shift_segments(img, 1.5, 0.1, grid=2)
    assert _same_partition(one, two)


def test_unknown_fusion_rule_is_refused():
    with pytest.raises(EnvstrataError, match="fusion"):
        mean_shift_segments(_tiny_image(), 1.0, 0.1, fusion="nearest")
