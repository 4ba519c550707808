"""pipeline/metrics.py against analytic values and peer libraries (scikit-image, cvvdp)."""

import math

import numpy as np
import pytest
import torch

from pipeline import metrics
from pipeline.core.envmap import luminance


def _scene(seed=0, size=48):
    g = torch.Generator().manual_seed(seed)
    coarse = torch.rand((1, 3, 6, 6), generator=g)
    image = torch.nn.functional.interpolate(coarse, size=(size, size), mode="bilinear", align_corners=False)[0]
    mask = torch.zeros(size, size, dtype=torch.bool)
    mask[6:-6, 4:-4] = True
    return image * 3.0, mask


def test_ssim_of_an_image_with_itself_is_one():
    image, mask = _scene()
    assert metrics.ssim(image, image, mask).score.item() == pytest.approx(1.0, abs=1e-6)


def test_ssim_drops_monotonically_with_noise():
    image, mask = _scene()
    g = torch.Generator().manual_seed(1)
    noise = torch.randn(image.shape, generator=g)
    scores = [metrics.ssim(image + s * noise, image, mask).score.item() for s in (0.0, 0.05, 0.1, 0.2, 0.4, 0.8)]
    assert all(a > b for a, b in zip(scores, scores[1:])), scores


def test_ssim_matches_scikit_image_on_the_same_luminance():
    skimage_metrics = pytest.importorskip("skimage.metrics")
    image, _ = _scene(size=64)
    g = torch.Generator().manual_seed(2)
    test = image + 0.2 * torch.randn(image.shape, generator=g)
    full = torch.ones(64, 64, dtype=torch.bool)
    exposure = metrics.display_exposure(image[None], full[None])
    a = metrics.display_luminance(test[None], exposure)[0, 0].double().numpy()
    b = metrics.display_luminance(image[None], exposure)[0, 0].double().numpy()
    theirs = skimage_metrics.structural_similarity(a, b, data_range=1.0, gaussian_weights=True, sigma=1.5,
                                                   use_sample_covariance=False)
    # scikit-image averages the map after cropping (win − 1)/2 = 5 pixels of border.
    ours_map = metrics.ssim(test, image, full).ssim_map[0]
    assert ours_map[5:-5, 5:-5].mean().item() == pytest.approx(theirs, abs=1e-3)


def test_display_mapping_puts_the_99th_percentile_at_one():
    image, mask = _scene()
    exposure = metrics.display_exposure(image[None], mask[None])
    lum = luminance(image.double())[mask]
    assert exposure.item() == pytest.approx(1.0 / torch.quantile(lum, 0.99).item())


def test_rmse_and_relative_rmse_are_analytic_for_a_constant_offset():
    image, mask = _scene()
    assert metrics.rmse(image + 0.25, image, mask).item() == pytest.approx(0.25)
    mean = image[:, mask].double().mean().item()
    assert metrics.relative_rmse(image + 0.25, image, mask).item() == pytest.approx(0.25 / mean)


def test_background_pixels_do_not_count():
    image, mask = _scene()
    spoiled = image.clone()
    spoiled[:, ~mask] = 1e6
    assert metrics.rmse(spoiled, image, mask).item() == 0.0
    assert metrics.ssim(spoiled, image, mask).score.item() == pytest.approx(1.0, abs=1e-6)


def test_batches_score_each_image():
    image, mask = _scene()
    batch = torch.stack([image, image + 0.1, image + 0.2])
    errors = metrics.rmse(batch, image, mask)
    assert torch.allclose(errors, torch.tensor([0.0, 0.1, 0.2], dtype=torch.float64), atol=1e-6)


def test_mismatched_sizes_are_a_clear_error():
    image, mask = _scene()
    with pytest.raises(metrics.EnvstrataError, match="differ in size"):
        metrics.rmse(image[:, :10], image, mask)


def test_jod_of_identical_images_is_ten_and_drops_with_noise():
    pytest.importorskip("pycvvdp")
    image, mask = _scene(size=64)
    assert metrics.jod(image, image, mask).item() == pytest.approx(10.0, abs=1e-4)
    g = torch.Generator().manual_seed(3)
    noisy = image * (1 + 0.5 * torch.rand(image.shape, generator=g))
    assert metrics.jod(noisy, image, mask).item() < 9.9
