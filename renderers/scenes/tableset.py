"""The ``tableset`` scene: a round table with four chairs, plates, cups and a fruit bowl on a floor."""

from __future__ import annotations

import math

import numpy as np

from ..camera import Camera
from ..primitives import Part, box, ellipsoid, lathe, rotation_y, torus_arc
from .base import Scene, register, scene_from_parts


def _chair(angle_deg: float, distance: float) -> list[Part]:
    """A chair facing the table centre from ``distance`` at ``angle_deg`` about +Y."""
    local: list[Part] = [box((0.0, 0.45, 0.0), (0.42, 0.04, 0.42))]
    for sx in (-1, 1):
        for sz in (-1, 1):
            local.append(box((0.18 * sx, 0.215, 0.18 * sz), (0.035, 0.43, 0.035)))
        local.append(box((0.18 * sx, 0.72, 0.19), (0.035, 0.5, 0.035)))  # back posts
    for y in (0.62, 0.76, 0.9):
        local.append(box((0.0, y, 0.19), (0.36, 0.05, 0.025)))  # back slats
    rot = rotation_y(angle_deg)
    offset = rot @ np.array([0.0, 0.0, distance])
    return [p.transformed(rot, offset) for p in local]


def _cup(position, angle_deg: float) -> list[Part]:
    wall = [
        (0.0, 0.0),
        (0.028, 0.0),
        (0.036, 0.02),
        (0.041, 0.075),
        (0.042, 0.08),
        (0.037, 0.08),
        (0.034, 0.02),
        (0.025, 0.008),
        (0.0, 0.008),
    ]
    # An arc of 200° in the XY plane, turned to open towards the cup's wall on +X.
    a = math.radians(-100.0)
    turn = np.array([[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0], [0.0, 0.0, 1.0]])
    handle = torus_arc(0.024, 0.006, 200.0, 24, 10).transformed(turn, (0.04, 0.045, 0.0))
    rot = rotation_y(angle_deg)
    pos = np.asarray(position, dtype=np.float64)
    return [lathe(wall, 40).transformed(rot, pos), handle.transformed(rot, pos)]


def build_tableset(seed: int = 0) -> Scene:
    """A round table set for four, with chairs, on a floor (~40k triangles)."""
    top_y = 0.74
    parts: list[Part] = [
        lathe([(0.0, top_y - 0.04), (0.58, top_y - 0.04), (0.6, top_y - 0.02), (0.58, top_y), (0.0, top_y)], 128),
        lathe(
            [
                (0.0, 0.0),
                (0.3, 0.0),
                (0.3, 0.03),
                (0.08, 0.06),
                (0.05, 0.1),
                (0.045, top_y - 0.04),
                (0.0, top_y - 0.04),
            ],
            64,
        ),
    ]
    rng = np.random.default_rng(seed)
    for k in range(4):
        angle = 90.0 * k + 45.0
        parts += _chair(angle, 0.78)
        rot = rotation_y(angle)
        plate_at = rot @ np.array([0.0, top_y, 0.36])
        plate = [(0.0, 0.0), (0.07, 0.0), (0.115, 0.014), (0.12, 0.018), (0.113, 0.018), (0.07, 0.006), (0.0, 0.006)]
        parts.append(lathe(plate, 64).transformed(translation=plate_at))
        parts += _cup(rot @ np.array([0.17, top_y, 0.3]), angle + rng.uniform(-20.0, 20.0))
    # Centrepiece: a bowl of fruit.
    bowl = [
        (0.0, 0.0),
        (0.05, 0.0),
        (0.11, 0.04),
        (0.14, 0.09),
        (0.133, 0.09),
        (0.1, 0.045),
        (0.045, 0.007),
        (0.0, 0.007),
    ]
    parts.append(lathe(bowl, 64).transformed(translation=(0.0, top_y, 0.0)))
    for k in range(6):
        a = 2 * math.pi * k / 6 + rng.uniform(-0.2, 0.2)
        parts.append(ellipsoid((0.065 * math.cos(a), top_y + 0.06, 0.065 * math.sin(a)), (0.037, 0.035, 0.037), 12, 24))
    parts.append(ellipsoid((0.0, top_y + 0.11, 0.0), (0.04, 0.038, 0.04), 12, 24))
    camera = Camera(eye=(1.2, 1.75, 2.2), target=(0.0, 0.42, 0.0), fov_deg=40.0)
    return scene_from_parts("tableset", parts, camera, seed=seed, ground_extent=12.0, orbit_elevation=(15.0, 45.0))


register("tableset", build_tableset, rank=3)
