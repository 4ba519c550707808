"""The renderer under stress: extreme powers, huge and tiny light counts, degenerate
meshes, a camera inside geometry — finite output or a clear EnvstrataError.

Tiny images (≤ 8×8) keep every case cheap. The independent expectation for the extreme
powers is linearity: the ray caster's output (direct light + ambient = total power / 4π)
is linear in the lights' power, so rendering at power p and dividing by p must give the
rendering at power 1.
"""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
import torch

import renderers
from pipeline.core.errors import EnvstrataError
from pipeline.core.lights import LightSet
from renderers import Camera
from tests.conftest import REPO
from tests.stress import CASES, case_counter

LABEL = "renderer"
_report = case_counter(LABEL)

SIZE = 8


def random_lights(n: int, power: float, seed: int = 0) -> LightSet:
    """``n`` seeded directions uniform on the sphere, each with RGB power ``power``."""
    g = torch.Generator().manual_seed(seed)
    d = torch.randn(n, 3, generator=g, dtype=torch.float64)
    d /= d.norm(dim=1, keepdim=True)
    return LightSet(d, torch.full((n, 3), float(power), dtype=torch.float64), method="stress")


def assert_finite_image(image: torch.Tensor, mask: torch.Tensor, what: str) -> None:
    assert torch.isfinite(image).all(), f"{what}: non-finite pixels"
    assert (image >= 0).all(), f"{what}: negative radiance"
    assert mask.dtype == torch.bool


@pytest.mark.parametrize("power", [1e30, 1e-30])
@pytest.mark.parametrize("n", [1, 7])
def test_extreme_power_is_finite_and_linear(power, n):
    CASES[LABEL] += 1
    lights = random_lights(n, power, seed=n)
    image, mask = renderers.render("ball", lights, SIZE, SIZE)
    assert_finite_image(image, mask, f"power {power:g}, n={n}")
    unit, _ = renderers.render("ball", random_lights(n, 1.0, seed=n), SIZE, SIZE)
    scaled = image.double() / power
    assert float(unit.max()) > 0
    assert torch.allclose(scaled, unit.double(), rtol=1e-5, atol=1e-7 * float(unit.max())), (
        f"power {power:g}: image / power differs from the unit-power image"
    )


def test_hundred_thousand_lights_tiny_image():
    CASES[LABEL] += 1
    n = 100_000
    lights = random_lights(n, 1.0 / n, seed=3)
    image, mask = renderers.render("ball", lights, 4, 4)
    assert_finite_image(image, mask, "N = 1e5")
    assert image.shape == (4, 4, 3)
    # Uniform lights of total power 1 on a white-ish diffuse ball: lit, and no more than
    # the total power could deliver (irradiance ≤ Σ power) times the albedo (≤ 1) / π.
    assert float(image.max()) > 0
    assert float(image.max()) <= 1.0 / np.pi + 1.0 / (4 * np.pi) + 1e-6


def test_zero_power_lights_give_black_scene():
    CASES[LABEL] += 1
    image, mask = renderers.render("ball", random_lights(5, 0.0), SIZE, SIZE)
    assert_finite_image(image, mask, "zero power")
    assert float(image[mask].abs().max()) == 0.0


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -1.0])
def test_non_finite_or_negative_power_is_a_clear_error(bad):
    CASES[LABEL] += 1
    lights = random_lights(3, 1.0)
    lights.power[1, 2] = bad
    with pytest.raises(EnvstrataError, match="non-finite|negative"):
        renderers.render("ball", lights, SIZE, SIZE)


def test_power_beyond_float32_range():
    """Power 1e39 is a finite float64 (valid in a lights JSON) but overflows float32: the
    renderer must still give finite pixels, or refuse with a clear EnvstrataError."""
    CASES[LABEL] += 1
    lights = random_lights(2, 1e39)
    try:
        image, mask = renderers.render("ball", lights, SIZE, SIZE)
    except EnvstrataError as exc:
        assert "power" in str(exc)
        return
    bad = int((~torch.isfinite(image)).any(dim=-1).sum())
    assert bad == 0, f"power 1e39 (finite in a lights file) rendered {bad} Inf/NaN pixel(s)"


def _write_obj(path, vertices, faces) -> None:
    lines = [f"v {x} {y} {z}" for x, y, z in vertices] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces]
    path.write_text("\n".join(lines) + "\n")


