"""``renderers.render``: one scene, one view, one material, one or several light sets."""

from __future__ import annotations

import math
from typing import Sequence

import torch

from pipeline.core.envmap import check_map_shape
from pipeline.core.errors import EnvstrataError
from pipeline.core.lights import LightSet

from .camera import Camera, view_camera
from .light_upload import upload_lights
from .materials import Material, ambient_of_map
from .materials import material as make_material
from .raycaster import Skips, render_view
from .scenes import Scene, get_scene

#: Largest light power the float32 kernels can shade without overflowing.
FLOAT32_MAX = float(torch.finfo(torch.float32).max)


def resolve_ambient(ambient, envmap: torch.Tensor | None, total_power: torch.Tensor) -> torch.Tensor:
    """The ambient radiance A per light set, (S, 3) float64.

    Precedence: an explicit ``ambient`` (scalar or RGB triple) for every set; else the
    mean radiance of ``envmap`` (total_power/4π) for every set; else each set's own
    total power / 4π — the map's mean radiance for any power-conserving sampler, but
    pass ``envmap`` or ``ambient`` when comparing sets that do not conserve power.
    """
    count = total_power.shape[0]
    if ambient is not None:
        a = torch.as_tensor(ambient, dtype=torch.float64).flatten().cpu()
        if a.numel() not in (1, 3) or not torch.isfinite(a).all() or (a < 0).any():
            raise EnvstrataError(f"ambient must be a finite non-negative number or RGB triple, got {ambient!r}")
        return a.expand(3).reshape(1, 3).repeat(count, 1)
    if envmap is not None:
        return ambient_of_map(envmap).cpu().reshape(1, 3).repeat(count, 1)
    return total_power.double().cpu() / (4.0 * math.pi)


#: How a light is shaded: a direction, or the vMF lobe of its stratum (see renderers.materials).
LIGHT_MODELS = ("delta", "lobe")


def check_light_model(light_model: str, sets: Sequence[LightSet] = ()) -> str:
    """``light_model`` checked, and for "lobe" every set checked to carry lobes."""
    if light_model not in LIGHT_MODELS:
        raise EnvstrataError(f"light model must be one of {', '.join(LIGHT_MODELS)}, got {light_model!r}")
    if light_model == "lobe":
        for k, ls in enumerate(sets):
            if ls.sharpness is None:
                raise EnvstrataError(
                    f"light set {ls.method or k!r} has no lobes (a point sampler's, or a file before schema "
                    "version 3): light model 'lobe' needs lights from a stratifying sampler"
                )
    return light_model


def _check_lights(lights) -> tuple[list[LightSet], bool]:
    batched = isinstance(lights, (list, tuple))
    sets = list(lights) if batched else [lights]
    if not sets:
        raise EnvstrataError("render needs at least one light set")
    for k, ls in enumerate(sets):
        if not isinstance(ls, LightSet):
            raise EnvstrataError(f"lights[{k}] must be a LightSet, got {type(ls).__name__}")
        if not (torch.isfinite(ls.directions).all() and torch.isfinite(ls.power).all()):
            raise EnvstrataError(f"light set {ls.method or k!r} holds non-finite directions or power")
        if (ls.power < 0).any():
            raise EnvstrataError(f"light set {ls.method or k!r} holds negative power")
        if (ls.power > FLOAT32_MAX).any():
            # The kernels shade in float32: such a light would turn pixels into Inf.
            raise EnvstrataError(
                f"light set {ls.method or k!r} holds power above {FLOAT32_MAX:.3g}, beyond the renderer's float32 range"
            )
    return sets, batched


def render(
    scene: "str | Scene",
    lights: "LightSet | Sequence[LightSet]",
    width: int = 256,
    height: int = 256,
    material: "str | Material" = "diffuse",
    ks: float | None = None,
    ns: float | None = None,
    view: "int | Camera" = 0,
    device=None,
    envmap: torch.Tensor | None = None,
    ambient=None,
    skips: Skips = Skips(),
    reuse_visibility: bool = False,
    light_model: str = "delta",
) -> tuple[torch.Tensor, torch.Tensor]:
    """Ray-cast ``scene`` lit by ``lights``.

    Args:
        scene: a name (``ball``, ``girl``, ``tableset``, ``tree``), a mesh path or a Scene.
        lights: a LightSet, or a list of them for a batched render of one view.
        width, height: image size in pixels.
        material: ``diffuse``, ``phong`` (with ``ks``, ``ns``) or a :class:`Material`.
        view: 0 for the scene's camera, k ≥ 1 for the k-th of :func:`orbit_views`, or a Camera.
        device: torch device; default the lights' device. Warp runs there too.
        envmap: optional (3, H, W) map: background pixels show it, and it sets the ambient A.
        ambient: explicit ambient radiance A (number or RGB); see :func:`resolve_ambient`.
        skips: work-avoiding shortcuts (tests turn them off; results do not change).
        reuse_visibility: keep the shadow rays' answers in memory for a later render of the
            same view with the same light directions (any power, any material); the ground
            truth uses it, since its directions do not depend on the map.
        light_model: "delta" shades every light as a direction; "lobe" as the vMF lobe of
            its stratum (``LightSet.sharpness``; every set must carry lobes), with the shadow
            of its centre direction (see :mod:`renderers.materials`).

    Returns:
        image (height, width, 3) float32 linear radiance — or (S, height, width, 3) for a
        list of S light sets — and mask (height, width) bool, True on scene pixels.
    """
    scene = get_scene(scene)
    sets, batched = _check_lights(lights)
    check_light_model(light_model, sets)
    mat = make_material(material, ks, ns)
    if (
        isinstance(width, bool)
        or isinstance(height, bool)
        or int(width) != width
        or int(height) != height
        or width < 1
        or height < 1
    ):
        raise EnvstrataError(f"image size must be positive integers, got {width}x{height}")
    device = torch.device(device) if device is not None else sets[0].directions.device
    if envmap is not None:
        if envmap.dim() != 3:
            raise EnvstrataError(f"envmap must be one (3, H, W) map, got shape {tuple(envmap.shape)}")
        check_map_shape(envmap.shape, "envmap")
        envmap = envmap.to(device)
    camera = view_camera(scene, view)
    upload = upload_lights(sets, device)
    amb = resolve_ambient(ambient, envmap, upload.total_power)
    images, mask = render_view(
        scene, upload, camera, int(width), int(height), mat, amb, envmap, device, skips, reuse_visibility, light_model
    )
    return (images if batched else images[0]), mask
