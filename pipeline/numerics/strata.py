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
regions, :func:`pipeline.numerics.kcenter.kcenter_sets`), pruning scans the pixel grid once, and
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

from dataclasses import dataclass, field

import numpy as np
import torch
import warp as wp

from pipeline.core import warp_runtime
from pipeline.core.errors import EnvstrataError

from .graph import components, connected_labels, find_root, grid_edges
from .kcenter import kcenter_sets

wp.set_module_options({"enable_backward": False})

DEFAULT_A = 1.0
DEFAULT_B = 0.25
DEFAULT_ZETA = 4e-4  # sr
DEFAULT_ALPHA = 2.0
DEFAULT_EPSILON = 0.01  # relative change of Γ_a that stops Alg. 1
DEFAULT_MAX_SPLIT_ROUNDS = 20


def importance(lum: np.ndarray, omega: np.ndarray, a: float = DEFAULT_A, b: float = DEFAULT_B) -> np.ndarray:
    """Eq. 5: Γ = L^a Δω^b, elementwise (float64)."""
    return np.power(lum, a) * np.power(omega, b)


@dataclass
class PixelData:
    """Per-pixel inputs of one frame, flattened row-major (H·W,).

    Attributes:
        lum: luminance × Δω of the original radiance, float64.
        omega: pixel solid angle (sr), float64.
        dirs: (H·W, 3) float64 pixel-centre directions.
        height, width: map size.
    """

    lum: np.ndarray
    omega: np.ndarray
    dirs: np.ndarray
    height: int
    width: int
    #: (H·W,) int64 all −1 between uses: a pixel → local index table, kept so that each
    #: split of a small region costs O(its pixels), not O(map) (see :func:`_pieces`).
    _local: np.ndarray | None = field(default=None, repr=False, compare=False)

    def local_index(self) -> np.ndarray:
        if self._local is None:
            self._local = np.full(self.height * self.width, -1, np.int64)
        return self._local

    @classmethod
    def from_radiance(cls, radiance: torch.Tensor) -> "PixelData":
        """Build from a (3, H, W) radiance map (any device; the graph work runs on the CPU)."""
        from pipeline.core.envmap import directions, solid_angles, weighted_luminance

        h, w = radiance.shape[-2:]
        lum = weighted_luminance(radiance).cpu().numpy().reshape(-1)
        omega = solid_angles(h, w).numpy().reshape(-1).copy()
        dirs = directions(h, w, dtype=torch.float64).numpy().reshape(-1, 3)
        return cls(lum, omega, dirs, h, w)


class Regions:
    """A labelling with its per-region sums: L (luminance), Δω and pixel count M."""

    def __init__(self, labels: np.ndarray, pix: PixelData):
        self.labels = np.ascontiguousarray(labels, dtype=np.int64).reshape(pix.height, pix.width)
        self.pix = pix
        flat = self.labels.reshape(-1)
        self.count = int(flat.max()) + 1 if flat.size else 0
        self.lum = np.bincount(flat, weights=pix.lum, minlength=self.count)
        self.omega = np.bincount(flat, weights=pix.omega, minlength=self.count)
        self.size = np.bincount(flat, minlength=self.count)

    def gamma(self, a: float, b: float) -> np.ndarray:
        return importance(self.lum, self.omega, a, b)


def frozen_regions(flat: np.ndarray, frozen: np.ndarray | None, count: int) -> np.ndarray:
    """(count,) bool: which labels of the flat label map lie in the frozen pixel mask."""
    if frozen is None:
        return np.zeros(count, bool)
    return np.bincount(flat, weights=frozen.reshape(-1).astype(np.float64), minlength=count)[:count] > 0


