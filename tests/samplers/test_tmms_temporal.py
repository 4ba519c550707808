"""tmms_temporal: strata carried across frames — exact N and power per frame, nothing moves
where nothing changed, whole-pixel turns followed exactly, and less flicker than tmms."""

import numpy as np
import pytest
import torch

from pipeline import metrics
from pipeline.core import data, hdr_io
from pipeline.core.envmap import degrees_for_roll, directions, luminance, rotation_matrix_y, solid_angles, total_power
from pipeline.core.errors import EnvstrataError
from pipeline.core.synthetic import flame_sequence, sky_with_sun, studio
from pipeline.numerics import strata
from pipeline.samplers import get, sample
from pipeline.samplers.tmms_temporal import strata_unchanged, unbalanced
from tests.conftest import require_data


def _chain(frames, n, **params):
    """tmms_temporal frame by frame, each call given the previous frame and its lights."""
    previous, out = None, []
    for frame in frames:
        lights = sample(frame, n, "tmms_temporal", previous=previous, **params)[0]
        out.append(lights)
        previous = (frame, lights)
    return out


def _check_frame(lights, radiance, n):
    assert len(lights) == n and lights.labels.shape == radiance.shape[1:]
    assert len(torch.unique(lights.labels)) == n and int(lights.labels.max()) == n - 1
    assert strata.split_disconnected(lights.labels.numpy()).max() + 1 == n  # strata stay 4-connected
    want = total_power(radiance)
    assert ((lights.power.sum(0) - want).abs() <= 1e-9 * want.abs()).all()


def test_registered_as_a_temporal_power_conserving_method():
    info = get("tmms_temporal")
    assert info.temporal and info.conserves_power and not info.randomised
    assert not get("tmms").temporal


def test_the_first_frame_is_tmms_bit_for_bit_with_its_lights_at_the_energy_centre():
    x = studio(32)
    ours, theirs = sample(x, 60, "tmms_temporal")[0], sample(x, 60, "tmms")[0]
    assert torch.equal(ours.labels, theirs.labels) and torch.equal(ours.power, theirs.power)
    # each light at the luminance-weighted mean direction of its stratum (brute force)
    weights = (luminance(x.double()) * solid_angles(32, 64)).reshape(-1)
    dirs = directions(32, 64, dtype=torch.float64).reshape(-1, 3)
    for k in range(60):
        inside = ours.labels.reshape(-1) == k
        mean = (dirs[inside] * weights[inside, None]).sum(0)
        if weights[inside].sum() > 0:
            assert torch.allclose(ours.directions[k], mean / mean.norm(), atol=1e-9)
    assert torch.equal(ours.directions, theirs.directions)  # the same placement as tmms, bit for bit
    centred = sample(x, 60, "tmms_temporal", placement="centre")[0]
    assert torch.equal(centred.directions, sample(x, 60, "tmms", placement="centre")[0].directions)


@pytest.mark.parametrize("name", ["grace", "uffizi", "pisa"])
def test_tmms_output_is_balanced_so_a_static_map_keeps_every_stratum(name):
    require_data()
    x = hdr_io.load(data.resolve(name))
    regions = strata.Regions(sample(x, 300, "tmms")[0].labels.numpy(), strata.PixelData.from_radiance(x))
    assert not unbalanced(regions, strata.DEFAULT_A, strata.DEFAULT_B, strata.DEFAULT_ALPHA).any()  # no margin needed
    first = sample(x, 300, "tmms_temporal")[0]
    again = sample(x, 300, "tmms_temporal", previous=(x, first))[0]
    assert torch.equal(again.labels, first.labels)
    assert torch.equal(again.directions, first.directions) and torch.equal(again.power, first.power)
    assert again.timing_s["meanshift"] == 0.0 and again.timing_s["kept"] == 1.0  # no segmentation at all


