"""Strata construction: merge order against a naive O(R²) Algorithm 2, pruning, split, N."""

import numpy as np
import pytest
import torch

from pipeline.core.errors import EnvstrataError
from pipeline.core.synthetic import sky_with_sun
from pipeline.numerics import strata


def _naive_merge_order(lum, omega, adj, n, a=1.0, b=0.25):
    """Algorithm 2 with the paper's dense adjacency matrix and full scans."""
    lum, omega = list(map(float, lum)), list(map(float, omega))
    r = len(lum)
    A = np.zeros((r, r), bool)
    for u, v in adj:
        A[u, v] = A[v, u] = True
    alive = [True] * r
    merges = []
    while sum(alive) > n:
        i = min((lum[k] ** a * omega[k] ** b, k) for k in range(r) if alive[k])[1]
        j = min(((lum[i] + lum[q]) ** a * (omega[i] + omega[q]) ** b, q) for q in range(r) if A[i, q] and alive[q])[1]
        merges.append((i, j))
        lum[i] += lum[j]
        omega[i] += omega[j]
        alive[j] = False
        A[i] |= A[j]
        A[:, i] |= A[:, j]
        A[i, i] = False
        A[j, :] = A[:, j] = False
    return merges


def _random_region_graph(seed, h=6, w=12, r=25):
    """Random labels on a small sphere grid (Voronoi of random seeds), with stats."""
    rng = np.random.default_rng(seed)
    pts = np.stack([rng.integers(0, h, r), rng.integers(0, w, r)], 1)
    rows, cols = np.mgrid[0:h, 0:w]
    dc = np.abs(cols[..., None] - pts[:, 1])
    dc = np.minimum(dc, w - dc)
    labels = np.argmin((rows[..., None] - pts[:, 0]) ** 2 + dc**2, axis=-1)
    labels = strata.compact(strata.split_disconnected(labels))
    k = labels.max() + 1
    lum = rng.random(k) * 10 ** rng.uniform(-2, 2, k)
    lum[rng.random(k) < 0.2] = 0.0  # black regions: exact ties of Γ
    omega = rng.uniform(0.01, 0.5, k)
    u, v, _ = strata.region_adjacency(labels)
    return labels, lum, omega, list(zip(u.tolist(), v.tolist()))


