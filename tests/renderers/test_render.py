"""The ray caster against analytic values, an independent numpy shading, and its own skips."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

import renderers
from pipeline.core import warp_runtime
from pipeline.core.envmap import directions_to_pixels
from pipeline.core.errors import EnvstrataError
from pipeline.core.lights import LightSet
from renderers import light_upload, raycaster
from renderers.camera import Camera
from renderers.primitives import Part, merge
from renderers.scenes import Scene, get_scene
from tests.conftest import random_lights

KA, KD = 0.05, 0.5


def _unit(v):
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


def _quad_scene(occluders=True) -> Scene:
    """A 2 m square in the plane z = 0 facing +Z, seen head-on from z = 3 (no ground)."""
    part = Part(
        np.array([[-1.0, -1.0, 0.0], [1.0, -1.0, 0.0], [1.0, 1.0, 0.0], [-1.0, 1.0, 0.0]]),
        np.array([[0, 1, 2], [0, 2, 3]]),
    )
    v, f, n = merge([part])
    cam = Camera(eye=(0.3, 0.2, 3.0), target=(0.0, 0.0, 0.0), fov_deg=30.0)
    return Scene("quad", v, f, n, cam, ground=False, occluders=occluders)


def _lights(dirs, power) -> LightSet:
    d = torch.tensor(np.array([_unit(x) for x in dirs]), dtype=torch.float64)
    return LightSet(d, torch.tensor(power, dtype=torch.float64))


def _pixel_points_on_plane_z0(camera: Camera, width: int, height: int) -> np.ndarray:
    """World point where each pixel's ray meets z = 0 (independent of the ray caster)."""
    _, dirs = camera.rays(width, height)
    d = dirs.double().numpy()
    eye = np.asarray(camera.eye)
    t = -eye[2] / d[:, 2]
    return eye + t[:, None] * d


def test_diffuse_plane_facing_a_single_light():
    scene = _quad_scene()
    power = [[1.0, 2.0, 3.0]]
    for direction, cosine in (((0, 0, 1), 1.0), ((0, math.sin(math.pi / 3), 0.5), 0.5)):
        image, mask = renderers.render(scene, _lights([direction], power), 32, 32, ambient=(0.2, 0.4, 0.6))
        assert mask.float().mean() > 0.5
        expected = KA * torch.tensor([0.2, 0.4, 0.6]) + KD / math.pi * cosine * torch.tensor(power[0])
        torch.testing.assert_close(image[mask], expected.float().expand(int(mask.sum()), 3), rtol=1e-5, atol=1e-6)


def test_phong_plane_matches_numpy_formula():
    """Phong on a plane: every pixel against an independent evaluation of the documented formula."""
    scene = _quad_scene()
    w = h = 24
    dirs = [(0.3, 0.2, 1.0), (-0.5, 0.1, 0.7), (0.0, -0.4, 0.2), (0.2, 0.0, -1.0)]  # the last is behind
    power = [[1.0, 0.5, 0.2], [0.3, 0.6, 0.9], [2.0, 2.0, 2.0], [5.0, 5.0, 5.0]]
    ks, ns = 0.6, 10.0
    image, mask = renderers.render(scene, _lights(dirs, power), w, h, material="phong", ks=ks, ns=ns, ambient=0.5)
    p = _pixel_points_on_plane_z0(scene.camera, w, h)
    inside = (np.abs(p[:, 0]) < 1) & (np.abs(p[:, 1]) < 1)
    assert np.array_equal(inside.reshape(h, w), mask.numpy())
    n = np.array([0.0, 0.0, 1.0])
    v = np.asarray(scene.camera.eye) - p
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    expected = np.full((len(p), 3), KA * 0.5)
    for d, e in zip(dirs, power):
        w_k = _unit(d)
        cos = max(0.0, float(n @ w_k))
        r = 2 * (n @ w_k) * n - w_k
        spec = ks * (ns + 2) / (2 * math.pi) * np.maximum(0.0, v @ r) ** ns
        expected += np.outer((KD / math.pi + spec) * cos, e)
    got = image.reshape(-1, 3).double().numpy()
    np.testing.assert_allclose(got[inside], expected[inside], rtol=2e-4, atol=1e-6)


