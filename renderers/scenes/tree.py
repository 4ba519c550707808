"""The ``tree`` scene: a trunk with seeded random branches and foliage clusters on a ground plane."""

from __future__ import annotations

import math

import numpy as np

from ..camera import Camera
from ..primitives import Part, displaced_blob, lathe, limb
from .base import Scene, register, scene_from_parts


def build_tree(seed: int = 0) -> Scene:
    """A trunk with two levels of seeded random branches and lumpy foliage clusters (~45k triangles)."""
    rng = np.random.default_rng(seed)
    trunk_top = np.array([0.0, 1.25, 0.0])
    parts: list[Part] = [
        lathe([(0.0, 0.0), (0.2, 0.0), (0.13, 0.08), (0.11, 0.3), (0.09, 1.0), (0.075, 1.25), (0.0, 1.3)], 32),
    ]
    tips = []
    n_main = 5
    for k in range(n_main):
        az = 2 * math.pi * (k + rng.uniform(-0.2, 0.2)) / n_main
        up = math.radians(rng.uniform(35.0, 55.0))
        d = np.array([math.cos(up) * math.sin(az), math.sin(up), math.cos(up) * math.cos(az)])
        start = trunk_top - [0.0, rng.uniform(0.0, 0.25), 0.0]
        end = start + d * rng.uniform(0.6, 0.8)
        parts.append(limb(start, end, 0.055, 0.035, 16, 3))
        for _ in range(2):
            d2 = d + rng.normal(size=3) * 0.5 + [0.0, 0.3, 0.0]
            d2 /= np.linalg.norm(d2)
            tip = end + d2 * rng.uniform(0.35, 0.5)
            parts.append(limb(end, tip, 0.032, 0.018, 12, 3))
            tips.append(tip)
    for tip in tips:
        parts.append(displaced_blob(tip + [0.0, 0.08, 0.0], rng.uniform(0.28, 0.38), rng, rings=24, segments=48))
    parts.append(displaced_blob(trunk_top + [0.0, 0.45, 0.0], 0.5, rng, rings=32, segments=64))
    camera = Camera(eye=(0.0, 1.6, 5.2), target=(0.0, 1.05, 0.0), fov_deg=42.0)
    return scene_from_parts("tree", parts, camera, seed=seed, ground_extent=15.0, orbit_elevation=(5.0, 35.0))


register("tree", build_tree, rank=4)
