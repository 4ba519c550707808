"""The normals a scene shows, and a lighting error (and a target) taken over them (issue 22)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from pipeline.core.envmap import directions, solid_angles
from pipeline.core.errors import EnvstrataError
from pipeline.core.synthetic import sky_with_sun
from pipeline.experiments.scene_aware import scene_normals
from pipeline.experiments.target_error import sample_to_target
from pipeline.metrics import NormalSet, fibonacci_sphere, lighting_error
from pipeline.samplers import sample


def test_a_weighted_normal_set_matches_a_brute_force():
    g = torch.Generator().manual_seed(5)
    x = torch.rand(3, 8, 16, generator=g) ** 3 * 4
    lights = sample(x, 6, method="median_cut")[0]
    normals = torch.tensor([[0.0, 1.0, 0.0], [0.6, 0.0, -0.8], [0.0, -0.6, 0.8]], dtype=torch.float64)
    weights = torch.tensor([1.0, 4.0, 0.5], dtype=torch.float64)
    got = lighting_error(lights, x, NormalSet(normals, weights), lobes=(1, 20))
    dirs = directions(8, 16, dtype=torch.float64).reshape(-1, 3).numpy()
    power = (x.double().reshape(3, -1) * solid_angles(8, 16).reshape(1, -1)).numpy().T
    ld, lp = lights.directions.numpy(), lights.power.numpy()
    for e in (1, 20):
        num = den = 0.0
        for n, w in zip(normals.numpy(), weights.numpy()):
            ref = sum(power[p] * max(0.0, float(n @ dirs[p])) ** e for p in range(len(dirs)))
            ours = sum(lp[k] * max(0.0, float(n @ ld[k])) ** e for k in range(len(ld)))
            num += w * float(((ours - ref) ** 2).sum())
            den += w * float((ref**2).sum())
        assert got[e] == pytest.approx(math.sqrt(num / den), rel=1e-10)


def test_equal_weights_on_the_fibonacci_normals_give_the_unweighted_error():
    x = sky_with_sun(32)
    lights = sample(x, 20)[0]
    even = NormalSet(fibonacci_sphere(64), torch.full((64,), 3.0, dtype=torch.float64))
    assert lighting_error(lights, x, even) == pytest.approx(lighting_error(lights, x, normals=64), rel=1e-12)


def test_bad_normal_sets_are_refused():
    with pytest.raises(EnvstrataError, match="normal set"):
        NormalSet(torch.zeros(3, 2, dtype=torch.float64), torch.ones(3, dtype=torch.float64))
    with pytest.raises(EnvstrataError, match="do not all vanish"):
        NormalSet(fibonacci_sphere(4), torch.zeros(4, dtype=torch.float64))


def _ball_pixels(size: int, radius: float) -> int:
    """Image pixels of the ball's default camera (eye (0, 0, 3.6), fov 40°) whose ray passes
    within ``radius`` of the origin: an analytic count, independent of the renderer."""
    t = math.tan(math.radians(20.0))
    c = (np.arange(size) + 0.5) * (2.0 / size) - 1.0
    x, y = np.meshgrid(c * t, -c * t)
    d = np.stack([x, y, -np.ones_like(x)], -1)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    eye = np.array([0.0, 0.0, 3.6])
    closest = eye - (d @ eye)[..., None] * d  # the point of each ray nearest the origin
    return int((np.linalg.norm(closest, axis=-1) < radius).sum())


def test_the_ball_shows_its_visible_cap_weighted_by_image_pixels():
    shown = scene_normals("ball", 0, 32, 32)
    # every visible pixel counted once; the tessellated sphere's silhouette is within 1e-3 of the sphere's
    assert _ball_pixels(32, 0.999) <= float(shown.weights.sum()) <= _ball_pixels(32, 1.0)
    # the cap seen from 3.6 units: normals within arccos(1 / 3.6) of the axis towards the camera, centred on it
    assert float(shown.normals[:, 2].min()) >= 1.0 / 3.6 - 1e-2
    mean = (shown.normals * shown.weights[:, None]).sum(0) / shown.weights.sum()
    assert abs(float(mean[0])) < 0.02 and abs(float(mean[1])) < 0.02 and float(mean[2]) > 0.5
    assert len(shown.normals) <= 256


def test_a_scene_aware_target_is_met_over_the_normals_the_scene_shows():
    x = sky_with_sun(32, sun_elevation=30.0)
    v = torch.ones(32, 64, dtype=torch.float64)
    v[20:] = 0.0  # the lower rows: not received
    shown = scene_normals("girl", 0, 16, 16)
    found = sample_to_target(x, 0.02, "median_cut", receptance=v, normals=shown)
    cut = x * (v > 0)
    assert lighting_error(found.lights, cut, shown, lobes=(1,))[1] == found.error <= 0.02
    # the measure is not the Fibonacci sphere's: the girl shows mostly the upward-facing ground
    assert lighting_error(found.lights, cut, lobes=(1,))[1] != found.error


def test_a_view_is_traced_once(monkeypatch):
    import renderers.receptance as rc
    from pipeline.experiments import scene_aware

    traced = []
    trace = rc.visible_points
    monkeypatch.setattr(rc, "visible_points", lambda *a: traced.append(1) or trace(*a))
    scene_aware._NORMALS.clear()
    first = scene_normals("ball", 0, 16, 16)
    again = scene_normals("ball", 0, 16, 16)
    assert len(traced) == 1 and torch.equal(first.normals, again.normals) and torch.equal(first.weights, again.weights)
    scene_normals("ball", 0, 16, 12)  # another image size: another view
    assert len(traced) == 2
