"""Spherical Q²-tree (Wan, Wong & Leung, "Spherical Q²-tree for sampling dynamic
environment sequences", EGSR 2005, the paper's [3]) — registry name ``q2tree``.

The Q²-tree is an equal-area spherical quadtree; here it is the HEALPix NESTED hierarchy
(12 equal-area base quadrilaterals, each split into 4 equal-area children, see
:mod:`._healpix`). Every map pixel belongs to the fine cell containing its centre, and a
node's energy is Σ Y × Δω over its pixels (Y the luminance), so node sums are exact
tree reductions of the pixel energies.

1. Start from the 12 base cells as leaves.
2. Split the leaf of highest energy into its 4 children (+3 leaves) while the leaf
   count stays ≤ N (a max-heap; ties go to the leaf with more pixels).
3. The remaining r = (N − 12) mod 3 leaves come from 2-way splits of the r most
   energetic leaves into two halves of two children each (children 4p, 4p+1 | 4p+2,
   4p+3, which share an edge), so that exactly N leaves result.
4. One light per leaf at its energy centroid (a unit-vector mean) with its RGB power.

For N < 12 the base cells are grouped into N runs of consecutive base cells of near
equal size (the 3 rings of 4 for N = 3, hemispheres of 6 for N = 2, the sphere for
N = 1): the Q²-tree has no coarser level to choose from. A leaf holding no map pixel
(possible only when the tree is finer than the map) gets zero power at its cell centre.
Only leaves of ≥ 2 pixels are split; if that cannot reach N on a tiny map an
:class:`EnvstrataError` says so.

Parameters: none besides ``n`` (:class:`~pipeline.samplers.base.NoParams`). Deterministic
(``seed`` is ignored).
"""

from __future__ import annotations

import functools
import heapq
import math

import numpy as np
import torch

from pipeline.core.envmap import EnvMapBatch, angles_to_directions, pixel_angles, weighted_luminance
from pipeline.core.errors import EnvstrataError
from pipeline.core.lights import LightSet, lights_from_labels

from ._healpix import ang2pix_nest, pix2ang_nest
from .base import NoParams, register


def fine_order(height: int, width: int) -> int:
    """The HEALPix level with at least as many cells as the map has pixels (≥ 1)."""
    return max(1, math.ceil(math.log(height * width / 12.0, 4)))


@functools.lru_cache(maxsize=8)
def _pixel_cells_cached(height: int, width: int, order: int, device: str) -> torch.Tensor:
    theta, phi = pixel_angles(height, width, device=device)
    return ang2pix_nest(order, theta[:, None].expand(height, width), phi[None, :].expand(height, width))


def pixel_cells(height: int, width: int, order: int, device=None) -> torch.Tensor:
    """NESTED index (H, W) int64 at level ``order`` of the cell holding each pixel centre.

    A pure function of the map size, cached (frames of a sequence share it); do not modify.
    """
    return _pixel_cells_cached(height, width, order, str(torch.device(device or "cpu")))


def _level_sums(fine: np.ndarray, order: int) -> list[np.ndarray]:
    """[sums at level 0, …, level ``order``] of a per-fine-cell array (12·4^order,)."""
    sums = [fine]
    for _ in range(order):
        sums.append(sums[-1].reshape(-1, 4).sum(axis=1))
    return sums[::-1]


def q2tree_leaves(energy: np.ndarray, counts: np.ndarray, order: int, n: int) -> list[tuple[int, int, int]]:
    """The n leaves as (level, start, stop): fine-cell ranges [start, stop) at level ``order``.

    ``level`` is the node's HEALPix level, k + 0.5 for a half of a level-k node, −1 for a
    group of base cells (N < 12).

    Args:
        energy, counts: (12·4^order,) energy and map-pixel count of every fine cell.
    """
    e_lv, c_lv = _level_sums(energy, order), _level_sums(counts, order)

    def span(level):  # fine cells per node of a level
        return 4 ** (order - level)

    if n < 12:
        bounds = np.linspace(0, 12, n + 1).round().astype(int)
        return [(-1, int(a) * span(0), int(b) * span(0)) for a, b in zip(bounds[:-1], bounds[1:])]

    def key(level, p):
        return (-float(e_lv[level][p]), -int(c_lv[level][p]), level, p)

    heap = [key(0, p) for p in range(12)]
    heapq.heapify(heap)
    final: list[tuple[int, int]] = []  # leaves that cannot split (one pixel or finest level)
    splits, halves = divmod(n - 12, 3)

    def pop_splittable():
        while heap:
            _, _, level, p = heapq.heappop(heap)
            if level < order and c_lv[level][p] >= 2:
                return level, p
            final.append((level, p))
        raise EnvstrataError(f"q2tree cannot make {n} leaves from a map this small; use a larger map or fewer lights")

    for _ in range(splits):
        level, p = pop_splittable()
        for child in range(4 * p, 4 * p + 4):
            heapq.heappush(heap, key(level + 1, child))
    leaves = []
    for _ in range(halves):
        level, p = pop_splittable()
        half = 2 * span(level + 1)
        start = p * span(level)
        leaves += [(level + 0.5, start, start + half), (level + 0.5, start + half, start + 2 * half)]
    leaves += [(lv, p * span(lv), (p + 1) * span(lv)) for lv, p in final]
    leaves += [(lv, p * span(lv), (p + 1) * span(lv)) for _, _, lv, p in heap]
    return sorted(leaves, key=lambda leaf: leaf[1])


def q2tree_lights(radiance: torch.Tensor, n: int) -> LightSet:
    """Q²-tree lights of one (3, H, W) map; ``labels`` maps each pixel to its leaf."""
    _, h, w = radiance.shape
    dev = radiance.device
    order = fine_order(h, w)
    cells = pixel_cells(h, w, order, device=dev).reshape(-1)
    n_fine = 12 * 4**order
    energy = torch.zeros(n_fine, dtype=torch.float64, device=dev).index_add_(
        0, cells, weighted_luminance(radiance).reshape(-1)
    )
    counts = torch.bincount(cells, minlength=n_fine)
    leaves = q2tree_leaves(energy.cpu().numpy(), counts.cpu().numpy(), order, n)
    starts = torch.tensor([a for _, a, _ in leaves], dtype=torch.int64, device=dev)
    labels = (torch.searchsorted(starts, cells, right=True) - 1).reshape(h, w)
    # Empty leaves point at the fine cell in the middle of their range.
    middle = torch.tensor([(a + b) // 2 for _, a, b in leaves], dtype=torch.int64, device=dev)
    empty = angles_to_directions(*pix2ang_nest(order, middle))
    params = {"levels": [lv for lv, _, _ in leaves]}
    return lights_from_labels(
        radiance, labels, "q2tree", "energy", fallback="area", count=n, empty=empty, params=params
    )


def sample_q2tree(batch: EnvMapBatch, n: int, *, seed: int = 0, params: NoParams = NoParams()) -> list[LightSet]:
    return [q2tree_lights(frame, n) for frame in batch.radiance]


register(
    "q2tree",
    sample_q2tree,
    NoParams,
    rank=5,
    paper_column=2,
    description="spherical Q2-tree: equal-area HEALPix quadtree split at the most energetic node, a light per leaf",
    reference="Wan, Wong & Leung 2005, Spherical Q2-tree for sampling dynamic environment sequences (paper ref. [3])",
)
