"""Median cut light probe sampling (Debevec, "A median cut algorithm for light probe
sampling", SIGGRAPH 2006 posters/courses) — registry name ``median_cut``.

Algorithm, on the lat-long map with the solid-angle-weighted luminance w = Y × Δω as
energy (Debevec's cos-latitude scaling, here with exact pixel solid angles):

1. Start with the whole map as one rectangular region.
2. Cut the region along its longer side — the width measured at the region's middle
   latitude, (Δφ · sin θ_mid), against the height Δθ — at the pixel boundary that splits
   its energy closest to half (zero-energy regions are cut in the geometric middle).
3. For N not a power of two, always cut the region with the most energy next (a
   max-heap; ties go to the larger region). Single pixels are never cut.
4. One light per region at its energy centroid (a unit-vector mean, seam-free) with the
   region's total RGB power Σ radiance × Δω.

Region energies and cut searches use a summed-area table, so a cut costs O(side) and the
whole method O(pixels + N·side + N log N). The serial cut loop runs on a host copy of the
summed-area table; the per-pixel work (table, labels, powers) runs on the map's device.

Parameters: none besides ``n`` (:class:`~pipeline.samplers.base.NoParams`). Deterministic
(``seed`` is ignored).
"""

from __future__ import annotations

import heapq
import math

import numpy as np
import torch

from pipeline.core.envmap import EnvMapBatch, weighted_luminance
from pipeline.core.lights import LightSet, lights_from_labels

from .base import NoParams, register


def _summed_area_table(energy: torch.Tensor) -> np.ndarray:
    """(H+1, W+1) float64 table S with S[i, j] = Σ energy[:i, :j]."""
    h, w = energy.shape
    table = torch.zeros(h + 1, w + 1, dtype=torch.float64, device=energy.device)
    table[1:, 1:] = energy.double().cumsum(0).cumsum(1)
    return table.cpu().numpy()


class _Cutter:
    """Region energies and median cuts on one map's summed-area table."""

    def __init__(self, sat: np.ndarray):
        self.sat = sat
        self.h, self.w = sat.shape[0] - 1, sat.shape[1] - 1

    def energy(self, r0: int, r1: int, c0: int, c1: int) -> float:
        s = self.sat
        return float(s[r1, c1] - s[r0, c1] - s[r1, c0] + s[r0, c0])

    def split(self, region: tuple[int, int, int, int]) -> tuple[tuple, tuple] | None:
        """Cut ``(r0, r1, c0, c1)`` into two, or None for a single pixel."""
        r0, r1, c0, c1 = region
        rows, cols = r1 - r0, c1 - c0
        if rows * cols <= 1:
            return None
        height = math.pi * rows / self.h
        width = 2.0 * math.pi * cols / self.w * math.sin(math.pi * (r0 + r1) / (2.0 * self.h))
        along_cols = cols >= 2 and (width >= height or rows < 2)
        s = self.sat
        if along_cols:
            cuts = np.arange(c0 + 1, c1)
            left = s[r1, cuts] - s[r0, cuts] - s[r1, c0] + s[r0, c0]
        else:
            cuts = np.arange(r0 + 1, r1)
            left = s[cuts, c1] - s[cuts, c0] - s[r0, c1] + s[r0, c0]
        half = 0.5 * self.energy(r0, r1, c0, c1)
        middle = 0.5 * (cuts[0] + cuts[-1])
        # Closest to half the energy; among exact ties (e.g. no energy) the most central.
        best = cuts[np.lexsort((np.abs(cuts - middle), np.abs(left - half)))[0]]
        if along_cols:
            return (r0, r1, c0, int(best)), (r0, r1, int(best), c1)
        return (r0, int(best), c0, c1), (int(best), r1, c0, c1)


def median_cut_regions(energy: torch.Tensor, n: int) -> list[tuple[int, int, int, int]]:
    """The n median-cut rectangles ``(r0, r1, c0, c1)`` (half-open) of an (H, W) energy map."""
    cutter = _Cutter(_summed_area_table(energy))
    h, w = energy.shape
    heap: list = []
    done: list = []
    count = 0

    def push(region):
        nonlocal count
        r0, r1, c0, c1 = region
        if (r1 - r0) * (c1 - c0) <= 1:
            done.append(region)
        else:
            heapq.heappush(heap, (-cutter.energy(*region), -(r1 - r0) * (c1 - c0), count, region))
        count += 1

    push((0, h, 0, w))
    while len(heap) + len(done) < n:
        _, _, _, region = heapq.heappop(heap)  # never empty: n ≤ H·W is checked by sample()
        for part in cutter.split(region):
            push(part)
    return done + [item[3] for item in heap]


def median_cut_lights(radiance: torch.Tensor, n: int) -> LightSet:
    """Median-cut lights of one (3, H, W) map; ``labels`` maps each pixel to its region."""
    regions = median_cut_regions(weighted_luminance(radiance), n)
    labels = np.empty(radiance.shape[1:], dtype=np.int64)
    for k, (r0, r1, c0, c1) in enumerate(regions):
        labels[r0:r1, c0:c1] = k
    labels_t = torch.from_numpy(labels).to(radiance.device)
    return lights_from_labels(radiance, labels_t, "median_cut", "energy", fallback="area", count=n)


def sample_median_cut(batch: EnvMapBatch, n: int, *, seed: int = 0, params: NoParams = NoParams()) -> list[LightSet]:
    return [median_cut_lights(frame, n) for frame in batch.radiance]


register(
    "median_cut",
    sample_median_cut,
    NoParams,
    rank=3,
    description="median cut: recursive equal-energy cuts of the lat-long map, a light per rectangle",
    reference="Debevec 2006, A median cut algorithm for light probe sampling (paper ref. [6])",
)
