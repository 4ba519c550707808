"""Image metrics of a rendering against its ground truth, over the object mask.

All functions take renderings as (B, 3, H, W) or (3, H, W) linear-radiance tensors, the
ground truth as one (3, H, W) image (or a matching batch) and the object mask as (H, W)
bool (or (B, H, W)); background pixels never count. Results are per image of the batch.

- :func:`ssim`: SSIM of kornia (11×11 Gaussian window, σ = 1.5) on luminance after one
  display mapping fixed by the ground truth: exposure so that the GT's 99th percentile
  of luminance over the mask maps to 1, clamp to [0, 1], then the sRGB curve. Every
  method of a frame sees the same mapping, so none is favoured.
- :func:`ssim_paper`: Wang et al. 2004's own protocol (``ssim_index.m``) on 8-bit sRGB
  gray at exposure 1 over the whole frame, as the paper's SSIM [32] would be applied to
  saved renderings; :func:`ssim_hdr`: the same window and constants on linear luminance
  (MATLAB ``ssim`` on double images, L = 1), whose score depends on the map's absolute
  scale. Offered beside :func:`ssim` for comparison with the paper's tables (issue 15).
- :func:`rmse`: RMSE of linear radiance over the mask (all three channels), and
  :func:`relative_rmse`, RMSE divided by the GT's mean radiance over the mask so that
  values compare across maps.
- :func:`jod`: ColorVideoVDP (``cvvdp``) quality in JOD units (10 = identical), on an
  HDR display model; see its docstring for the luminance scaling.
"""

from __future__ import annotations

from dataclasses import dataclass

import kornia
import torch

from .core.envmap import luminance
from .core.errors import EnvstrataError

#: SSIM window, as in Wang et al. 2004 and the paper's SSIM maps.
SSIM_WINDOW = 11
#: Percentile of the GT's luminance (over the mask) that the display mapping puts at 1.
EXPOSURE_PERCENTILE = 0.99


def _batch(images: torch.Tensor, what: str) -> torch.Tensor:
    if images.dim() == 3:
        images = images[None]
    if images.dim() != 4 or images.shape[1] != 3:
        raise EnvstrataError(f"{what}: expected (B, 3, H, W) or (3, H, W), got {tuple(images.shape)}")
    return images


def _prepare(render: torch.Tensor, reference: torch.Tensor, mask: torch.Tensor | None):
    render = _batch(render, "rendering")
    reference = _batch(reference, "ground truth").to(render.device)
    if reference.shape[0] == 1 and render.shape[0] > 1:
        reference = reference.expand_as(render)
    if reference.shape != render.shape:
        raise EnvstrataError(
            f"rendering {tuple(render.shape)} and ground truth {tuple(reference.shape)} differ in size"
        )
    b, _, h, w = render.shape
    if mask is None:
        mask = torch.ones(h, w, dtype=torch.bool, device=render.device)
    mask = mask.to(render.device, torch.bool)
    if mask.dim() == 2:
        mask = mask[None].expand(b, h, w)
    if mask.shape != (b, h, w):
        raise EnvstrataError(f"mask {tuple(mask.shape)} does not match images {b}x{h}x{w}")
    return render, reference, mask


