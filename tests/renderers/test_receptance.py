"""The scene receptance against brute force: its zeros against every visibility bit of the
exact ground truth, its values against a dense sum over every (scene pixel, map pixel)."""

from __future__ import annotations

import math

import pytest
import torch

from pipeline.core.envmap import angles_to_directions, pixel_angles
from pipeline.core.synthetic import sky_with_sun
from renderers import exact, raycaster, receptance, visibility_store
from renderers.camera import view_camera
from renderers.materials import ambient_of_map, material
from renderers.scenes import get_scene


def dense_receptance(scene, camera, size: int, h: int, w: int) -> torch.Tensor:
    """Σ_p max(0, n_s·ω) [n_g·ω > 0] [misses the ground square], every pair visited, with the
    probe's relaxation (horizons from −MARGIN, the square shrunk by MARGIN)."""
    dirs, hit, pos, ns, ng = raycaster.trace_primary(scene, camera, size, size, torch.device("cpu"))
    m = hit.bool()
    offset = raycaster.scene_mesh(scene, "cpu").offset
    o = pos[m].double() + offset * ng[m].double()
    theta, phi = pixel_angles(h, w)
    d = angles_to_directions(theta[:, None], phi[None]).reshape(-1, 3)
    cos_n, cos_g = ns[m].double() @ d.T, ng[m].double() @ d.T
    margin = receptance.MARGIN
    ok = (cos_n > -margin) & (cos_g > -margin)
    if scene.ground:
        t = o[:, 1:2] / (-d[None, :, 1])
        e = scene.ground_extent - margin
        inside = ((o[:, 0:1] + t * d[None, :, 0]).abs() <= e) & ((o[:, 2:3] + t * d[None, :, 2]).abs() <= e)
        ok &= ~((d[None, :, 1] < 0) & (o[:, 1:2] > 0) & inside)
    return torch.where(ok, cos_n, 0.0).sum(0).clamp_min(0.0).reshape(h, w)


@pytest.mark.parametrize("name,view,size", [("girl", 0, 20), ("girl", 1, 18), ("tree", 0, 18), ("ball", 0, 16)])
def test_zeros_are_blocked_for_every_visible_point(name, view, size):
    scene, env = get_scene(name), sky_with_sun(32, sun_elevation=35.0)
    camera = view_camera(scene, view)
    map_h, map_w = env.shape[-2:]
    v = receptance.receptance(scene, camera, size, size, map_h, map_w)
    visibility_store.forget()
    hit = raycaster.trace_primary(scene, camera, size, size, torch.device("cpu"))[1]
    lit = torch.zeros(int(hit.sum()) * map_h * map_w, dtype=torch.uint8)
    exact.exact_render(scene, env, camera, size, size, material("diffuse"), ambient_of_map(env), env, "cpu", lit=lit)
    received = lit.view(-1, map_h, map_w).bool().any(0)  # some visible point sees the light, unshadowed
    zeros = v == 0
    assert zeros.any() and not (zeros & received).any()
    # Its values are the dense sum's (the probe ignores triangles, so it bounds what is received).
    assert torch.allclose(v, dense_receptance(scene, camera, size, map_h, map_w), rtol=1e-12, atol=1e-9)


def test_ball_zeros_only_behind_it():
    """A convex ball without ground receives every direction but a cap behind it, whose half-angle is
    arcsin(r / distance) as seen from the camera (the visible cap's normals reach that far)."""
    scene = get_scene("ball")
    v = receptance.receptance(scene, 0, 48, 48, 64, 128)
    theta, phi = pixel_angles(64, 128)
    d = angles_to_directions(theta[:, None], phi[None])
    eye, target = (torch.tensor(x, dtype=torch.float64) for x in (scene.camera.eye, scene.camera.target))
    away = (target - eye) / (target - eye).norm()
    cap = math.asin(1.0 / float((target - eye).norm()))
    angle = torch.acos((d @ away).clamp(-1, 1))
    pixel = math.pi / 64
    assert (v[angle > cap + pixel] > 0).all()  # everything outside the cap is received
    assert (v[angle < cap - 2 * pixel] == 0).all() and (v == 0).any()  # the cap's inside is not


def test_cached_per_view():
    a = receptance.receptance("girl", 0, 16, 16, 16, 32)
    assert receptance.receptance("girl", 0, 16, 16, 16, 32) is a
    b = receptance.receptance("girl", 1, 16, 16, 16, 32)
    assert b is not a and not torch.equal(a, b)
