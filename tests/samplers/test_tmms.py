"""The paper's sampler end to end: exact N, power, partition, connectivity, rotation, determinism."""

import json

import pytest
import torch

from pipeline.core import hdr_io
from pipeline.core.envmap import EnvMapBatch, degrees_for_roll, downsample, rotation_matrix_y, total_power
from pipeline.core.errors import EnvstrataError
from pipeline.core.synthetic import sky_with_sun, studio
from pipeline.numerics import strata
from pipeline.samplers import methods, sample
from pipeline.samplers.tmms import canonical_shift, clear_cache
from tests.conftest import real_map_names, require_data

COUNTS = (1, 8, 80, 300, 400)


def _check(lights, radiance, n):
    assert len(lights) == n and lights.directions.dtype == torch.float64
    assert torch.allclose(lights.directions.norm(dim=1), torch.ones(n, dtype=torch.float64), atol=1e-12)
    want = total_power(radiance)
    assert ((lights.power.sum(0) - want).abs() <= 1e-9 * want.abs().clamp_min(1e-300)).all()
    labels = lights.labels
    assert labels.dtype == torch.int32 and labels.shape == radiance.shape[1:]
    assert labels.min() == 0 and labels.max() == n - 1  # every pixel in exactly one stratum
    assert len(torch.unique(labels)) == n
    pieces = strata.split_disconnected(labels.numpy())
    assert pieces.max() + 1 == n  # every stratum 4-connected, seam-aware


def test_registered():
    info = methods()["tmms"]
    assert info.conserves_power and not info.randomised and "Feng" in info.reference


@pytest.mark.parametrize("name", [n for n in real_map_names((256, 128))] or ["none"])
def test_exact_n_power_partition_on_real_probes(name):
    require_data()
    from pipeline.core import data

    x = hdr_io.load(data.resolve(name))
    for n in COUNTS:
        lights = sample(x, n, method="tmms")[0]
        _check(lights, x, n)


def test_exact_n_on_the_1k_maps_downsampled_to_256():
    """Every 1024×512 map, 4× downsampled (power-preserving) to keep CI fast, N = 300."""
    require_data()
    from pipeline.core import data

    for name in real_map_names((1024, 512)):
        x = downsample(hdr_io.load(data.resolve(name)), 4)
        _check(sample(x, 300)[0], x, 300)


@pytest.mark.parametrize("pixels", [1, 37, 200])
def test_rolling_the_map_rotates_the_lights(pixels):
    x = studio(32) + 0.1 * sky_with_sun(32)
    base = sample(x, 40)[0]
    rolled = sample(torch.roll(x, pixels, dims=-1), 40)[0]
    rot = rotation_matrix_y(degrees_for_roll(pixels, x.shape[-1]))
    # same strata, in the same order (labels are content-defined), directions rotated
    assert torch.equal(rolled.power, base.power)
    assert torch.allclose(rolled.directions, base.directions @ rot.T, atol=1e-5)
    assert torch.equal(rolled.labels, torch.roll(base.labels, pixels, dims=-1))


def test_rotation_on_a_real_probe():
    require_data()
    from pipeline.core import data

    x = hdr_io.load(data.resolve(real_map_names((256, 128))[0]))
    base = sample(x, 300)[0]
    rolled = sample(torch.roll(x, 77, dims=-1), 300)[0]
    rot = rotation_matrix_y(degrees_for_roll(77, x.shape[-1]))
    assert torch.equal(rolled.power, base.power)
    assert torch.allclose(rolled.directions, base.directions @ rot.T, atol=1e-5)


def test_canonical_shift_follows_the_roll():
    x = sky_with_sun(16)
    s = canonical_shift(x)
    for k in (1, 5, 31):
        assert canonical_shift(torch.roll(x, k, dims=-1)) == (s + k) % 32


