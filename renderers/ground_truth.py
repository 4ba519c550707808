"""Ground truth: the render lit by every pixel of the map (the paper's Section 4), cached on disk.

``resolution="full"`` is the paper's protocol: every pixel of the (optionally rotated)
map is a directional light, rendered exactly and fast by :mod:`renderers.exact`, whose
shadow rays are kept per view, in memory and on disk beside these results. A
resolution (W, H) instead downsamples the map power-preservingly and renders every pixel
of that as a light (:func:`pipeline.core.lights.pixel_lights`) with the ordinary ray caster.
The ambient term and the background always come from the full-resolution (rotated) map,
so a ground truth and any sampler's render of the same map share the same A.

Results are cached as ``.npz`` files under ``cache_dir`` (default
``$ENVSTRATA_CACHE/gt`` or ``~/.cache/envstrata/gt``), keyed by scene geometry, view,
material, image size, map content hash, rotation, GT resolution and renderer version.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from pipeline.core.atomic import write_bytes_atomic
from pipeline.core.envmap import check_map_shape, content_hash, downsample, downsample_factor, rotate
from pipeline.core.errors import DAMAGED_NPZ, EnvstrataError
from pipeline.core.lights import LightSet, pixel_lights

from .api import render
from .camera import Camera, view_camera
from .exact import ExactStats, exact_render
from .materials import ambient_of_map
from .materials import material as make_material
from .scenes import Scene, get_scene

#: Bump when a change to the renderer changes pixels, so stale cache entries are ignored.
RENDERER_VERSION = 1
#: The version of the exact ("full") ground truth's pixels, in its cache keys.
EXACT_VERSION = 2  # 2: the Phong lobe of open blocks summed as a polynomial
#: The GT resolutions of the convergence report, (width, height).
CONVERGENCE_LEVELS = ((64, 32), (128, 64), (256, 128), (512, 256))


@dataclass(frozen=True)
class GroundTruthStats:
    """How one ground truth was made: read from the disk cache (``cached``) or computed, and for
    a full one computed, what the exact renderer did (rays cast, where its visibility came from)."""

    cached: bool
    exact: ExactStats | None = None


def default_cache_dir() -> Path:
    root = os.environ.get("ENVSTRATA_CACHE")
    return Path(root) / "gt" if root else Path.home() / ".cache" / "envstrata" / "gt"


def ground_truth_lights(radiance: torch.Tensor, resolution: tuple[int, int]) -> LightSet:
    """Every pixel of ``radiance`` downsampled to ``resolution`` = (width, height) as a light."""
    _, h, w = radiance.shape
    factor = downsample_factor(w, h, resolution)
    small = downsample(radiance, factor) if factor > 1 else radiance
    return pixel_lights(small)


def _camera_key(camera: Camera) -> dict:
    return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(camera).items()}


def ground_truth(
    scene: "str | Scene", envmap: torch.Tensor, resolution: "str | tuple[int, int]" = (256, 128), **kwargs
) -> tuple[torch.Tensor, torch.Tensor]:
    """Render ``scene`` lit by every pixel of ``envmap`` at the GT ``resolution``.

    Args:
        resolution: ``"full"`` (every pixel of the map a light, exact: see
            :mod:`renderers.exact`) or (width, height) of a downsampled map.
        envmap: (3, H, W) linear radiance, full resolution (background and ambient use it).
        rotation: degrees about +Y applied to the map first (pipeline.core.envmap.rotate).
        cache: read and write the disk cache; ``cache_dir`` overrides its location.
        progress: a full GT only: ``progress(done, total, rays)`` while the view's shadow rays
            are cast (:func:`renderers.exact.exact_render`); None: silent.
        Other arguments as :func:`renderers.render`.

    Returns:
        image (height, width, 3) float32 and mask (height, width) bool, on ``device``
        (default: the map's device).
    """
    image, mask, _ = ground_truth_entry(scene, envmap, resolution, **kwargs)
    return image, mask


def ground_truth_entry(
    scene: "str | Scene",
    envmap: torch.Tensor,
    resolution: "str | tuple[int, int]" = (256, 128),
    width: int = 256,
    height: int = 256,
    material="diffuse",
    ks: float | None = None,
    ns: float | None = None,
    view=0,
    rotation: float = 0.0,
    device=None,
    cache: bool = True,
    cache_dir: str | os.PathLike | None = None,
    progress=None,
) -> tuple[torch.Tensor, torch.Tensor, GroundTruthStats]:
    """:func:`ground_truth` plus how it was made (:class:`GroundTruthStats`)."""
    if not isinstance(envmap, torch.Tensor) or envmap.dim() != 3:
        raise EnvstrataError("ground truth needs one (3, H, W) environment map tensor")
    check_map_shape(envmap.shape, "environment map")
    scene = get_scene(scene)
    mat = make_material(material, ks, ns)
    device = torch.device(device) if device is not None else envmap.device
    camera = view_camera(scene, view)
    full = is_full(resolution)
    key = {
        "version": RENDERER_VERSION,
        "scene": scene.key,
        "camera": _camera_key(camera),
        "material": mat.key(),
        "image": [int(width), int(height)],
        "map": content_hash(envmap),
        "rotation": float(rotation),
        "resolution": "full" if full else [int(resolution[0]), int(resolution[1])],
    }
    if full:
        key["exact"] = EXACT_VERSION
    path = None
    folder = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    if cache:
        digest = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:32]
        path = folder / f"{scene.name}-{digest}.npz"
        hit = _read_cache(path, key)
        if hit is not None:
            return hit[0].to(device), hit[1].to(device), GroundTruthStats(cached=True)
    radiance = envmap.to(device)
    if rotation:
        radiance = rotate(radiance, float(rotation))
    exact = None
    if full:  # shadow rays kept in memory and, with the cache, on disk
        image, mask, exact = exact_render(
            scene,
            radiance,
            camera,
            int(width),
            int(height),
            mat,
            ambient_of_map(radiance),
            radiance,
            device,
            folder if cache else None,
            progress=progress,
        )
    else:
        lights = ground_truth_lights(radiance, resolution)
        # The GT light directions depend only on the resolution: later ground truths of this
        # view (other maps, rotations, materials) reuse these shadow rays' answers.
        image, mask = render(
            scene,
            lights,
            width,
            height,
            mat,
            view=camera,
            device=device,
            envmap=radiance,
            ambient=ambient_of_map(radiance),
            reuse_visibility=True,
        )
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        buffer = io.BytesIO()
        np.savez_compressed(
            buffer, image=image.cpu().numpy(), mask=mask.cpu().numpy(), key=json.dumps(key, sort_keys=True)
        )
        write_bytes_atomic(path, buffer.getvalue())
    return image, mask, GroundTruthStats(cached=False, exact=exact)


def is_full(resolution) -> bool:
    """Whether a GT resolution is ``"full"`` (every pixel of the map); anything else must be (W, H)."""
    if isinstance(resolution, str):
        if resolution != "full":
            raise EnvstrataError(f"ground-truth resolution must be 'full' or (width, height), got {resolution!r}")
        return True
    return False


def resolution_label(resolution, map_shape=None) -> str:
    """``"full"`` (with the map's WxH when ``map_shape`` is given) or ``"WxH"``."""
    if is_full(resolution):
        return f"full ({map_shape[-1]}x{map_shape[-2]})" if map_shape is not None else "full"
    return f"{int(resolution[0])}x{int(resolution[1])}"


def _read_cache(path: Path, key: dict) -> tuple[torch.Tensor, torch.Tensor] | None:
    if not path.is_file():
        return None
    try:
        with np.load(path) as data:
            if json.loads(str(data["key"])) != json.loads(json.dumps(key, sort_keys=True)):
                return None
            return torch.from_numpy(data["image"].copy()), torch.from_numpy(data["mask"].copy())
    except DAMAGED_NPZ:
        return None  # a damaged entry is recomputed and overwritten


@dataclass
class ConvergenceLevel:
    """One row of the convergence report."""

    resolution: "tuple[int, int] | str"  # (W, H) or "full"
    seconds: float
    cached: bool
    rmse_to_previous: float | None  # RMSE over scene pixels vs. the previous level
    relative_to_previous: float | None  # that RMSE / RMS of this level's scene pixels


def convergence_report(
    scene: "str | Scene", envmap: torch.Tensor, levels=CONVERGENCE_LEVELS, **kwargs
) -> list[ConvergenceLevel]:
    """Ground truth at increasing resolutions and the RMSE between successive ones.

    Levels the map cannot be downsampled to (larger than it, or not a divisor) are left
    out; ``"full"`` is the exact ground truth. Keyword arguments go to :func:`ground_truth`.
    When the RMSE between two levels is far below the differences between samplers, the
    coarser one is enough.
    """
    w = envmap.shape[-1]
    usable = [lv for lv in levels if lv == "full" or (lv[0] <= w and w % lv[0] == 0)]
    if not usable:
        raise EnvstrataError(f"none of the ground-truth levels {levels} divides the map width {w}")
    report, previous = [], None
    for level in usable:
        t0 = time.perf_counter()
        image, mask, made = ground_truth_entry(scene, envmap, resolution=level, **kwargs)
        seconds = time.perf_counter() - t0
        rmse = rel = None
        if previous is not None and mask.any():
            diff = (image - previous)[mask]
            rmse = float(diff.double().pow(2).mean().sqrt())
            rms = float(image[mask].double().pow(2).mean().sqrt())
            rel = rmse / rms if rms > 0 else math.inf
        report.append(ConvergenceLevel(level if level == "full" else tuple(level), seconds, made.cached, rmse, rel))
        previous = image
    return report


def format_convergence(report: list[ConvergenceLevel]) -> str:
    """The report as a small text table."""
    lines = ["GT resolution   seconds   RMSE vs previous   relative"]
    for row in report:
        res = resolution_label(row.resolution)
        secs = f"{row.seconds:8.2f}" + (" (cached)" if row.cached else "")
        if row.rmse_to_previous is None:
            lines.append(f"{res:>13}   {secs}")
        else:
            lines.append(f"{res:>13}   {secs}   {row.rmse_to_previous:16.4g}   {row.relative_to_previous:8.2%}")
    return "\n".join(lines)
