"""Every sampler × the adversarial corpus × N ∈ {1, 2, 7, 300}: the invariants hold.

For each case: no exception other than :class:`EnvstrataError` (only where N exceeds the
map's pixels, the documented limit); exactly N lights (the ground truth: one per pixel,
its documented contract); finite directions and power; unit directions to 1e-6;
non-negative power; power conserved to 1e-9 relative where the method promises it
(``conserves_power``), and zero power from a black map for every method; labels, where
given, name lights 0..N−1; bit-identical directions and power on a second run with the
same seed. The expectations are independent of the samplers: the map's power is
:func:`pipeline.core.envmap.total_power` (a float64 row-weighted sum).
"""

from __future__ import annotations

import re

import pytest
import torch

from pipeline.core.envmap import EnvMapBatch, total_power
from pipeline.core.errors import EnvstrataError
from pipeline.samplers import methods, sample
from tests.stress import CASES, case_counter
from tests.stress.corpus import corpus, dirty_map, finite_relative_error

LABEL = "samplers"
_report = case_counter(LABEL)

COUNTS = (1, 2, 7, 300)
CORPUS = {m.name: m for m in corpus(seed=0, height=16)}
METHODS = list(methods())
#: Per-method parameters: tmms must segment on both runs (no cache) for the determinism check to mean anything.
PARAMS = {"tmms": {"cache": False}}
SEED = 7
POWER_RTOL = 1e-9
UNIT_TOL = 1e-6


def _run(method: str, radiance: torch.Tensor, n: int):
    return sample(EnvMapBatch(radiance), n, method=method, seed=SEED, **PARAMS.get(method, {}))


def check_lights(method: str, radiance: torch.Tensor, n: int, lights_list) -> None:
    """Assert the invariants of one sampler result (a one-frame list of LightSets)."""
    info = methods()[method]
    h, w = radiance.shape[-2:]
    assert isinstance(lights_list, list) and len(lights_list) == 1, "one LightSet per frame"
    lights = lights_list[0]
    expected_n = h * w if method == "ground_truth" else n
    assert len(lights) == expected_n, f"{len(lights)} lights, expected {expected_n}"
    d, p = lights.directions, lights.power
    assert d.dtype == torch.float64 and p.dtype == torch.float64
    assert torch.isfinite(d).all(), "non-finite directions"
    assert torch.isfinite(p).all(), "non-finite power"
    assert (p >= 0).all(), f"negative power: min {float(p.min())}"
    norm_err = float((d.norm(dim=1) - 1.0).abs().max())
    assert norm_err <= UNIT_TOL, f"direction length off by {norm_err:.3g}"
    reference = total_power(radiance)
    if info.conserves_power:
        err = finite_relative_error(p.sum(dim=0), reference)
        assert err <= POWER_RTOL, f"power not conserved: relative error {err:.3g}"
    if float(reference.abs().max()) == 0.0:
        assert float(p.abs().max()) == 0.0, "a black map must give zero power"
    if lights.labels is not None:
        labels = lights.labels
        assert tuple(labels.shape) == (h, w)
        assert int(labels.min()) >= 0 and int(labels.max()) < len(lights), "labels name a light that does not exist"


@pytest.mark.parametrize("map_name", list(CORPUS))
@pytest.mark.parametrize("method", METHODS)
def test_sampler_invariants_on_corpus(method, map_name):
    radiance = CORPUS[map_name].radiance
    pixels = CORPUS[map_name].pixels
    for n in COUNTS:
        CASES[LABEL] += 1
        if n > pixels:
            with pytest.raises(EnvstrataError, match=rf"n = {n} lights requested"):
                _run(method, radiance, n)
            continue
        try:
            first = _run(method, radiance, n)
        except EnvstrataError as exc:  # pragma: no cover - a failure report, not a pass
            pytest.fail(f"{method} on {map_name}, n={n}: unexpected EnvstrataError: {exc}")
        try:
            check_lights(method, radiance, n, first)
        except AssertionError as exc:
            raise AssertionError(f"{method} on {map_name} ({CORPUS[map_name].note}), n={n}: {exc}") from None
        second = _run(method, radiance, n)
        assert torch.equal(first[0].directions, second[0].directions), (
            f"{method} on {map_name}, n={n}: directions differ between runs"
        )
        assert torch.equal(first[0].power, second[0].power), (
            f"{method} on {map_name}, n={n}: power differs between runs"
        )


@pytest.mark.parametrize("method", METHODS)
def test_bad_light_counts_are_clear_errors(method):
    radiance = CORPUS["lognormal"].radiance
    for n in (0, -1, -300, 513, 10**9):
        CASES[LABEL] += 1
        with pytest.raises(EnvstrataError, match="lights requested"):
            _run(method, radiance, n)
    for n in (1.5, "7", True, None):
        CASES[LABEL] += 1
        with pytest.raises(EnvstrataError, match="must be an integer"):
            _run(method, radiance, n)


@pytest.mark.parametrize("method", METHODS)
def test_sample_rejects_nonfinite_input(method):
    """A NaN/±Inf/negative map given straight to ``sample`` (no ``read_map`` in between) must
    raise a clear EnvstrataError — or, if a method chooses to cope, give finite lights.
    Neither a raw numpy/torch exception nor a silent NaN is acceptable."""
    CASES[LABEL] += 1
    x = dirty_map(16, seed=0)
    try:
        result = _run(method, x, 7)
    except EnvstrataError as exc:
        message = str(exc)
        assert "\n" not in message
        assert re.search(r"(?i)nan|finite|inf|negative", message), (
            f"{method} on a NaN/Inf map: the error does not name the problem: {message}"
        )
        return
    except Exception as exc:  # noqa: BLE001 - the point is to name the leak
        pytest.fail(f"{method} on a NaN/Inf map: raw {type(exc).__name__}: {exc}")
    lights = result[0]
    finite = bool(torch.isfinite(lights.directions).all()) and bool(torch.isfinite(lights.power).all())
    assert finite, f"{method} on a NaN/Inf map returned non-finite lights without an error"