def compact(labels: np.ndarray) -> np.ndarray:
    """Renumber labels to 0..R−1 in order of each label's first pixel (row-major).

    O(pixels) for non-negative labels below 4× the pixel count (a sort otherwise).
    """
    flat = labels.reshape(-1)
    n = flat.size
    if n and (flat.min() < 0 or flat.max() >= 4 * n + 16):
        _, first, inverse = np.unique(flat, return_index=True, return_inverse=True)
        rank = np.empty(len(first), np.int64)
        rank[np.argsort(first, kind="stable")] = np.arange(len(first))
        return rank[inverse].reshape(labels.shape)
    r = int(flat.max()) + 1 if n else 0
    first = np.full(r, n, np.int64)
    np.minimum.at(first, flat, np.arange(n, dtype=np.int64))
    present = np.nonzero(first < n)[0]
    rank = np.zeros(r, np.int64)
    rank[present[np.argsort(first[present], kind="stable")]] = np.arange(len(present))
    return rank[flat].reshape(labels.shape)


def split_disconnected(labels: np.ndarray) -> np.ndarray:
    """Give every 4-connected (seam-aware) piece of every label its own label."""
    h, w = labels.shape
    p, q, _ = grid_edges(h, w)
    flat = labels.reshape(-1)
    return connected_labels(flat[p] == flat[q], p, q, h, w).astype(np.int64)


