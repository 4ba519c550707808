"""The adaptive split (Alg. 1, Eq. 6–8) and the split to a count.

- :func:`adaptive_split` splits every region with Γ > α Γ_a into N_k = min(⌊Γ_k / Γ_a⌋, M_k)
  parts with farthest-point k-centre on the pixel directions, until Γ_a changes by less
  than ε (relative); a part that is not 4-connected becomes several regions, so every
  region stays connected. A round costs O(pixels split): one batched k-centre launch over
  all its regions (:func:`pipeline.numerics.kcenter.kcenter_sets`).
- :func:`split_to_count` splits the region of largest Γ in two until there are at least N.

Label maps are (H, W) numpy int arrays, 0..R−1 (:mod:`pipeline.numerics.strata_regions`); frozen
regions are never split (:mod:`pipeline.numerics.strata`).
"""

from __future__ import annotations

import numpy as np
import torch

from pipeline.core.errors import EnvstrataError

from .graph import components
from .kcenter import kcenter_sets
from .strata_regions import (
    DEFAULT_A,
    DEFAULT_ALPHA,
    DEFAULT_B,
    DEFAULT_EPSILON,
    DEFAULT_MAX_SPLIT_ROUNDS,
    PixelData,
    Regions,
    compact,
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
    labels = compact(labels)
    reg = Regions(labels, pix)
    flat = labels.reshape(-1).copy()
    still = list(frozen_regions(flat, frozen, reg.count))
    fixed = int(sum(still))
    free_pixels = int(reg.size.sum() - reg.size[np.asarray(still, bool)].sum())
    if n > fixed + free_pixels:
        raise EnvstrataError(
            f"cannot make {n} strata from a map of {int(reg.size.sum())} pixels"
            + (f" with {fixed} frozen strata" if fixed else "")
        )
    lum, omega, size = list(reg.lum), list(reg.omega), list(reg.size)
    members = None
    while len(size) < n:
        if members is None:
            order, starts = _pixels_by_label(flat)
            members = [order[starts[k] : starts[k + 1]] for k in range(len(size))]
        gamma = importance(np.asarray(lum), np.asarray(omega), a, b)
        splittable = (np.asarray(size) >= 2) & ~np.asarray(still, bool)
        k = int(np.lexsort((np.arange(len(size)), -np.asarray(omega), -gamma, ~splittable))[0])
        pixels = members[k]
        local = _split_region(pixels, 2, pix)
        for piece in range(int(local.max()) + 1):
            sel = pixels[local == piece]
            target = k if piece == 0 else len(size)
            if piece > 0:
                lum.append(0.0), omega.append(0.0), size.append(0), members.append(sel), still.append(False)
            else:
                members[k] = sel
            flat[sel] = target
            lum[target], omega[target], size[target] = pix.lum[sel].sum(), pix.omega[sel].sum(), len(sel)
    return compact(flat.reshape(labels.shape))