def _constant_map(height, value):
    return torch.tensor(value, dtype=torch.float32)[:, None, None].expand(3, height, 2 * height).contiguous()


def test_constant_environment_on_unoccluded_sphere():
    """Every pixel a light: Σ L Δω max(0, n·ω)/π = L, so a constant sky gives kd·L + ka·A."""
    value = [1.0, 0.5, 0.25]
    env = _constant_map(128, value)
    image, mask = renderers.ground_truth("ball", env, resolution=(128, 64), width=40, height=40, cache=False)
    assert mask.sum() > 500
    expected = (KD + KA) * torch.tensor(value)
    rel = (image[mask] - expected).abs() / expected
    assert rel.max() < 1e-3, float(rel.max())


def test_light_straight_above_girl_darkens_only_the_ground_under_her(device):
    scene = get_scene("girl")
    e, w, h = 3.0, 64, 64
    image, mask = renderers.render(scene, _lights([(0, 1, 0)], [[e, e, e]]), w, h, ambient=1.0, device=device)
    lit = KA + KD / math.pi * e
    _, hit, pos, ns, ng = raycaster.trace_primary(scene, scene.camera, w, h, device)
    pos, ng = pos.double().cpu().numpy(), ng.double().cpu().numpy()
    ground = hit.bool().cpu().numpy() & (np.abs(pos[:, 1]) < 1e-5) & (ng[:, 1] == 1.0)
    lo, hi = scene.bounds()
    pad = 0.01
    footprint = (
        (pos[:, 0] > lo[0] - pad) & (pos[:, 0] < hi[0] + pad) & (pos[:, 2] > lo[2] - pad) & (pos[:, 2] < hi[2] + pad)
    )
    value = image.reshape(-1, 3)[:, 1].double().cpu().numpy()
    shadowed = np.abs(value - KA) < 1e-5
    far, under = ground & ~footprint, ground & footprint
    assert far.sum() > 1000 and under.sum() > 20
    # Ground away from under her is fully lit, everywhere ...
    np.testing.assert_allclose(value[far], lit, rtol=1e-5)
    # ... and a good part of the ground under her is in shadow, with only the ambient term left.
    assert shadowed[under].mean() > 0.3
    assert np.all(shadowed[under] | (np.abs(value[under] - lit) < 1e-4))


@pytest.mark.parametrize(
    "scene,skip,material",
    [
        ("ball", "occluder_free", "diffuse"),
        ("girl", "horizon", "phong"),
        ("girl", "specular", "diffuse"),
        ("tree", "background", "phong"),
        ("tableset", "own_convex_group", "phong"),
    ],
)
def test_each_skip_changes_no_pixel(scene, skip, material):
    lights = random_lights(24, seed=3, zero_every=5)
    fast, mask = renderers.render(scene, lights, 40, 40, material=material)
    off = renderers.Skips(**{skip: False})
    slow, mask2 = renderers.render(scene, lights, 40, 40, material=material, skips=off)
    assert torch.equal(mask, mask2)
    torch.testing.assert_close(slow, fast, rtol=1e-6, atol=1e-7)


def test_ball_really_has_no_possible_occluder():
    """Casting the shadow rays the ball skips finds no occluder: lights below the horizon only."""
    scene = get_scene("ball")
    assert not scene.occluders
    lights = random_lights(64, seed=5)
    a, _ = renderers.render(scene, lights, 48, 48, skips=raycaster.NO_SKIPS)
    b, _ = renderers.render(scene, lights, 48, 48)
    torch.testing.assert_close(a, b, rtol=1e-6, atol=1e-7)


