"""Every comparison sampler on the real maps: exactly N lights, power conserved.

Needs ENVSTRATA_DATA (the folder holding ``envmaps/``); skipped with a reason otherwise.
To keep CI short: N ∈ {1, 80, 300, 400} on the 256×128 probes (all probes for the fast
methods, the first two for structured and lightcuts, whose k-centre is the slow part); on
the 1024×512 maps N = 300 at full resolution for median_cut, q2tree, hsw and mcis, and for
all methods on a power-preserving downsampled copy (4× → 256×128; 8× → 128×64 and the
first three maps for structured and lightcuts). Lightcuts uses 600 base lights here
(3000 in the benchmark), which runs the same code.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from pipeline.core import hdr_io
from pipeline.core.envmap import downsample, total_power
from pipeline.samplers import get, sample
from tests.conftest import require_data

METHODS = ["median_cut", "structured", "q2tree", "hsw", "lightcuts", "fhis", "mcis"]
FAST = ["median_cut", "q2tree", "hsw", "mcis"]
SLOW = ["structured", "lightcuts"]
PARAMS = {"lightcuts": {"base_lights": 600}}


def _maps(folder: str) -> list[Path]:
    root = require_data()
    files = sorted((root / "envmaps" / folder).glob("*.hdr"))
    if not files:
        pytest.skip(f"no .hdr maps under {root / 'envmaps' / folder}")
    return files


def _check(radiance: torch.Tensor, method: str, n: int) -> None:
    lights = sample(radiance, n, method=method, seed=0, **PARAMS.get(method, {}))[0]
    assert len(lights) == n, f"{method}: {len(lights)} lights for n = {n}"
    assert bool(torch.isfinite(lights.power).all() and torch.isfinite(lights.directions).all())
    assert torch.allclose(torch.linalg.norm(lights.directions, dim=1), torch.ones(n, dtype=torch.float64), atol=1e-9)
    truth = total_power(radiance)
    if get(method).conserves_power:
        assert torch.allclose(lights.total_power(), truth, rtol=1e-9, atol=0), method
    else:  # unbiased estimators: luminance exact, colour within a loose bound
        lum = torch.tensor([0.2126, 0.7152, 0.0722], dtype=torch.float64)
        got = lights.total_power()
        assert torch.isclose(got @ lum, truth @ lum, rtol=1e-9)
        if n >= 80:  # chromaticity (power / its luminance) per channel within 10 %: on the shared maps
            # HSW and MCIS stay within 4.6 % / 5.1 % at N = 80 and 1.1 % / 4.3 % at N = 300–400
            want, chroma = truth / (truth @ lum), got / (got @ lum)
            assert ((chroma - want).abs() <= 0.1 * want).all(), (method, n, chroma, want)


@pytest.fixture(scope="module")
def probes():
    return [(p.stem, hdr_io.load(p)) for p in _maps("probes_256")]


@pytest.fixture(scope="module")
def polyhaven():
    return [(p.stem, hdr_io.load(p)) for p in _maps("polyhaven_1k")]


@pytest.mark.parametrize("method", METHODS)
def test_probes_every_n(probes, method):
    for _, radiance in probes[:2] if method in SLOW else probes:
        for n in (1, 80, 300, 400):
            _check(radiance, method, n)


@pytest.mark.parametrize("method", FAST)
def test_1k_maps_full_resolution(polyhaven, method):
    for _, radiance in polyhaven:
        _check(radiance, method, 300)


@pytest.mark.parametrize("method", METHODS)
def test_1k_maps_downsampled(polyhaven, method):
    for _, radiance in polyhaven[:3] if method in SLOW else polyhaven:
        _check(downsample(radiance, 8 if method in SLOW else 4), method, 300)
