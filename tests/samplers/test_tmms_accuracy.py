"""The paper's sampler against the classic ones, scored by the exact lighting error.

Real-data tests (skipped without ENVSTRATA_DATA): the 13 shared maps at N = 300, the
1024×512 ones power-preservingly downsampled to 512×256, and N = 80, 200, 400 on the five
256×128 probes, to keep CI short (the full-resolution figures are
``benchmarks/bench_accuracy.py``'s, in the README). The error is
:func:`pipeline.metrics.lighting_error`: diffuse and cos^20 lobe integrals for 256 normals
from every pixel of the map against the same from the lights.

These are properties, not tuned outcomes: tmms's parameters were chosen on these very maps,
so "tmms has the lowest error" and its rank are the benchmark's to report, not a test's.
"""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.core import data, hdr_io
from pipeline.core.envmap import downsample
from pipeline.core.tonemap import tone_map
from pipeline.experiments.spec import compared_methods
from pipeline.metrics import lighting_error, lighting_reference
from pipeline.numerics.meanshift import mean_shift_segments
from pipeline.samplers import get, sample
from tests.conftest import require_data

COUNTS = (80, 200, 400)
LOBES = (1, 20)
#: Runs averaged for the randomised methods (HSW, MCIS), whose one-seed error is noisy.
SEEDS = 4


@pytest.fixture(scope="module")
def shared_maps():
    require_data()
    maps = []
    for name in data.names():
        x = hdr_io.load(data.resolve(name))
        maps.append((name, downsample(x, 2) if x.shape[-1] > 512 else x))
    return maps


def _score(maps, counts) -> dict:
    """{(method, N): (maps, lobes) errors}; randomised methods averaged over SEEDS seeds."""
    out = {}
    for _, x in maps:
        reference = lighting_reference(x, lobes=LOBES)
        for method in compared_methods():
            seeds = range(SEEDS if get(method).randomised else 1)
            for n in counts:
                errors = [
                    lighting_error(sample(x, n, method=method, seed=s)[0], x, lobes=LOBES, reference=reference)
                    for s in seeds
                ]
                out.setdefault((method, n), []).append([np.mean([e[lobe] for e in errors]) for lobe in LOBES])
    return {key: np.array(value) for key, value in out.items()}


@pytest.fixture(scope="module")
def scores(shared_maps):
    """Every shared map at N = 300."""
    return _score(shared_maps, (300,))


@pytest.fixture(scope="module")
def probe_scores(shared_maps):
    """The five 256×128 probes at every N of COUNTS (small, so CI stays short)."""
    return _score([(name, x) for name, x in shared_maps if x.shape[-1] == 256], COUNTS)


def test_every_stratifying_method_beats_one_light_per_random_pixel_at_300(scores):
    """MCIS (independent samples) is the unstratified baseline: every method that stratifies
    must do better on average at 300 lights."""
    floor = scores["mcis", 300].mean(0)
    for method in compared_methods():
        if get(method).conserves_power:
            assert (scores[method, 300].mean(0) < floor).all(), (method, scores[method, 300].mean(0), floor)


def test_tmms_paper_reaches_300_by_algorithm_2_on_every_shared_map(shared_maps):
    """The paper's order: the mean-shift over-segments, Algorithm 1 leaves more than N regions,
    and Algorithm 2 (not tmms's extra split) merges them down to N. This is the property
    tmms_paper's h_r 0.03 was kept for on these very maps (it does not hold on the built-in sky
    and studio: README, "A synthetic family the tuning never saw"), so it guards that choice on
    them; it says nothing about accuracy."""
    for name, x in shared_maps:
        stats = sample(x, 300, method="tmms_paper")[0].stats
        assert stats.split > 300 and stats.extra_split == 0 and stats.merged == stats.split - 300, (name, stats)


@pytest.mark.parametrize("method", compared_methods())
def test_every_methods_error_falls_as_n_grows(probe_scores, method):
    means = [probe_scores[method, n].mean(0) for n in COUNTS]
    for fewer, more in zip(means, means[1:]):
        assert (more < fewer).all(), (method, means)


def test_the_block_grid_segments_and_matches_the_pixel_grids_accuracy(shared_maps):
    for name, x in shared_maps[:8]:
        h, w = x.shape[-2:]
        blocks = (h // 2) * (w // 2)
        labels, _ = mean_shift_segments(tone_map(x), grid=2)
        labels = labels.numpy()
        # the first version's grid 2 left 48–91 % of the blocks segments of their own
        assert int(labels.max()) + 1 <= 0.02 * blocks, name
        # and it does segment (3–60 segments per map at 512×256; one segment fails here).
        # (Chained fusion joins the brightest 0.1 % and the darkest 10 % of the pixels into one
        # segment on 6 of these 8 maps, so "bright and dark apart" is not a property it has.)
        assert int(labels.max()) + 1 >= 3, name
    errors = {grid: [] for grid in (1, 2)}
    for _, x in shared_maps[:3] + shared_maps[8:]:  # three 1k maps and the probes: grid 1 is the slow part
        reference = lighting_reference(x, lobes=LOBES)
        for grid in (1, 2):
            errors[grid].append(
                list(lighting_error(sample(x, 300, grid=grid)[0], x, lobes=LOBES, reference=reference).values())
            )
    one, two = np.mean(errors[1], axis=0), np.mean(errors[2], axis=0)
    assert (two <= 1.15 * one).all(), (one, two)
