"""Ground truth: every pixel a directional light — registry name ``ground_truth``.

The paper's reference renderings light the scene with all 1024 × 512 pixels, each a
directional light at its centre with power radiance × Δω (:func:`pipeline.core.lights.pixel_lights`).
``n`` is not used: the light count is W·H of the (possibly downsampled) map.

Parameters (:class:`GroundTruthParams`):

    ========== ====================== ======= ==================================================
    name       type                   default meaning
    ========== ====================== ======= ==================================================
    resolution tuple[int, int] | None None    (W, H) of a power-preserving downsampled copy to
                                              light with (:func:`pipeline.core.envmap.downsample`,
                                              in float64); the map's width and height must be
                                              one and the same integer factor of it
    ========== ====================== ======= ==================================================
"""

from __future__ import annotations

from dataclasses import dataclass

from pipeline.core.envmap import EnvMapBatch, downsample, downsample_factor
from pipeline.core.lights import LightSet, pixel_lights

from .base import register


@dataclass(frozen=True)
class GroundTruthParams:
    """The parameters of the ground truth (the module docstring's table); ``resolution`` is
    checked against the map's size when it is sampled."""

    resolution: tuple[int, int] | None = None


def sample_ground_truth(
    batch: EnvMapBatch, n: int, *, seed: int = 0, params: GroundTruthParams = GroundTruthParams()
) -> list[LightSet]:
    radiance = batch.radiance
    resolution = params.resolution
    params = {}
    if resolution is not None:
        factor = downsample_factor(batch.width, batch.height, resolution, "ground_truth resolution")
        # In float64: a float32 downsampled map would hold the power to ~1e-8 only (README: 1e-9).
        radiance = downsample(radiance.double(), factor) if factor > 1 else radiance
        params["resolution"] = [radiance.shape[-1], radiance.shape[-2]]
    out = []
    for frame in radiance:
        lights = pixel_lights(frame)
        lights.params = dict(params)
        out.append(lights)
    return out


register(
    "ground_truth",
    sample_ground_truth,
    GroundTruthParams,
    rank=10,
    is_reference=True,
    description="ground truth: every pixel a directional light (optionally of a downsampled map)",
    reference="Feng et al., Tone-mapped mean-shift based environment map sampling, sec. 4 (reference renderings)",
)
