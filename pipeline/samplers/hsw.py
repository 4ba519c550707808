"""Hierarchical sample warping (Clarberg, Jarosz, Akenine-Möller & Jensen, "Wavelet
importance sampling", SIGGRAPH 2005, the paper's [4]) with a constant BRDF — registry
name ``hsw``.

With a constant BRDF the product Clarberg et al. warp by is the environment map alone, so
the warp follows the mip-map (quadtree) of the solid-angle-weighted luminance
w = Y × Δω. A scrambled Sobol (0,2)-sequence of N points in [0, 1)² is warped top-down:
at each node a point is first sent left or right in proportion to the two column sums of
the node's four children and its x rescaled to [0, 1) within the chosen side, then up or
down in proportion to the chosen column's two children, rescaling y; the point descends
into that child and the process repeats to the pixels. The map (H × 2H) is two H × H
quadtrees side by side (a first split in x at the root); a side that is not a power of
two is padded with zero-energy cells, which no point can enter. The remaining (x, y)
place the point inside its pixel (y uniform in cos θ, i.e. in solid angle).

Each point becomes a light of RGB power L(ω) / (N · pdf(ω)), pdf(ω) = w_p / (Σw Δω_p):
the total power is right only in expectation. Randomised: the Sobol scrambling of a
frame uses a seed drawn from (seed, the frame's content hash, ``hsw``), so the same frame and
seed give bit-identical lights wherever it sits in a batch.

Parameters: none besides ``n`` and ``seed`` (:class:`~pipeline.samplers.base.NoParams`).
"""

from __future__ import annotations

import math

import torch

from pipeline.core.envmap import EnvMapBatch
from pipeline.core.lights import LightSet

from ._points import estimator_lights, frame_generator, pixel_point_directions, sampling_weights
from .base import NoParams, register


def mip_pyramid(weights: torch.Tensor) -> list[torch.Tensor]:
    """Sums of ``weights`` (H, W = 2H) over a quadtree: levels (2^l, 2^(l+1)), l = 0..K.

    Level K is the map zero-padded to (2^K, 2^(K+1)) with 2^K ≥ H; level 0 is (1, 2).
    """
    h, w = weights.shape
    k = max(0, math.ceil(math.log2(h)))
    size = 2**k
    fine = torch.zeros(size, 2 * size, dtype=torch.float64, device=weights.device)
    fine[:h, :w] = weights
    levels = [fine]
    while levels[-1].shape[0] > 1:
        f = levels[-1]
        levels.append(f.reshape(f.shape[0] // 2, 2, f.shape[1] // 2, 2).sum(dim=(1, 3)))
    return levels[::-1]


def _choose(first: torch.Tensor, second: torch.Tensor, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Warp x ∈ [0, 1) between two children of sums (first, second): (bit, rescaled x)."""
    total = first + second
    p = torch.where(total > 0, first / total.clamp_min(1e-300), torch.ones_like(total))
    bit = (x >= p).long()
    lo = torch.where(bit == 1, p, torch.zeros_like(p))
    width = torch.where(bit == 1, 1.0 - p, p)
    x_new = ((x - lo) / width.clamp_min(1e-300)).clamp(0.0, 1.0 - 2.0**-53)
    return bit, x_new


def warp_points(pyramid: list[torch.Tensor], points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Warp points (N, 2) in [0, 1)² down the pyramid: (rows, cols, (N, 2) offsets in the pixel)."""
    x, y = points[:, 0].clone(), points[:, 1].clone()
    root = pyramid[0][0]
    col, x = _choose(root[0].expand_as(x), root[1].expand_as(x), x)
    row = torch.zeros_like(col)
    for level in pyramid[1:]:
        r, c = 2 * row, 2 * col
        left = level[r, c] + level[r + 1, c]
        right = level[r, c + 1] + level[r + 1, c + 1]
        bx, x = _choose(left, right, x)
        c = c + bx
        by, y = _choose(level[r, c], level[r + 1, c], y)
        row, col = r + by, c
    return row, col, torch.stack([x, y], dim=1)


def hsw_lights(radiance: torch.Tensor, n: int, scramble_seed: int) -> LightSet:
    """N warped lights of one (3, H, W) map."""
    _, h, w = radiance.shape
    weights = sampling_weights(radiance)
    sobol = torch.quasirandom.SobolEngine(2, scramble=True, seed=scramble_seed)
    points = sobol.draw(n, dtype=torch.float64).to(radiance.device)
    rows, cols, offsets = warp_points(mip_pyramid(weights), points)
    # Padding cells have zero weight, so rows < H and cols < W; clamp guards rounding only.
    rows, cols = rows.clamp_max(h - 1), cols.clamp_max(w - 1)
    dirs = pixel_point_directions(rows, cols, offsets[:, 0], offsets[:, 1], h, w)
    return estimator_lights(radiance, weights, rows, cols, dirs, "hsw")


def _scramble_seed(seed: int, radiance: torch.Tensor) -> int:
    gen = frame_generator(seed, radiance.cpu(), "hsw")
    return int(torch.randint(0, 2**62, (1,), generator=gen))


def sample_hsw(batch: EnvMapBatch, n: int, *, seed: int = 0, params: NoParams = NoParams()) -> list[LightSet]:
    return [hsw_lights(frame, n, _scramble_seed(seed, frame)) for frame in batch.radiance]


register(
    "hsw",
    sample_hsw,
    NoParams,
    rank=6,
    paper_column=1,
    conserves_power=False,
    randomised=True,
    description="hierarchical sample warping of a (0,2)-sequence by the luminance mip-map, power L/(N pdf)",
    reference="Clarberg, Jarosz, Akenine-Moller & Jensen 2005, Wavelet importance sampling (paper ref. [4])",
)
