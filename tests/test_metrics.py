"""pipeline/metrics.py against analytic values and peer libraries (scikit-image, cvvdp)."""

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
    theirs = skimage_metrics.structural_similarity(
        a, b, data_range=1.0, gaussian_weights=True, sigma=1.5, use_sample_covariance=False
    )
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


@pytest.mark.slow  # over ~10 s on a loaded 2-core machine: not in make test-fast
def test_jod_of_identical_images_is_ten_and_drops_with_noise():
    pytest.importorskip("pycvvdp")
    image, mask = _scene(size=64)
    assert metrics.jod(image, image, mask).item() == pytest.approx(10.0, abs=1e-4)
    g = torch.Generator().manual_seed(3)
    noisy = image * (1 + 0.5 * torch.rand(image.shape, generator=g))
    assert metrics.jod(noisy, image, mask).item() < 9.9


# --------------------------------------------------------------- SSIM as the paper applied it


def _srgb8_gray_numpy(image: torch.Tensor, exposure: float = 1.0) -> np.ndarray:
    """Independent numpy path: 8-bit sRGB codes, then MATLAB rgb2gray's rounded luma."""
    v = np.clip(image.double().numpy() * exposure, 0.0, 1.0)
    v = np.where(v <= 0.0031308, 12.92 * v, 1.055 * np.maximum(v, 0.0031308) ** (1 / 2.4) - 0.055)
    codes = np.round(v * 255.0)
    return np.round(0.298936021293775 * codes[0] + 0.587043074451121 * codes[1] + 0.114020904255103 * codes[2])


def _wang_reference(a: np.ndarray, b: np.ndarray, data_range: float) -> float:
    skimage_metrics = pytest.importorskip("skimage.metrics")
    return skimage_metrics.structural_similarity(
        a, b, data_range=data_range, gaussian_weights=True, sigma=1.5, use_sample_covariance=False
    )


def test_ssim_paper_of_an_image_with_itself_is_exactly_one():
    image, mask = _scene()
    assert metrics.ssim_paper(image * 0.3, image * 0.3).score.item() == 1.0
    assert metrics.ssim_paper(image * 0.3, image * 0.3, mask).score.item() == 1.0


def test_ssim_paper_matches_scikit_image_on_the_same_8bit_gray_frame():
    image, _ = _scene(size=64)
    image = image * 0.3  # mostly below 1: exposure 1 clips only the brightest pixels
    g = torch.Generator().manual_seed(4)
    test = (image + 0.05 * torch.randn(image.shape, generator=g)).clamp_min(0.0)
    for exposure in (1.0, 2.5):
        theirs = _wang_reference(_srgb8_gray_numpy(test, exposure), _srgb8_gray_numpy(image, exposure), 255.0)
        ours = metrics.ssim_paper(test, image, exposure=exposure).score.item()
        assert ours == pytest.approx(theirs, abs=1e-9)
        assert ours < 0.99  # the noise is seen


def test_wang_map_of_two_constant_images_is_the_luminance_term():
    # No variance anywhere: SSIM = (2ab + C1)/(a² + b² + C1) · C2/C2, for a constant offset.
    a = torch.full((1, 1, 20, 24), 100.0, dtype=torch.float64)
    b = a + 30.0
    c1 = (0.01 * 255) ** 2
    expected = (2 * 100 * 130 + c1) / (100**2 + 130**2 + c1)
    ssim_map = metrics.ssim_wang_map(a, b, 255.0)
    assert ssim_map.shape == (1, 1, 10, 14)  # 'valid': 5 pixels of border lost on each side
    assert torch.allclose(ssim_map, torch.full_like(ssim_map, expected), rtol=0, atol=1e-12)


def test_display_8bit_is_the_rounded_srgb_curve_after_exposure_and_clamp():
    x = torch.tensor([0.0, 0.002, 0.2, 1.0, 7.0], dtype=torch.float64).reshape(1, 5, 1).expand(3, 5, 1)
    codes = metrics.display_8bit(x, exposure=1.0)[0, :, 0].tolist()
    assert codes == [0.0, round(12.92 * 0.002 * 255), round((1.055 * 0.2 ** (1 / 2.4) - 0.055) * 255), 255.0, 255.0]
    assert metrics.display_8bit(x, exposure=0.5)[0, 3, 0].item() == round((1.055 * 0.5 ** (1 / 2.4) - 0.055) * 255)


def test_ssim_paper_scores_the_whole_frame_unless_given_a_mask():
    image, _ = _scene(size=64)
    image = image * 0.3
    spoiled = image.clone()
    spoiled[:, :, :8] = 0.0  # a background strip, outside the mask's windows' reach of its centre
    whole = metrics.ssim_paper(spoiled, image).score.item()
    assert whole < 0.99
    full = torch.ones(64, 64, dtype=torch.bool)
    assert metrics.ssim_paper(spoiled, image, full).score.item() == pytest.approx(whole, abs=1e-12)
    inner = torch.zeros(64, 64, dtype=torch.bool)
    inner[20:44, 20:44] = True  # windows centred here never reach columns < 8
    assert metrics.ssim_paper(spoiled, image, inner).score.item() == pytest.approx(1.0, abs=1e-12)


def test_ssim_hdr_matches_scikit_image_on_linear_luminance():
    image, _ = _scene(size=64)
    g = torch.Generator().manual_seed(5)
    test = image * (1 + 0.1 * torch.randn(image.shape, generator=g))
    for data_range in (1.0, 0.05):
        theirs = _wang_reference(luminance(test.double()).numpy(), luminance(image.double()).numpy(), data_range)
        assert metrics.ssim_hdr(test, image, data_range=data_range).score.item() == pytest.approx(theirs, abs=1e-9)


def test_ssim_hdr_depends_on_the_absolute_scale_through_its_constants_only():
    image, mask = _scene(size=64)
    g = torch.Generator().manual_seed(6)
    test = image * (1 + 0.1 * torch.randn(image.shape, generator=g))
    scaled = metrics.ssim_hdr(test * 10.0, image * 10.0, mask).score.item()
    assert scaled == pytest.approx(metrics.ssim_hdr(test, image, mask, data_range=0.1).score.item(), abs=1e-7)
    # Radiance far above L: the constants vanish and the same rendering scores lower.
    assert scaled < metrics.ssim_hdr(test, image, mask).score.item()


def test_ssim_paper_and_ssim_hdr_refuse_images_smaller_than_the_window():
    image = torch.rand(3, 8, 30)
    with pytest.raises(metrics.EnvstrataError, match="at least 11x11"):
        metrics.ssim_paper(image, image)
    with pytest.raises(metrics.EnvstrataError, match="data_range"):
        metrics.ssim_hdr(image, image, data_range=0.0)
