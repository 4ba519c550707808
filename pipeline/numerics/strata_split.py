"""The adaptive split (Alg. 1, Eq. 6–8) and the split to a count.

- :func:`adaptive_split` splits every region with Γ > α Γ_a into N_k = min(⌊Γ_k / Γ_a⌋, M_k)
  parts with farthest-point k-centre on the pixel directions, until Γ_a changes by less
  than ε (relative); a part that is not 4-connected becomes several regions, so every
  region stays connected. A round costs O(pixels split): one batched k-centre launch over
  all its regions that also cuts the cells into 4-connected pieces
  (:func:`pipeline.numerics.kcenter.kcenter_pieces`).
- :func:`split_to_count` splits the region of largest Γ in two until there are at least N.

Label maps are (H, W) numpy int arrays, 0..R−1 (:mod:`pipeline.numerics.strata_regions`); frozen
regions are never split (:mod:`pipeline.numerics.strata`).
"""

from __future__ import annotations

import heapq

import numpy as np

from pipeline.core.errors import EnvstrataError

from .kcenter import kcenter_pieces
from .strata_regions import (
    DEFAULT_A,
    DEFAULT_ALPHA,
    DEFAULT_B,
    DEFAULT_EPSILON,
    DEFAULT_MAX_SPLIT_ROUNDS,
    PixelData,
    Regions,
    compact,
    first_pixels,
    frozen_regions,
    importance,
)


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


def _split_cells(pixels: np.ndarray, starts: np.ndarray, parts: np.ndarray, pix: PixelData) -> np.ndarray:
    """Split several regions at once into farthest-point k-centre cells, then into 4-connected
    (seam-aware) pieces (one kernel launch, :func:`pipeline.numerics.kcenter.kcenter_pieces`).

    ``pixels`` holds the regions' flat pixel indices one region after another (region g is
    ``pixels[starts[g]:starts[g + 1]]``), ``parts`` (G,) int64 the number of cells of each.
    Returns a piece id 0..P−1 per pixel, in order of each piece's first pixel in ``pixels``.
    """
    piece, pieces = kcenter_pieces(pix.grid(), pixels, starts, parts)
    first_piece = np.concatenate([[0], np.cumsum(pieces)[:-1]]).astype(np.int64)
    return piece + np.repeat(first_piece, np.diff(starts))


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
    first = first_pixels(flat)  # each label's first pixel (row-major; the map is compact)
    still = frozen_regions(flat, frozen, count)
    # every label's pixels, row-major, as one run of ``order`` (label k: order[lo[k]:lo[k] + size[k]]),
    # made at the first round that splits; a split reorders its region's run by piece, so the runs
    # stay put and a round reads only its regions
    order = lo = None
    gamma_a = importance(lum, omega, a, b).mean()
    for _ in range(max_rounds):
        gamma = importance(lum, omega, a, b)
        parts = np.minimum(np.floor(gamma / gamma_a) if gamma_a > 0 else np.zeros_like(gamma), size)
        todo = np.nonzero((gamma > alpha * gamma_a) & (parts >= 2) & ~still)[0]
        if len(todo) == 0:
            break
        if order is None:
            order, starts = _pixels_by_label(flat)
            lo = starts[:-1].copy()
        runs = _runs(lo[todo], size[todo])  # positions in ``order`` of the regions' pixels, in label order
        pixels = order[runs]
        starts = np.zeros(len(todo) + 1, np.int64)
        np.cumsum(size[todo], out=starts[1:])
        piece = _split_cells(pixels, starts, parts[todo].astype(np.int64), pix)
        pieces = int(piece.max()) + 1
        # the split regions die; their pieces get the new labels count .. count + pieces − 1
        flat[pixels] = count + piece
        lum[todo] = omega[todo] = 0.0
        size[todo] = 0
        first[todo] = flat.size
        # pieces are numbered region after region, so a stable sort by piece keeps each region's run
        by_piece = np.argsort(piece.astype(np.uint16) if pieces <= 1 << 16 else piece, kind="stable")
        order[runs] = pixels[by_piece]
        piece_size = np.bincount(piece, minlength=pieces)
        piece_start = np.zeros(pieces, np.int64)
        np.cumsum(piece_size[:-1], out=piece_start[1:])
        lum = np.concatenate([lum, np.bincount(piece, weights=pix.lum[pixels], minlength=pieces)])
        omega = np.concatenate([omega, np.bincount(piece, weights=pix.omega[pixels], minlength=pieces)])
        size = np.concatenate([size, piece_size])
        first = np.concatenate([first, order[runs[piece_start]]])  # a run's first pixel is its piece's first
        lo = np.concatenate([lo, runs[piece_start]])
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