def test_batched_render_equals_single_renders_and_is_deterministic():
    sets = [random_lights(16, seed=s, zero_every=5) for s in range(3)]
    batch, mask = renderers.render("girl", sets, 32, 24, material="phong", ks=0.3, ns=100, view=2)
    assert batch.shape == (3, 24, 32, 3) and batch.dtype == torch.float32
    for k, ls in enumerate(sets):
        single, m = renderers.render("girl", ls, 32, 24, material="phong", ks=0.3, ns=100, view=2)
        assert torch.equal(m, mask)
        torch.testing.assert_close(single, batch[k], rtol=0, atol=0)


def test_tiling_does_not_change_pixels(monkeypatch):
    lights = random_lights(20, seed=9, zero_every=5)
    a, _ = renderers.render("tableset", lights, 40, 40)
    monkeypatch.setattr(warp_runtime, "cpu_workers", lambda device=None: 1)
    monkeypatch.setattr(warp_runtime, "TILES_PER_CORE", 1)
    b, _ = renderers.render("tableset", lights, 40, 40)
    assert torch.equal(a, b)


def test_shared_light_set_is_uploaded_once():
    lights = random_lights(10, seed=1, zero_every=5)
    before = light_upload.UPLOAD_COUNT
    renderers.render("ball", lights, 16, 16)
    renderers.render("ball", lights, 16, 16, material="phong", view=1)
    renderers.render("girl", lights, 16, 16)
    assert light_upload.UPLOAD_COUNT == before + 1
    lights.power.mul_(2.0)  # an in-place change must not reuse the stale copy
    renderers.render("ball", lights, 16, 16)
    assert light_upload.UPLOAD_COUNT == before + 2


def test_background_shows_the_environment_and_is_masked_out():
    g = torch.Generator().manual_seed(0)
    env = torch.rand(3, 16, 32, generator=g) * 4
    lights = random_lights(4, seed=0, zero_every=5)
    image, mask = renderers.render("ball", lights, 32, 32, envmap=env)
    assert (~mask).sum() > 100
    _, dirs = get_scene("ball").camera.rays(32, 32)
    row, col = directions_to_pixels(dirs.double(), 16, 32)
    expected = env[:, row, col].T.reshape(32, 32, 3)
    assert torch.equal(image[~mask], expected[~mask])
    black, _ = renderers.render("ball", lights, 32, 32)
    assert torch.count_nonzero(black[~mask]) == 0


def test_ambient_defaults_to_the_lights_mean_radiance():
    lights = random_lights(12, seed=4, zero_every=5)
    # ka = 1, kd = 0 leaves only the ambient term.
    mat = renderers.Material(ka=1.0, kd=0.0)
    image, mask = renderers.render("ball", lights, 16, 16, material=mat)
    expected = (lights.total_power() / (4 * math.pi)).float()
    torch.testing.assert_close(image[mask], expected.expand(int(mask.sum()), 3), rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize(
    "call,match",
    [
        (lambda: renderers.render("nope", random_lights(2, 0)), "unknown scene"),
        (lambda: renderers.render("ball", "lights.json"), "LightSet"),
        (
            lambda: renderers.render(
                "ball", LightSet(torch.tensor([[0.0, 1.0, 0.0]]), torch.tensor([[math.nan, 0.0, 0.0]]))
            ),
            "non-finite",
        ),
        (lambda: renderers.render("ball", random_lights(2, 0), material="glass"), "unknown material"),
        (lambda: renderers.render("ball", random_lights(2, 0), material="phong", ns=-1), "ns"),
        (lambda: renderers.render("ball", random_lights(2, 0), width=0), "image size"),
        (lambda: renderers.render("ball", random_lights(2, 0), view=-2), "view"),
        (lambda: renderers.render("ball", random_lights(2, 0), envmap=torch.ones(3, 8, 8)), "2:1"),
    ],
)
def test_bad_requests_raise_one_line_errors(call, match):
    with pytest.raises(EnvstrataError, match=match):
        call()
