"""The ``girl`` scene (Sections 4.2, 4.4): a stylised standing girl (head, hair with pigtails, torso,
pleated dress, arms, hands, legs, feet) on a ground plane."""

from __future__ import annotations

import numpy as np

from ..camera import Camera
from ..primitives import Part, ellipsoid, lathe, limb
from .base import Scene, register, scene_from_parts


def build_girl(seed: int = 0) -> Scene:
    """A stylised girl about 1.45 m tall facing +Z, standing on the ground (~50k triangles)."""
    parts: list[Part] = []
    for side in (-1.0, 1.0):
        x = 0.085 * side
        # Shoes: flattened ellipsoids, toes towards +Z.
        parts.append(ellipsoid((x, 0.045, 0.03), (0.052, 0.045, 0.11), 16, 32))
        # Legs: shin and thigh, knees slightly apart.
        parts.append(limb((x, 0.07, 0.0), (x * 1.03, 0.40, 0.005), 0.036, 0.043, 24, 6))
        parts.append(limb((x * 1.03, 0.40, 0.005), (x * 0.95, 0.70, 0.0), 0.045, 0.062, 24, 6))
        # Socks' cuffs.
        parts.append(
            lathe([(0.0, 0.0), (0.041, 0.0), (0.043, 0.02), (0.041, 0.04), (0.0, 0.04)], 24).transformed(
                translation=(x, 0.09, 0.0)
            )
        )
        # Arms: puff sleeve, upper arm, forearm, hand.
        shoulder = np.array([0.165 * side, 1.06, 0.0])
        elbow = np.array([0.215 * side, 0.83, 0.03])
        wrist = np.array([0.235 * side, 0.63, 0.07])
        parts.append(ellipsoid(shoulder + [0.01 * side, -0.02, 0.0], (0.07, 0.065, 0.07), 16, 32))
        parts.append(limb(shoulder, elbow, 0.036, 0.031, 20, 5))
        parts.append(limb(elbow, wrist, 0.031, 0.026, 20, 5))
        parts.append(ellipsoid(wrist + [0.005 * side, -0.05, 0.01], (0.028, 0.05, 0.035), 12, 24))
        # Pigtails: a hair tie and a braid hanging behind the shoulders.
        tie = np.array([0.125 * side, 1.31, -0.05])
        parts.append(ellipsoid(tie, (0.035, 0.035, 0.035), 10, 20))
        parts.append(limb(tie, tie + [0.04 * side, -0.12, -0.02], 0.045, 0.05, 20, 5))
        parts.append(limb(tie + [0.04 * side, -0.12, -0.02], tie + [0.05 * side, -0.26, -0.03], 0.05, 0.022, 20, 5))
    # Dress: a pleated skirt from the waist to the knees, and the bodice up to the neck.
    pleats = lambda phi, y: 1.0 + 0.06 * np.clip((0.84 - y) / 0.4, 0.0, 1.0) * np.cos(14.0 * phi)  # noqa: E731
    skirt = [(0.0, 0.47), (0.29, 0.47), (0.305, 0.49), (0.26, 0.58), (0.2, 0.7), (0.15, 0.8), (0.135, 0.86)]
    bodice = [(0.135, 0.86), (0.13, 0.9), (0.145, 0.98), (0.15, 1.04), (0.13, 1.09), (0.07, 1.12), (0.0, 1.125)]
    profile = np.array(skirt + bodice[1:])
    fine = np.stack(
        [np.interp(np.linspace(0, len(profile) - 1, 60), np.arange(len(profile)), profile[:, c]) for c in range(2)], -1
    )
    parts.append(lathe(fine, 112, wobble=pleats).transformed(scale=(1.0, 1.0, 0.8)))
    # Neck and head; the face points along +Z.
    parts.append(limb((0.0, 1.08, 0.0), (0.0, 1.19, 0.0), 0.038, 0.04, 20, 4))
    parts.append(ellipsoid((0.0, 1.29, 0.01), (0.115, 0.128, 0.118), 56, 112))
    parts.append(ellipsoid((0.0, 1.275, 0.122), (0.014, 0.018, 0.018), 8, 16))  # nose
    for side in (-1.0, 1.0):
        parts.append(ellipsoid((0.113 * side, 1.28, 0.0), (0.016, 0.03, 0.02), 8, 16))  # ears
    # Hair: a cap over the back and top of the head, with a fringe above the brow.
    cap = ellipsoid((0.0, 1.3, -0.005), (0.127, 0.14, 0.13), 48, 96)
    v = cap.vertices
    keep = np.all((v[cap.faces, 2] < 0.045) | (v[cap.faces, 1] > 1.335), axis=1)
    parts.append(Part(v, cap.faces[keep]))
    camera = Camera(eye=(0.9, 1.25, 2.75), target=(0.0, 0.66, 0.0), fov_deg=36.0)
    return scene_from_parts("girl", parts, camera, seed=seed, ground_extent=12.0)


register("girl", build_girl, rank=2)