@pytest.mark.parametrize("seed", range(8))
def test_merge_order_matches_naive_dense_algorithm(seed):
    _, lum, omega, adj = _random_region_graph(seed)
    for n in (1, 3, len(lum) // 2):
        fast = strata.merge_order(lum, omega, (np.array([p[0] for p in adj]), np.array([p[1] for p in adj])), n)
        assert fast == _naive_merge_order(lum, omega, adj, n)
        assert len(fast) == len(lum) - n


def test_adjacency_wraps_across_the_seam_not_the_pole():
    labels = np.zeros((4, 8), np.int64)
    labels[:, 0] = 1
    labels[:, 7] = 2
    labels[0, 1:7] = 3
    u, v, length = strata.region_adjacency(labels)
    pairs = set(zip(u.tolist(), v.tolist()))
    assert (1, 2) in pairs  # columns 0 and W-1 touch
    assert (1, 3) in pairs and (2, 3) in pairs  # the pole row is a ring through the seam


def _pix(height=32):
    return strata.PixelData.from_radiance(sky_with_sun(height))


def test_prune_leaves_no_small_region_and_keeps_connectivity():
    pix = _pix(64)
    rng = np.random.default_rng(0)
    labels = rng.integers(0, 40, (64, 128))  # a confetti of tiny fragments
    out = strata.prune(strata.split_disconnected(labels), pix, zeta=4e-3)
    reg = strata.Regions(out, pix)
    assert (reg.omega >= 4e-3).all()
    assert strata.split_disconnected(out).max() == out.max()  # every region 4-connected


def test_colour_aware_pruning_joins_the_closest_colour_not_the_longest_boundary():
    pix = _pix(32)
    labels = np.zeros((32, 64), np.int64)
    labels[:, 32:] = 1
    labels[14:17, 29:32] = 2  # a 3×3 fragment on region 0's side of the border, touching region 1
    colour = np.zeros((32 * 64, 3))
    colour[labels.reshape(-1) == 1] = 1.0
    colour[labels.reshape(-1) == 2] = 0.9  # the fragment looks like region 1
    zeta = strata.Regions(labels, pix).omega[2] * 1.01  # only the fragment is small
    by_boundary = strata.prune(labels, pix, zeta)
    by_colour = strata.prune(labels, pix, zeta, colour=colour)
    # 3 + 3 + 3 edges to region 0, 3 to region 1: the boundary rule picks 0, the colour rule 1
    assert by_boundary[15, 30] == by_boundary[15, 0] != by_boundary[15, 40]
    assert by_colour[15, 30] == by_colour[15, 40] != by_colour[15, 0]


def test_adaptive_split_splits_the_bright_regions():
    pix = _pix(32)
    labels = np.repeat(np.arange(32), 2)[None, :].repeat(32, 0)  # 32 vertical stripes
    before = strata.Regions(labels, pix).gamma(1.0, 0.25)
    assert (before > 2 * before.mean()).any()  # the sun's stripe stands out
    out = strata.adaptive_split(labels, pix)
    after = strata.Regions(out, pix).gamma(1.0, 0.25)
    assert len(after) > 32 and after.max() < before.max()
    assert strata.split_disconnected(out).max() == out.max()


@pytest.mark.parametrize("n", [1, 2, 7, 50, 200])
def test_build_strata_gives_exactly_n_connected_strata(n):
    pix = _pix(16)
    segments = np.zeros((16, 32), np.int64)  # one segment: everything must come from splitting
    out = strata.build_strata(segments, pix, n)
    assert out.max() + 1 == n and out.min() == 0
    assert strata.split_disconnected(out).max() + 1 == n


def test_too_many_strata_is_a_clear_error():
    pix = _pix(4)
    with pytest.raises(EnvstrataError, match="pixels"):
        strata.split_to_count(np.zeros((4, 8), np.int64), pix, 33)


def _naive_prune(labels, pix, zeta):
    """Pruning recomputed from the pixels every round, best neighbour by a full lexsort."""
    labels = strata.compact(labels)
    while True:
        reg = strata.Regions(labels, pix)
        small = reg.omega < zeta
        if not small.any() or reg.count == 1:
            return labels
        u, v, length = strata.region_adjacency(labels)
        src, dst, blen = np.concatenate([u, v]), np.concatenate([v, u]), np.concatenate([length, length])
        keep = small[src]
        src, dst, blen = src[keep], dst[keep], blen[keep]
        order = np.lexsort((dst, -reg.omega[dst], -blen, src))
        src, dst = src[order], dst[order]
        first = np.ones(len(src), bool)
        first[1:] = src[1:] != src[:-1]
        parent = np.arange(reg.count)
        for s, d in zip(src[first], dst[first]):  # union the links, smaller root wins
            rs, rd = s, d
            while parent[rs] != rs:
                rs = parent[rs]
            while parent[rd] != rd:
                rd = parent[rd]
            parent[max(rs, rd)] = min(rs, rd)
        roots = np.array([_root(parent, k) for k in range(reg.count)])
        labels = strata.compact(roots[labels])


def _root(parent, k):
    while parent[k] != k:
        k = parent[k]
    return k


def _naive_split(labels, pix, alpha=2.0, epsilon=0.01, rounds=20):
    """Algorithm 1 one region at a time, relabelling the whole map every round."""
    from pipeline.numerics.kcenter import farthest_point_kcenter

    labels = strata.compact(labels)
    reg = strata.Regions(labels, pix)
    gamma_a = reg.gamma(1.0, 0.25).mean()
    for _ in range(rounds):
        gamma = reg.gamma(1.0, 0.25)
        parts = np.minimum(np.floor(gamma / gamma_a), reg.size)
        todo = np.nonzero((gamma > alpha * gamma_a) & (parts >= 2))[0]
        if len(todo) == 0:
            break
        flat = labels.reshape(-1).copy()
        fresh = reg.count
        for k in todo:
            pixels = np.nonzero(labels.reshape(-1) == k)[0]
            _, cell = farthest_point_kcenter(
                torch.from_numpy(pix.dirs[pixels]), int(parts[k]), torch.from_numpy(pix.omega[pixels])
            )
            flat[pixels] = np.where(cell.numpy() == 0, k, fresh + cell.numpy() - 1)
            fresh += int(parts[k]) - 1
        labels = strata.compact(strata.split_disconnected(flat.reshape(labels.shape)))
        reg = strata.Regions(labels, pix)
        new = reg.gamma(1.0, 0.25).mean()
        done = abs(gamma_a - new) <= epsilon * gamma_a
        gamma_a = new
        if done:
            break
    return labels


@pytest.mark.parametrize("seed", range(4))
def test_prune_and_split_match_naive_implementations(seed):
    rng = np.random.default_rng(seed)
    pix = _pix(32)
    labels = strata.split_disconnected(rng.integers(0, 12, (32, 64)))
    zeta = [1e-3, 4e-3, 2e-2, 1e-1][seed]
    pruned = strata.prune(labels, pix, zeta)
    assert np.array_equal(pruned, _naive_prune(labels, pix, zeta))
    assert np.array_equal(strata.adaptive_split(pruned, pix), _naive_split(pruned, pix))


# ---------------------------------------------------------------- frozen strata


def _frozen_case(seed, h=16):
    """Random segments on a sky map and a mask freezing about half of its regions."""
    pix = _pix(h)
    rng = np.random.default_rng(seed)
    labels, *_ = _random_region_graph(seed, h=h, w=2 * h, r=60)
    frozen_labels = rng.random(labels.max() + 1) < 0.5
    return pix, labels, frozen_labels[labels]


@pytest.mark.parametrize("seed", range(3))
def test_an_empty_frozen_mask_changes_nothing(seed):
    pix, labels, _ = _frozen_case(seed)
    none = np.zeros(labels.shape, bool)
    for n in (5, 40, 120):
        assert np.array_equal(strata.build_strata(labels, pix, n), strata.build_strata(labels, pix, n, frozen=none))


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("n", [40, 90])
def test_frozen_regions_come_out_exactly_as_they_went_in(seed, n):
    pix, labels, frozen = _frozen_case(seed)
    out = strata.build_strata(labels, pix, n, zeta=1e-2, frozen=frozen)
    assert out.max() + 1 == n and strata.split_disconnected(out).max() + 1 == n
    for k in np.unique(labels[frozen]):  # every frozen region is one output stratum, pixel for pixel
        inside = labels == k
        assert len(np.unique(out[inside])) == 1
        assert np.array_equal(out == out[inside][0], inside)


def test_merge_frozen_may_join_frozen_regions_but_never_cuts_them():
    pix, labels, frozen = _frozen_case(4)
    fixed = len(np.unique(labels[frozen]))
    n = fixed // 2  # fewer strata than frozen regions: only possible by merging frozen ones
    out = strata.build_strata(labels, pix, n, frozen=frozen, merge_frozen=True)
    assert out.max() + 1 == n and strata.split_disconnected(out).max() + 1 == n
    for k in np.unique(labels[frozen]):
        assert len(np.unique(out[labels == k])) == 1
    with pytest.raises(EnvstrataError, match="frozen"):
        strata.build_strata(labels, pix, n, frozen=frozen)


def test_merge_runs_on_free_areas_cut_apart_by_frozen_ones():
    # Two free bands (rows 0–3 and 12–15) separated by a frozen band: the free region
    # graph has two components, and Algorithm 2 must finish each without failing.
    pix = _pix(16)
    rng = np.random.default_rng(1)
    labels = strata.split_disconnected(rng.integers(0, 30, (16, 32)))
    frozen = np.zeros((16, 32), bool)
    frozen[4:12] = True
    labels[4:12] = labels.max() + 1  # the frozen band is one region
    out = strata.adaptive_merge(strata.split_disconnected(labels), pix, 3, frozen=frozen)
    assert out.max() + 1 == 3  # one stratum per free band, plus the frozen band
    assert len(np.unique(out[:4])) == len(np.unique(out[12:])) == 1
    with pytest.raises(EnvstrataError, match="disconnected"):
        strata.adaptive_merge(strata.split_disconnected(labels), pix, 2, frozen=frozen)
