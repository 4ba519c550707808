"""Pinhole cameras: look-at, vertical field of view, primary rays, and orbit viewpoints."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from pipeline.core.errors import EnvstrataError


@dataclass(frozen=True)
class Camera:
    """A pinhole camera at ``eye`` looking at ``target``; ``fov_deg`` is the vertical field of view.

    Image rows go top to bottom, columns left to right; the camera's up is ``up``
    projected perpendicular to the viewing direction. Units are the scene's (metres).
    """

    eye: tuple[float, float, float]
    target: tuple[float, float, float]
    up: tuple[float, float, float] = (0.0, 1.0, 0.0)
    fov_deg: float = 40.0

    def __post_init__(self):
        if not 0 < self.fov_deg < 180:
            raise EnvstrataError(f"camera field of view must be in (0, 180) degrees, got {self.fov_deg}")
        if np.linalg.norm(np.subtract(self.target, self.eye)) == 0:
            raise EnvstrataError("camera eye and target coincide")

    def basis(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(forward, right, up) unit vectors, float64 (3,) each."""
        forward = np.subtract(self.target, self.eye).astype(np.float64)
        forward /= np.linalg.norm(forward)
        right = np.cross(forward, np.asarray(self.up, dtype=np.float64))
        if np.linalg.norm(right) < 1e-9:
            raise EnvstrataError("camera up is parallel to the viewing direction")
        right /= np.linalg.norm(right)
        return forward, right, np.cross(right, forward)

    def rays(self, width: int, height: int, device=None) -> tuple[torch.Tensor, torch.Tensor]:
        """Ray origin (3,) and unit directions (H·W, 3), float32, through the pixel centres."""
        if width < 1 or height < 1:
            raise EnvstrataError(f"image size must be positive, got {width}x{height}")
        forward, right, up = (torch.as_tensor(a, dtype=torch.float64, device=device) for a in self.basis())
        tan_half = math.tan(math.radians(self.fov_deg) / 2.0)
        x = (
            ((torch.arange(width, dtype=torch.float64, device=device) + 0.5) * (2.0 / width) - 1.0)
            * tan_half
            * width
            / height
        )
        y = (1.0 - (torch.arange(height, dtype=torch.float64, device=device) + 0.5) * (2.0 / height)) * tan_half
        d = forward + x[None, :, None] * right + y[:, None, None] * up
        d = d / d.norm(dim=-1, keepdim=True)
        origin = torch.as_tensor(self.eye, dtype=torch.float32, device=device)
        return origin, d.reshape(-1, 3).float().contiguous()


def orbit_camera(target, distance: float, azimuth_deg: float, elevation_deg: float, fov_deg: float) -> Camera:
    """A camera ``distance`` from ``target`` at an azimuth (from +Z towards +X) and elevation."""
    a, e = math.radians(azimuth_deg), math.radians(elevation_deg)
    offset = distance * np.array([math.cos(e) * math.sin(a), math.sin(e), math.cos(e) * math.cos(a)])
    eye = tuple(float(v) for v in np.add(target, offset))
    return Camera(eye=eye, target=tuple(float(v) for v in target), fov_deg=fov_deg)


def orbit_views(scene, count: int, seed: int = 0) -> list[Camera]:
    """``count`` reproducible random viewpoints around ``scene`` (the paper's 20 per scene).

    Each view keeps the default camera's distance to its target and field of view and
    draws an azimuth in [0, 360) and an elevation in the scene's ``orbit_elevation``
    range. View k depends only on (seed, k), so ``orbit_views(s, 5)`` is a prefix of
    ``orbit_views(s, 20)``.
    """
    if count < 0:
        raise EnvstrataError(f"orbit view count must be >= 0, got {count}")
    return [orbit_view(scene, k, seed) for k in range(count)]


#: The largest orbit view index ``--view`` takes (view k costs the same for every k).
MAX_ORBIT_VIEW = 1_000_000


def orbit_view(scene, k: int, seed: int = 0) -> Camera:
    """The ``k``-th (from 0) of :func:`orbit_views`, computed alone: it depends only on (seed, k)."""
    base = scene.camera
    distance = float(np.linalg.norm(np.subtract(base.eye, base.target)))
    lo, hi = scene.orbit_elevation
    rng = np.random.default_rng([seed, k])
    azimuth = rng.uniform(0.0, 360.0)
    elevation = rng.uniform(lo, hi)
    return orbit_camera(base.target, distance, azimuth, elevation, base.fov_deg)


def view_camera(scene, view) -> Camera:
    """``view`` 0 is the scene's default camera, k ≥ 1 the k-th orbit view (seed 0), or a Camera."""
    if isinstance(view, Camera):
        return view
    if isinstance(view, bool) or not isinstance(view, (int, np.integer)) or not 0 <= view <= MAX_ORBIT_VIEW:
        raise EnvstrataError(
            f"view must be 0 (default camera), an orbit index from 1 to {MAX_ORBIT_VIEW} or a Camera, got {view!r}"
        )
    if view == 0:
        return scene.camera
    return orbit_view(scene, int(view) - 1)
