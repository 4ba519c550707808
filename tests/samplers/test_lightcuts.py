"""Lightcuts: agglomerative light tree over structured lights, horizontal cut."""

import numpy as np
import pytest
import torch

from pipeline.core.envmap import REC709, directions, total_power
from pipeline.core.synthetic import sky_with_sun
from pipeline.samplers import sample
from pipeline.samplers.lightcuts import LightTree


def _naive_merges(dirs, intensity):
    """Brute-force greedy build: merge the globally cheapest pair each step."""
    clusters = {i: (dirs[i].copy(), dirs[i].copy(), intensity[i]) for i in range(len(dirs))}
    merges = []
    nxt = len(dirs)
    while len(clusters) > 1:
        keys = sorted(clusters)
        best = None
        for i in keys:
            for j in keys:
                if i < j:
                    lo = np.minimum(clusters[i][0], clusters[j][0])
                    hi = np.maximum(clusters[i][1], clusters[j][1])
                    cost = (clusters[i][2] + clusters[j][2]) * ((hi - lo) ** 2).sum()
                    if best is None or cost < best[0]:
                        best = (cost, i, j, lo, hi)
        _, i, j, lo, hi = best
        merges.append({i, j})
        clusters[nxt] = (lo, hi, clusters[i][2] + clusters[j][2])
        del clusters[i], clusters[j]
        nxt += 1
    return merges


