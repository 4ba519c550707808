"""The exact ground truth at a realistic size against a brute force that shares none of its code.

The ball (Section 4.1: no ground, convex, so nothing shadows) at 64×64 under a 256×128 map:
every one of the map's 32,768 pixels is a light. The brute force makes its own primary rays
from the camera's documented convention (pinhole, vertical field of view, rows top to
bottom, rays through pixel centres), intersects them with the scene's triangles by
Möller–Trumbore in float64 numpy, interpolates the corner normals itself, places every map
pixel as a light from the README's conventions (θ = π(i + ½)/H, φ = 2π(j + ½)/W, direction
(sin θ sin φ, cos θ, −sin θ cos φ), power = radiance × (2π/W)(cos θ_top − cos θ_bottom)),
and sums Table 1's shading (ka·A + Σ_l (kd/π + ks (ns + 2)/(2π) (r·ω)^ns) (n·ω) E_l over the
lights above both horizons, A the map's mean radiance) over all of them in float64.
The renderer's primary hits are float32, so pixels agree to float32 precision, not bits.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from pipeline.core.synthetic import sky_with_sun
from renderers.ground_truth import ground_truth
from renderers.materials import material
from renderers.scenes import get_scene
from tests.brute_force import pixel_lights

SIZE = 64
MAP_HEIGHT = 128


def _rays(camera, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """Origin (3,) and unit directions (H·W, 3), float64, written from the Camera docstring."""
    eye, target, up = (np.asarray(v, np.float64) for v in (camera.eye, camera.target, camera.up))
    forward = (target - eye) / np.linalg.norm(target - eye)
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    true_up = np.cross(right, forward)
    t = math.tan(math.radians(camera.fov_deg) / 2)
    x = ((np.arange(width) + 0.5) / width * 2 - 1) * t * width / height
    y = (1 - (np.arange(height) + 0.5) / height * 2) * t
    d = forward + x[None, :, None] * right + y[:, None, None] * true_up
    d = d.reshape(-1, 3)
    return eye, d / np.linalg.norm(d, axis=1, keepdims=True)


def _intersect(eye, dirs, vertices, faces, corner_normals):
    """Nearest triangle hit per ray (Möller–Trumbore, float64): hit mask, point, shading normal
    (corner normals interpolated, normalised) and face normal, both turned towards the eye."""
    v0, v1, v2 = (vertices[faces[:, k]].astype(np.float64) for k in range(3))
    e1, e2 = v1 - v0, v2 - v0
    n = len(dirs)
    best_t = np.full(n, np.inf)
    best_f = np.full(n, -1)
    best_uv = np.zeros((n, 2))
    s = eye - v0  # (F, 3)
    q = np.cross(s, e1)  # (F, 3)
    for start in range(0, n, 64):
        d = dirs[start : start + 64]  # (R, 3)
        p = np.cross(d[:, None, :], e2[None])  # (R, F, 3)
        det = (p * e1[None]).sum(-1)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / det
            u = (p * s[None]).sum(-1) * inv
            v = (d @ q.T) * inv
            t = (e2 * q).sum(-1)[None, :] * inv
        ok = (np.abs(det) > 1e-14) & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 1e-9)
        t = np.where(ok, t, np.inf)
        f = t.argmin(1)
        rows = np.arange(len(d))
        tt = t[rows, f]
        hit = np.isfinite(tt)
        sl = slice(start, start + len(d))
        best_t[sl] = np.where(hit, tt, np.inf)
        best_f[sl] = np.where(hit, f, -1)
        best_uv[sl] = np.stack([u[rows, f], v[rows, f]], 1)
    hit = best_f >= 0
    f, (u, v) = best_f[hit], best_uv[hit].T
    point = eye + best_t[hit, None] * dirs[hit]
    cn = corner_normals[f].astype(np.float64)  # (P, 3 corners, 3)
    ns = (1 - u - v)[:, None] * cn[:, 0] + u[:, None] * cn[:, 1] + v[:, None] * cn[:, 2]
    ns /= np.linalg.norm(ns, axis=1, keepdims=True)
    ng = np.cross(e1[f], e2[f])
    ng /= np.linalg.norm(ng, axis=1, keepdims=True)
    view = -dirs[hit]
    ns = np.where(((ns * view).sum(1) < 0)[:, None], -ns, ns)
    ng = np.where(((ng * view).sum(1) < 0)[:, None], -ng, ng)
    return hit, point, ns, ng


def _background(x: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    _, h, w = x.shape
    theta = np.arccos(np.clip(dirs[:, 1], -1, 1))
    phi = np.mod(np.arctan2(dirs[:, 0], -dirs[:, 2]), 2 * np.pi)
    row = np.minimum((theta / np.pi * h).astype(int), h - 1)
    col = np.minimum((phi / (2 * np.pi) * w).astype(int), w - 1)
    return x[:, row, col].T


def brute_force(scene, x: torch.Tensor, mat) -> tuple[np.ndarray, np.ndarray]:
    env = x.double().numpy()
    eye, dirs = _rays(scene.camera, SIZE, SIZE)
    hit, _, ns, ng = _intersect(eye, dirs, scene.vertices, scene.faces, scene.corner_normals)
    light_dirs, power = pixel_lights(env)
    view = -dirs[hit]
    mirror = 2 * (ns * view).sum(1, keepdims=True) * ns - view
    ambient = power.sum(0) / (4 * np.pi)
    radiance = np.zeros((int(hit.sum()), 3))
    for start in range(0, len(light_dirs), 4096):
        w = light_dirs[start : start + 4096]
        cos_n = ns @ w.T
        above = (cos_n > 0) & ((ng @ w.T) > 0)
        f = np.full_like(cos_n, mat.kd / np.pi)
        if mat.ks > 0:
            f = f + mat.ks * (mat.ns + 2) / (2 * np.pi) * np.clip(mirror @ w.T, 0, None) ** mat.ns
        radiance += np.where(above, f * cos_n, 0.0) @ power[start : start + 4096]
    image = _background(env, dirs)
    image[hit] = radiance + mat.ka * ambient
    return image.reshape(SIZE, SIZE, 3), hit.reshape(SIZE, SIZE)


@pytest.mark.parametrize("name", ["diffuse", "phong"])
def test_exact_ground_truth_of_the_ball_matches_an_independent_brute_force(name):
    scene = get_scene("ball")
    x = sky_with_sun(MAP_HEIGHT, sun_elevation=30.0, sun_diameter=3.0, sun_radiance=2000.0)
    mat = material(name)
    image, mask = ground_truth("ball", x, resolution="full", width=SIZE, height=SIZE, material=name, cache=False)
    want, want_mask = brute_force(scene, x, mat)
    mask = mask.numpy()
    assert mask.sum() > 0.3 * SIZE * SIZE
    # float32 against float64 primary rays may disagree on a silhouette pixel or two
    assert (mask != want_mask).sum() <= 4
    both = mask & want_mask
    got = image.double().numpy()
    rel = np.abs(got[both] - want[both]) / np.abs(want[both]).max(1, keepdims=True)
    assert rel.max() < 2e-4, float(rel.max())
    assert np.allclose(got[~mask & ~want_mask], want[~mask & ~want_mask], rtol=1e-6)