def test_two_runs_give_bit_identical_json(tmp_path):
    x = sky_with_sun(32)
    texts = []
    for run in range(2):
        clear_cache()
        lights = sample(x, 25)[0]
        lights.timing_s = {}  # wall-clock times are the only thing allowed to differ
        lights.to_json(tmp_path / f"run{run}.json")
        texts.append((tmp_path / f"run{run}.json").read_bytes())
    assert texts[0] == texts[1]
    assert json.loads(texts[0])["n"] == 25


def test_a_batch_larger_than_the_segment_cache_reads_its_kept_frames_first():
    """17 frames, the first already segmented: the 16 computed would push it out of the cache
    before it is read (a KeyError before)."""
    clear_cache()
    frames = [sky_with_sun(8) * (1.0 + 0.01 * k) for k in range(17)]
    alone = sample(frames[0], 6)[0]
    batch = sample(EnvMapBatch(torch.stack(frames), [f"f{k}" for k in range(17)]), 6)
    assert batch[0].timing_s["meanshift"] == 0.0 and torch.equal(batch[0].labels, alone.labels)
    assert all(lights.timing_s["meanshift"] > 0 for lights in batch[1:])


def test_segmentation_cache_reruns_only_split_and_merge():
    clear_cache()
    x = sky_with_sun(32)
    first = sample(x, 10)[0]
    second = sample(x, 20)[0]
    assert first.timing_s["meanshift"] > 0 and second.timing_s["meanshift"] == 0.0
    for stage in ("tonemap", "meanshift", "prune", "split", "merge", "lights", "total"):
        assert stage in second.timing_s
    again = sample(x, 10, cache=False)[0]
    assert torch.equal(again.power, first.power)


def test_batches_give_the_same_lights_as_single_frames():
    frames = torch.stack([sky_with_sun(16), studio(16)])
    both = sample(EnvMapBatch(frames), 12)
    for f, lights in zip(frames, both):
        single = sample(f, 12, cache=False)[0]
        assert torch.equal(single.power, lights.power)


def test_classical_variant_runs_on_raw_radiance():
    x = sky_with_sun(32)
    lights = sample(x, 16, tonemap=False, h_r=6.0)[0]
    _check(lights, x, 16)
    assert lights.params["tonemap"] is False


@pytest.mark.parametrize(
    "kw,match", [(dict(h_s=0), "h_s"), (dict(bogus=1), "unknown"), (dict(h_r=float("nan")), "h_r")]
)
def test_bad_parameters_are_clear_errors(kw, match):
    with pytest.raises(EnvstrataError, match=match):
        sample(sky_with_sun(8), 4, **kw)


@pytest.mark.parametrize("n", [0, 8 * 16 + 1])
def test_bad_n_is_a_clear_error(n):
    with pytest.raises(EnvstrataError, match="n ="):
        sample(sky_with_sun(8), n)


def test_black_map_still_gives_exactly_n():
    x = torch.zeros(3, 16, 32)
    _check(sample(x, 9)[0], x, 9)


@pytest.mark.parametrize("method", ["tmms", "tmms_paper"])
def test_every_result_accounts_for_its_stages(method):
    """lights.stats: the count after each stage chains to the light count, and the stages'
    seconds are those of timing_s (the stage tests are tests/samplers/test_tmms_stages.py)."""
    x = studio(32) + 0.1 * sky_with_sun(32)
    for n in (8, 300):
        lights = sample(x, n, method=method)[0]
        st = lights.stats
        assert st.pruned <= st.segments and st.split >= st.pruned
        assert st.strata == st.split + st.extra_split - st.merged == len(lights) == n
        assert (st.extra_split == 0) or (st.merged == 0 and st.split < n)  # the extra split only tops up
        for stage in ("tonemap", "meanshift", "prune", "split", "extra_split", "merge", "lights"):
            assert st.seconds[stage] == lights.timing_s[stage] >= 0
        assert lights.to("cpu").stats is st
