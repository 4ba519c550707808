"""Scene-aware sampling from the experiments' side: the receptance of the scene a run renders.

Samplers never import renderers (:mod:`pipeline.samplers` takes the receptance as data);
this module computes it (:func:`renderers.receptance.receptance`, cached per view) for the
scene, view and image size a run renders, and offers :func:`sample_for_scene`, the Python
form of ``envstrata sample --for-scene SCENE --view K``.
"""

from __future__ import annotations

import torch

from pipeline.core.envmap import EnvMapBatch, total_power
from pipeline.core.lights import LightSet
from pipeline.samplers import sample

from .spec import Frame, RunSettings


def scene_receptance(scene, view, width: int, height: int, map_height: int, map_width: int, device) -> torch.Tensor:
    """(map_height, map_width) float64 receptance of ``scene`` seen from ``view`` at width × height."""
    from renderers.receptance import receptance  # the renderer only once a scene is asked for

    return receptance(scene, view, width, height, map_height, map_width, device)


def run_receptance(settings: RunSettings, frames: list[Frame], batch: EnvMapBatch) -> torch.Tensor | None:
    """(B, H, W) receptance of each frame's view for a ``--scene-aware`` run, else None."""
    if not settings.scene_aware:
        return None
    maps = [
        scene_receptance(
            settings.scene,
            f.setting(settings, "view"),
            settings.width,
            settings.height,
            *batch.radiance.shape[-2:],
            batch.device,
        )
        for f in frames
    ]
    return torch.stack(maps)


def dropped_fraction(lights: LightSet, radiance: torch.Tensor) -> float:
    """The share of the map's power (RGB summed) that scene-aware sampling left out; 0 without it."""
    if lights.power_dropped is None:
        return 0.0
    total = float(total_power(radiance).sum())
    return float(lights.power_dropped.sum()) / total if total > 0 else 0.0


def sample_for_scene(
    envmap_batch, n: int, method: str = "tmms", scene="girl", view=0, width: int = 256, height: int = 256, **kwargs
) -> list[LightSet]:
    """:func:`pipeline.samplers.sample` for what ``scene`` shows from ``view`` at ``width`` × ``height``:
    directions no visible point receives are left out (their power in ``power_dropped``)."""
    batch = EnvMapBatch.of(envmap_batch)
    v = scene_receptance(scene, view, width, height, batch.height, batch.width, batch.device)
    return sample(batch, n, method=method, receptance=v, **kwargs)