def composite_background(render: torch.Tensor, reference: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """The rendering with its background pixels taken from the ground truth.

    Windowed metrics (SSIM, cvvdp) see a few background pixels around the object's
    edge; making them identical keeps the score about the object alone.
    """
    return torch.where(mask[:, None], render, reference)


def srgb_encode(linear: torch.Tensor) -> torch.Tensor:
    """The sRGB transfer curve on values in [0, 1]."""
    return torch.where(linear <= 0.0031308, 12.92 * linear, 1.055 * linear.clamp_min(0.0031308) ** (1 / 2.4) - 0.055)


def display_exposure(reference: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Per image (B,): 1 / (the 99th percentile of the GT's luminance over the mask)."""
    lum = luminance(reference.double())
    scales = []
    for k in range(lum.shape[0]):
        values = lum[k][mask[k]]
        level = torch.quantile(values, EXPOSURE_PERCENTILE) if values.numel() else torch.zeros((), dtype=torch.float64)
        # A black ground truth has no exposure to fix; any scale maps it to 0.
        scales.append(1.0 / level if level > 0 else torch.ones((), dtype=torch.float64))
    return torch.stack(scales).to(reference.device)


def display_image(image: torch.Tensor, exposure) -> torch.Tensor:
    """Linear radiance of any shape as display sRGB in [0, 1]: × exposure, clamp, sRGB curve."""
    return srgb_encode((image.double() * exposure).clamp(0.0, 1.0)).float()


def display_luminance(images: torch.Tensor, exposure: torch.Tensor) -> torch.Tensor:
    """Luminance (B, 1, H, W) in [0, 1] after exposure, clamp and sRGB: SSIM's input."""
    lum = luminance(images.double()) * exposure[:, None, None]
    return srgb_encode(lum.clamp(0.0, 1.0))[:, None].float()


@dataclass
class SSIMResult:
    score: torch.Tensor  # (B,) mean SSIM over the mask
    ssim_map: torch.Tensor  # (B, H, W), the paper's SSIM maps (1 = identical)


def ssim(render: torch.Tensor, reference: torch.Tensor, mask: torch.Tensor | None = None) -> SSIMResult:
    """SSIM over the object mask with kornia's 11×11 Gaussian window (see module doc)."""
    render, reference, mask = _prepare(render, reference, mask)
    exposure = display_exposure(reference, mask)
    a = display_luminance(composite_background(render, reference, mask), exposure)
    b = display_luminance(reference, exposure)
    ssim_map = kornia.metrics.ssim(a, b, SSIM_WINDOW, max_val=1.0)[:, 0]
    ssim_map = torch.where(mask, ssim_map, torch.ones_like(ssim_map))  # background: identical
    weights = mask.float()
    score = (ssim_map * weights).sum(dim=(1, 2)) / weights.sum(dim=(1, 2)).clamp_min(1.0)
    return SSIMResult(score.double(), ssim_map)


def rmse(render: torch.Tensor, reference: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
    """Root mean square error of linear radiance over the mask, (B,) float64."""
    render, reference, mask = _prepare(render, reference, mask)
    diff = (render.double() - reference.double()) ** 2
    weights = mask[:, None].double()
    count = (weights.sum(dim=(1, 2, 3)) * 3).clamp_min(1.0)
    return torch.sqrt((diff * weights).sum(dim=(1, 2, 3)) / count)


def relative_rmse(render: torch.Tensor, reference: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
    """RMSE divided by the ground truth's mean radiance over the mask, (B,) float64."""
    render, reference, mask = _prepare(render, reference, mask)
    weights = mask[:, None].double()
    mean = (reference.double() * weights).sum(dim=(1, 2, 3)) / (weights.sum(dim=(1, 2, 3)) * 3).clamp_min(1.0)
    error = rmse(render, reference, mask)
    return torch.where(mean > 0, error / torch.where(mean > 0, mean, torch.ones_like(mean)), error)


# ------------------------------------------------------------- SSIM as the paper applied it

#: Wang et al. 2004's stabilising constants (their ``ssim_index.m``): C1 = (K1 L)², C2 = (K2 L)².
WANG_K1, WANG_K2 = 0.01, 0.03
#: Wang et al.'s window: an 11×11 Gaussian of σ = 1.5, normalised to sum 1.
WANG_SIGMA = 1.5
#: MATLAB ``rgb2gray`` weights (Rec. 601 luma), applied to 8-bit sRGB codes.
REC601_LUMA = (0.298936021293775, 0.587043074451121, 0.114020904255103)


def ssim_wang_map(a: torch.Tensor, b: torch.Tensor, data_range: float) -> torch.Tensor:
    """Wang et al. 2004's SSIM map of two (B, C, H, W) images, per channel, 'valid' part only.

    Local means, variances and covariance under the 11×11 Gaussian window of σ = 1.5
    summing to 1 (MATLAB ``fspecial('gaussian')``, kornia's Gaussian kernel) (population
    moments, no padding: the map is (B, C, H − 10, W − 10) for the 11×11 window), then
    ((2 μa μb + C1)(2 σab + C2)) / ((μa² + μb² + C1)(σa² + σb² + C2)) with
    C1 = (0.01 L)², C2 = (0.03 L)² for the dynamic range L = ``data_range``. This is
    ``ssim_index.m`` (filter2 'valid') and scikit-image's ``structural_similarity`` with
    ``gaussian_weights=True, sigma=1.5, use_sample_covariance=False`` before its mean.
    """
    a, b = a.double(), b.double()
    channels = a.shape[1]
    window = kornia.filters.get_gaussian_kernel2d(
        (SSIM_WINDOW, SSIM_WINDOW), (WANG_SIGMA, WANG_SIGMA), device=a.device, dtype=torch.float64
    )[None].expand(channels, 1, -1, -1)

    def blur(x):
        return torch.nn.functional.conv2d(x, window, groups=channels)

    mu_a, mu_b = blur(a), blur(b)
    var_a = blur(a * a) - mu_a * mu_a
    var_b = blur(b * b) - mu_b * mu_b
    cov = blur(a * b) - mu_a * mu_b
    c1, c2 = (WANG_K1 * data_range) ** 2, (WANG_K2 * data_range) ** 2
    return ((2 * mu_a * mu_b + c1) * (2 * cov + c2)) / ((mu_a * mu_a + mu_b * mu_b + c1) * (var_a + var_b + c2))


def display_8bit(image: torch.Tensor, exposure=1.0) -> torch.Tensor:
    """Linear radiance as 8-bit sRGB codes 0..255 (float64): × exposure, clamp to [0, 1],
    sRGB curve, round — what writing the rendering to a PNG does."""
    return torch.round(srgb_encode((image.double() * exposure).clamp(0.0, 1.0)) * 255.0)


def gray_8bit(codes: torch.Tensor) -> torch.Tensor:
    """(B, 3, H, W) 8-bit codes to (B, 1, H, W) 8-bit gray, as MATLAB ``rgb2gray`` (rounded)."""
    w = torch.tensor(REC601_LUMA, dtype=torch.float64, device=codes.device)
    return torch.round(torch.einsum("bchw,c->bhw", codes.double(), w))[:, None]


def _wang_score(ssim_map: torch.Tensor, mask: torch.Tensor, whole_frame: bool) -> SSIMResult:
    """Mean of a (B, H−10, W−10) 'valid' map over the frame or over the mask's pixels in it;
    the returned map is padded back to (B, H, W) with 1 on the unscored 5-pixel border."""
    pad = (SSIM_WINDOW - 1) // 2
    full = torch.nn.functional.pad(ssim_map, (pad, pad, pad, pad), value=1.0)
    if whole_frame:
        score = ssim_map.mean(dim=(1, 2))
    else:
        inner = mask[:, pad:-pad, pad:-pad].double()
        score = (ssim_map * inner).sum(dim=(1, 2)) / inner.sum(dim=(1, 2)).clamp_min(1.0)
        full = torch.where(mask, full, torch.ones_like(full))
    return SSIMResult(score.double(), full.float())


def _check_wang_size(render: torch.Tensor) -> None:
    if min(render.shape[-2:]) < SSIM_WINDOW:
        raise EnvstrataError(
            f"SSIM needs images of at least {SSIM_WINDOW}x{SSIM_WINDOW} pixels, "
            f"got {render.shape[-1]}x{render.shape[-2]}"
        )


def ssim_paper(
    render: torch.Tensor, reference: torch.Tensor, mask: torch.Tensor | None = None, exposure: float = 1.0
) -> SSIMResult:
    """SSIM as Wang et al. 2004 (the paper's [32]) is applied to saved renderings.

    The paper names SSIM [32] but not how it was applied; this is the protocol of the
    authors' reference code ``ssim_index.m`` on images written as 8-bit files:

    1. both images to 8-bit sRGB codes: linear radiance × ``exposure`` (default 1, i.e.
       radiance 1 is white, as a renderer writing a PNG/LDR file does), clamped to
       [0, 1], the sRGB curve, × 255, rounded (:func:`display_8bit`);
    2. to 8-bit gray as MATLAB ``rgb2gray`` (Rec. 601 luma, rounded; :func:`gray_8bit`);
    3. the SSIM map with the 11×11 Gaussian window (σ = 1.5), K1 = 0.01, K2 = 0.03 and
       L = 255, on the 'valid' part of the frame only (no padding; :func:`ssim_wang_map`);
    4. its mean over the whole frame, background included, when ``mask`` is None (the
       default, as ``ssim_index.m`` does), else over the mask's pixels in the valid part.

    Unlike :func:`ssim`, the rendering's background is not replaced by the ground
    truth's: the frame is scored as rendered (renderers given ``envmap=`` show the same
    background as the ground truth). On this project's exact ground truth the score
    stays close to :func:`ssim`'s (see ``benchmarks/bench_ssim_variants.py``): the
    paper's 0.85–0.99 is not reproduced by any display choice alone.

    Returns:
        :class:`SSIMResult`: score (B,) float64 and the map (B, H, W), 1 on the 5-pixel
        border that the valid window does not reach (and off the mask when one is given).
    """
    render, reference, mask_b = _prepare(render, reference, mask)
    _check_wang_size(render)
    a = gray_8bit(display_8bit(render, exposure))
    b = gray_8bit(display_8bit(reference, exposure))
    return _wang_score(ssim_wang_map(a, b, 255.0)[:, 0], mask_b, mask is None)


def ssim_hdr(
    render: torch.Tensor, reference: torch.Tensor, mask: torch.Tensor | None = None, data_range: float = 1.0
) -> SSIMResult:
    """Wang et al.'s SSIM on linear radiance, as MATLAB's ``ssim`` on double images.

    The Rec. 709 luminance of the linear images (no exposure, no clamp, no curve), the
    11×11 Gaussian window (σ = 1.5), C1 = (0.01 L)², C2 = (0.03 L)² with L =
    ``data_range`` (MATLAB's default for floating-point images is 1), on the 'valid' part
    of the frame; mean over the whole frame when ``mask`` is None, else over the mask's
    pixels there. The constants are absolute, so the score depends on the map's
    absolute scale: where the radiance is far above L the constants vanish and SSIM
    turns into a scale-free correlation that nearly flat regions (floors, dim shadow)
    pull down for every method alike (``benchmarks/bench_ssim_variants.py`` measures it;
    the README gives the figures). Offered to show that dependence, not as a ranking
    metric.
    """
    if not data_range > 0:
        raise EnvstrataError(f"data_range must be positive, got {data_range!r}")
    render, reference, mask_b = _prepare(render, reference, mask)
    _check_wang_size(render)
    a = luminance(render.double())[:, None]
    b = luminance(reference.double())[:, None]
    return _wang_score(ssim_wang_map(a, b, float(data_range))[:, 0], mask_b, mask is None)


# --------------------------------------------------------------------------- ColorVideoVDP

#: cvvdp display model: a 30-inch 4K HDR monitor, peak 1500 cd/m², 10 lux ambient, seen from
#: 0.75 m, taking linear BT.709 RGB in absolute cd/m² (cvvdp's "standard_hdr_linear").
JOD_DISPLAY = "standard_hdr_linear"
#: Absolute scaling: the GT's 99th-percentile luminance over the mask is shown at this many cd/m².
JOD_PEAK_NITS = 500.0

_cvvdp_models: dict = {}


def _cvvdp(device: torch.device):
    try:
        import pycvvdp
    except ImportError:
        raise EnvstrataError("the JOD metric needs ColorVideoVDP: pip install cvvdp") from None
    key = str(device)
    if key not in _cvvdp_models:
        _cvvdp_models[key] = pycvvdp.cvvdp(display_name=JOD_DISPLAY, device=device, quiet=True)
    return _cvvdp_models[key]


def jod(render: torch.Tensor, reference: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
    """ColorVideoVDP quality (JOD, 10 = no visible difference) per image, (B,) float64.

    Both images are scaled to absolute luminance by one factor fixed by the ground truth
    (its 99th percentile over the mask shown at ``JOD_PEAK_NITS`` cd/m²), given to cvvdp
    as linear BT.709 RGB in cd/m² on the ``JOD_DISPLAY`` model. Background pixels of the
    rendering are replaced by the ground truth's, so only the object can differ (cvvdp
    has no mask). Stands in for the paper's HDR-VDP-2 MOS.
    """
    render, reference, mask = _prepare(render, reference, mask)
    model = _cvvdp(render.device)
    scale = display_exposure(reference, mask) * JOD_PEAK_NITS
    render = composite_background(render, reference, mask)
    scores = []
    for k in range(render.shape[0]):
        test = render[k].double() * scale[k]
        ref = reference[k].double() * scale[k]
        with torch.no_grad():
            q, _ = model.predict(test.permute(1, 2, 0).float(), ref.permute(1, 2, 0).float(), dim_order="HWC")
        scores.append(float(q))
    return torch.tensor(scores, dtype=torch.float64)


# --------------------------------------------------------------------------- temporal


def flicker(
    render: torch.Tensor,
    previous_render: torch.Tensor,
    reference: torch.Tensor,
    previous_reference: torch.Tensor,
    mask: torch.Tensor,
) -> torch.Tensor:
    """Temporal error: how much more (or less) a rendering changes between frames than its GT.

    Per pixel the frame-to-frame change of the rendering minus that of the ground truth,
    |(R_t − R_{t−1}) − (G_t − G_{t−1})|, averaged over the pixels inside the object in
    both frames and the three channels, divided by the GT's mean radiance there (so values
    compare across maps). 0 means the rendering flickers exactly as much as the lighting.

    Args:
        render, previous_render: (B, 3, H, W) renderings of frames t and t−1 (one per method).
        reference, previous_reference: (3, H, W) ground truths of frames t and t−1.
        mask: (H, W) bool, object pixels in both frames.

    Returns:
        (B,) float64.
    """
    render, reference, mask_b = _prepare(render, reference, mask)
    previous_render, previous_reference, _ = _prepare(previous_render, previous_reference, mask)
    change = (render.double() - previous_render.double()) - (reference.double() - previous_reference.double())
    weights = mask_b[:, None].double()
    count = (weights.sum(dim=(1, 2, 3)) * 3).clamp_min(1.0)
    error = (change.abs() * weights).sum(dim=(1, 2, 3)) / count
    mean = (reference.double() * weights).sum(dim=(1, 2, 3)) / count
    return torch.where(mean > 0, error / torch.where(mean > 0, mean, torch.ones_like(mean)), error)


# The renderer-free lighting error has its own module; imported here for the callers that
# know it as part of the metrics.
from .lighting_error import (  # noqa: E402
    DEFAULT_LOBES,
    CapOccluder,
    NormalSet,
    fibonacci_sphere,
    lighting_error,
    lighting_reference,
    lobe_integrals,
)

__all__ = [
    "DEFAULT_LOBES",
    "CapOccluder",
    "NormalSet",
    "composite_background",
    "display_8bit",
    "display_exposure",
    "display_image",
    "display_luminance",
    "fibonacci_sphere",
    "flicker",
    "gray_8bit",
    "jod",
    "lighting_error",
    "lighting_reference",
    "lobe_integrals",
    "relative_rmse",
    "rmse",
    "srgb_encode",
    "ssim",
    "ssim_hdr",
    "ssim_paper",
    "ssim_wang_map",
]
