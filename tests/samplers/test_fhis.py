"""FHIS: Penrose (Robinson triangle) tiling thresholded by importance."""

import math

import numpy as np
import pytest
import torch

from pipeline.core.envmap import directions, total_power
from pipeline.core.synthetic import sky_with_sun
from pipeline.samplers import sample
from pipeline.samplers.fhis import FAT, THIN, _min_barycentric, prototile, subdivide


def _area(a, b, c):
    return abs((b[0] - a[0]) * (c[1] - a[1]) - (c[0] - a[0]) * (b[1] - a[1])) / 2


def _angles(a, b, c):
    def at(p, q, r):
        u, v = q - p, r - p
        return math.degrees(math.acos(np.dot(u, v) / np.linalg.norm(u) / np.linalg.norm(v)))

    return sorted(round(x) for x in (at(a, b, c), at(b, c, a), at(c, a, b)))


def test_deflation_gives_robinson_triangles_that_tile_the_parent():
    tiles = [prototile(64, 32)]
    for _ in range(5):
        nxt = []
        for tile in tiles:
            children = subdivide(*tile)
            assert math.isclose(sum(_area(*c[1:]) for c in children), _area(*tile[1:]), rel_tol=1e-9)
            for kind, *v in children:
                assert _angles(*v) == ([36, 72, 72] if kind == THIN else [36, 36, 108])
            nxt += children
        tiles = nxt
    # Thin:fat counts approach 1:φ in a Penrose tiling.
    thin = sum(1 for t in tiles if t[0] == THIN)
    assert abs((len(tiles) - thin) / thin - (1 + math.sqrt(5)) / 2) < 0.2


def test_prototile_holds_every_pixel_centre():
    kind, a, b, c = prototile(64, 32)
    assert kind == FAT
    pts = np.array([[0.0, 0.0], [64.0, 0.0], [0.0, 32.0], [64.0, 32.0]])
    assert (_min_barycentric(pts, a, b, c) > 0).all()


def test_count_is_exact_for_every_n_up_to_60():
    x = sky_with_sun(16)
    for n in range(1, 61):
        assert len(sample(x, n, method="fhis")[0]) == n


def test_bright_pixel_is_isolated_in_a_small_tile():
    x = torch.full((3, 32, 64), 1e-3)
    x[:, 11, 50] = 1e6
    lights = sample(x, 40, method="fhis")[0]
    target = directions(32, 64, dtype=torch.float64)[11, 50]
    k = int(torch.argmax(lights.directions @ target))
    assert float(torch.acos((lights.directions[k] @ target).clamp(-1, 1))) < 1e-3
    assert int((lights.labels == k).sum()) <= 4


@pytest.mark.parametrize("n", [1, 80, 300])
def test_power_conserved(n):
    x = sky_with_sun(32)
    lights = sample(x, n, method="fhis")[0]
    assert len(lights) == n
    assert torch.allclose(lights.total_power(), total_power(x), rtol=1e-9, atol=0)


def _heap_reference(energy, n):
    """Brute-force FHIS: split the most important tile first, one at a time (a max-heap)."""
    import heapq

    h, w = energy.shape
    rows, cols = np.divmod(np.arange(h * w), w)
    pts = np.stack([cols + 0.5, rows + 0.5], axis=1)
    flat = energy.ravel()
    heap, final, seq = [], [], 0

    def push(tile, pix):
        nonlocal seq
        if len(pix) == 1:
            final.append(pix)
        else:
            heapq.heappush(heap, (-flat[pix].sum(), -len(pix), seq, tile, pix))
        seq += 1

    push(prototile(w, h), np.arange(h * w))
    count = 1
    while count < n:
        _, _, _, tile, pix = heapq.heappop(heap)
        children = subdivide(*tile)
        owner = np.argmax(np.stack([_min_barycentric(pts[pix], *c[1:]) for c in children]), axis=0)
        parts = [(child, pix[owner == k]) for k, child in enumerate(children) if (owner == k).any()]
        if count + len(parts) - 1 > n:  # overshoot by one: the two least important stay together
            parts.sort(key=lambda part: flat[part[1]].sum(), reverse=True)
            final.append(np.concatenate([parts[-2][1], parts[-1][1]]))
            parts = parts[:-2]
            count += len(parts)
        else:
            count += len(parts) - 1
        for child, part in parts:
            push(child, part)
    return [frozenset(p.tolist()) for p in final + [item[4] for item in heap]]


@pytest.mark.parametrize("n", [1, 2, 17, 80, 203])
def test_batched_tiling_matches_one_at_a_time_heap(n):
    from pipeline.samplers.fhis import penrose_tiles

    energy = np.random.default_rng(n).random((24, 48)) ** 4  # no ties between tiles
    labels = penrose_tiles(energy, n).ravel()
    ours = {frozenset(np.nonzero(labels == k)[0].tolist()) for k in range(n)}
    assert ours == set(_heap_reference(energy, n))


def test_pixels_go_to_the_child_tile_that_holds_them():
    from pipeline.samplers.fhis import _child_lines, _child_of_points, _deflate

    rng = np.random.default_rng(3)
    tiles = [prototile(64, 32)]
    for _ in range(4):
        tiles = [c for t in tiles for c in subdivide(*t)]
    kind = np.array([t[0] for t in tiles])
    verts = np.array([np.stack(t[1:]) for t in tiles])
    kids_kind, kids = _deflate(kind, verts[:, 0], verts[:, 1], verts[:, 2])
    # random points inside each parent (uniform barycentric)
    u = rng.dirichlet([1, 1, 1], size=(len(tiles), 50))
    pts = np.einsum("tpv,tvd->tpd", u, verts).reshape(-1, 2)
    owner = np.repeat(np.arange(len(tiles)), 50)
    slot = _child_of_points(kind == THIN, _child_lines(kind, kids), owner, pts[:, 0], pts[:, 1])
    assert (kids_kind[owner, slot] >= 0).all()
    inside = np.array([_min_barycentric(p[None], *kids[t, s])[0] for p, t, s in zip(pts, owner, slot)])
    assert (inside > -1e-9).all()
