"""Monte Carlo importance sampling of the environment map — registry name ``mcis``.

What pbrt-v4 (``PiecewiseConstant2D`` behind ``ImageInfiniteLight``) and Mitsuba 3
(``envmap``'s hierarchical warp of the same distribution) do: N i.i.d. directions from
the piecewise-constant 2-D distribution of the solid-angle-weighted luminance
w = Y × Δω — a row from the marginal distribution Σ_j w[i, j], then a column from that
row's conditional distribution — each uniform in solid angle inside its pixel. Every
sample is a light of RGB power L(ω) / (N · pdf(ω)), pdf in solid-angle measure.

The total power equals the map's power only in expectation (an unbiased estimator, not a
stratification). Randomised: each frame draws from a ``torch.Generator`` seeded with (seed,
the frame's content hash, ``mcis``), so the same frame and seed give bit-identical lights on a
device, wherever the frame sits in a batch.

Parameters: none besides ``n`` and ``seed`` (:class:`~pipeline.samplers.base.NoParams`).
"""

from __future__ import annotations

import torch

from pipeline.core.envmap import EnvMapBatch
from pipeline.core.lights import LightSet

from ._points import estimator_lights, frame_generator, pixel_point_directions, sampling_weights
from .base import NoParams, register


def _invert_cdf(cdf: torch.Tensor, u: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Bin k with cdf[..., k] ≤ u < cdf[..., k+1] and the offset of u within it, in [0, 1).

    ``cdf`` is (K+1,) or (..., K+1) non-decreasing from 0 to 1, ``u`` (...,) uniform in [0, 1).
    Empty bins (zero width) are never returned.
    """
    cdf = cdf.expand(*u.shape, cdf.shape[-1]).contiguous()
    k = torch.searchsorted(cdf, u[..., None].contiguous(), right=True)[..., 0] - 1
    k = k.clamp(0, cdf.shape[-1] - 2)
    lo = cdf.gather(-1, k[..., None])[..., 0]
    hi = cdf.gather(-1, (k + 1)[..., None])[..., 0]
    offset = ((u - lo) / (hi - lo).clamp_min(1e-300)).clamp(0.0, 1.0 - 2.0**-53)
    return k, offset


def _cdf(weights: torch.Tensor) -> torch.Tensor:
    """Normalised cumulative distribution (..., K+1) of non-negative weights (..., K)."""
    c = torch.cat([torch.zeros_like(weights[..., :1]), weights.cumsum(-1)], dim=-1)
    return c / c[..., -1:].clamp_min(1e-300)


def mcis_lights(radiance: torch.Tensor, n: int, generator: torch.Generator) -> LightSet:
    """N importance-sampled lights of one (3, H, W) map."""
    _, h, w = radiance.shape
    weights = sampling_weights(radiance)
    u = torch.rand(n, 2, generator=generator, device=radiance.device, dtype=torch.float64)
    rows, v_off = _invert_cdf(_cdf(weights.sum(dim=1)), u[:, 0])
    cols, u_off = _invert_cdf(_cdf(weights)[rows], u[:, 1])
    dirs = pixel_point_directions(rows, cols, u_off, v_off, h, w)
    return estimator_lights(radiance, weights, rows, cols, dirs, "mcis")


def sample_mcis(batch: EnvMapBatch, n: int, *, seed: int = 0, params: NoParams = NoParams()) -> list[LightSet]:
    return [mcis_lights(frame, n, frame_generator(seed, frame, "mcis")) for frame in batch.radiance]


register(
    "mcis",
    sample_mcis,
    NoParams,
    rank=9,
    conserves_power=False,
    randomised=True,
    description="Monte Carlo importance sampling of the luminance (pbrt-v4 / Mitsuba 3), power L/(N pdf)",
    reference="Pharr, Jakob & Humphreys, Physically Based Rendering 4th ed. (2023), sec. 12.5 image infinite lights",
)
