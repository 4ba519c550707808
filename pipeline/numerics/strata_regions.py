"""Label maps and their regions, the common ground of the strata steps (:mod:`pipeline.numerics.strata`).

A region k has integrated luminance L_k = Σ luminance × Δω of the ORIGINAL radiance (not
tone-mapped), solid angle Δω_k (exact pixel solid angles) and the importance
Γ_k = L_k^a Δω_k^b (Eq. 5; a = 1, b = 1/4). Label maps are (H, W) numpy int arrays, 0..R−1;
per-pixel inputs are float64 numpy. Adjacency is 4-neighbour on the sphere: columns wrap
across the seam and each pole row is connected along its ring (through the seam), but not
across the pole.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from .graph import connected_labels, grid_edges
from .kcenter import PixelGrid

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
    #: ``dirs`` and ``omega`` as warp arrays with the splits' scratch, made on first use
    #: (:meth:`grid`), so that each split of a small region costs O(its pixels), not O(map).
    _grid: PixelGrid | None = field(default=None, repr=False, compare=False)

    def grid(self) -> PixelGrid:
        """The pixel grid of the k-centre splits (:func:`pipeline.numerics.kcenter.kcenter_pieces`)."""
        if self._grid is None:
            self._grid = PixelGrid(self.dirs, self.omega, self.height, self.width)
        return self._grid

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
    if first_pixels(flat) is not None:  # compact already (most callers' labels): the same labels, as int64
        return flat.astype(np.int64).reshape(labels.shape)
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


def first_pixels(flat: np.ndarray) -> np.ndarray | None:
    """Each label's first pixel (row-major) when the flat labels are compact (0..R−1 numbered in
    order of first pixel: the running maximum then steps by one at each label's first pixel), else None."""
    if not flat.size or flat[0] != 0:
        return None
    step = np.diff(np.maximum.accumulate(flat), prepend=flat[:1] - 1)
    if step.max() > 1 or flat.min() < 0:
        return None
    return np.flatnonzero(step)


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
