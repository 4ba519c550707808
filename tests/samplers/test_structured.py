"""Structured importance sampling (Agarwal et al. 2003)."""

import math

import numpy as np
import pytest
import torch

from pipeline.core.envmap import angles_to_directions, directions, luminance, row_solid_angles, total_power
from pipeline.core.synthetic import sky_with_sun
from pipeline.samplers import sample
from pipeline.samplers.structured import apportion, seam_components


def test_apportion_is_proportional_capped_and_exact():
    assert apportion(np.array([1.0, 2.0, 3.0]), 6, np.array([9, 9, 9])).tolist() == [1, 2, 3]
    assert apportion(np.array([1.0, 1.0, 1.0]), 4, np.array([9, 9, 9])).sum() == 4
    # The heavy set is capped at 2; the rest goes to the others by weight.
    assert apportion(np.array([100.0, 1.0, 3.0]), 10, np.array([2, 50, 50])).tolist() == [2, 2, 6]


def test_component_across_the_seam_is_one_component():
    level = np.zeros((8, 16), dtype=np.int64)
    level[3:5, :2] = 1
    level[3:5, 14:] = 1
    comp = seam_components(level)
    assert len(np.unique(comp[level == 1])) == 1
    assert len(np.unique(comp)) == 2


def _disc(h, elevation, azimuth, radius_deg):
    d = directions(h, 2 * h, dtype=torch.float64)
    c = angles_to_directions(
        torch.tensor(math.radians(90 - elevation), dtype=torch.float64),
        torch.tensor(math.radians(azimuth), dtype=torch.float64),
    )
    return torch.acos((d @ c).clamp(-1, 1)) < math.radians(radius_deg)


def _hamilton(weights, total):
    """Independent largest-remainder rounding (no caps needed here)."""
    q = [total * w / sum(weights) for w in weights]
    base = [math.floor(v) for v in q]
    for i in sorted(range(len(q)), key=lambda i: -(q[i] - base[i]))[: total - sum(base)]:
        base[i] += 1
    return base


def test_counts_follow_gamma():
    h = 64
    a_mask, b_mask = _disc(h, 30, 60, 14), _disc(h, -20, 250, 25)  # both hold more pixels than samples
    x = torch.ones(3, h, 2 * h)
    x[:, a_mask] = 400.0
    x[:, b_mask] = 100.0
    n = 60
    lights = sample(x, n, method="structured", levels=5)[0]

    # Expected, from the definitions: thresholds μ + kσ (solid-angle weighted).
    omega = row_solid_angles(h, 2 * h)[:, None].expand(h, 2 * h)
    y = luminance(x.double())
    mu = float((y * omega).sum() / (4 * math.pi))
    sigma = math.sqrt(float(((y - mu) ** 2 * omega).sum() / (4 * math.pi)))

    def level_of(v):
        return sum(v >= mu + k * sigma for k in range(4))

    masks = {"a": a_mask, "b": b_mask, "bg": ~(a_mask | b_mask)}
    value = {"a": 400.0, "b": 100.0, "bg": 1.0}

    # Γ = (∫ L dω) · Δω^(1/4): the integrated luminance, as the paper defines L for Eq. 5.
    def gamma(m):
        return float((y * omega)[m].sum()) * float(omega[m].sum()) ** 0.25

    levels = sorted({level_of(v) for v in value.values()})
    members = {lv: [k for k in masks if level_of(value[k]) == lv] for lv in levels}
    union = {lv: torch.stack([masks[k] for k in members[lv]]).any(dim=0) for lv in levels}
    per_level = dict(zip(levels, _hamilton([gamma(union[lv]) for lv in levels], n)))
    expected = {}
    for lv in levels:
        expected.update(zip(members[lv], _hamilton([gamma(masks[k]) for k in members[lv]], per_level[lv])))

    centre_pixels = torch.stack(
        [
            torch.tensor(
                divmod(
                    int(
                        torch.nonzero(
                            (lights.labels == k).reshape(-1)
                            & (
                                directions(h, 2 * h, dtype=torch.float64).reshape(-1, 3) @ lights.directions[k]
                                > 1 - 1e-12
                            )
                        )[0]
                    ),
                    2 * h,
                )
            )
            for k in range(n)
        ]
    )
    got = {k: int(m[centre_pixels[:, 0], centre_pixels[:, 1]].sum()) for k, m in masks.items()}
    assert got == expected


def test_lights_sit_on_a_pixel_of_their_own_stratum():
    x = sky_with_sun(32)
    lights = sample(x, 40, method="structured")[0]
    d = directions(32, 64, dtype=torch.float64).reshape(-1, 3)
    best = torch.argmax(d @ lights.directions.T, dim=0)  # the pixel each light is at
    assert torch.allclose(d[best], lights.directions, atol=1e-12)
    assert torch.equal(lights.labels.reshape(-1)[best].long(), torch.arange(40))


@pytest.mark.parametrize("n", [1, 7, 80, 300])
def test_exact_count_and_power(n):
    x = sky_with_sun(32)
    lights = sample(x, n, method="structured")[0]
    assert len(lights) == n
    assert torch.allclose(lights.total_power(), total_power(x), rtol=1e-9, atol=0)


def test_subgrid_components_still_get_exact_nearest_centre_strata():
    # max_candidates small enough that the large components choose centres on a sub-grid;
    # every pixel must still belong to the nearest light of its own component (brute force).
    from pipeline.samplers.structured import intensity_levels

    x = sky_with_sun(32)
    lights = sample(x, 40, method="structured", max_candidates=64)[0]
    h, w = 32, 64
    omega = row_solid_angles(h, w)[:, None].expand(h, w)
    comp = seam_components(intensity_levels(luminance(x.double()), omega, 5).numpy()).ravel()
    d = directions(h, w, dtype=torch.float64).reshape(-1, 3)
    centre_pix = torch.argmax(d @ lights.directions.T, dim=0).numpy()
    labels = lights.labels.reshape(-1).numpy()
    for c in np.unique(comp[centre_pix]):
        mine = np.nonzero(comp[centre_pix] == c)[0]
        pix = np.nonzero(comp == c)[0]
        sims = (d[pix] @ lights.directions[mine].T).numpy()
        got = sims[np.arange(len(pix)), np.searchsorted(mine, labels[pix])]
        assert np.isin(labels[pix], mine).all()
        assert np.allclose(got, sims.max(axis=1), rtol=0, atol=1e-12)


def test_unsampled_components_join_the_strata_around_them():
    """A component too small for a sample is absorbed by a stratum that touches it on the
    grid, not by whichever centre happens to be nearest somewhere else on the sphere."""
    h = 32
    x = torch.full((3, h, 2 * h), 0.01)
    x[:, 3:6, 10:14] = 500.0  # one bright patch takes almost every sample
    x[:, 20, 40] = 0.02  # a one-pixel component of another level, far from the patch
    labels = sample(x, 12, method="structured")[0].labels
    neighbours = {int(labels[19, 40]), int(labels[21, 40]), int(labels[20, 39]), int(labels[20, 41])}
    assert int(labels[20, 40]) in neighbours
