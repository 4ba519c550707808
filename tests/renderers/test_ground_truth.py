"""Ground truth: every pixel a light, its disk cache, rotation, and the convergence report."""

from __future__ import annotations

import math

import pytest
import torch

import renderers
from pipeline.core.envmap import rotation_matrix_y, total_power
from pipeline.core.errors import EnvstrataError
from pipeline.core.synthetic import sky_with_sun
from renderers.camera import Camera
from renderers.ground_truth import convergence_report, format_convergence, ground_truth_entry, ground_truth_lights


@pytest.fixture
def sky():
    return sky_with_sun(32)  # (3, 32, 64)


def test_ground_truth_lights_conserve_power_at_every_resolution(sky):
    for res in ((64, 32), (32, 16), (16, 8)):
        lights = ground_truth_lights(sky, res)
        assert len(lights) == res[0] * res[1]
        torch.testing.assert_close(lights.total_power(), total_power(sky), rtol=1e-6, atol=0)
    for bad in ((128, 64), (24, 12), (30, 16)):
        with pytest.raises(EnvstrataError, match="resolution"):
            ground_truth_lights(sky, bad)


def test_cache_hit_is_identical_and_keys_separate_settings(sky, tmp_path):
    kw = dict(resolution=(32, 16), width=24, height=24, cache_dir=tmp_path)
    a, ma, made = ground_truth_entry("ball", sky, **kw)
    assert not made.cached and made.exact is None and len(list(tmp_path.glob("ball-*.npz"))) == 1
    b, mb, made = ground_truth_entry("ball", sky, **kw)
    assert made.cached and torch.equal(a, b) and torch.equal(ma, mb)
    for change in (dict(rotation=90.0), dict(material="phong"), dict(view=1), dict(resolution=(16, 8))):
        c, _, made = ground_truth_entry("ball", sky, **{**kw, **change})
        assert not made.cached and not torch.equal(a, c), change
    _, _, made = ground_truth_entry("ball", sky * 2, **kw)
    assert not made.cached
    # A damaged entry is recomputed, not trusted.
    entry = sorted(tmp_path.glob("ball-*.npz"))[0]
    entry.write_bytes(b"garbage")
    for path in tmp_path.glob("ball-*.npz"):
        if path != entry:
            path.unlink()
    d, _, made = ground_truth_entry("ball", sky, **kw)
    assert not made.cached and torch.equal(a, d)


def test_rotating_map_and_camera_together_leaves_the_ball_unchanged(sky):
    """A 90° turn about +Y maps the ball's tessellation and the 64-wide map onto themselves."""
    kw = dict(resolution=(64, 32), width=32, height=32, cache=False, material="phong", ks=0.3, ns=10)
    base = renderers.get_scene("ball").camera
    a, ma = renderers.ground_truth("ball", sky, view=base, **kw)
    eye = (rotation_matrix_y(90.0) @ torch.tensor(base.eye, dtype=torch.float64)).tolist()
    turned = Camera(eye=tuple(eye), target=base.target, fov_deg=base.fov_deg)
    b, mb = renderers.ground_truth("ball", sky, view=turned, rotation=90.0, **kw)
    assert torch.equal(ma, mb)
    torch.testing.assert_close(b[mb], a[ma], rtol=2e-4, atol=1e-5)
    c, _ = renderers.ground_truth("ball", sky, view=base, rotation=90.0, **kw)
    assert (c[ma] - a[ma]).abs().max() > 0.01  # the rotation does change what the ball sees


def test_convergence_report_rmse_shrinks_with_resolution(tmp_path):
    env = sky_with_sun(32, sun_elevation=50.0)
    report = convergence_report(
        "girl", env, levels=((8, 4), (16, 8), (32, 16), (64, 32), (128, 64)), width=24, height=24, cache_dir=tmp_path
    )
    assert [r.resolution for r in report] == [(8, 4), (16, 8), (32, 16), (64, 32)]  # 128x64 > the map
    assert report[0].rmse_to_previous is None
    errors = [r.rmse_to_previous for r in report[1:]]
    assert errors[-1] < errors[0] and all(math.isfinite(e) and e > 0 for e in errors)
    assert "64x32" in format_convergence(report)
    again = convergence_report("girl", env, levels=((8, 4), (16, 8)), width=24, height=24, cache_dir=tmp_path)
    assert all(r.cached for r in again)


def test_ground_truths_of_one_view_reuse_their_shadow_rays(sky, monkeypatch):
    """GT light directions do not depend on the map: a second GT of the view casts no shadow
    ray, and gives what a GT computed from scratch gives."""
    from collections import OrderedDict

    from renderers import raycaster

    monkeypatch.setattr(raycaster, "_KEPT", OrderedDict())
    kw = dict(resolution=(32, 16), width=24, height=24, cache=False)
    renderers.ground_truth("girl", sky, **kw)
    launches = raycaster.VISIBILITY_LAUNCHES
    other = dict(rotation=45.0, material="phong", ks=0.4, ns=20.0)
    kept, mask = renderers.ground_truth("girl", sky * 3.0 + 0.1, **kw, **other)
    assert raycaster.VISIBILITY_LAUNCHES == launches  # no shadow ray cast
    renderers.ground_truth("girl", sky, view=1, **kw)
    assert raycaster.VISIBILITY_LAUNCHES > launches  # another view: its own shadow rays
    launches = raycaster.VISIBILITY_LAUNCHES
    monkeypatch.setattr(raycaster, "VISIBILITY_CACHE_BYTES", 0)  # nothing kept from now on
    monkeypatch.setattr(raycaster, "_KEPT", OrderedDict())
    fresh, mask2 = renderers.ground_truth("girl", sky * 3.0 + 0.1, **kw, **other)
    assert raycaster.VISIBILITY_LAUNCHES > launches
    assert torch.equal(mask, mask2) and torch.equal(kept, fresh)
    assert not raycaster._KEPT
