"""Brute-force references the tests share, written from the README's conventions alone (not the code under test)."""

from __future__ import annotations

import numpy as np


def pixel_lights(x) -> tuple[np.ndarray, np.ndarray]:
    """Every pixel of a (3, H, W) map (array or CPU tensor) as a light: (H·W, 3) directions and
    (H·W, 3) float64 power. θ = π(i + ½)/H, φ = 2π(j + ½)/W, direction (sin θ sin φ, cos θ,
    −sin θ cos φ), power = radiance × (2π/W)(cos θ_top − cos θ_bottom)."""
    x = np.asarray(x, dtype=np.float64)
    _, h, w = x.shape
    theta = np.pi * (np.arange(h) + 0.5) / h
    phi = 2 * np.pi * (np.arange(w) + 0.5) / w
    t, p = np.meshgrid(theta, phi, indexing="ij")
    dirs = np.stack([np.sin(t) * np.sin(p), np.cos(t), -np.sin(t) * np.cos(p)], -1).reshape(-1, 3)
    edges = np.pi * np.arange(h + 1) / h
    omega = np.repeat((2 * np.pi / w) * (np.cos(edges[:-1]) - np.cos(edges[1:])), w)
    return dirs, x.reshape(3, -1).T * omega[:, None]
