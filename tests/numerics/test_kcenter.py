"""Farthest-point k-centre against exhaustive search and its seam-independence."""

import itertools

import numpy as np
import pytest
import torch

from pipeline.core.envmap import rotation_matrix_y
from pipeline.core.errors import EnvstrataError
from pipeline.numerics.kcenter import farthest_point_kcenter, kcenter_sets


def _random_unit(m, seed):
    g = torch.Generator().manual_seed(seed)
    p = torch.randn(m, 3, generator=g, dtype=torch.float64)
    return p / p.norm(dim=1, keepdim=True)


def _radius(points, centres):
    return torch.cdist(points, points[centres]).min(dim=1).values.max().item()


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("k", [1, 2, 3, 4])
def test_two_approximation_against_exhaustive_optimum(seed, k):
    points = _random_unit(9, seed)
    centres, assignment = farthest_point_kcenter(points, k)
    assert centres.dtype == torch.int64 and assignment.dtype == torch.int64
    assert len(set(centres.tolist())) == k
    optimum = min(_radius(points, list(c)) for c in itertools.combinations(range(9), k))
    assert _radius(points, centres) <= 2.0 * optimum + 1e-12
    # assignment = nearest centre (brute force), each centre owns itself
    dist = torch.cdist(points, points[centres])
    assert torch.allclose(dist.gather(1, assignment[:, None])[:, 0], dist.min(dim=1).values, atol=1e-12)
    assert assignment[centres].tolist() == list(range(k))


def test_first_centre_is_farthest_from_weighted_mean():
    points = _random_unit(50, 7)
    weights = torch.rand(50, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    centres, _ = farthest_point_kcenter(points, 1, weights)
    mean = (points * weights[:, None]).sum(0)
    mean = mean / mean.norm()
    assert centres[0] == torch.argmax((points - mean).norm(dim=1))


def test_k_equals_m_gives_every_point():
    points = _random_unit(12, 3)
    centres, assignment = farthest_point_kcenter(points, 12)
    assert sorted(centres.tolist()) == list(range(12))
    assert torch.equal(centres[assignment], torch.arange(12))


def test_equivariant_under_rotation_about_y_even_with_exact_ties():
    # A symmetric ring of equal-height points: all distances tie exactly in exact arithmetic.
    phi = torch.arange(16, dtype=torch.float64) * (2 * torch.pi / 16) + 0.1
    ring = torch.stack([0.6 * torch.sin(phi), torch.full_like(phi, 0.8), -0.6 * torch.cos(phi)], 1)
    points = torch.cat([ring, _random_unit(20, 5)])
    centres, assignment = farthest_point_kcenter(points, 5)
    for degrees in (22.5, 90.0, 137.0):
        rotated = points @ rotation_matrix_y(degrees).T
        perm = torch.randperm(len(points), generator=torch.Generator().manual_seed(2))  # seam moves = order changes
        c2, a2 = farthest_point_kcenter(rotated[perm], 5)
        assert perm[c2].tolist() == centres.tolist()
        assert torch.equal(a2, assignment[perm])


@pytest.mark.parametrize("k", [0, 4, 2.0])
def test_bad_k_is_a_clear_error(k):
    with pytest.raises(EnvstrataError, match="k-centre"):
        farthest_point_kcenter(_random_unit(3, 0), k)


def _greedy_reference(points, k, weights):
    """The textbook farthest-point rule in float64 numpy, without quantisation (sets with
    no near-ties give the same centres)."""
    p = points.numpy()
    mean = (p * weights.numpy()[:, None]).sum(0)
    centres = [int(np.argmax(np.linalg.norm(p - mean / np.linalg.norm(mean), axis=1)))]
    dist = np.linalg.norm(p - p[centres[0]], axis=1)
    for _ in range(1, k):
        centres.append(int(np.argmax(dist)))
        dist = np.minimum(dist, np.linalg.norm(p - p[centres[-1]], axis=1))
    return centres


@pytest.mark.parametrize("seed", range(4))
def test_centres_match_a_plain_greedy_reference(seed):
    points = _random_unit(200, 10 + seed)
    weights = torch.rand(200, generator=torch.Generator().manual_seed(seed), dtype=torch.float64)
    centres, _ = farthest_point_kcenter(points, 25, weights)
    assert centres.tolist() == _greedy_reference(points, 25, weights)


@pytest.mark.parametrize("seed", range(3))
def test_many_centres_in_a_cap_match_the_reference_centres_and_nearest_centre(seed):
    # 3000 points in a 40° cap split 120 ways: most cells lie far from each new centre, so the
    # kernel skips them by its bound; every point must still end at its nearest centre
    g = torch.Generator().manual_seed(seed)
    theta = torch.acos(1 - torch.rand(3000, generator=g, dtype=torch.float64) * (1 - np.cos(np.radians(40))))
    phi = torch.rand(3000, generator=g, dtype=torch.float64) * 2 * np.pi
    points = torch.stack([torch.sin(theta) * torch.cos(phi), torch.cos(theta), torch.sin(theta) * torch.sin(phi)], 1)
    weights = torch.ones(3000, dtype=torch.float64)
    centres, assignment = farthest_point_kcenter(points, 120, weights)
    want = _greedy_reference(points, 120, weights)
    assert centres.tolist() == want
    nearest = torch.cdist(points, points[want]).argmin(dim=1)
    assert torch.equal(assignment, nearest)


def test_batched_sets_match_one_call_per_set_for_any_thread_count():
    sizes, ks = [5, 1, 40, 17, 300, 8], [3, 1, 40, 2, 31, 8]
    sets = [_random_unit(m, 20 + i) for i, m in enumerate(sizes)]
    points = torch.cat(sets)
    weights = torch.rand(len(points), generator=torch.Generator().manual_seed(3), dtype=torch.float64)
    starts = torch.tensor([0] + list(np.cumsum(sizes)), dtype=torch.int64)
    threads = torch.get_num_threads()
    results = []
    try:
        for t in (1, 2, 3):
            torch.set_num_threads(t)
            results.append(kcenter_sets(points, starts, torch.tensor(ks), weights))
    finally:
        torch.set_num_threads(threads)
    for centres, assignment in results[1:]:
        assert torch.equal(centres, results[0][0]) and torch.equal(assignment, results[0][1])
    centres, assignment = results[0]
    offsets = np.cumsum([0] + ks)
    for s, (pts, k) in enumerate(zip(sets, ks)):
        c1, a1 = farthest_point_kcenter(pts, k, weights[starts[s] : starts[s + 1]])
        assert torch.equal(centres[offsets[s] : offsets[s + 1]], c1)
        assert torch.equal(assignment[starts[s] : starts[s + 1]], a1)


def test_bad_sets_are_a_clear_error():
    with pytest.raises(EnvstrataError, match="k-centre"):
        kcenter_sets(_random_unit(4, 0), torch.tensor([0, 2, 4]), torch.tensor([1, 3]))