@pytest.mark.parametrize("pixels", [3, -17])
def test_a_whole_pixel_turn_rolls_the_strata_and_rotates_the_lights(pixels):
    x = sky_with_sun(32)
    first = sample(x, 80, "tmms_temporal")[0]
    turned = torch.roll(x, pixels, dims=-1)
    second = sample(turned, 80, "tmms_temporal", previous=(x, first))[0]
    assert second.timing_s["shift_px"] == pixels % 64
    assert torch.equal(second.labels, torch.roll(first.labels, pixels, dims=-1))
    rot = rotation_matrix_y(degrees_for_roll(pixels, 64))
    assert torch.allclose(second.directions, first.directions @ rot.T, atol=1e-9)
    assert torch.allclose(second.power, first.power, rtol=1e-12)


def test_a_new_light_source_re_stratifies_near_it_and_nowhere_else():
    x = sky_with_sun(48, sun_azimuth=60.0)
    n = 120
    first = sample(x, n, "tmms_temporal")[0]
    lit = x.clone()
    lit[:, 40:43, 20:23] += 40.0 * float(x.max())  # a bright lamp appears low in a dim part of the sky
    second = sample(lit, n, "tmms_temporal", previous=(x, first))[0]
    _check_frame(second, lit, n)
    lamp = torch.zeros(48, 96, dtype=torch.bool)
    lamp[40:43, 20:23] = True
    # The lamp's area now has more lights than before, and they take the released indices...
    assert len(torch.unique(second.labels[lamp])) > len(torch.unique(first.labels[lamp]))
    # ...while every light whose stratum was carried over keeps its index, pixels and power.
    same = [k for k in range(n) if torch.equal(second.labels == k, first.labels == k)]
    assert len(same) >= 0.8 * n
    far = torch.tensor(same)
    assert torch.allclose(second.power[far], first.power[far], rtol=1e-12, atol=0)
    assert torch.allclose(second.directions[far], first.directions[far], rtol=0, atol=1e-12)


@pytest.mark.slow  # over ~10 s on a loaded 2-core machine: not in make test-fast
def test_exact_n_and_power_on_every_frame_of_the_flame():
    frames = flame_sequence(frames=8, height=32)
    for n in (1, 30, 300):
        for frame, lights in zip(frames, _chain(frames, n)):
            _check_frame(lights, frame, n)


@pytest.mark.parametrize("resegment", [True, False])
def test_a_batch_is_the_same_as_frame_by_frame(resegment):
    frames = flame_sequence(frames=5, height=32)
    batched = sample(frames, 50, "tmms_temporal", resegment=resegment)
    for a, b in zip(batched, _chain(frames, 50, resegment=resegment)):
        assert torch.equal(a.labels, b.labels) and torch.equal(a.directions, b.directions)
    # a batch that starts mid-sequence continues it exactly
    tail = sample(frames[2:], 50, "tmms_temporal", resegment=resegment, previous=(frames[1], batched[1]))
    assert all(torch.equal(a.directions, b.directions) for a, b in zip(tail, batched[2:]))


@pytest.mark.slow  # over ~10 s on a loaded 2-core machine: not in make test-fast
def test_flickers_less_than_tmms_on_the_flame_with_the_same_quality():
    import renderers

    frames = flame_sequence(frames=6, height=32)
    temporal = _chain(frames, 48)
    per_frame = [sample(f, 48, "tmms")[0] for f in frames]
    scores = {"tmms": [], "tmms_temporal": []}
    flicker = {"tmms": [], "tmms_temporal": []}
    previous = None
    for k, frame in enumerate(frames):
        gt, mask = renderers.ground_truth("girl", frame, resolution=(64, 32), width=40, height=40, cache=False)
        images, _ = renderers.render("girl", [per_frame[k], temporal[k]], 40, 40, envmap=frame)
        ours, ref = images.permute(0, 3, 1, 2), gt.permute(2, 0, 1)
        for i, method in enumerate(scores):
            scores[method].append(float(metrics.relative_rmse(ours[i : i + 1], ref, mask)[0]))
        if previous is not None:
            change = metrics.flicker(ours, previous[0], ref, previous[1], mask & previous[2])
            for i, method in enumerate(flicker):
                flicker[method].append(float(change[i]))
        previous = (ours, ref, mask)
    assert np.mean(flicker["tmms_temporal"]) < 0.5 * np.mean(flicker["tmms"])
    assert np.mean(scores["tmms_temporal"]) < 1.1 * np.mean(scores["tmms"])


