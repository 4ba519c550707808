"""Each stage of the paper's pipeline does its job: switched off, the lights change, and the
property the paper gives that stage for fails (Section 3 of Feng et al.).

The fixture is a 128×64 map built so that every stage has work: a dim sky and floor with two
dim patches of "visible" range, a large textured bright window (a highlight of large area,
so of large Γ) and a small sun. Tone mapping keeps the textured window one segment where a
fixed bandwidth on radiance shatters it (Section 3.1–3.2), the mean-shift segments follow
the window's edge, Algorithm 1 splits the window's large Γ (Section 3.3.1), Algorithm 2
merges down to N (Section 3.3.2), and the light sits where the stratum's energy is.
"""

import numpy as np
import pytest
import torch

from pipeline.core.envmap import EnvMapBatch, solid_angles, weighted_luminance
from pipeline.metrics import lighting_error
from pipeline.numerics.strata import importance
from pipeline.samplers import sample
from pipeline.samplers.tmms import TmmsParams, clear_cache, sample_tmms
from pipeline.samplers.tmms_paper import TmmsPaperParams

N = 16
WINDOW = (slice(10, 30), slice(20, 50))


def stage_map() -> torch.Tensor:
    """(3, 64, 128) radiance: dim sky and floor, two dim patches, a textured bright window, a sun."""
    h, w = 64, 128
    g = torch.Generator().manual_seed(7)
    x = torch.empty(3, h, w)
    x[:, :32] = torch.tensor([0.20, 0.25, 0.35])[:, None, None]
    x[:, 32:] = torch.tensor([0.06, 0.05, 0.04])[:, None, None]
    x[:, 40:56, 10:40] = torch.tensor([0.5, 0.4, 0.3])[:, None, None]
    x[:, 8:20, 70:100] = torch.tensor([0.9, 0.9, 1.0])[:, None, None]
    texture = 1 + 0.3 * torch.rand(1, 20, 30, generator=g)
    x[:, WINDOW[0], WINDOW[1]] = torch.tensor([60.0, 55.0, 45.0])[:, None, None] * texture
    x[:, 14:17, 105:108] = torch.tensor([4000.0, 3600.0, 3000.0])[:, None, None]
    return x


@pytest.fixture(autouse=True)
def _fresh_cache():
    clear_cache()
    yield
    clear_cache()


def _lights(params, n=N):
    return sample_tmms(EnvMapBatch.of(stage_map()), n, params=params)[0]


def _window() -> np.ndarray:
    mask = np.zeros((64, 128), bool)
    mask[WINDOW] = True
    return mask


def _same(a, b) -> bool:
    return len(a) == len(b) and torch.equal(a.labels, b.labels) and torch.equal(a.directions, b.directions)


def _straddling(lights) -> int:
    """Strata holding pixels both inside and outside the bright window."""
    labels, win = lights.labels.numpy(), _window()
    inside = np.bincount(labels[win], minlength=len(lights)) > 0
    outside = np.bincount(labels[~win], minlength=len(lights)) > 0
    return int((inside & outside).sum())


def _gamma_spread(lights) -> float:
    """max Γ / mean Γ of the strata (Eq. 5): 1 is perfectly balanced."""
    x = stage_map()
    labels = lights.labels.numpy().reshape(-1)
    lum = weighted_luminance(x).reshape(-1).numpy()
    omega = solid_angles(64, 128).reshape(-1).numpy()
    gamma = importance(np.bincount(labels, weights=lum), np.bincount(labels, weights=omega))
    return float(gamma.max() / gamma.mean())


def test_tmms_paper_reaches_n_by_algorithm_2_on_the_fixture():
    lights = sample(stage_map(), N, method="tmms_paper")[0]
    stats = lights.stats
    assert len(lights) == N and stats.strata == N
    assert stats.extra_split == 0 and stats.merged == stats.split - N > 0 and stats.merged_to_n
    assert stats.segments <= stats.split  # Algorithm 1 only adds regions
    assert set(stats.seconds) >= {"tonemap", "meanshift", "prune", "split", "extra_split", "merge", "lights"}


def test_tone_mapping_keeps_a_textured_highlight_whole_and_changes_the_lights():
    """Section 3.2: a fixed bandwidth on raw radiance shatters a bright region into many small
    segments; on the tone-mapped map the same bandwidth keeps it together."""
    on, off = _lights(TmmsPaperParams()), _lights(TmmsPaperParams(tonemap=False))
    assert on.stats.segments <= 20 and off.stats.segments >= 100
    assert not _same(on, off)


def test_mean_shift_strata_follow_the_highlight_edge_and_one_segment_does_not():
    """Section 3: the segments "capture shapes of light regions"; with the whole map one
    segment, more strata straddle the window's edge and the lighting error rises."""
    on, off = _lights(TmmsPaperParams()), _lights(TmmsPaperParams(meanshift=False))
    assert off.stats.segments == 1
    assert _straddling(off) > _straddling(on)
    assert lighting_error(off, stage_map())[1] > 2 * lighting_error(on, stage_map())[1]
    assert not _same(on, off)


def test_algorithm_1_splits_the_large_highlight_and_balances_importance():
    """Section 3.3.1: regions of large Γ are split, so the strata's Γ are balanced and the
    bright window gets several strata."""
    on, off = _lights(TmmsPaperParams()), _lights(TmmsPaperParams(split=False))
    assert on.stats.split > on.stats.pruned and off.stats.split == off.stats.pruned
    win = _window()
    assert len(np.unique(on.labels.numpy()[win])) > 2 * len(np.unique(off.labels.numpy()[win]))
    assert _gamma_spread(off) > 2 * _gamma_spread(on)
    assert not _same(on, off)


def test_algorithm_2_merges_to_exactly_n_and_without_it_the_count_is_not_n():
    on, off = _lights(TmmsPaperParams()), _lights(TmmsPaperParams(merge=False))
    assert len(on) == N and on.stats.merged > 0
    assert off.stats.merged == 0 and len(off) == off.stats.split > N


def test_energy_placement_beats_the_centre_on_diffuse_and_changes_only_directions():
    """A light at its stratum's energy centre makes a diffuse surface's irradiance from the
    stratum exact to first order; at the geometric centre it does not."""
    energy, centre = _lights(TmmsParams()), _lights(TmmsParams(placement="centre"))
    assert torch.equal(energy.labels, centre.labels) and torch.equal(energy.power, centre.power)
    assert not torch.equal(energy.directions, centre.directions)
    assert lighting_error(centre, stage_map())[1] > 1.5 * lighting_error(energy, stage_map())[1]


def test_tmms_records_its_extra_split_where_algorithm_1_leaves_fewer_than_n():
    """tmms's tuned h_r under-segments: at N = 24 Algorithm 1 leaves fewer regions than N on
    the fixture, and the split to N (not in the paper) makes the rest."""
    stats = _lights(TmmsParams(), n=24).stats
    assert stats.split < 24 and stats.extra_split == 24 - stats.split and stats.merged == 0
    assert _lights(TmmsParams(extra_split=False), n=24).stats.strata == stats.split
