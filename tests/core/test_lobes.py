"""Light lobes (pipeline.core.lobes): the vMF algebra against independent quadrature, the
moment match on maps whose spread is known, and lobes in lights files."""

from __future__ import annotations

import json
import math
from functools import lru_cache

import numpy as np
import pytest
import torch
from scipy import integrate

from pipeline.core import lobes
from pipeline.core.envmap import directions as pixel_directions
from pipeline.core.errors import EnvstrataError
from pipeline.core.lights import LightSet, lights_from_labels, read_lights, write_npz

KAPPAS = [0.0, 1e-4, 0.5, 3.0, 40.0, 1e3, 1e5]


@pytest.mark.parametrize("kappa", KAPPAS)
def test_lobe_integral_is_the_power(kappa):
    """∫ a·exp(κ(μ·ω − 1)) dω over the sphere, by adaptive quadrature in θ, is the light's power."""
    power = torch.tensor([[2.5, 1e-3, 7e4]], dtype=torch.float64)
    amp = lobes.amplitude(power, torch.tensor([kappa], dtype=torch.float64))[0]
    # the lobe's width in θ is ~1/√κ: tell quad where it lives
    edge = min(math.pi, 20.0 / math.sqrt(kappa)) if kappa > 0 else math.pi
    for c in range(3):

        def f(theta):
            return 2 * math.pi * float(amp[c]) * math.exp(kappa * (math.cos(theta) - 1.0)) * math.sin(theta)

        total = integrate.quad(f, 0.0, edge, epsabs=0, epsrel=1e-12, limit=200)[0]
        if edge < math.pi:
            total += integrate.quad(f, edge, math.pi, epsabs=0, epsrel=1e-12, limit=200)[0]
        assert total == pytest.approx(float(power[0, c]), rel=1e-9)


def test_concentration_inverts_the_mean_resultant():
    kappa = torch.tensor([0.0, 1e-4, 0.01, 0.7, 5.0, 80.0, 3e3, 1e6], dtype=torch.float64)
    back = lobes.concentration(lobes.mean_resultant(kappa))
    assert torch.allclose(back, kappa, rtol=1e-6, atol=1e-9)
    assert torch.isinf(lobes.concentration(torch.tensor([1.0]))).all()


def _vmf_map(axis, kappa, height=256):
    """An equirect map whose radiance is a vMF lobe of sharpness ``kappa`` about ``axis``."""
    d = pixel_directions(height, 2 * height, dtype=torch.float64)
    a = torch.nn.functional.normalize(torch.tensor(axis, dtype=torch.float64), dim=0)
    radiance = torch.exp(kappa * ((d @ a) - 1.0))
    return radiance[None].expand(3, -1, -1).contiguous(), a


@pytest.mark.parametrize("kappa", [4.0, 60.0, 500.0])
def test_moment_match_recovers_a_known_spread(kappa):
    """A map that *is* one vMF lobe, as one stratum, gives back its κ (to the pixel grid's 2 %)."""
    radiance, axis = _vmf_map([0.2, 0.7, -0.4], kappa)
    labels = torch.zeros(radiance.shape[1:], dtype=torch.int32)
    lights = lights_from_labels(radiance, labels, placement="energy", count=1)
    assert torch.allclose(lights.directions[0], axis, atol=1e-3)
    assert float(lights.sharpness[0]) == pytest.approx(kappa, rel=0.02)


def test_a_stratum_of_one_pixel_is_a_delta():
    radiance, _ = _vmf_map([0.0, 1.0, 0.0], 10.0, height=8)
    labels = torch.zeros(8, 16, dtype=torch.int32)
    labels[3, 5] = 1  # a single pixel
    labels[6, 7:9] = 2  # two pixels: a finite spread
    lights = lights_from_labels(radiance, labels, count=3)
    assert math.isinf(lights.sharpness[1]) and math.isfinite(lights.sharpness[2])
    assert lights.sharpness[2] > lights.sharpness[0]


