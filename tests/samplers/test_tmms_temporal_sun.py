"""tmms_temporal on a moving sun: the partition stays put in the world.

A day sky's glow turns with the sun's azimuth, so rolling the previous frame's map by the
sun's move in whole pixels matches the new frame better than leaving it — but not exactly,
for the sun also climbs. Following such a partial match rolled every stratum, and so every
light and the pattern of its error over the object, by a pixel each frame: on the day
sequence that made tmms_temporal flicker as much as per-frame tmms. Only an exact turn is
followed now; elsewhere the strata away from the sun keep their pixels."""

import math

import numpy as np
import torch

from pipeline.core.envmap import directions
from pipeline.core.synthetic import sky_with_sun
from pipeline.samplers import sample
from pipeline.samplers.tmms import canonical_shift
from pipeline.samplers.tmms_temporal import log_luminance

HEIGHT, N = 32, 40
PIXEL_DEG = 360.0 / (2 * HEIGHT)


def _rising_sun(frames=5):
    """The sun one pixel further in azimuth and 2° higher each frame."""
    return [
        sky_with_sun(HEIGHT, sun_elevation=10.0 + 2.0 * k, sun_azimuth=100.0 + PIXEL_DEG * k) for k in range(frames)
    ]


def _far_from(sun_maps, degrees):
    """(H, W) bool: pixels more than ``degrees`` from the brightest pixel of every map."""
    d = directions(HEIGHT, 2 * HEIGHT, dtype=torch.float64)
    far = torch.ones(HEIGHT, 2 * HEIGHT, dtype=torch.bool)
    for x in sun_maps:
        brightest = d.reshape(-1, 3)[int(x.sum(0).argmax())]
        far &= (d @ brightest) < math.cos(math.radians(degrees))
    return far


def test_a_rising_sun_matches_a_roll_only_partly():
    # The premise: a one-pixel roll explains most, not all, of each frame's change.
    frames = _rising_sun()
    for before, after in zip(frames, frames[1:]):
        assert (canonical_shift(after) - canonical_shift(before)) % after.shape[-1] == 1
        now, then = log_luminance(after), log_luminance(before)
        still = float((now - then).abs().sum())
        rolled = float((now - torch.roll(then, 1, dims=-1)).abs().sum())
        assert 0.2 * still < rolled < still


def test_strata_away_from_a_moving_sun_keep_their_pixels():
    frames = _rising_sun()
    previous, chain = None, []
    for x in frames:
        lights = sample(x, N, "tmms_temporal", previous=previous)[0]
        chain.append(lights)
        previous = (x, lights)
    kept = total = 0
    for k in range(1, len(frames)):
        before, after = chain[k - 1].labels.numpy(), chain[k].labels.numpy()
        far = _far_from(frames[k - 1 : k + 1], 45.0).numpy()
        for label in np.unique(before[far]):
            region = before == label
            if not far[region].all():
                continue
            total += 1
            kept += bool(np.unique(after[region]).size == 1 and (after == after[region][0]).sum() == region.sum())
    # A roll would have changed every one of them (a rolled stratum holds other pixels).
    assert total >= 10 and kept >= 0.9 * total
    assert all(lights.timing_s["shift_px"] == 0.0 for lights in chain)  # the partial match is not followed


def test_the_same_input_gives_bit_identical_lights():
    frames = _rising_sun(3)
    runs = []
    for _ in range(2):
        previous, out = None, []
        for x in frames:
            lights = sample(x, N, "tmms_temporal", previous=previous)[0]
            out.append(lights)
            previous = (x, lights)
        runs.append(out)
    for a, b in zip(*runs):
        assert torch.equal(a.directions, b.directions) and torch.equal(a.power, b.power)
        assert torch.equal(a.labels, b.labels)
