"""Independent check of the ray caster against Mitsuba 3 (``pip install mitsuba``, the ``validate`` extra).

Mitsuba renders the same tessellated ball (same vertices, faces and vertex normals) with
a diffuse BSDF (reflectance kd = 0.5) under the same map as an ``envmap`` emitter, using
the ``direct`` integrator at high spp (``scalar_rgb`` variant, CPU, offline). Ours renders
the ground truth (every map pixel a light) with ka = 0. Mitsuba's envmap interpolates the
map bilinearly while the ground truth treats each pixel as constant radiance; the test
also renders our ground truth of the map bilinearly upsampled ×2 (a piecewise-constant
approximation of Mitsuba's interpretation) and checks that this difference is below
Mitsuba's Monte Carlo noise, so comparing the constant-pixel ground truth is fair.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

import renderers
from docs.mitsuba_scene import write_ply as _write_ply
from docs.mitsuba_scene import write_scene
from pipeline.core import data, hdr_io
from pipeline.core.envmap import directions
from renderers.camera import Camera
from renderers.scenes import get_scene

mi = pytest.importorskip("mitsuba", reason="the Mitsuba 3 check needs `pip install mitsuba` (the validate extra)")

W = H = 64
SPP = 32
RUNS = 16  # many runs, so the per-pixel standard error itself is well estimated (t, 15 dof)


@pytest.fixture(scope="module")
def variant():
    mi.set_variant("scalar_rgb")
    return mi


def _sensor(camera: Camera, width, height, spp):
    return {
        "type": "perspective",
        "fov": camera.fov_deg,
        "fov_axis": "y",
        "to_world": mi.ScalarTransform4f().look_at(
            origin=list(camera.eye), target=list(camera.target), up=list(camera.up)
        ),
        "film": {
            "type": "hdrfilm",
            "width": width,
            "height": height,
            "rfilter": {"type": "box"},
            "pixel_format": "rgb",
        },
        "sampler": {"type": "independent", "sample_count": spp},
    }


def _envmap(radiance: torch.Tensor):
    pixels = np.ascontiguousarray(radiance.permute(1, 2, 0).numpy().astype(np.float32))
    return {"type": "envmap", "bitmap": mi.Bitmap(pixels)}


def _mitsuba_direction(i, j, height, width):
    """Where Mitsuba's envmap puts the value of pixel (i, j): φ at the column centre as ours, but θ = π·i/(H − 1).

    Mitsuba 3 (envmap.cpp) wraps u with a half-pixel shift but scales v by (H − 1): its rows
    are samples from the zenith (row 0) to the nadir (row H − 1), not pixel centres. The
    difference from our θ = π(i + 0.5)/H is zero at the horizon and half a row at the poles.
    """
    theta, phi = math.pi * i / (height - 1), 2 * math.pi * (j + 0.5) / width
    return (math.sin(theta) * math.sin(phi), math.cos(theta), -math.sin(theta) * math.cos(phi))


def _blob_centre(env, target):
    cam = Camera(eye=(0.0, 0.0, 0.0), target=target, fov_deg=30.0)
    scene = mi.load_dict(
        {"type": "scene", "integrator": {"type": "direct"}, "sensor": _sensor(cam, 41, 41, 16), "emitter": _envmap(env)}
    )
    image = np.array(mi.render(scene, seed=0))[..., 0].astype(np.float64)
    if image.sum() == 0:
        return None
    rows, cols = np.indices(image.shape)
    return (image * rows).sum() / image.sum(), (image * cols).sum() / image.sum()


def test_mitsuba_envmap_direction_convention(variant):
    """A one-hot 64x32 map: the lit pixel appears straight ahead of a camera looking where we predict."""
    h, w, i, j = 32, 64, 9, 40
    env = torch.zeros(3, h, w)
    env[:, i, j] = 100.0
    # Mitsuba's convention: the blob (a bilinear tent, 11° wide in a 30° view) is centred.
    row, col = _blob_centre(env, _mitsuba_direction(i, j, h, w))
    assert abs(row - 20) < 0.5 and abs(col - 20) < 0.5, (row, col)
    # Ours differs in θ only, here by π((i + 0.5)/H − i/(H − 1)) = 1.18°: the blob sits that much higher.
    ours = directions(h, w, dtype=torch.float64)[i, j].tolist()
    row, col = _blob_centre(env, tuple(ours))
    shift_px = math.tan(math.pi * ((i + 0.5) / h - i / (h - 1))) / math.tan(math.radians(15.0)) * 20.5
    assert abs((20 - row) - shift_px) < 0.3 and abs(col - 20) < 0.5, (row, col, shift_px)
    assert _blob_centre(env, tuple(-c for c in ours)) is None  # nothing behind


def _mitsuba_upsample(radiance: torch.Tensor, factor: int) -> torch.Tensor:
    """The map as Mitsuba's envmap sees it, sampled at the centres of a ×factor finer grid.

    Bilinear between Mitsuba's sample positions (see :func:`_mitsuba_direction`):
    rows at θ = π·i/(H − 1), columns at φ = 2π(j + 0.5)/W wrapping around.
    """
    _, h, w = radiance.shape
    padded = torch.cat([radiance[..., -1:], radiance, radiance[..., :1]], dim=-1)[None]  # columns -1 .. W
    hh, ww = h * factor, w * factor
    theta = (torch.arange(hh, dtype=torch.float64) + 0.5) * (math.pi / hh)
    phi = (torch.arange(ww, dtype=torch.float64) + 0.5) * (2 * math.pi / ww)
    row = theta / math.pi * (h - 1)  # continuous row index in Mitsuba's convention
    col = phi / (2 * math.pi) * w - 0.5 + 1.0  # continuous column index in the padded map
    grid = torch.stack(torch.meshgrid(col / (w + 1) * 2 - 1, row / (h - 1) * 2 - 1, indexing="xy"), dim=-1)
    out = torch.nn.functional.grid_sample(padded, grid[None].float(), mode="bilinear", align_corners=True)
    return out[0]


def test_ball_ground_truth_matches_mitsuba_direct(variant, tmp_path):
    if data.data_root() is None:
        pytest.skip(f"the real map needs {data.ENV_VAR}")
    env = hdr_io.load(data.resolve("grace"))  # 256x128
    ball = get_scene("ball")
    normals = np.zeros_like(ball.vertices)
    for c in range(3):
        normals[ball.faces[:, c]] = ball.corner_normals[:, c]
    ply = tmp_path / "ball.ply"
    _write_ply(ply, ball.vertices, ball.faces, normals)
    scene = mi.load_dict(
        {
            "type": "scene",
            "integrator": {"type": "direct"},
            "sensor": _sensor(ball.camera, W, H, SPP),
            "emitter": _envmap(env),
            "ball": {
                "type": "ply",
                "filename": str(ply),
                "face_normals": False,
                "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": [0.5, 0.5, 0.5]}},
            },
        }
    )
    runs = np.stack([np.array(mi.render(scene, seed=k)) for k in range(RUNS)]).astype(np.float64)  # (R, H, W, 3)
    theirs = runs.mean(axis=0)
    sem = runs.std(axis=0, ddof=1) / math.sqrt(RUNS)

    material = renderers.Material(ka=0.0, kd=0.5)
    ours, mask = renderers.ground_truth(
        ball, env, resolution=(256, 128), width=W, height=H, material=material, cache=False
    )
    as_mitsuba, _ = renderers.ground_truth(
        ball, _mitsuba_upsample(env, 2), resolution=(512, 256), width=W, height=H, material=material, cache=False
    )
    # Interior pixels only: at the silhouette Mitsuba's box filter mixes in the background.
    m = mask.numpy().copy()
    for _ in range(2):
        m[1:-1, 1:-1] = m[1:-1, 1:-1] & m[:-2, 1:-1] & m[2:, 1:-1] & m[1:-1, :-2] & m[1:-1, 2:]
    m[[0, -1], :] = m[:, [0, -1]] = False
    ours, as_mitsuba = ours.double().numpy()[m], as_mitsuba.double().numpy()[m]
    theirs, sem = theirs[m], sem[m]
    scale = theirs.mean()
    rel_noise = sem.mean() / scale  # Mitsuba's per-pixel standard error, relative
    # The aggregate over all pixels: its standard error from the per-pixel ones (independent pixels).
    agg_noise = math.sqrt((sem**2).sum()) / theirs.sum()

    def stats(image):
        z = (image - theirs) / np.maximum(sem, 1e-12)
        return np.abs(image - theirs).mean() / scale, image.sum() / theirs.sum() - 1.0, float(np.sqrt((z**2).mean()))

    err_m, agg_m, rmsz_m = stats(as_mitsuba)
    err_c, agg_c, rmsz_c = stats(ours)
    gap = np.abs(ours - as_mitsuba).mean() / scale
    print(
        f"\nMitsuba check, ball + diffuse, grace 256x128, {m.sum()} interior pixels, {SPP * RUNS} spp: "
        f"Mitsuba noise {rel_noise:.2%} per pixel (s.e.m./mean), {agg_noise:.3%} aggregate.\n"
        f"  our GT of the map as Mitsuba reads it: mean |diff|/mean {err_m:.2%}, aggregate {agg_m:+.3%}, rms z {rmsz_m:.2f}\n"
        f"  our constant-pixel GT:                 mean |diff|/mean {err_c:.2%}, aggregate {agg_c:+.3%}, rms z {rmsz_c:.2f}\n"
        f"  constant-pixel vs Mitsuba's reading of the map: {gap:.2%} per pixel"
    )
    # Accounting for the interpretation, the renderers agree within Mitsuba's noise ...
    assert rmsz_m < 1.3
    assert abs(agg_m) < 4 * agg_noise + 1e-3
    assert err_m < 1.2 * rel_noise
    # ... and the constant-pixel ground truth is within a few per cent (the interpretation gap).
    assert abs(agg_c) < 0.05 and err_c < 2.0 * rel_noise


def test_exported_lights_load_in_mitsuba_and_render_like_ours(variant, tmp_path):
    """``sample --out lights.xml`` is a scene file Mitsuba 3 loads alone and ``<include>``s from a
    scene; the ball lit by it (path integrator, direct light only) matches our render of the
    same lights within Mitsuba's noise. Built-in map: no data needed."""
    from pipeline.core.lights import to_mitsuba_xml
    from pipeline.core.synthetic import sky_with_sun
    from pipeline.samplers import sample

    lights = sample(sky_with_sun(16), 6, method="median_cut")[0]
    (tmp_path / "lights.xml").write_text(to_mitsuba_xml(lights))
    alone = mi.load_file(str(tmp_path / "lights.xml"))
    assert len(alone.emitters()) == 6

    ball, w = get_scene("ball"), 40
    write_scene(tmp_path, "ball", "lights.xml", w, w, 64)
    scene = mi.load_file(str(tmp_path / "scene.xml"))
    assert len(scene.emitters()) == 6
    runs = np.stack([np.array(mi.render(scene, seed=k)) for k in range(8)]).astype(np.float64)
    theirs, sem = runs.mean(axis=0), runs.std(axis=0, ddof=1) / math.sqrt(len(runs))

    ours, mask = renderers.render(ball, lights, w, w, material=renderers.Material(ka=0.0, kd=0.5))
    m = mask.numpy().copy()
    for _ in range(2):  # interior pixels: at the silhouette the box filter mixes in the background
        m[1:-1, 1:-1] = m[1:-1, 1:-1] & m[:-2, 1:-1] & m[2:, 1:-1] & m[1:-1, :-2] & m[1:-1, 2:]
    m[[0, -1], :] = m[:, [0, -1]] = False
    ours, theirs, sem = ours.double().numpy()[m], theirs[m], sem[m]
    assert theirs.mean() > 0
    aggregate = ours.sum() / theirs.sum() - 1.0
    agg_noise = math.sqrt((sem**2).sum()) / theirs.sum()
    print(
        f"\nMitsuba path integrator vs ours, ball under 6 exported lights, {m.sum()} interior pixels: "
        f"aggregate {aggregate:+.3%} (noise {agg_noise:.3%}), mean |diff|/mean "
        f"{np.abs(ours - theirs).mean() / theirs.mean():.2%}"
    )
    assert abs(aggregate) < 4 * agg_noise + 2e-3
    # Pixel by pixel within Mitsuba's noise, and 1 % of the mean where a pixel has none
    # (lit by one light only, a pixel's samples all agree).
    z = np.abs(ours - theirs) / np.maximum(sem, 0.01 * theirs.mean())
    print(f"rms z {float(np.sqrt((z**2).mean())):.2f}")
    assert float(np.sqrt((z**2).mean())) < 2.0