def region_adjacency(labels: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Adjacent label pairs (u < v) and their shared boundary length in pixel edges."""
    h, w = labels.shape
    p, q, _ = grid_edges(h, w)
    flat = labels.reshape(-1)
    a, b = flat[p], flat[q]
    cross = a != b
    lo, hi = np.minimum(a[cross], b[cross]), np.maximum(a[cross], b[cross])
    r = int(flat.max()) + 1
    keys, length = np.unique(lo * r + hi, return_counts=True)
    return keys // r, keys % r, length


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


def _pixels_of(flat: np.ndarray, chosen: np.ndarray, count: int) -> tuple[np.ndarray, np.ndarray]:
    """Pixels of the labels ``chosen`` (ascending), grouped by label in that order and
    row-major within a label, and each group's start (len(chosen) + 1,)."""
    slot = np.full(count, -1, np.int64)
    slot[chosen] = np.arange(len(chosen))
    owner = slot[flat]
    pixels = np.nonzero(owner >= 0)[0]
    owner = owner[pixels]
    # a stable radix sort when the group ids fit 16 bits
    key = owner.astype(np.uint16) if len(chosen) <= 1 << 16 else owner
    pixels = pixels[np.argsort(key, kind="stable")]
    starts = np.zeros(len(chosen) + 1, np.int64)
    np.cumsum(np.bincount(owner, minlength=len(chosen)), out=starts[1:])
    return pixels, starts


def _pixels_by_label(labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Flat pixel indices sorted by label (row-major within a label) and each label's start."""
    flat = labels.reshape(-1)
    count = int(flat.max()) + 1
    return _pixels_of(flat, np.arange(count), count)


def _kcenter_cells(pixels: np.ndarray, starts: np.ndarray, parts: np.ndarray, pix: PixelData) -> np.ndarray:
    """Farthest-point k-centre cells of several regions at once (one kernel launch).

    ``pixels`` holds the regions' flat pixel indices one region after another (region g is
    ``pixels[starts[g]:starts[g + 1]]``), ``parts`` (G,) int64 the number of cells of each.
    Returns each pixel's cell, numbered globally: region g's cells are
    sum(parts[:g]) .. sum(parts[:g + 1]) − 1.
    """
    _, local = kcenter_sets(
        torch.from_numpy(pix.dirs[pixels]),
        torch.from_numpy(starts),
        torch.from_numpy(parts),
        torch.from_numpy(pix.omega[pixels]),
    )
    first_cell = np.concatenate([[0], np.cumsum(parts)[:-1]]).astype(np.int64)
    return local.numpy() + np.repeat(first_cell, np.diff(starts))


def _pieces(pixels: np.ndarray, cell: np.ndarray, pix: PixelData) -> np.ndarray:
    """4-connected (seam-aware) pieces of cells: ``pixels`` flat indices, ``cell`` the cell
    id of each. Returns a piece id 0..P−1 per pixel, in order of each piece's first
    pixel in ``pixels``."""
    h, w = pix.height, pix.width
    local = pix.local_index()
    local[pixels] = np.arange(len(pixels))
    try:
        row, col = pixels // w, pixels % w
        right = row * w + (col + 1) % w
        down = np.where(row + 1 < h, pixels + w, -1)
        src, dst = [], []
        for nb in (right, down):
            ok = nb >= 0
            ln = np.where(ok, local[np.where(ok, nb, 0)], -1)
            ok &= ln >= 0
            ok[ok] = cell[ok] == cell[ln[ok]]
            src.append(np.nonzero(ok)[0])
            dst.append(ln[ok])
    finally:
        local[pixels] = -1
    _, comp = components(np.concatenate(src), np.concatenate(dst), len(pixels))
    return comp.astype(np.int64)


def _split_region(pixels: np.ndarray, parts: int, pix: PixelData) -> np.ndarray:
    """Split one region (flat pixel indices) into ``parts`` k-centre cells, then into
    4-connected pieces. Returns a local label 0..P−1 per pixel (P ≥ parts)."""
    starts = np.array([0, len(pixels)], np.int64)
    return _pieces(pixels, _kcenter_cells(pixels, starts, np.array([parts], np.int64), pix), pix)


def adaptive_split(
    labels: np.ndarray,
    pix: PixelData,
    a: float = DEFAULT_A,
    b: float = DEFAULT_B,
    alpha: float = DEFAULT_ALPHA,
    epsilon: float = DEFAULT_EPSILON,
    max_rounds: int = DEFAULT_MAX_SPLIT_ROUNDS,
    frozen: np.ndarray | None = None,
) -> np.ndarray:
    """Algorithm 1: split regions with Γ > α Γ_a into N_k = min(⌊Γ_k/Γ_a⌋, M_k) parts.

    A round splits all its regions with one batched k-centre launch and updates the sums
    of the split pixels only: a split region's label dies and its 4-connected pieces get
    fresh labels, so a round costs O(pixels split), not O(map). Γ_a is the mean over the
    live regions in order of their first pixel (the order of a compacted map), frozen ones
    included; frozen regions are never split.
    """
    flat = compact(labels).reshape(-1).copy()
    count = int(flat.max()) + 1
    lum = np.bincount(flat, weights=pix.lum, minlength=count)
    omega = np.bincount(flat, weights=pix.omega, minlength=count)
    size = np.bincount(flat, minlength=count)
    first = np.full(count, flat.size, np.int64)  # each label's first pixel (row-major)
    np.minimum.at(first, flat, np.arange(flat.size, dtype=np.int64))
    still = frozen_regions(flat, frozen, count)
    gamma_a = importance(lum, omega, a, b).mean()
    for _ in range(max_rounds):
        gamma = importance(lum, omega, a, b)
        parts = np.minimum(np.floor(gamma / gamma_a) if gamma_a > 0 else np.zeros_like(gamma), size)
        todo = np.nonzero((gamma > alpha * gamma_a) & (parts >= 2) & ~still)[0]
        if len(todo) == 0:
            break
        pixels, starts = _pixels_of(flat, todo, count)
        piece = _pieces(pixels, _kcenter_cells(pixels, starts, parts[todo].astype(np.int64), pix), pix)
        pieces = int(piece.max()) + 1
        # the split regions die; their pieces get the new labels count .. count + pieces − 1
        flat[pixels] = count + piece
        lum[todo] = omega[todo] = 0.0
        size[todo] = 0
        first[todo] = flat.size
        piece_first = np.full(pieces, flat.size, np.int64)
        np.minimum.at(piece_first, piece, pixels)
        lum = np.concatenate([lum, np.bincount(piece, weights=pix.lum[pixels], minlength=pieces)])
        omega = np.concatenate([omega, np.bincount(piece, weights=pix.omega[pixels], minlength=pieces)])
        size = np.concatenate([size, np.bincount(piece, minlength=pieces)])
        first = np.concatenate([first, piece_first])
        still = np.concatenate([still, np.zeros(pieces, bool)])
        count += pieces
        live = np.nonzero(size > 0)[0]
        live = live[np.argsort(first[live], kind="stable")]
        gamma_new = importance(lum[live], omega[live], a, b).mean()
        converged = abs(gamma_a - gamma_new) <= epsilon * gamma_a
        gamma_a = gamma_new
        if converged:
            break
    return compact(flat.reshape(labels.shape))


def split_to_count(
    labels: np.ndarray,
    pix: PixelData,
    n: int,
    a: float = DEFAULT_A,
    b: float = DEFAULT_B,
    frozen: np.ndarray | None = None,
) -> np.ndarray:
    """Split the free region of largest Γ (ties: larger Δω, then lower label) in two until ≥ n regions."""
    return SplitLadder(labels, pix, a, b, frozen).labels(n)


class SplitLadder:
    """:func:`split_to_count` for every n from one run: its splits do not depend on n (it only
    stops at the first count ≥ n), so they are recorded as they are made, further on demand,
    and :meth:`labels` replays the ones n needs."""

    def __init__(
        self, labels: np.ndarray, pix: PixelData, a: float = DEFAULT_A, b: float = DEFAULT_B, frozen=None
    ) -> None:
        labels = compact(labels)
        reg = Regions(labels, pix)
        self.shape, self.pix, self.a, self.b = labels.shape, pix, a, b
        self.start = labels.reshape(-1).copy()
        self.flat = self.start.copy()
        self.still = list(frozen_regions(self.flat, frozen, reg.count))
        self.fixed = int(sum(self.still))
        self.free_pixels = int(reg.size.sum() - reg.size[np.asarray(self.still, bool)].sum())
        self.lum, self.omega, self.size = list(reg.lum), list(reg.omega), list(reg.size)
        self.members = None
        self.counts = [reg.count]  # regions after each split
        self.splits: list[list[tuple[np.ndarray, int]]] = []  # per split: (pixels, label) it assigns

    def labels(self, n: int) -> np.ndarray:
        """The (H, W) labels :func:`split_to_count` gives for n."""
        self._grow(n)
        done = int(np.searchsorted(np.asarray(self.counts), n))  # the first split count reaching n
        flat = self.start.copy()
        for split in self.splits[:done]:
            for sel, target in split:
                flat[sel] = target
        return compact(flat.reshape(self.shape))

    def _grow(self, n: int) -> None:
        if n > self.fixed + self.free_pixels:
            raise EnvstrataError(
                f"cannot make {n} strata from a map of {len(self.start)} pixels"
                + (f" with {self.fixed} frozen strata" if self.fixed else "")
            )
        lum, omega, size, still, flat, pix = self.lum, self.omega, self.size, self.still, self.flat, self.pix
        while len(size) < n:
            if self.members is None:
                order, starts = _pixels_by_label(flat)
                self.members = [order[starts[k] : starts[k + 1]] for k in range(len(size))]
            members = self.members
            gamma = importance(np.asarray(lum), np.asarray(omega), self.a, self.b)
            splittable = (np.asarray(size) >= 2) & ~np.asarray(still, bool)
            k = int(np.lexsort((np.arange(len(size)), -np.asarray(omega), -gamma, ~splittable))[0])
            pixels = members[k]
            local = _split_region(pixels, 2, pix)
            split = []
            for piece in range(int(local.max()) + 1):
                sel = pixels[local == piece]
                target = k if piece == 0 else len(size)
                if piece > 0:
                    lum.append(0.0), omega.append(0.0), size.append(0), members.append(sel), still.append(False)
                else:
                    members[k] = sel
                flat[sel] = target
                split.append((sel, target))
                lum[target], omega[target], size[target] = pix.lum[sel].sum(), pix.omega[sel].sum(), len(sel)
            self.splits.append(split)
            self.counts.append(len(size))


@wp.func
def _heap_before(
    hkey: wp.array(dtype=wp.float64), hlab: wp.array(dtype=wp.int32), hver: wp.array(dtype=wp.int32), x: int, y: int
):
    """Heap order: (Γ, label, version) lexicographic, as Python's tuple comparison."""
    if hkey[x] != hkey[y]:
        return hkey[x] < hkey[y]
    if hlab[x] != hlab[y]:
        return hlab[x] < hlab[y]
    return hver[x] < hver[y]


@wp.func
def _heap_swap(
    hkey: wp.array(dtype=wp.float64), hlab: wp.array(dtype=wp.int32), hver: wp.array(dtype=wp.int32), x: int, y: int
):
    k = hkey[x]
    hkey[x] = hkey[y]
    hkey[y] = k
    lab = hlab[x]
    hlab[x] = hlab[y]
    hlab[y] = lab
    ver = hver[x]
    hver[x] = hver[y]
    hver[y] = ver


@wp.func
def _heap_push(
    hkey: wp.array(dtype=wp.float64),
    hlab: wp.array(dtype=wp.int32),
    hver: wp.array(dtype=wp.int32),
    size: int,
    key: wp.float64,
    label: int,
    version: int,
):
    """Insert into the binary heap of ``size`` entries; returns the new size."""
    hkey[size] = key
    hlab[size] = label
    hver[size] = version
    x = size
    while x > 0:
        up = (x - 1) // 2
        if not _heap_before(hkey, hlab, hver, x, up):
            break
        _heap_swap(hkey, hlab, hver, x, up)
        x = up
    return size + 1


@wp.func
def _heap_pop(
    hkey: wp.array(dtype=wp.float64), hlab: wp.array(dtype=wp.int32), hver: wp.array(dtype=wp.int32), size: int
):
    """Move the root to slot size − 1 and restore the heap on the first size − 1 slots."""
    last = size - 1
    _heap_swap(hkey, hlab, hver, 0, last)
    x = int(0)
    while 2 * x + 1 < last:
        c = 2 * x + 1
        if c + 1 < last and _heap_before(hkey, hlab, hver, c + 1, c):
            c = c + 1
        if not _heap_before(hkey, hlab, hver, c, x):
            break
        _heap_swap(hkey, hlab, hver, x, c)
        x = c
    return last


@wp.kernel
def _merge_kernel(
    lum: wp.array(dtype=wp.float64),  # (R,) region luminance, updated as regions merge
    omega: wp.array(dtype=wp.float64),  # (R,) region solid angle
    a: wp.float64,
    b: wp.float64,
    target: int,  # regions to leave
    head: wp.array(dtype=wp.int32),  # (R,) first neighbour entry of each region, −1 if none
    tail: wp.array(dtype=wp.int32),  # (R,) last neighbour entry
    nbr: wp.array(dtype=wp.int32),  # (E,) neighbour of an entry (a region, maybe since absorbed)
    nxt: wp.array(dtype=wp.int32),  # (E,) next entry of the same list, −1 at the end
    parent: wp.array(dtype=wp.int32),  # (R,) union-find: absorbed → absorber, roots point to themselves
    mark: wp.array(dtype=wp.int32),  # (R,) scratch, zeros: last scan that saw a region
    version: wp.array(dtype=wp.int32),  # (R,) zeros: heap entries with an older version are stale
    hkey: wp.array(dtype=wp.float64),  # (2R,) heap scratch
    hlab: wp.array(dtype=wp.int32),
    hver: wp.array(dtype=wp.int32),
    kept: wp.array(dtype=wp.int32),  # (R,) out: region i* of each merge
    absorbed: wp.array(dtype=wp.int32),  # (R,) out: region j* of each merge
    status: wp.array(dtype=wp.int32),  # (2,) out: merges done, 1 if the graph was disconnected
):
    r = lum.shape[0]
    size = int(0)
    for i in range(r):
        size = _heap_push(hkey, hlab, hver, size, wp.pow(lum[i], a) * wp.pow(omega[i], b), i, 0)
    remaining = r
    merges = int(0)
    while remaining > target and size > 0:
        size = _heap_pop(hkey, hlab, hver, size)
        i = hlab[size]
        if parent[i] == i and hver[size] == version[i]:  # else: stale entry
            # scan i's neighbours: resolve absorbed ones to their root, drop i itself and
            # duplicates (compacting the list), keep the j minimising (Γ(i ∪ j), j)
            stamp = merges + 1
            best = int(-1)
            best_key = wp.float64(0.0)
            prev = int(-1)
            e = int(head[i])
            while e >= 0:
                following = int(nxt[e])
                q = find_root(parent, int(nbr[e]))
                if q == i or mark[q] == stamp:
                    if prev < 0:
                        head[i] = following
                    else:
                        nxt[prev] = following
                else:
                    mark[q] = stamp
                    nbr[e] = q
                    prev = e
                    key = wp.pow(lum[i] + lum[q], a) * wp.pow(omega[i] + omega[q], b)
                    if best < 0 or key < best_key or (key == best_key and q < best):
                        best = q
                        best_key = key
                e = following
            tail[i] = prev
            if best < 0:
                continue  # no neighbour left: i is alone in its component, which is done
            j = best
            kept[merges] = i
            absorbed[merges] = j
            merges += 1
            lum[i] = lum[i] + lum[j]
            omega[i] = omega[i] + omega[j]
            parent[j] = i
            if head[j] >= 0:  # i inherits j's neighbour list
                if head[i] < 0:
                    head[i] = head[j]
                else:
                    nxt[tail[i]] = head[j]
                tail[i] = tail[j]
                head[j] = -1
            version[i] = version[i] + 1
            size = _heap_push(hkey, hlab, hver, size, wp.pow(lum[i], a) * wp.pow(omega[i], b), i, version[i])
            remaining -= 1
    status[0] = merges
    if remaining > target:
        status[1] = 1  # the region graph has more components than target


def merge_order(
    lum: np.ndarray,
    omega: np.ndarray,
    pairs: tuple[np.ndarray, np.ndarray],
    n: int,
    a: float = DEFAULT_A,
    b: float = DEFAULT_B,
) -> list[tuple[int, int]]:
    """Algorithm 2 on a region graph: the (kept, absorbed) merges that leave n regions.

    Picks i* = argmin Γ_i (ties: lower label), then j* = argmin over neighbours of
    Γ(L_i + L_j, Δω_i + Δω_j) (ties: lower label); j* is absorbed into i*. A binary heap
    with lazy invalidation (an entry whose region died or changed since is skipped) and
    sparse neighbour lists: j*'s list is appended to i*'s, and absorbed neighbours are
    resolved through a union-find and deduplicated when i*'s list is next scanned. It
    runs as one single-threaded warp kernel on the CPU.
    """
    r = len(lum)
    u = np.asarray(pairs[0], np.int64)
    v = np.asarray(pairs[1], np.int64)
    link = u != v
    src = np.concatenate([u[link], v[link]])
    dst = np.concatenate([v[link], u[link]])
    order = np.argsort(src, kind="stable")
    src, nbr = src[order], dst[order].astype(np.int32)
    e = len(src)
    nxt = np.arange(1, e + 1, dtype=np.int32)
    last = np.ones(e, bool)
    last[:-1] = src[1:] != src[:-1]
    nxt[last] = -1
    head = np.full(r, -1, np.int32)
    tail = np.full(r, -1, np.int32)
    starts = np.searchsorted(src, np.arange(r))
    stops = np.searchsorted(src, np.arange(r), side="right")
    has = stops > starts
    head[has] = starts[has]
    tail[has] = stops[has] - 1
    out = np.zeros((2, max(r, 1)), np.int32)
    status = np.zeros(2, np.int32)
    warp_runtime.init()
    arr = lambda x, dtype: wp.array(np.ascontiguousarray(x), dtype=dtype, device="cpu")  # noqa: E731
    kept_wp, absorbed_wp, status_wp = arr(out[0], wp.int32), arr(out[1], wp.int32), arr(status, wp.int32)
    wp.launch(
        _merge_kernel,
        dim=1,
        device="cpu",
        inputs=[
            arr(np.asarray(lum, np.float64), wp.float64),
            arr(np.asarray(omega, np.float64), wp.float64),
            float(a),
            float(b),
            int(n),
            arr(head, wp.int32),
            arr(tail, wp.int32),
            arr(nbr, wp.int32),
            arr(nxt, wp.int32),
            arr(np.arange(r, dtype=np.int32), wp.int32),
            arr(np.zeros(r, np.int32), wp.int32),
            arr(np.zeros(r, np.int32), wp.int32),
            arr(np.zeros(2 * r, np.float64), wp.float64),
            arr(np.zeros(2 * r, np.int32), wp.int32),
            arr(np.zeros(2 * r, np.int32), wp.int32),
        ],
        outputs=[kept_wp, absorbed_wp, status_wp],
    )
    wp.synchronize_device("cpu")
    count, disconnected = status_wp.numpy().tolist()
    if disconnected:
        raise EnvstrataError("region graph is disconnected: cannot merge down to the requested count")
    kept, absorbed = kept_wp.numpy()[:count].tolist(), absorbed_wp.numpy()[:count].tolist()
    return list(zip(kept, absorbed))


def adaptive_merge(
    labels: np.ndarray,
    pix: PixelData,
    n: int,
    a: float = DEFAULT_A,
    b: float = DEFAULT_B,
    frozen: np.ndarray | None = None,
) -> np.ndarray:
    """Algorithm 2 on a label map: merge down to exactly n regions (needs ≥ n regions).

    With ``frozen``, Algorithm 2 runs on the graph of the free regions alone (their
    adjacencies among themselves) down to n minus the frozen count.
    """
    labels = compact(labels)
    reg = Regions(labels, pix)
    if reg.count < n:
        raise EnvstrataError(f"adaptive merge needs at least {n} regions, got {reg.count}")
    if reg.count == n:
        return labels
    u, v, _ = region_adjacency(labels)
    free = np.nonzero(~frozen_regions(labels.reshape(-1), frozen, reg.count))[0]
    target = n - (reg.count - len(free))
    if target < 1 and reg.count > n:
        raise EnvstrataError(f"adaptive merge: {reg.count - len(free)} frozen strata leave no room for {n}")
    # Free regions keep their relative order, so ties break as on the whole graph.
    local = np.full(reg.count, -1, np.int64)
    local[free] = np.arange(len(free))
    link = (local[u] >= 0) & (local[v] >= 0)
    order = merge_order(reg.lum[free], reg.omega[free], (local[u[link]], local[v[link]]), max(target, 1), a, b)
    return apply_merges(labels, [(free[keep], free[absorbed]) for keep, absorbed in order], reg.count)


def apply_merges(labels: np.ndarray, merges: list[tuple[int, int]], count: int) -> np.ndarray:
    """The (H, W) label map of ``count`` regions after the (kept, absorbed) merges of
    :func:`merge_order`, compacted. Algorithm 2 is greedy, so the merges that leave n regions
    are the first count − n of those that leave fewer: one order gives every n below count."""
    parent = np.arange(count)
    for keep, absorbed in merges:
        parent[absorbed] = keep
    # resolve chains absorbed → keep → … to the surviving root
    while True:
        nxt = parent[parent]
        if np.array_equal(nxt, parent):
            break
        parent = nxt
    return compact(parent[labels])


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