def _runs(starts: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """The positions starts[g] .. starts[g] + lengths[g] − 1 of every run g, one run after another."""
    total = int(lengths.sum())
    offset = np.zeros(len(lengths), np.int64)
    np.cumsum(lengths[:-1], out=offset[1:])
    return np.arange(total, dtype=np.int64) + np.repeat(starts - offset, lengths)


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
    and :meth:`labels` replays the ones n needs.

    The region to split next comes from a heap ordered as the rule (largest Γ, then larger Δω,
    then lower label). Its k-centre split is made in one launch with those of the regions next
    in the heap (:data:`SPECULATE` at most): a region's split depends on its pixels alone, so a
    split made ahead is the one the rule would make when it gets there, and it is kept until
    then (the regions that n does not reach are split for nothing)."""

    #: Regions split in one k-centre launch: the one the rule takes and those next in line.
    SPECULATE = 16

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
        self.heap: list[tuple[float, float, int]] | None = None  # (−Γ, −Δω, label) of splittable regions
        self.ahead: dict[int, np.ndarray] = {}  # label → its pieces' local labels, split ahead

    def labels(self, n: int) -> np.ndarray:
        """The (H, W) labels :func:`split_to_count` gives for n."""
        self._grow(n)
        done = int(np.searchsorted(np.asarray(self.counts), n))  # the first split count reaching n
        flat = self.start.copy()
        for split in self.splits[:done]:
            for sel, target in split:
                flat[sel] = target
        return compact(flat.reshape(self.shape))

    def _push(self, labels: list[int]) -> None:
        """Put the splittable ones of ``labels`` (their sums just set) on the heap."""
        gamma = importance(
            np.asarray([self.lum[k] for k in labels]), np.asarray([self.omega[k] for k in labels]), self.a, self.b
        )
        for k, g in zip(labels, gamma.tolist()):
            if self.size[k] >= 2 and not self.still[k]:
                heapq.heappush(self.heap, (-g, -self.omega[k], k))

    def _split_ahead(self, k: int, remaining: int) -> None:
        """Split region k, and the regions next in the heap, in one launch (:attr:`ahead`)."""
        chosen = [k]
        for _, _, j in heapq.nsmallest(min(self.SPECULATE, remaining) - 1, self.heap):
            if j not in self.ahead:
                chosen.append(j)
        sets = [self.members[j] for j in chosen]
        starts = np.zeros(len(sets) + 1, np.int64)
        np.cumsum([len(m) for m in sets], out=starts[1:])
        piece, _ = kcenter_pieces(self.pix.grid(), np.concatenate(sets), starts, np.full(len(sets), 2, np.int64))
        for g, j in enumerate(chosen):
            self.ahead[j] = piece[starts[g] : starts[g + 1]]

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
                self.heap = []
                self._push(list(range(len(size))))
            members = self.members
            # a region's entry is never stale: a split region leaves the heap and comes back
            # (as its first piece) with the piece's sums
            _, _, k = heapq.heappop(self.heap)
            if k not in self.ahead:
                self._split_ahead(k, n - len(size))
            pixels = members[k]
            local = self.ahead.pop(k)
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
            self._push([target for _, target in split])
            self.splits.append(split)
            self.counts.append(len(size))
