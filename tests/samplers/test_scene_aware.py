"""Scene-aware sampling: directions the scene cannot receive (receptance V = 0) get no light
and no power; their power is reported as dropped; without zeros the lights are unchanged."""

from __future__ import annotations

import pytest
import torch

from pipeline.core.envmap import directions_to_pixels, solid_angles, total_power
from pipeline.core.errors import EnvstrataError
from pipeline.core.lights import LightSet, read_npz, write_npz
from pipeline.core.synthetic import sky_with_sun
from pipeline.samplers import methods, sample
from renderers.receptance import receptance

METHODS = [m for m in methods() if m != "ground_truth"]


@pytest.fixture(scope="module")
def girl():
    """A small sky and the girl's receptance on its grid (about half the map unreceived)."""
    x = sky_with_sun(32, sun_elevation=30.0)
    v = receptance("girl", 0, 24, 24, *x.shape[-2:])
    assert 0.2 < float((v == 0).double().mean()) < 0.8
    return x, v


def _stray_power(lights: LightSet, v: torch.Tensor) -> int:
    row, col = directions_to_pixels(lights.directions, *v.shape)
    return int(((v[row, col] == 0) & (lights.power.sum(1) > 0)).sum())


@pytest.mark.parametrize("method", METHODS)
def test_no_light_where_nothing_receives(method, girl):
    x, v = girl
    # A sun where the scene receives nothing: scene-blind sampling aims a light at it, scene-aware none.
    zero_rows, zero_cols = (v == 0).nonzero().T
    sun = x.clone()
    sun[:, zero_rows[len(zero_rows) // 2], zero_cols[len(zero_cols) // 2]] = 5e4
    blind = sample(sun, 24, method=method)[0]
    aware = sample(sun, 24, method=method, receptance=v)[0]
    assert _stray_power(blind, v) > 0 and _stray_power(aware, v) == 0
    # The power dropped is that of the V = 0 pixels, summed independently.
    exact = (sun.double() * solid_angles(*v.shape)).mul(v == 0).sum((1, 2))
    assert torch.allclose(aware.power_dropped, exact, rtol=1e-12)
    if methods()[method].conserves_power:
        assert torch.allclose(aware.power.sum(0) + aware.power_dropped, total_power(sun), rtol=1e-9)
    assert blind.power_dropped is None


@pytest.mark.parametrize("method", METHODS)
def test_nothing_to_cut_same_lights(method, girl):
    """A receptance without zeros leaves the lights bit-identical; on a map already black where
    V = 0, only lights that scene-blind placement aimed at a V = 0 pixel move, powers stay."""
    x, v = girl
    a, b = sample(x, 20, method=method)[0], sample(x, 20, method=method, receptance=torch.rand(v.shape) + 0.5)[0]
    assert torch.equal(a.directions, b.directions) and torch.equal(a.power, b.power)
    assert torch.equal(b.power_dropped, torch.zeros(3, dtype=torch.float64))
    dark = x * (v > 0)
    a, b = sample(dark, 20, method=method)[0], sample(dark, 20, method=method, receptance=v)[0]
    row, col = directions_to_pixels(a.directions, *v.shape)
    moved = (v[row, col] == 0) & (a.power.sum(1) > 0)
    assert torch.equal(a.power, b.power) and torch.equal(a.directions[~moved], b.directions[~moved])
    assert _stray_power(b, v) == 0


def test_temporal_previous_is_cut_alike(girl):
    x, v = girl
    first = sample(x, 16, method="tmms_temporal", receptance=v)[0]
    turned = torch.roll(x, 1, dims=-1)
    again = sample(turned, 16, method="tmms_temporal", previous=(x, first), receptance=v)[0]
    assert _stray_power(again, v) == 0 and torch.allclose(again.power.sum(0) + again.power_dropped, total_power(turned))


def test_bad_receptance(girl):
    x, v = girl
    for bad, words in ((v[:-1], "map per frame"), (-v, ">= 0"), (v * float("nan"), "finite"), ([1.0], "map per frame")):
        with pytest.raises(EnvstrataError, match=words):
            sample(x, 8, receptance=bad)


@pytest.mark.parametrize("suffix", [".json", ".npz"])
def test_power_dropped_in_lights_file(girl, tmp_path, suffix):
    x, v = girl
    lights = sample(x, 8, receptance=v)[0]
    path = tmp_path / f"l{suffix}"
    lights.to_json(path) if suffix == ".json" else write_npz(lights, path)
    back = LightSet.from_json(path) if suffix == ".json" else read_npz(path)
    assert torch.equal(back.power_dropped, lights.power_dropped) and lights.power_dropped.sum() > 0
