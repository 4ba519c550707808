"""Point samples to lights: shared by the unbiased estimators (HSW and MCIS).

Both methods draw N directions ω_k from a pdf proportional, pixel by pixel, to the
solid-angle-weighted luminance w = luminance × Δω and uniform in solid angle inside a
pixel, so in solid-angle measure pdf(ω) = w_p / (Σw · Δω_p) for ω in pixel p. Each sample
becomes a light of RGB power L(ω) / (N · pdf(ω)) — the one-sample Monte Carlo estimator of
∫ L dω, averaged over N. The lights' total power is the map's power only in expectation.
"""

from __future__ import annotations

import hashlib
import math

import numpy as np
import torch

from pipeline.core.envmap import angles_to_directions, content_hash, luminance, row_solid_angles
from pipeline.core.lights import LightSet


def frame_generator(seed: int, radiance: torch.Tensor, method: str) -> torch.Generator:
    """A torch.Generator on ``radiance``'s device for one (3, H, W) frame: its stream depends on
    (seed, the frame's content, method) only, never on the frame's place in a batch, so a
    re-batched or resumed run draws exactly what an unbroken one drew."""
    digest = hashlib.sha256(f"{content_hash(radiance)}/{method}".encode()).digest()
    words = [int.from_bytes(digest[k : k + 4], "little") for k in range(0, 16, 4)]
    state = int(np.random.SeedSequence([int(seed) & 0xFFFFFFFF, *words]).generate_state(1, dtype=np.uint64)[0])
    gen = torch.Generator(device=radiance.device)
    gen.manual_seed(state & 0x7FFFFFFFFFFFFFFF)
    return gen


def sampling_weights(radiance: torch.Tensor) -> torch.Tensor:
    """Per-pixel sampling weight (H, W) float64: luminance × Δω, or Δω for a black map.

    A black map has no luminance to follow; sampling it uniformly in solid angle keeps the
    pdf defined, and every light then has zero power, which is the right estimate.
    """
    _, h, w = radiance.shape
    omega = row_solid_angles(h, w, device=radiance.device)[:, None].expand(h, w)
    weights = luminance(radiance.double()) * omega
    return weights if float(weights.sum()) > 0 else omega.clone()


def pixel_point_directions(
    rows: torch.Tensor, cols: torch.Tensor, u: torch.Tensor, v: torch.Tensor, height: int, width: int
) -> torch.Tensor:
    """Directions (N, 3) of points at offsets (u, v) ∈ [0, 1)² inside pixels (rows, cols).

    u moves linearly in azimuth; v moves linearly in cos θ between the pixel's top and
    bottom edges, so a uniform v is uniform in solid angle within the pixel.
    """
    phi = (cols.double() + u) * (2.0 * math.pi / width)
    cos_top = torch.cos(rows.double() * (math.pi / height))
    cos_bottom = torch.cos((rows.double() + 1.0) * (math.pi / height))
    cos_theta = (cos_top - v * (cos_top - cos_bottom)).clamp(-1.0, 1.0)
    return angles_to_directions(torch.acos(cos_theta), phi)


def estimator_lights(
    radiance: torch.Tensor,
    weights: torch.Tensor,
    rows: torch.Tensor,
    cols: torch.Tensor,
    dirs: torch.Tensor,
    method: str,
    params: dict | None = None,
) -> LightSet:
    """Lights of power L(ω)/(N·pdf(ω)) for samples in pixels (rows, cols) at directions ``dirs``.

    Args:
        radiance: (3, H, W) map; weights: (H, W) the sampling weights the samples followed.
        rows, cols: (N,) int64 pixel of each sample; dirs: (N, 3) its direction.
    """
    _, h, w = radiance.shape
    n = rows.shape[0]
    omega = row_solid_angles(h, w, device=radiance.device)[rows]
    w_p = weights[rows, cols]
    # L / (N pdf) with pdf = w_p / (Σw Δω_p); w_p > 0 for every sample that can be drawn.
    scale = weights.sum() * omega / (n * w_p)
    power = radiance.double()[:, rows, cols].T * scale[:, None]
    return LightSet(dirs.to(torch.float64), power, None, method=method, params=dict(params or {}))
