"""Strata from a segmentation: pruning, adaptive split (Alg. 1) and adaptive merge (Alg. 2).

Section 3.3 of the paper. A region k has integrated luminance L_k = Σ luminance × Δω of the
ORIGINAL radiance (not tone-mapped), solid angle Δω_k (exact pixel solid angles) and the
importance Γ_k = L_k^a Δω_k^b (Eq. 5; a = 1, b = 1/4).

- :func:`prune` merges every region with Δω < ζ (0.0004 sr) into the neighbour it shares
  the longest boundary with, in rounds, until none is left (the paper's fragment pruning).
- :func:`adaptive_split` (Alg. 1, Eq. 6–8) splits every region with Γ > α Γ_a into
  N_k = min(⌊Γ_k / Γ_a⌋, M_k) parts with farthest-point k-centre on the pixel directions,
  until Γ_a changes by less than ε (relative); a part that is not 4-connected becomes
  several regions, so every region stays connected.
- :func:`split_to_count` splits the region of largest Γ in two until there are at least N.
- :func:`adaptive_merge` (Alg. 2, Eq. 9–10) repeatedly merges the region of minimum Γ with
  the neighbour j minimising Γ(L_i + L_j, Δω_i + Δω_j) until exactly N remain. Adjacency is
  sparse neighbour lists and candidates sit in a heap with lazy invalidation (a popped
  entry whose region died or changed since is skipped), O(R log R) instead of the paper's
  dense R × R matrix; the loop is a single-threaded warp kernel.

Speed: a split round costs O(pixels split) (one batched k-centre launch over all its
regions, :func:`pipeline.numerics.kcenter.kcenter_pieces`), pruning scans the pixel grid once, and
connected components use a union-find kernel (:func:`pipeline.numerics.graph.components`).

Adjacency is 4-neighbour on the sphere: columns wrap across the seam and each pole row is
connected along its ring (through the seam), but not across the pole, so a union of
adjacent regions is always 4-connected. Ties are broken by region label, so callers wanting
seam independence pass labels numbered in a seam-independent way (see ``samplers.tmms``).

Label maps here are (H, W) numpy int arrays, 0..R−1; per-pixel inputs are float64 numpy.

Frozen strata: every step takes an optional ``frozen`` (H, W) bool pixel mask. A region
whose pixels are frozen is left exactly as it is — never pruned, split, merged or made to
absorb a neighbour — and counts towards n; only the other regions are worked on. The
temporal sampler (``samplers.tmms_temporal``) freezes the strata of the previous frame
where the map has not changed. Regions never straddle the mask (no step joins a frozen
and a free region), so a region's flag is "any of its pixels is frozen".
"""

from __future__ import annotations

import numpy as np

from .strata_merge import adaptive_merge, apply_merges, merge_order
from .strata_prune import prune
from .strata_regions import (
    DEFAULT_A,
    DEFAULT_ALPHA,
    DEFAULT_B,
    DEFAULT_EPSILON,
    DEFAULT_MAX_SPLIT_ROUNDS,
    DEFAULT_ZETA,
    PixelData,
    Regions,
    compact,
    frozen_regions,
    importance,
    region_adjacency,
    split_disconnected,
)
from .strata_split import SplitLadder, adaptive_split, split_to_count

__all__ = [
    "DEFAULT_A",
    "DEFAULT_ALPHA",
    "DEFAULT_B",
    "DEFAULT_EPSILON",
    "DEFAULT_MAX_SPLIT_ROUNDS",
    "DEFAULT_ZETA",
    "PixelData",
    "Regions",
    "SplitLadder",
    "adaptive_merge",
    "adaptive_split",
    "apply_merges",
    "build_strata",
    "compact",
    "frozen_regions",
    "importance",
    "merge_order",
    "prune",
    "region_adjacency",
    "split_disconnected",
    "split_to_count",
]


def build_strata(
    segments: np.ndarray,
    pix: PixelData,
    n: int,
    a: float = DEFAULT_A,
    b: float = DEFAULT_B,
    zeta: float = DEFAULT_ZETA,
    alpha: float = DEFAULT_ALPHA,
    epsilon: float = DEFAULT_EPSILON,
    timing: dict | None = None,
    frozen: np.ndarray | None = None,
    merge_frozen: bool = False,
    prune_colour: np.ndarray | None = None,
) -> np.ndarray:
    """Segments → exactly n 4-connected strata: prune, Alg. 1, split to ≥ n, Alg. 2.

    ``timing`` (optional dict) receives seconds for "prune", "split" and "merge";
    ``frozen`` (H, W) bool marks pixels whose segments are kept as they are (module doc).
    ``merge_frozen`` lets Alg. 2 merge frozen regions too (they are still never pruned or
    split): the light count can then move from where importance fell to where it rose.
    ``prune_colour`` ((H·W, C) features) makes pruning colour-aware (:func:`prune`).
    """
    import time

    clock = time.perf_counter
    t0 = clock()
    labels = split_disconnected(segments)
    labels = prune(labels, pix, zeta, frozen=frozen, colour=prune_colour)
    t1 = clock()
    labels = adaptive_split(labels, pix, a, b, alpha, epsilon, frozen=frozen)
    labels = split_to_count(labels, pix, n, a, b, frozen=frozen)
    t2 = clock()
    labels = adaptive_merge(labels, pix, n, a, b, frozen=None if merge_frozen else frozen)
    t3 = clock()
    if timing is not None:
        timing.update(prune=t1 - t0, split=t2 - t1, merge=t3 - t2)
    return labels
