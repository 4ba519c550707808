"""N for a target error: against a scan of every N on a small map, and its refusals."""

from __future__ import annotations

import pytest
import torch

from pipeline.core.errors import EnvstrataError
from pipeline.core.synthetic import flame_sequence, sky_with_sun
from pipeline.experiments.target_error import sample_to_target
from pipeline.metrics import lighting_error, lighting_reference
from pipeline.samplers import sample


@pytest.mark.parametrize("method,top,targets", [("tmms", 24, (0.05, 0.02)), ("median_cut", 40, (0.05, 0.02))])
def test_n_is_the_smallest_that_meets_the_target(method, top, targets):
    x = sky_with_sun(32, sun_elevation=30.0)
    ref = lighting_reference(x, lobes=(1,))
    scan = [lighting_error(sample(x, n, method=method)[0], x, lobes=(1,), reference=ref)[1] for n in range(1, top + 1)]
    found = []
    for target in targets:
        smallest = next(n for n, e in enumerate(scan, 1) if e <= target)
        result = sample_to_target(x, target, method=method)
        assert result.error <= target and len(result.lights) == result.n
        assert smallest <= result.n <= 1.1 * smallest and scan[result.n - 1] == result.error
        found.append(result.n)
    assert found == sorted(found) and found[0] < found[-1]  # a tighter target never needs fewer lights


def test_with_a_receptance_the_error_leaves_blocked_directions_out():
    x = sky_with_sun(32, sun_elevation=30.0)
    v = (x[0] * 0 + 1).double()
    v[20:] = 0  # the lower rows: not received
    result = sample_to_target(x, 0.02, method="median_cut", receptance=v)
    cut = x * (v > 0)
    assert result.lights.power_dropped.sum() > 0
    assert lighting_error(result.lights, cut, lobes=(1,))[1] == result.error <= 0.02


@pytest.mark.parametrize(
    "target,kwargs,words",
    [
        (0.0, {}, "positive"),
        (-1.0, {}, "positive"),
        (float("nan"), {}, "positive"),
        (float("inf"), {}, "finite"),
        (0.01, {"lobe": 7}, "--lobe"),
        (1e-9, {"max_n": 8}, r"not reached within --max-n 8: best error [0-9.e-]+ at N = \d"),
        (0.01, {"method": "ground_truth"}, "cannot honour"),
    ],
)
def test_refusals(target, kwargs, words):
    with pytest.raises(EnvstrataError, match=words):
        sample_to_target(sky_with_sun(16), target, **kwargs)


def test_tmms_temporal_follows_a_target_on_a_map_too_small_to_keep_its_strata():
    # 512 pixels: frame 1's search asks for more strata than the kept ones leave free pixels for,
    # so more of frame 0's strata must be released (this raised "cannot make 76 strata" before)
    x = flame_sequence(2, height=16)
    first = sample_to_target(x[0], 0.002, "tmms_temporal")
    second = sample_to_target(x[1], 0.002, "tmms_temporal", previous=(x[0], first.lights))
    assert second.error <= 0.002 and len(second.lights) == second.n
    assert (second.lights.labels.unique() == torch.arange(second.n, dtype=second.lights.labels.dtype)).all()
