"""Scene-aware sampling: the directions a scene cannot receive are cut out of the map.

:func:`pipeline.samplers.sample` applies this to every method when given ``receptance=``.

A receptance (:mod:`renderers.receptance` computes one for a scene and view; samplers never
import renderers, so it arrives as data) is an (H, W) or (B, H, W) tensor of weights ≥ 0 per
map pixel, 0 exactly where no visible point of the scene receives that direction.

Every method then samples the map with those pixels set to 0, so that:

- the stratifying methods (tmms, tmms_temporal, median_cut, q2tree, structured, lightcuts,
  fhis) stratify only directions with V > 0 — a V = 0 pixel carries no power into any
  stratum, splits nothing and draws no light towards it;
- hsw and mcis, whose samples follow the map's luminance × solid angle, draw none there
  (their importance is the map's times [V > 0]).

Power stays Σ radiance × Δω over each stratum's V > 0 pixels; the power of the V = 0
pixels is what is dropped (:attr:`LightSet.power_dropped`). A stratum that straddles a zero
boundary may have its placement (e.g. an energy-weighted mean direction) fall on a V = 0
pixel, where it would light nothing: such a light is moved to the received pixel of its
stratum nearest to it (:func:`place_received`). Only V's zeros are used, not its values:
a receptance with no zero leaves every method's lights bit-identical.
"""

from __future__ import annotations

import torch

from .envmap import EnvMapBatch, directions, directions_to_pixels, total_power
from .errors import EnvstrataError
from .lights import LightSet


def check_receptance(receptance, batch: EnvMapBatch) -> torch.Tensor:
    """The receptance as a (B, H, W) bool mask of received pixels on the batch's device."""
    size = (batch.height, batch.width)
    if (
        not isinstance(receptance, torch.Tensor)
        or tuple(receptance.shape[-2:]) != size
        or receptance.dim() not in (2, 3)
    ):
        got = tuple(receptance.shape) if isinstance(receptance, torch.Tensor) else type(receptance).__name__
        raise EnvstrataError(f"receptance must be an {size[0]}x{size[1]} map per frame (H, W) or (B, H, W), got {got}")
    if receptance.dim() == 3 and receptance.shape[0] != len(batch):
        raise EnvstrataError(f"receptance holds {receptance.shape[0]} maps for a batch of {len(batch)} frames")
    if not bool(torch.isfinite(receptance).all()) or bool((receptance < 0).any()):
        raise EnvstrataError("receptance must be finite and >= 0")
    mask = receptance.to(batch.device) > 0
    return mask.expand(len(batch), *size) if mask.dim() == 2 else mask


def cut(batch: EnvMapBatch, mask: torch.Tensor) -> tuple[EnvMapBatch, torch.Tensor]:
    """The batch with unreceived pixels set to 0, and the power dropped (B, 3) float64."""
    radiance = batch.radiance
    kept = torch.where(mask[:, None], radiance, torch.zeros((), dtype=radiance.dtype, device=radiance.device))
    dropped = total_power(torch.where(mask[:, None], torch.zeros_like(radiance), radiance))
    return EnvMapBatch(kept, list(batch.names)), dropped


def place_received(lights: LightSet, mask: torch.Tensor) -> None:
    """Move each light with power that points at an unreceived pixel of ``mask`` (H, W) to the
    received pixel of its stratum (of the map, without labels) nearest to it, in place."""
    h, w = mask.shape
    row, col = directions_to_pixels(lights.directions, h, w)
    mask = mask.to(lights.directions.device)
    stray = (~mask[row, col] & (lights.power.sum(1) > 0)).nonzero().flatten().tolist()
    if not stray:
        return
    grid = directions(h, w, device=mask.device, dtype=torch.float64).reshape(-1, 3)
    flat = mask.reshape(-1)
    labels = None if lights.labels is None else lights.labels.to(mask.device).reshape(-1)
    for k in stray:
        allowed = flat if labels is None else flat & (labels == k)
        if not bool(allowed.any()):
            allowed = flat
        closeness = torch.where(allowed, grid @ lights.directions[k].to(grid.device), -2.0)
        lights.directions[k] = grid[int(closeness.argmax())].to(lights.directions.device)
