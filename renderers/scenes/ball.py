"""The ``ball`` scene (Section 4.1): one sphere, no ground — convex, so nothing can shadow anything."""

from __future__ import annotations

from ..camera import Camera
from ..primitives import ellipsoid
from .base import Scene, register, scene_from_parts


def build_ball(seed: int = 0) -> Scene:
    """A unit sphere at the origin (96 × 192 lat-long tessellation, ~37k triangles)."""
    parts = [ellipsoid((0.0, 0.0, 0.0), (1.0, 1.0, 1.0), rings=96, segments=192)]
    camera = Camera(eye=(0.0, 0.0, 3.6), target=(0.0, 0.0, 0.0), fov_deg=40.0)
    return scene_from_parts(
        "ball", parts, camera, seed=seed, ground=False, occluders=False, orbit_elevation=(-60.0, 60.0)
    )


register("ball", build_ball, rank=1)