def test_lobes_leave_directions_and_power_alone():
    radiance, _ = _vmf_map([0.3, 0.5, 0.8], 30.0, height=32)
    labels = (torch.arange(64)[None, :] // 8).expand(32, 64).to(torch.int32).contiguous()
    lights = lights_from_labels(radiance, labels)
    # the same step without the lobe: power is the strata's exact sum, directions the centres
    from pipeline.core.lights import stratum_power

    assert torch.equal(lights.power, stratum_power(radiance, labels, 8))
    assert lights.sharpness.shape == (8,) and bool((lights.sharpness > 0).all())


@lru_cache(maxsize=2)
def _sphere_grid(n):
    th = (torch.arange(n, dtype=torch.float64) + 0.5) * math.pi / n
    ph = (torch.arange(2 * n, dtype=torch.float64) + 0.5) * math.pi / n
    t, p = torch.meshgrid(th, ph, indexing="ij")
    w = torch.sin(t) * (math.pi / n) ** 2
    om = torch.stack([torch.sin(t) * torch.cos(p), torch.sin(t) * torch.sin(p), torch.cos(t)], -1)
    return om.reshape(-1, 3), w.reshape(-1)


@pytest.mark.parametrize("kappa", [0.05, 2.0, 30.0, 900.0])
def test_lobe_cosine_against_sphere_quadrature(kappa):
    """D(κ, c) and the renderer's table of it against a dense grid over the whole sphere."""
    om, w = _sphere_grid(800 if kappa < 100 else 1500)
    mu = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64)
    dens = torch.exp(kappa * (om @ mu - 1.0)) * w
    dens = dens / dens.sum()
    for c in (-0.7, -0.1, 0.0, 0.04, 0.5, 0.97):
        normal = torch.tensor([math.sqrt(1 - c * c), 0.0, c], dtype=torch.float64)
        brute = float((dens * (om @ normal).clamp_min(0)).sum())
        assert float(lobes.lobe_cosine(torch.tensor(kappa), torch.tensor(c))) == pytest.approx(brute, abs=2e-5)
        assert float(lobes.lookup_cosine(torch.tensor(kappa), torch.tensor(c))) == pytest.approx(brute, abs=1e-4)
    # a delta is the clamped cosine itself
    assert float(lobes.lookup_cosine(torch.tensor(math.inf), torch.tensor(0.3, dtype=torch.float64))) == 0.3


def test_vmf_quadrature_moments():
    axes = torch.nn.functional.normalize(torch.randn(4, 3, generator=torch.Generator().manual_seed(1)), dim=1).double()
    kappa = torch.tensor([0.3, 8.0, 200.0, math.inf], dtype=torch.float64)
    nodes, weights = lobes.vmf_quadrature(axes, kappa)
    assert float(weights.sum()) == pytest.approx(1.0, abs=1e-12)
    mean = (nodes * weights[None, :, None]).sum(1)
    # the lobe's mean direction is A₃(κ)·μ (up to the quadrature's 1e-3 on the broadest lobe)
    assert torch.allclose(mean, lobes.mean_resultant(kappa)[:, None] * axes, atol=1e-3)
    assert torch.allclose(nodes[3], axes[3].expand(nodes.shape[1], 3))


def test_half_power_angle():
    # half the power of a vMF within θ: (1 − e^{−κ(1−cos θ)}) / (1 − e^{−2κ}) = 1/2
    for kappa in (1.0, 50.0, 1e4):
        theta = math.radians(float(lobes.half_power_angle(torch.tensor(kappa))) / 2)
        share = -math.expm1(-kappa * (1 - math.cos(theta))) / -math.expm1(-2 * kappa)
        assert share == pytest.approx(0.5, rel=1e-9)


def _lobed_lights():
    d = torch.nn.functional.normalize(torch.tensor([[0.0, 1.0, 0.0], [1.0, 1.0, 0.0], [0, 0, -1.0]]), dim=1)
    p = torch.tensor([[1.0, 2.0, 3.0], [0.5, 0.5, 0.5], [0.0, 0.0, 0.0]])
    return LightSet(d, p, method="tmms", sharpness=torch.tensor([12.5, math.inf, 0.0]))


@pytest.mark.parametrize("suffix", [".json", ".npz"])
def test_lobes_round_trip(tmp_path, suffix):
    lights = _lobed_lights()
    path = tmp_path / f"l{suffix}"
    lights.to_json(path) if suffix == ".json" else write_npz(lights, path)
    back = read_lights(path)
    assert torch.equal(back.sharpness, lights.sharpness)
    if suffix == ".json":
        entry = json.loads(path.read_text())["lobes"]
        assert entry["sharpness"][1] is None and entry["amplitude"][1] is None  # a delta
        assert entry["amplitude"][0] == pytest.approx(lights.lobe_amplitude()[0].tolist(), rel=1e-12)


def test_version_2_files_have_no_lobes(tmp_path):
    data = _lobed_lights().to_dict()
    data.pop("lobes")
    data["version"] = 2
    (tmp_path / "v2.json").write_text(json.dumps(data))
    assert read_lights(tmp_path / "v2.json").sharpness is None


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda e: e["sharpness"].__setitem__(0, float("nan")), "sharpness nan"),
        (lambda e: e["sharpness"].__setitem__(0, -1.0), "sharpness -1.0"),
        (lambda e: e["sharpness"].pop(), "one sharpness per light"),
        (lambda e: e["amplitude"][0].__setitem__(0, 99.0), "does not integrate to its power"),
    ],
)
def test_damaged_lobes_are_refused(tmp_path, edit, message):
    data = _lobed_lights().to_dict()
    edit(data["lobes"])
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    with pytest.raises(EnvstrataError, match=message):
        read_lights(path)


def test_npz_with_negative_sharpness_is_refused(tmp_path):
    path = tmp_path / "l.npz"
    write_npz(_lobed_lights(), path)
    with np.load(path) as data:
        arrays = dict(data)
    arrays["sharpness"] = np.array([1.0, -2.0, 3.0])
    np.savez(path, **arrays)
    with pytest.raises(EnvstrataError, match="sharpness"):
        read_lights(path)
