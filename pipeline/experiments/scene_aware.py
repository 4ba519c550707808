"""Scene-aware sampling from the experiments' side: the receptance of the scene a run renders.

Samplers never import renderers (:mod:`pipeline.samplers` takes the receptance as data);
this module computes it (:func:`renderers.receptance.receptance`, cached per view) for the
scene, view and image size a run renders, the normals that view shows (:func:`scene_normals`,
which a scene-aware target error is taken over), and offers :func:`sample_for_scene`, the
Python form of ``envstrata sample --for-scene SCENE --view K``.
"""

from __future__ import annotations

import torch

from pipeline.core.envmap import EnvMapBatch, total_power
from pipeline.core.kept import Kept
from pipeline.core.lights import LightSet
from pipeline.metrics import NormalSet, fibonacci_sphere
from pipeline.samplers import sample

from .spec import Frame, RunSettings


def scene_receptance(scene, view, width: int, height: int, map_height: int, map_width: int, device) -> torch.Tensor:
    """(map_height, map_width) float64 receptance of ``scene`` seen from ``view`` at width × height."""
    from renderers.receptance import receptance  # the renderer only once a scene is asked for

    return receptance(scene, view, width, height, map_height, map_width, device)


#: Bins of :func:`scene_normals`: the visible normals are gathered on a Fibonacci sphere of this many.
NORMAL_BINS = 256


def scene_normals(scene, view, width: int, height: int, device="cpu", bins: int = NORMAL_BINS) -> NormalSet:
    """The shading normals ``scene`` shows from ``view`` at ``width`` × ``height``, as at most
    ``bins`` normals weighted by the image pixels that show them.

    Each visible pixel's normal goes to the nearest of ``bins`` Fibonacci directions; a bin
    is represented by the mean of its normals, weighted by its pixel count (empty bins are
    dropped). A lighting error over this set weighs normals as an image error weighs pixels.
    """
    from renderers.camera import view_camera
    from renderers.receptance import view_key
    from renderers.scenes import get_scene

    scene = get_scene(scene)
    camera = view_camera(scene, view)
    key = view_key(scene, camera, width, height, torch.device(device)) + (int(bins),)
    return _NORMALS.get(key, lambda: _binned_normals(scene, camera, view, width, height, torch.device(device), bins))


#: The shown normals of the last views asked for (a sequence asks once per frame).
_NORMALS: "Kept[NormalSet]" = Kept(16)


def _binned_normals(scene, camera, view, width: int, height: int, device: torch.device, bins: int) -> NormalSet:
    from renderers.receptance import visible_points

    _, normals, _, weight = visible_points(scene, camera, width, height, device)
    if normals.shape[0] == 0:
        from pipeline.core.errors import EnvstrataError

        raise EnvstrataError(f"{scene.name}: view {view} shows no point of the scene")
    centres = fibonacci_sphere(bins, device=normals.device)
    nearest = torch.cat([(part @ centres.T).argmax(1) for part in normals.split(1 << 14)])
    total = torch.zeros(bins, dtype=torch.float64, device=normals.device).index_add_(0, nearest, weight)
    mean = torch.zeros((bins, 3), dtype=torch.float64, device=normals.device)
    mean.index_add_(0, nearest, normals * weight[:, None])
    used = total > 0
    return NormalSet(mean[used] / mean[used].norm(dim=1, keepdim=True).clamp_min(1e-300), total[used])


def run_normals(settings: RunSettings, frames: list[Frame]) -> list[NormalSet] | None:
    """Per frame, the normals its view shows (:func:`scene_normals`) for a ``--scene-aware`` run, else None."""
    if not settings.scene_aware:
        return None
    return [scene_normals(settings.scene, f.setting(settings, "view"), settings.width, settings.height) for f in frames]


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