def _numpy_build(dirs, intensity, uniforms):
    """The vectorised numpy build the warp kernel replaced, kept as an independent reference.

    Same slot scheme (a merge keeps the new cluster in one child's slot and moves the last
    slot into the other's), every slot keeps its cheapest partner, and only the new cluster
    and the clusters whose partner was consumed are rescanned. Returns (left, right, rep,
    lo, hi, intensity) of the L − 1 clusters (rep for all 2L − 1 nodes).
    """
    count = len(dirs)
    floor = 1e-12 * float(intensity.mean()) if float(intensity.max()) > 0 else 1.0
    left, right = np.full(count - 1, -1), np.full(count - 1, -1)
    out_lo, out_hi, out_inten = np.zeros((count - 1, 3)), np.zeros((count - 1, 3)), np.zeros(count - 1)
    rep = np.arange(2 * count - 1)
    m = count
    node = np.arange(count)
    lo, hi = dirs.T.copy(), dirs.T.copy()
    inten = np.maximum(intensity, floor)
    best = np.zeros(count, dtype=np.int64)
    best_cost = np.full(count, np.inf)

    def rescan(slots):
        for chunk in np.array_split(slots, len(slots) // 256) if len(slots) > 256 else (slots,):
            ext = np.maximum(hi[:, None, :m], hi[:, chunk, None]) - np.minimum(lo[:, None, :m], lo[:, chunk, None])
            costs = (inten[:m] + inten[chunk, None]) * np.einsum("akm,akm->km", ext, ext)
            rows = np.arange(len(chunk))
            costs[rows, chunk] = np.inf
            best[chunk] = costs.argmin(axis=1)
            best_cost[chunk] = costs[rows, best[chunk]]

    rescan(np.arange(count))
    for k in range(count - 1):
        sa = int(np.argmin(best_cost[:m]))
        sb = int(best[sa])
        a, b = int(node[sa]), int(node[sb])
        left[k], right[k] = a, b
        lo[:, sa] = np.minimum(lo[:, sa], lo[:, sb])
        hi[:, sa] = np.maximum(hi[:, sa], hi[:, sb])
        out_lo[k], out_hi[k] = lo[:, sa], hi[:, sa]
        total = inten[sa] + inten[sb]
        rep[count + k] = rep[a] if uniforms[k] < inten[sa] / total else rep[b]
        out_inten[k] = inten[sa] = total
        node[sa] = count + k
        if m == 2:
            break
        stale = np.nonzero((best[:m] == sa) | (best[:m] == sb))[0]
        stale = stale[(stale != sa) & (stale != sb)]
        last = m - 1
        if sb != last:
            lo[:, sb], hi[:, sb] = lo[:, last], hi[:, last]
            inten[sb], node[sb] = inten[last], node[last]
            best[sb], best_cost[sb] = best[last], best_cost[last]
            best[:last][best[:last] == last] = sb
            stale[stale == last] = sb
            sa = sb if sa == last else sa
        m -= 1
        rescan(np.concatenate([[sa], stale]))
    return left, right, rep, out_lo, out_hi, out_inten


@pytest.mark.parametrize("seed,count", [(1, 40), (2, 300), (3, 700)])
def test_warp_build_equals_numpy_reference(seed, count):
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(count, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    intensity = rng.random(count) ** 4  # a wide range, as structured lights have
    intensity[rng.random(count) < 0.1] = 0.0  # and some black lights (the floor)
    uniforms = rng.random(count - 1)
    tree = LightTree(d, intensity, uniforms)
    left, right, rep, lo, hi, inten = _numpy_build(d, intensity, uniforms)
    assert np.array_equal(tree.left[count:], left) and np.array_equal(tree.right[count:], right)
    assert np.array_equal(tree.rep, rep)
    assert np.array_equal(tree.lo[count:], lo) and np.array_equal(tree.hi[count:], hi)
    assert np.array_equal(tree.intensity[count:], inten)
    assert np.array_equal(tree.lo[:count], d)  # the lights' own boxes are left alone


def test_warp_build_equals_numpy_reference_with_tied_costs():
    # pixel directions of a small map with equal intensities: mirror-symmetric pairs tie
    # exactly, so the merge order depends on the tie-break (the lowest slot, like argmin)
    d = directions(8, 16).reshape(-1, 3).double().numpy()
    intensity = np.ones(len(d))
    uniforms = np.random.default_rng(5).random(len(d) - 1)
    tree = LightTree(d, intensity, uniforms)
    left, right, rep, *_ = _numpy_build(d, intensity, uniforms)
    assert np.array_equal(tree.left[len(d) :], left) and np.array_equal(tree.right[len(d) :], right)
    assert np.array_equal(tree.rep, rep)


def test_warp_build_equals_numpy_reference_on_structured_lights():
    x = sky_with_sun(32)
    base = sample(x, 500, method="structured")[0]
    intensity = (base.power @ torch.tensor(REC709, dtype=torch.float64)).numpy()
    uniforms = np.random.default_rng(4).random(499)
    tree = LightTree(base.directions.numpy(), intensity, uniforms)
    left, right, rep, *_ = _numpy_build(base.directions.numpy(), intensity, uniforms)
    assert np.array_equal(tree.left[500:], left) and np.array_equal(tree.right[500:], right)
    assert np.array_equal(tree.rep, rep)


def test_tree_build_matches_brute_force_greedy():
    rng = np.random.default_rng(0)
    d = rng.normal(size=(25, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    intensity = rng.random(25) ** 2 + 0.01
    tree = LightTree(d, intensity, rng.random(24))
    ours = [{int(tree.left[k]), int(tree.right[k])} for k in range(25, 49)]
    assert ours == _naive_merges(d, intensity)


def test_cut_of_one_is_one_light_with_the_total_power():
    x = sky_with_sun(32)
    lights = sample(x, 1, method="lightcuts", base_lights=200)[0]
    assert len(lights) == 1
    assert torch.allclose(lights.total_power(), total_power(x), rtol=1e-9, atol=0)


def test_full_cut_returns_the_base_lights():
    x = sky_with_sun(16)
    base = sample(x, 60, method="structured")[0]
    cut = sample(x, 60, method="lightcuts", base_lights=60)[0]
    order_b = torch.argsort(base.directions[:, 0] * 1e6 + base.directions[:, 1])
    order_c = torch.argsort(cut.directions[:, 0] * 1e6 + cut.directions[:, 1])
    assert torch.allclose(base.directions[order_b], cut.directions[order_c])
    assert torch.allclose(base.power[order_b], cut.power[order_c], rtol=1e-12)


def test_representatives_are_base_lights_and_seeded():
    x = sky_with_sun(16)
    a = sample(x, 20, method="lightcuts", base_lights=150, seed=1)[0]
    b = sample(x, 20, method="lightcuts", base_lights=150, seed=1)[0]
    base = sample(x, 150, method="structured")[0]
    assert torch.equal(a.directions, b.directions)
    match = (a.directions @ base.directions.T).max(dim=1).values
    assert bool((match > 1 - 1e-12).all())


@pytest.mark.parametrize("n", [1, 80, 300])
def test_exact_count_and_power(n):
    x = sky_with_sun(32)
    lights = sample(x, n, method="lightcuts", base_lights=600)[0]
    assert len(lights) == n
    assert torch.allclose(lights.total_power(), total_power(x), rtol=1e-9, atol=0)
