"""From a partition of the map to lights: shared by the stratifying baselines.

Median cut, the Q²-tree, FHIS, structured importance sampling and lightcuts all end the
same way: every pixel belongs to one region (a label map), and each region becomes one
directional light whose RGB power is Σ radiance × Δω over its pixels (float64), so the
lights' powers sum to the map's power exactly. They differ only in where the light points:
the region's *energy centroid* (median cut, Q²-tree, FHIS) or a chosen pixel (structured's
k-centre, lightcuts' representative), so :func:`region_lights` takes either.
"""

from __future__ import annotations

import torch

from pipeline.core.envmap import directions, luminance, row_solid_angles
from pipeline.core.errors import EnvstrataError
from pipeline.core.lights import LightSet, stratum_power

#: A centroid vector shorter than this fraction of its weight is "no direction" (e.g. a
#: region wrapping the whole sphere): fall back to a weaker definition.
_DEGENERATE = 1e-9


def _normalised_or_nan(vec: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    """vec (K, 3) / |vec|, NaN rows where |vec| ≤ _DEGENERATE × weight (K,)."""
    norm = torch.linalg.norm(vec, dim=1)
    ok = (norm > _DEGENERATE * weight) & (norm > 0)
    out = vec / norm.clamp_min(1e-300)[:, None]
    return torch.where(ok[:, None], out, torch.full_like(out, float("nan")))


def energy_centroids(radiance: torch.Tensor, labels: torch.Tensor, n: int,
                     fallback: torch.Tensor | None = None) -> torch.Tensor:
    """Energy centroid direction (n, 3) float64 of every region, seam-free.

    The centroid is Σ (luminance × Δω) d / |Σ (luminance × Δω) d| over the region's
    pixel-centre directions d, a mean of unit vectors, so a region astride the longitude
    seam or around a pole gets its true centre, not the mean of its (θ, φ). A region with
    no energy uses its solid-angle centroid instead; one whose centroid vanishes (it wraps
    the sphere) uses its first pixel; an empty region (no pixel) uses ``fallback`` (n, 3).
    """
    _, h, w = radiance.shape
    dev = radiance.device
    d = directions(h, w, device=dev, dtype=torch.float64).reshape(-1, 3)
    omega = row_solid_angles(h, w, device=dev)[:, None].expand(h, w).reshape(-1)
    energy = luminance(radiance.double()).reshape(-1) * omega
    idx = labels.reshape(-1).long().to(dev)

    def sums(weight: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        vec = torch.zeros(n, 3, dtype=torch.float64, device=dev).index_add_(0, idx, d * weight[:, None])
        tot = torch.zeros(n, dtype=torch.float64, device=dev).index_add_(0, idx, weight)
        return vec, tot

    by_energy = _normalised_or_nan(*sums(energy))
    by_area = _normalised_or_nan(*sums(omega))
    first = torch.full((n,), h * w, dtype=torch.int64, device=dev)
    first.scatter_reduce_(0, idx, torch.arange(h * w, device=dev), reduce="amin")
    empty = first == h * w
    if bool(empty.any()) and fallback is None:
        raise EnvstrataError(f"{int(empty.sum())} of {n} regions hold no pixel and no fallback direction was given")
    by_pixel = d[first.clamp_max(h * w - 1)]
    if fallback is not None:
        by_pixel = torch.where(empty[:, None], fallback.to(dev, torch.float64), by_pixel)
    out = torch.where(torch.isnan(by_area), by_pixel, by_area)
    return torch.where(torch.isnan(by_energy), out, by_energy)


def region_lights(radiance: torch.Tensor, labels: torch.Tensor, n: int, method: str,
                  light_directions: torch.Tensor | None = None, fallback: torch.Tensor | None = None,
                  params: dict | None = None) -> LightSet:
    """One light per region of ``labels`` (H, W) in [0, n): power = the region's Σ radiance × Δω.

    Directions are ``light_directions`` (n, 3) when given, else the energy centroids (see
    :func:`energy_centroids`, which uses ``fallback`` for regions without pixels).
    """
    power = stratum_power(radiance, labels, n)
    dirs = light_directions if light_directions is not None else energy_centroids(radiance, labels, n, fallback)
    return LightSet(dirs.to(torch.float64), power, labels.to(torch.int32), method=method, params=dict(params or {}))
