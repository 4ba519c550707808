"""Lobe lights in the renderer and the lighting error: one lobe against the quadrature of the
same lobe as many deltas, the delta model untouched, and the errors for lights without lobes."""

from __future__ import annotations

import math

import pytest
import torch

import renderers
from pipeline.core.errors import EnvstrataError
from pipeline.core.lights import LightSet
from pipeline.core.lobes import vmf_quadrature
from pipeline.lighting_error import lighting_error
from tests.conftest import random_lights

AXIS = torch.nn.functional.normalize(torch.tensor([[0.3, 0.6, 0.7]], dtype=torch.float64), dim=1)
POWER = torch.tensor([[1.0, 0.8, 0.6]], dtype=torch.float64)


def _relative_rmse(image, reference, mask):
    return float((image - reference)[mask].pow(2).mean().sqrt() / reference[mask].mean())


def _one_lobe_and_its_quadrature(kappa):
    lobe = LightSet(AXIS, POWER, sharpness=torch.tensor([kappa]))
    nodes, weights = vmf_quadrature(AXIS, torch.tensor([kappa], dtype=torch.float64), rings=48, spokes=64)
    return lobe, LightSet(nodes[0], POWER * weights[:, None])


# (kappa, material, bound on the lobe's error): the diffuse lobe is exact but for the table
# and the facets; the Phong lobe is a first-moment match (renderers.materials).
CASES = [
    (10.0, dict(material="diffuse"), 2e-3),
    (100.0, dict(material="diffuse"), 2e-3),
    (1000.0, dict(material="diffuse"), 2e-3),
    (100.0, dict(material="phong", ks=0.6, ns=10), 0.02),
    (100.0, dict(material="phong", ks=0.6, ns=100), 0.025),
    (1000.0, dict(material="phong", ks=0.6, ns=1000), 0.01),
    (10.0, dict(material="phong", ks=0.6, ns=100), 0.08),
]


@pytest.mark.parametrize("kappa, mat, bound", CASES)
def test_one_lobe_against_its_quadrature(device, kappa, mat, bound):
    """The ball (no shadows) under one lobe light, against 3072 deltas that integrate the same
    lobe; the delta model, which ignores the spread, is several times further off."""
    lobe, quadrature = _one_lobe_and_its_quadrature(kappa)
    args = dict(width=40, height=40, ambient=0.0, device=device, **mat)
    reference, mask = renderers.render("ball", quadrature, **args)
    shaded, _ = renderers.render("ball", lobe, light_model="lobe", **args)
    as_delta, _ = renderers.render("ball", lobe, **args)
    error = _relative_rmse(shaded, reference, mask)
    assert error <= bound
    assert _relative_rmse(as_delta, reference, mask) > 2.0 * error


def test_delta_model_ignores_lobes(device):
    lights = random_lights(64, seed=3)
    lobed = LightSet(lights.directions, lights.power, sharpness=torch.linspace(1.0, 500.0, 64))
    for scene in ("ball", "girl"):
        plain, _ = renderers.render(scene, lights, 24, 24, material="phong", ks=0.3, ns=10, device=device)
        with_lobes, _ = renderers.render(scene, lobed, 24, 24, material="phong", ks=0.3, ns=10, device=device)
        assert torch.equal(plain, with_lobes)


def test_delta_lobes_shade_as_deltas(device):
    """κ = ∞ everywhere: the lobe model shades delta lights exactly as the delta model does."""
    lights = random_lights(48, seed=5)
    deltas = LightSet(lights.directions, lights.power, sharpness=torch.full((48,), math.inf))
    for scene in ("ball", "girl"):
        args = dict(width=24, height=24, material="phong", ks=0.6, ns=100, device=device)
        a, mask = renderers.render(scene, deltas, **args)
        b, _ = renderers.render(scene, deltas, light_model="lobe", **args)
        assert torch.equal(a, b)


def test_lobe_model_needs_lobes():
    with pytest.raises(EnvstrataError, match="has no lobes"):
        renderers.render("ball", random_lights(4, seed=1), 8, 8, light_model="lobe")
    with pytest.raises(EnvstrataError, match="light model"):
        renderers.render("ball", random_lights(4, seed=1), 8, 8, light_model="area")


def test_lighting_error_scores_the_lobe():
    """A map that is one vMF lobe is reproduced by one lobe light with that lobe, and the lobe
    model scores it so; as a delta the same light misses the glossy integrals."""
    from pipeline.core.envmap import directions

    kappa = 40.0
    d = directions(128, 256, dtype=torch.float64)
    radiance = torch.exp(kappa * (d @ AXIS[0] - 1.0))[None].expand(3, -1, -1).contiguous()
    from pipeline.core.lights import lights_from_labels

    light = lights_from_labels(radiance, torch.zeros(128, 256, dtype=torch.int32), placement="energy", count=1)
    as_lobe = lighting_error(light, radiance, normals=128, light_model="lobe")
    as_delta = lighting_error(light, radiance, normals=128)
    assert max(as_lobe.values()) < 0.01
    assert as_delta[100] > 10 * as_lobe[100]
    with pytest.raises(EnvstrataError, match="no lobes"):
        lighting_error(random_lights(3, seed=2), radiance, normals=16, light_model="lobe")


@pytest.mark.slow  # over ~10 s on a loaded 2-core machine: not in make test-fast
def test_render_cli_light_model(tmp_path):
    """`render --light-model lobe` shades a lobed lights file and refuses one without lobes in one line."""
    from tests.conftest import run_cli

    lobed, plain = tmp_path / "lobed.json", tmp_path / "plain.json"
    LightSet(AXIS, POWER, sharpness=torch.tensor([30.0])).to_json(lobed)
    LightSet(AXIS, POWER).to_json(plain)
    out = run_cli(
        "render",
        "--scene",
        "ball",
        "--lights",
        str(plain),
        "--light-model",
        "lobe",
        "--out",
        str(tmp_path / "a.exr"),
        "--width",
        "8",
        "--height",
        "8",
    )
    assert out.returncode == 2 and out.stderr.count("\n") == 1 and "has no lobes" in out.stderr
    assert not (tmp_path / "a.exr").exists()
    ok = run_cli(
        "render",
        "--scene",
        "ball",
        "--lights",
        str(lobed),
        "--light-model",
        "lobe",
        "--out",
        str(tmp_path / "b.exr"),
        "--width",
        "8",
        "--height",
        "8",
    )
    assert ok.returncode == 0, ok.stderr
    assert (tmp_path / "b.exr").exists()
