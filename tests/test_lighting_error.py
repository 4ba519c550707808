"""The renderer-free lighting error: analytic integrals, brute force, and its zero."""

import math

import numpy as np
import pytest
import torch

from pipeline.core.envmap import directions, solid_angles
from pipeline.core.errors import EnvstrataError
from pipeline.core.lights import LightSet, pixel_lights
from pipeline.core.synthetic import sky_with_sun
from pipeline.metrics import CapOccluder, fibonacci_sphere, lighting_error, lighting_reference, lobe_integrals
from pipeline.samplers import sample
from tests import brute_force


def test_fibonacci_normals_are_unit_and_spread_evenly():
    n = fibonacci_sphere(500)
    assert n.shape == (500, 3) and n.dtype == torch.float64
    assert torch.allclose(n.norm(dim=1), torch.ones(500, dtype=torch.float64), atol=1e-12)
    assert n.mean(0).norm() < 1e-2  # balanced over the sphere
    assert (n @ n.T - 2 * torch.eye(500, dtype=torch.float64)).max() < 1.0  # no two the same


@pytest.mark.parametrize("e", [1, 20, 100])
def test_a_uniform_map_gives_the_analytic_lobe_integral(e):
    # ∫ max(0, n·ω)^e dω = 2π / (e + 1) for every n: irradiance π for e = 1
    x = torch.ones(3, 256, 512)
    ref = lighting_reference(x, normals=64, lobes=(e,))
    assert torch.allclose(ref, torch.full_like(ref, 2 * math.pi / (e + 1)), rtol=2e-3)


def test_lobe_integrals_match_a_brute_force_loop():
    g = torch.Generator().manual_seed(3)
    x = torch.rand(3, 8, 16, generator=g) ** 4 * 5
    normals = fibonacci_sphere(7)
    got = lighting_reference(x, normals=7, lobes=(1, 20))
    dirs = directions(8, 16, dtype=torch.float64).reshape(-1, 3).numpy()
    omega = solid_angles(8, 16).reshape(-1).numpy()
    rad = x.double().reshape(3, -1).numpy()
    for slot, e in enumerate((1, 20)):
        for k, n in enumerate(normals.numpy()):
            want = [sum(rad[c, p] * omega[p] * max(0.0, float(n @ dirs[p])) ** e for p in range(128)) for c in range(3)]
            assert np.allclose(got[slot, k].numpy(), want, rtol=1e-12, atol=1e-300)


def _brute_force_error(dirs, power, ref_dirs, ref_power, normals, e) -> float:
    """‖I_lights − I_map‖ / ‖I_map‖ over the normals and channels, I = Σ P max(0, n·d)^e."""
    ours = (np.clip(normals @ dirs.T, 0, None) ** e) @ power
    theirs = (np.clip(normals @ ref_dirs.T, 0, None) ** e) @ ref_power
    return float(np.linalg.norm(ours - theirs) / np.linalg.norm(theirs))


def test_every_pixel_as_a_light_has_no_error_and_fewer_lights_match_a_brute_force():
    x = sky_with_sun(32)
    dirs, power = brute_force.pixel_lights(x)
    every = LightSet(torch.from_numpy(dirs), torch.from_numpy(power))
    errors = lighting_error(every, x, normals=64)
    assert set(errors) == {1, 20, 100} and max(errors.values()) < 1e-9
    normals = fibonacci_sphere(64).numpy()
    for lights in (
        LightSet(torch.tensor([[0.0, 1.0, 0.0]]), torch.from_numpy(power.sum(0, keepdims=True))),
        sample(x, 20, method="median_cut")[0],
    ):
        got = lighting_error(lights, x, normals=64)
        for e in (1, 20, 100):
            want = _brute_force_error(lights.directions.numpy(), lights.power.numpy(), dirs, power, normals, e)
            assert got[e] == pytest.approx(want, rel=1e-9), e
            assert want > 1e-3


@pytest.mark.slow  # over ~10 s on a loaded 2-core machine: not in make test-fast
def test_error_falls_as_lights_are_added():
    x = sky_with_sun(64)
    ref = lighting_reference(x)
    for method in ("tmms", "median_cut"):
        errs = [lighting_error(sample(x, n, method=method)[0], x, reference=ref)[1] for n in (8, 32, 128, 512)]
        assert all(a > b for a, b in zip(errs, errs[1:])), (method, errs)


def test_a_cap_occluder_blocks_the_same_directions_for_map_and_lights():
    x = torch.ones(3, 128, 256)
    up = torch.tensor([[0.0, 1.0, 0.0], [0.0, -1.0, 0.0]], dtype=torch.float64)
    cap = CapOccluder((0.0, 1.0, 0.0), 90.0)  # the whole upper hemisphere
    pixels = pixel_lights(x)
    visible = cap.visible(pixels.directions)
    got = lobe_integrals(pixels.directions, pixels.power * visible[:, None], up, (1,))[0, :, 0]
    assert got[0] == 0.0 and abs(got[1] - math.pi) < 1e-3
    # a light inside the cap counts for nothing, so a set that lives there has error 1
    lights = LightSet(torch.tensor([[0.0, 1.0, 0.0]]), pixels.power.sum(0, keepdim=True))
    assert lighting_error(lights, x, normals=32, occluder=CapOccluder((0.0, 1.0, 0.0), 60.0))[1] == pytest.approx(1.0)


def test_a_black_map_and_bad_input():
    black = torch.zeros(3, 16, 32)
    assert lighting_error(pixel_lights(black), black, normals=8) == {1: 0.0, 20: 0.0, 100: 0.0}
    bright = LightSet(torch.tensor([[0.0, 1.0, 0.0]]), torch.ones(1, 3))
    assert lighting_error(bright, black, normals=8)[1] == float("inf")
    with pytest.raises(EnvstrataError, match="NaN"):
        lighting_error(bright, torch.full((3, 16, 32), float("nan")), normals=8)
    with pytest.raises(EnvstrataError, match=r"\(3, H, W\)"):
        lighting_error(bright, torch.ones(16, 32), normals=8)
    with pytest.raises(EnvstrataError, match="normals"):
        lighting_error(bright, torch.ones(3, 16, 32), normals=0)
    reference = lighting_reference(torch.ones(3, 16, 32), normals=8, lobes=(1,))
    with pytest.raises(EnvstrataError, match="reference"):
        lighting_error(bright, torch.ones(3, 16, 32), normals=8, reference=reference)  # made for one lobe, not three
