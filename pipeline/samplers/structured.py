"""Structured importance sampling (Agarwal, Ramamoorthi, Belongie & Jensen, "Structured
importance sampling of environment maps", SIGGRAPH 2003, the paper's [2]) — registry
name ``structured``.

1. Hierarchical thresholding: with μ and σ the solid-angle-weighted mean and standard
   deviation of the luminance Y, thresholds t_k = μ + kσ (k = 0 … levels − 2) cut the
   map into ``levels`` intensity levels (level ℓ holds the pixels above ℓ thresholds).
2. Each level is split into connected components (8-connected, joined across the
   longitude seam).
3. Sample counts follow Γ = L^a Δω^b (a = 1, b = 1/4; L the integrated luminance ∫ L dω,
   as the paper defines it for Eq. 5, and Δω the solid angle of the set): first to the
   levels in proportion to each level's Γ, then within a level to its components in proportion to theirs, by largest remainders
   (never more samples than pixels), so the counts sum to exactly N.
4. A component with k samples is stratified by Hochbaum–Shmoys farthest-point k-centre
   on its pixel directions (all components in one batched call,
   :func:`pipeline.numerics.kcenter.kcenter_sets`); each stratum is the set of pixels nearest to
   its centre, and the light sits at the centre. For speed the centres of a large
   component are chosen among its pixels on a sub-grid of stride s (at most
   ``max_candidates`` of them); its strata are still the exact nearest-centre cells of all
   its pixels (a k-d tree query). The k-centre's 2-approximation then holds on the sub-grid,
   and the covering radius grows by at most s pixels.
   Pixels of components that got no sample join the stratum of the nearest sampled pixel
   on the map grid (seam-wrapped), so an unsampled component merges into the strata that
   surround it and every pixel belongs to one stratum.
5. One light per stratum with its integrated RGB power Σ radiance × Δω.

Parameters (:class:`StructuredParams`; deterministic, ``seed`` is ignored):

    ============== ===== ============ ==========================================================
    name           type  default      meaning
    ============== ===== ============ ==========================================================
    levels         int   5            intensity levels (thresholds μ, μ+σ, μ+2σ, μ+3σ)
    a              float 1.0          exponent of L in Γ = L^a Δω^b, as in the original
    b              float 0.25         exponent of Δω in Γ
    max_candidates int   8192         k-centre candidate pixels per component (larger: slower,
                                      closer to the exact k-centre on every pixel)
    ============== ===== ============ ==========================================================
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import torch
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from pipeline.core.envmap import EnvMapBatch, directions, luminance, row_solid_angles
from pipeline.core.errors import EnvstrataError
from pipeline.core.lights import LightSet, lights_from_labels
from pipeline.numerics.kcenter import kcenter_sets

from .base import register

_EIGHT = np.ones((3, 3), dtype=bool)


@dataclass(frozen=True)
class StructuredParams:
    """The parameters of structured importance sampling (the module docstring's table)."""

    levels: int = 5
    a: float = 1.0
    b: float = 0.25
    max_candidates: int = 8192

    def __post_init__(self):
        if isinstance(self.max_candidates, bool) or not isinstance(self.max_candidates, int) or self.max_candidates < 1:
            raise EnvstrataError(f"structured: max_candidates must be a positive integer, got {self.max_candidates!r}")
        if isinstance(self.levels, bool) or not isinstance(self.levels, int) or self.levels < 1:
            raise EnvstrataError(f"structured: levels must be a positive integer, got {self.levels!r}")
        for name in ("a", "b"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not np.isfinite(value) or value < 0:
                raise EnvstrataError(f"structured: exponent {name} must be a finite number >= 0, got {value!r}")


def intensity_levels(lum: torch.Tensor, omega: torch.Tensor, levels: int) -> torch.Tensor:
    """Level (H, W) int64 in [0, levels) of every pixel: how many of μ + kσ it reaches."""
    area = omega.sum()
    mu = (lum * omega).sum() / area
    sigma = torch.sqrt(((lum - mu) ** 2 * omega).sum() / area)
    thresholds = mu + sigma * torch.arange(levels - 1, dtype=torch.float64, device=lum.device)  # ascending
    return torch.searchsorted(thresholds, lum.contiguous(), right=True)  # how many are <= lum


def seam_components(level: np.ndarray) -> np.ndarray:
    """Connected components (H, W) int64 of equal-level pixels, 8-connected and seam-wrapped."""
    h, w = level.shape
    comp = np.zeros((h, w), dtype=np.int64)
    count = 0
    for value in np.unique(level):
        lab, k = ndimage.label(level == value, structure=_EIGHT)
        comp[lab > 0] = lab[lab > 0] + count - 1
        count += k
    # Column W−1 touches column 0 (same row and both diagonals).
    rows = np.arange(h)
    edges = []
    for di in (-1, 0, 1):
        r = rows[(rows + di >= 0) & (rows + di < h)]
        a, b = comp[r, 0], comp[r + di, w - 1]
        same = level[r, 0] == level[r + di, w - 1]
        edges.append((a[same], b[same]))
    a = np.concatenate([e[0] for e in edges])
    b = np.concatenate([e[1] for e in edges])
    graph = coo_matrix((np.ones(len(a)), (a, b)), shape=(count, count))
    _, merged = connected_components(graph, directed=False)
    return merged[comp]


def apportion(weights: np.ndarray, total: int, caps: np.ndarray) -> np.ndarray:
    """Integers ≤ caps summing to ``total``, proportional to ``weights`` by largest remainders."""
    weights = np.asarray(weights, dtype=np.float64)
    caps = np.asarray(caps, dtype=np.int64)
    if total > caps.sum():
        raise EnvstrataError(f"cannot place {total} samples in sets of {int(caps.sum())} pixels in all")
    if weights.sum() <= 0:
        weights = caps.astype(np.float64)
    # Sets whose share exceeds their pixel count are filled; the rest is shared again.
    alloc = np.zeros(len(caps), dtype=np.int64)
    free = np.ones(len(caps), dtype=bool)
    while True:
        remaining = total - int(alloc[~free].sum())
        w = np.where(free, weights, 0.0)
        if w.sum() <= 0:
            w = np.where(free, caps, 0).astype(np.float64)
        quota = remaining * w / w.sum() if w.sum() > 0 else np.zeros_like(w)
        over = free & (quota > caps)
        if not over.any():
            break
        alloc[over] = caps[over]
        free &= ~over
    alloc[free] = np.floor(quota[free]).astype(np.int64)
    left = total - int(alloc.sum())
    room = np.nonzero(free & (alloc < caps))[0]
    # Largest remainder first; ties to the heavier set, then the earlier one.
    order = room[np.lexsort((room, -weights[room], -(quota[room] - alloc[room])))]
    alloc[order[:left]] += 1
    return alloc


def gamma(lum_sum: np.ndarray, area: np.ndarray, a: float, b: float) -> np.ndarray:
    """Γ = L^a Δω^b with L = lum_sum = ∫ L dω, the set's integrated luminance.

    The paper we implement adopts this metric from Agarwal et al. and defines L as the
    region's integrated illumination (its Sec. 3.3, Eq. 5); tmms's strata use the same Γ,
    so both methods balance their samples by one measure.
    """
    return lum_sum**a * area**b


def allocate(
    level: np.ndarray, comp: np.ndarray, energy: np.ndarray, omega: np.ndarray, n: int, a: float, b: float
) -> np.ndarray:
    """Samples per component (K,) int64: to levels ∝ Γ, then to each level's components ∝ Γ."""
    k = int(comp.max()) + 1
    comp_energy = np.bincount(comp.ravel(), energy.ravel(), minlength=k)
    comp_area = np.bincount(comp.ravel(), omega.ravel(), minlength=k)
    comp_pixels = np.bincount(comp.ravel(), minlength=k)
    comp_level = np.zeros(k, dtype=np.int64)
    comp_level[comp.ravel()] = level.ravel()
    values = np.unique(comp_level)
    lv_energy = np.array([comp_energy[comp_level == v].sum() for v in values])
    lv_area = np.array([comp_area[comp_level == v].sum() for v in values])
    lv_pixels = np.array([comp_pixels[comp_level == v].sum() for v in values])
    per_level = apportion(gamma(lv_energy, lv_area, a, b), n, lv_pixels)
    counts = np.zeros(k, dtype=np.int64)
    for v, n_level in zip(values, per_level):
        members = np.nonzero(comp_level == v)[0]
        counts[members] = apportion(
            gamma(comp_energy[members], comp_area[members], a, b), int(n_level), comp_pixels[members]
        )
    return counts


def candidate_mask(comp: np.ndarray, counts: np.ndarray, max_candidates: int) -> tuple[np.ndarray, np.ndarray]:
    """The pixels the k-centre runs on, (H·W,) bool, and which components (K,) use a sub-grid.

    A component of more than ``max_candidates`` pixels offers those on a sub-grid of
    stride s = ⌈√(size / max_candidates)⌉ (rows and columns divisible by s), unless that
    leaves fewer than its k samples; every other component offers all its pixels.
    """
    h, w = comp.shape
    flat = comp.ravel()
    size = np.bincount(flat, minlength=len(counts))
    stride = np.ceil(np.sqrt(size / max_candidates)).astype(np.int64)[flat]
    rows, cols = np.divmod(np.arange(h * w), w)
    on_grid = (rows % stride == 0) & (cols % stride == 0)
    gridded = (size > max_candidates) & (np.bincount(flat, on_grid, minlength=len(counts)) >= counts)
    return on_grid | ~gridded[flat], gridded


def _nearest(points: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """Index of the nearest centre (chordal distance) of every point: (M, 3), (k, 3) float64."""
    if len(points) == 0:
        return np.zeros(0, dtype=np.int64)
    return cKDTree(centres).query(points, workers=-1)[1].astype(np.int64)


def structured_lights(radiance: torch.Tensor, n: int, params: StructuredParams = StructuredParams()) -> LightSet:
    """Structured-importance lights of one (3, H, W) map; ``labels`` maps pixels to strata."""
    levels, a, b, max_candidates = params.levels, params.a, params.b, params.max_candidates
    _, h, w = radiance.shape
    dev = radiance.device
    omega = row_solid_angles(h, w, device=dev)[:, None].expand(h, w)
    lum = luminance(radiance.double())
    level = intensity_levels(lum, omega, levels).cpu().numpy()
    comp = seam_components(level)
    counts = allocate(level, comp, (lum * omega).cpu().numpy(), omega.cpu().numpy(), n, a, b)

    # Every sampled component is one point set of a single batched k-centre; its pixels
    # (or sub-grid candidates) are stored one set after another, in pixel order.
    flat = comp.ravel()
    by_comp = np.argsort(flat, kind="stable")
    bounds = np.concatenate([[0], np.cumsum(np.bincount(flat, minlength=len(counts)))])
    candidate, gridded = candidate_mask(comp, counts, max_candidates)
    sets = np.nonzero(counts)[0]
    cand = by_comp[(candidate & (counts > 0)[flat])[by_comp]]
    sizes = np.bincount(flat[cand], minlength=len(counts))[sets]
    starts = np.concatenate([[0], np.cumsum(sizes)])
    ks = counts[sets]
    first_label = np.concatenate([[0], np.cumsum(ks)])
    dirs = directions(h, w, device=dev, dtype=torch.float64).reshape(-1, 3)
    cand_t = torch.from_numpy(cand).to(dev)
    local, assignment = kcenter_sets(
        dirs[cand_t], torch.from_numpy(starts), torch.from_numpy(ks), weights=omega.reshape(-1)[cand_t]
    )
    centre_pix = cand[np.repeat(starts[:-1], ks) + local.cpu().numpy()]  # (n,) light k's pixel

    labels = np.full(h * w, -1, dtype=np.int64)
    labels[cand] = assignment.cpu().numpy() + np.repeat(first_label[:-1], sizes)
    dirs_np = dirs.cpu().numpy()
    # A sub-grid component's strata are the nearest-centre cells of all its pixels.
    for s in np.nonzero(gridded[sets])[0]:
        pix = by_comp[bounds[sets[s]] : bounds[sets[s] + 1]]
        mine = slice(first_label[s], first_label[s + 1])
        labels[pix] = _nearest(dirs_np[pix], dirs_np[centre_pix[mine]]) + first_label[s]
    labels[centre_pix] = np.arange(n)
    labels = _absorb_unsampled(labels.reshape(h, w)).reshape(-1)
    centre_dirs = dirs[torch.from_numpy(centre_pix).to(dev)]
    return lights_from_labels(
        radiance,
        torch.from_numpy(labels.reshape(h, w)).to(dev),
        "structured",
        count=n,
        directions=centre_dirs,
        params=dataclasses.asdict(params),
    )


def _absorb_unsampled(labels: np.ndarray) -> np.ndarray:
    """Give each pixel of a component that got no sample (label −1) the stratum of the
    nearest sampled pixel on the map grid, so an unsampled component merges into the strata
    that surround it rather than into whichever centre is nearest anywhere on the sphere
    (which, with few centres, can be on the far side). The seam wraps: the grid is padded
    by half its width on each side before the distance transform.
    """
    missing = labels < 0
    if not missing.any():
        return labels
    h, w = labels.shape
    pad = w // 2
    wrapped = np.concatenate([labels[:, -pad:], labels, labels[:, :pad]], axis=1) if pad else labels
    _, (rows, cols) = ndimage.distance_transform_edt(wrapped < 0, return_indices=True)
    nearest = wrapped[rows, cols][:, pad : pad + w] if pad else wrapped[rows, cols]
    return np.where(missing, nearest, labels)


def sample_structured(
    batch: EnvMapBatch, n: int, *, seed: int = 0, params: StructuredParams = StructuredParams()
) -> list[LightSet]:
    return [structured_lights(frame, n, params) for frame in batch.radiance]


register(
    "structured",
    sample_structured,
    StructuredParams,
    rank=4,
    paper_column=0,
    description="structured importance sampling: intensity levels, components by L*dw^(1/4), k-centre strata",
    reference="Agarwal, Ramamoorthi, Belongie & Jensen 2003, Structured importance sampling of environment maps "
    "(paper ref. [2])",
)
