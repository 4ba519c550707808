"""Fragment pruning (Section 3.3): every region with Δω < ζ (0.0004 sr) is merged into the
neighbour it shares the longest boundary with, in rounds, until none is left.

Label maps are (H, W) numpy int arrays, 0..R−1 (:mod:`pipeline.numerics.strata_regions`); frozen
regions are never pruned nor made to absorb a neighbour (:mod:`pipeline.numerics.strata`).
"""

from __future__ import annotations

import numpy as np

from .graph import components
from .strata_regions import DEFAULT_ZETA, PixelData, compact, frozen_regions, region_adjacency


def prune(
    labels: np.ndarray,
    pix: PixelData,
    zeta: float = DEFAULT_ZETA,
    max_rounds: int = 100,
    frozen: np.ndarray | None = None,
    colour: np.ndarray | None = None,
) -> np.ndarray:
    """Merge regions with Δω < ζ into the neighbour sharing the longest boundary.

    Each round, every small region picks its neighbour with the longest shared boundary
    (ties: larger Δω, then smaller label); the chosen links are merged as connected
    components. With ``colour`` ((H·W, C) float64 per-pixel features, e.g. the tone-mapped
    map) the neighbour whose Δω-weighted mean colour is closest comes first, and the
    boundary length only breaks ties. Rounds repeat until no region is below ζ or only one
    region is left.
    The pixel grid is scanned once for the region adjacency; later rounds relabel and
    re-sum that region graph (a merged pair's boundary is the sum of its parts').
    Frozen regions are neither pruned nor chosen as a neighbour; a small free region with
    only frozen neighbours stays as it is.
    """
    flat = compact(labels).reshape(-1)
    u, v, length = region_adjacency(flat.reshape(labels.shape))
    for _ in range(max_rounds):
        r = int(flat.max()) + 1
        omega = np.bincount(flat, weights=pix.omega, minlength=r)
        still = frozen_regions(flat, frozen, r)
        small = (omega < zeta) & ~still
        if not small.any() or r == 1:
            break
        # (small region, neighbour, boundary) for both directions of every adjacency
        src = np.concatenate([u, v])
        dst = np.concatenate([v, u])
        blen = np.concatenate([length, length])
        keep = small[src] & ~still[dst]
        src, dst, blen = src[keep], dst[keep], blen[keep]
        if len(src) == 0:
            break
        if colour is not None:  # closest mean colour first
            mean = (
                np.stack(
                    [np.bincount(flat, weights=pix.omega * colour[:, c], minlength=r) for c in range(colour.shape[1])],
                    axis=1,
                )
                / np.maximum(omega, 1e-300)[:, None]
            )
            gap = ((mean[src] - mean[dst]) ** 2).sum(axis=1)
            best_gap = np.full(r, np.inf)
            np.minimum.at(best_gap, src, gap)
            c = gap == best_gap[src]
            src, dst, blen = src[c], dst[c], blen[c]
        # best neighbour per source: longest boundary, then larger Δω, then smaller label
        best_len = np.zeros(r, np.int64)
        np.maximum.at(best_len, src, blen)
        c = blen == best_len[src]
        src, dst = src[c], dst[c]
        best_om = np.full(r, -np.inf)
        np.maximum.at(best_om, src, omega[dst])
        c = omega[dst] == best_om[src]
        best_dst = np.full(r, r, np.int64)
        np.minimum.at(best_dst, src[c], dst[c])
        s = np.nonzero(best_dst < r)[0]
        # Labels are in first-pixel order and components come numbered by their smallest
        # label, so the merged labelling is compact (first-pixel order) as it stands.
        count, group = components(s, best_dst[s], r)
        flat = group.astype(np.int64)[flat]
        a, b = group[u].astype(np.int64), group[v].astype(np.int64)
        cross = a != b
        pair, where = np.unique(np.minimum(a, b)[cross] * count + np.maximum(a, b)[cross], return_inverse=True)
        u, v = pair // count, pair % count
        length = np.bincount(where, weights=length[cross], minlength=len(pair)).astype(np.int64)
    return flat.reshape(labels.shape)