@pytest.mark.parametrize("n", [14, 26])
def test_another_n_than_the_previous_frame_keeps_the_other_strata(n):
    """A light count that changes (sequence --target-error) gives a valid frame whose strata
    are mostly the previous ones: on a still map each merge or split touches at most two of
    them; on a moving flame far more survive than in a fresh tmms."""
    still = sky_with_sun(32, sun_elevation=30.0)
    flame = flame_sequence(2, height=32)
    for before, now in ((still, still), (flame[0], flame[1])):
        first = sample(before, 20, "tmms_temporal")[0]
        lights = sample(now, n, "tmms_temporal", previous=(before, first))[0]
        _check_frame(lights, now, n)
        old, labels = first.labels.numpy(), lights.labels.numpy()
        kept = strata_unchanged(labels, old)
        for k in np.nonzero(kept)[0]:  # a stratum carried unchanged keeps its index where it still exists
            index = int(old[labels == k][0])
            assert index == k or index >= n
        if before is still:
            assert kept.sum() >= 20 - 2 * abs(n - 20)
        else:
            assert kept.sum() > strata_unchanged(sample(now, n, "tmms")[0].labels.numpy(), old).sum() + 3


def test_bad_previous_is_a_clear_error():
    x = studio(16)
    first = sample(x, 20, "tmms_temporal")[0]
    with pytest.raises(EnvstrataError, match="radiance"):
        sample(x, 20, "tmms_temporal", previous=(studio(32), first))
    with pytest.raises(EnvstrataError, match="strata map"):
        sample(x, 20, "tmms_temporal", previous=(x, sample(x, 20, "mcis")[0]))
    with pytest.raises(EnvstrataError, match="only temporal methods"):
        sample(x, 20, "tmms", previous=(x, first))
    with pytest.raises(EnvstrataError, match="unknown parameter"):
        sample(x, 20, "tmms_temporal", bogus=1)
    with pytest.raises(EnvstrataError, match="hysteresis"):
        sample(x, 20, "tmms_temporal", hysteresis=0.5)
    with pytest.raises(EnvstrataError, match="placement"):
        sample(x, 20, "tmms_temporal", placement="middle")


def test_without_the_canonical_seam_a_turn_is_still_followed():
    x = sky_with_sun(32)
    first = sample(x, 40, "tmms_temporal", canonical_seam=False)[0]
    second = sample(torch.roll(x, 5, dims=-1), 40, "tmms_temporal", canonical_seam=False, previous=(x, first))[0]
    assert second.timing_s["shift_px"] == 5
    assert torch.equal(second.labels, torch.roll(first.labels, 5, dims=-1))


def test_black_frames_hot_pixels_and_float16_behave():
    sky = sky_with_sun(16)
    hot = torch.full_like(sky, 1e-6)
    hot[:, 5, 7] = 1e5  # a single hot pixel on a nearly black map
    frames = [torch.zeros_like(sky), torch.zeros_like(sky), sky, hot, sky.half().float(), torch.zeros_like(sky)]
    for frame, lights in zip(frames, _chain(frames, 24)):
        _check_frame(lights, frame, 24)
        assert len(lights) == 24 and torch.isfinite(lights.directions).all() and torch.isfinite(lights.power).all()
    hot_lights = _chain([frames[2], frames[3]], 24)[1]
    brightest = int(hot_lights.power.sum(1).argmax())
    assert (hot_lights.labels == brightest).sum() == 1  # the hot pixel got a stratum of its own