TETRA_V = [(0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0), (0.5, 0.0, 0.0)]
TETRA_F = [(0, 2, 1), (0, 1, 3), (0, 3, 2), (1, 2, 3)]
# Zero-area triangles: a repeated vertex, three collinear vertices, all three the same.
DEGENERATE_F = [(0, 0, 1), (0, 4, 1), (2, 2, 2)]


def test_mesh_with_degenerate_triangles(tmp_path):
    CASES[LABEL] += 1
    path = tmp_path / "degenerate.obj"
    _write_obj(path, TETRA_V, TETRA_F + DEGENERATE_F)
    scene = renderers.load_mesh(path)
    # Dropping the zero-area triangles and keeping them are both fine; losing real ones is not.
    assert scene.triangle_count in (len(TETRA_F), len(TETRA_F) + len(DEGENERATE_F))
    assert np.isfinite(scene.corner_normals).all(), "degenerate triangles gave non-finite shading normals"
    image, mask = renderers.render(scene, random_lights(4, 1.0), SIZE, SIZE)
    assert_finite_image(image, mask, "mesh with degenerate triangles")
    assert mask.any(), "the tetrahedron should be in view"


#: Runs in a child process: a crash of the ray caster must fail this test, not kill pytest.
ONLY_DEGENERATE = """
import sys, torch, renderers
from pipeline.core.errors import EnvstrataError
from pipeline.core.lights import LightSet
try:
    scene = renderers.load_mesh(sys.argv[1])
    d = torch.tensor([[0.0, 1.0, 0.0]], dtype=torch.float64)
    image, mask = renderers.render(scene, LightSet(d, torch.ones(1, 3, dtype=torch.float64)), 8, 8)
except EnvstrataError as exc:
    print("clear error:", exc)
    sys.exit(0)
sys.exit(0 if bool(torch.isfinite(image).all()) else 3)
"""


def test_mesh_of_only_degenerate_triangles(tmp_path):
    """Every triangle has zero area: load_mesh should refuse it (or the render be finite).
    Run in a subprocess because the ray caster has been seen to segfault on it."""
    CASES[LABEL] += 1
    path = tmp_path / "flat.obj"
    _write_obj(path, [(0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (2.0, 0.0, 0.0), (0.0, 1.0, 0.0)], [(0, 1, 2), (3, 3, 3)])
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.run(
        [sys.executable, "-c", ONLY_DEGENERATE, str(path)], capture_output=True, text=True, env=env, timeout=300
    )
    assert proc.returncode == 0, (
        f"a mesh of zero-area triangles: exit code {proc.returncode} "
        f"({'killed by signal ' + str(-proc.returncode) if proc.returncode < 0 else 'non-finite image'}); "
        f"stderr tail: {proc.stderr.strip().splitlines()[-1:] if proc.stderr.strip() else ''}"
    )


@pytest.mark.parametrize("text", ["", "v 0 0 0\n", "this is not a mesh\n", "v nan 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"])
def test_unreadable_meshes_are_clear_errors(tmp_path, text):
    CASES[LABEL] += 1
    path = tmp_path / "bad.obj"
    path.write_text(text)
    with pytest.raises(EnvstrataError, match="bad.obj"):
        renderers.load_mesh(path)


@pytest.mark.parametrize(
    "scene, eye, target",
    [
        ("ball", (0.0, 0.0, 0.0), (0.0, 0.0, 1.0)),  # at the centre of the sphere
        ("ball", (0.0, 0.0, 0.999), (0.0, 0.0, 0.0)),  # just inside its surface, looking through it
        ("girl", (0.0, 1.0, 0.0), (0.0, 1.0, 1.0)),  # inside the torso
    ],
)
def test_camera_inside_geometry(scene, eye, target):
    CASES[LABEL] += 1
    image, mask = renderers.render(scene, random_lights(5, 1.0), SIZE, SIZE, view=Camera(eye=eye, target=target))
    assert_finite_image(image, mask, f"camera inside {scene}")


def test_background_of_a_hot_envmap_is_finite():
    CASES[LABEL] += 1
    envmap = torch.zeros(3, 16, 32)
    envmap[:, 3, 5] = 1e30
    image, mask = renderers.render("ball", random_lights(3, 1.0), SIZE, SIZE, envmap=envmap)
    assert_finite_image(image, mask, "1e30 envmap background")


@pytest.mark.parametrize("size", [(0, 8), (8, -1), (2.5, 8)])
def test_bad_image_sizes_are_clear_errors(size):
    CASES[LABEL] += 1
    with pytest.raises(EnvstrataError, match="image size"):
        renderers.render("ball", random_lights(1, 1.0), *size)
