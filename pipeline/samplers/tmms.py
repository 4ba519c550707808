"""The paper's sampler: tone-mapped mean-shift + prune + adaptive split and merge ("tmms").

Feng et al., "Tone-Mapped Mean-shift Based Environment Map Sampling", IEEE TVCG 2016,
Section 3. Per frame:

1. tone map (Eq. 4, :mod:`pipeline.core.tonemap`) — skipped with ``tonemap=False``, the
   classical clustering of Section 3.1 on raw radiance;
2. mean-shift segmentation (Eq. 2–3, :mod:`pipeline.numerics.meanshift`), all frames of the
   batch in one kernel launch;
3. pruning, adaptive split (Alg. 1), split to at least N, adaptive merge (Alg. 2) to
   exactly N strata (:mod:`pipeline.numerics.strata`). The split to at least N
   (:func:`pipeline.numerics.strata.split_to_count`: bisect the region of largest Γ while
   there are fewer than N) is NOT in the paper: the paper over-segments, so Algorithm 1
   leaves more regions than N and Algorithm 2 merges them down. At tmms's tuned h_r = 0.2
   the mean-shift gives few segments and this extra split makes most strata on most maps;
   ``tmms_paper`` (:mod:`pipeline.samplers.tmms_paper`) is the pipeline as the paper
   states it, where Algorithm 2 does;
4. one light per stratum (:func:`pipeline.core.lights.lights_from_labels`).

Every LightSet records how its strata were made (:class:`StageStats` in ``lights.stats``):
the region count after each stage of step 3 and each stage's seconds (also in
``timing_s``). The switches ``meanshift``, ``split``, ``extra_split`` and ``merge`` turn a
stage off, for ablations and for the tests that each stage matters.

Seam independence: before step 2 each frame is rolled so that its seam sits at a
content-defined column (the start of the lexicographically largest rotation of the
per-column radiance sums, which are bit-identical under a roll). Every tie-break after
that depends on content only, so rolling the input by whole pixels rolls the labels and
rotates the lights exactly; the result is rolled / rotated back to the input's frame.
``canonical_seam=False`` turns this off (the algorithms are seam-aware either way; only
float tie-breaks and the mean-shift block grid then depend on the seam position).

The segmentation of steps 1–2 is cached per frame, keyed by a hash of the frame's
radiance and the parameters steps 1–2 depend on (:class:`Segmentation`), so a sweep over N
reruns only steps 3–4.

Placement: the paper collapses a stratum "to a directional light source located at the
center, by integrating pixel intensities". That sentence allows the geometric centre
("centre": the solid-angle-weighted mean direction, moved into the stratum when it falls
outside) and the intensity-weighted one ("energy", the default: the luminance × Δω
weighted mean direction, which makes a diffuse surface's irradiance from the stratum
exact to first order); README, "The paper's sampler, measured", compares them.

The code, a module per job: :mod:`~pipeline.samplers._tmms_segment` (steps 1–2, their cache and its key
:class:`Segmentation`, the canonical seam), :mod:`~pipeline.samplers._tmms_strata` (steps 3–4 of
one frame, :class:`StageStats`); this module has the parameters, samples a batch, keeps the
:class:`MergeLadder` and registers the method, and every name above can be imported from it.

Parameters (:class:`TmmsParams`; ``seed`` is not used, the method is deterministic):

    ============== ===== ============ ==========================================================
    name           type  default      meaning
    ============== ===== ============ ==========================================================
    h_s            float 1.5          mean-shift spatial bandwidth σ, pixels
    h_r            float 0.2          mean-shift range bandwidth σ (tone-mapped units, or radiance
                                      units with ``tonemap=False``)
    truncation     float 3.0          mean-shift kernel cut-off, in bandwidths
    tolerance      float 0.1          mean-shift convergence, shift in bandwidth units
    max_iter       int   20           mean-shift iterations at most
    grid           int   2            mean-shift block grid (1: every pixel clustered)
    tonemap        bool  True         cluster the tone-mapped map (Eq. 4); False: raw radiance
    rho            float -2.0         tone-map exposure ρ of Eq. 4
    a              float 1.0          exponent of L in Γ = L^a Δω^b (Eq. 5)
    b              float 0.25         exponent of Δω in Eq. 5
    zeta           float 0.0004       pruning: fragments below ζ sr join a neighbour
    alpha          float 2.0          Alg. 1 splits strata with Γ > α Γ_a
    epsilon        float 0.01         Alg. 1 stops when Γ_a changes by less (relative)
    canonical_seam bool  True         work at the content-defined seam (above)
    fusion         str   "chain"      mean-shift mode fusion, "chain" or "bounded"
                                      (:mod:`pipeline.numerics.meanshift`)
    cache          bool  True         reuse a frame's cached segmentation
    placement      str   "energy"     light direction, "energy" or "centre" (above)
    prune          str   "boundary"   a fragment joins the neighbour of longest shared boundary
                                      ("boundary") or of closest mean colour ("colour")
    meanshift      bool  True         segment by mean-shift; False: the whole map is one segment
    split          bool  True         run Algorithm 1; False: skip it
    extra_split    bool  True         split to at least N where fewer regions are left (not in
                                      the paper); False: skip it (then fewer than N lights may come)
    merge          bool  True         run Algorithm 2; False: skip it (the light count is then
                                      the regions the earlier stages left, not N)
    ============== ===== ============ ==========================================================
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import torch

from pipeline.core.envmap import EnvMapBatch
from pipeline.core.errors import EnvstrataError
from pipeline.core.light_placement import PixelTerms
from pipeline.core.lights import LightSet
from pipeline.numerics import meanshift, strata

from ._tmms_segment import Segmentation, canonical_shift, clear_cache, segment, segment_in_place
from ._tmms_strata import StageStats, lights_at_seam, pixel_data, prune_features, stratify
from .base import register

__all__ = [
    "PRUNE_RULES",
    "MergeLadder",
    "Segmentation",
    "StageStats",
    "TmmsParams",
    "canonical_shift",
    "clear_cache",
    "lights_at_seam",
    "pixel_data",
    "prune_features",
    "sample_tmms",
    "segment",
    "segment_in_place",
    "stratify",
]


#: Pruning rules: merge a fragment into the neighbour with the longest shared boundary (the
#: paper's "merge them into their nearby regions"), or into the one of closest mean colour.
PRUNE_RULES = ("boundary", "colour")


def _check_number(name: str, value, positive: bool = True) -> float:
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, float))
        or not np.isfinite(value)
        or (positive and value <= 0)
    ):
        raise EnvstrataError(f"tmms parameter {name} must be a {'positive ' if positive else ''}number, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class TmmsParams:
    """The parameters of tmms (the table of the module docstring), checked on construction."""

    #: The method named in error messages.
    METHOD: ClassVar[str] = "tmms"

    h_s: float = meanshift.DEFAULT_H_S
    h_r: float = meanshift.DEFAULT_H_R
    truncation: float = meanshift.DEFAULT_TRUNCATION
    tolerance: float = meanshift.DEFAULT_TOLERANCE
    max_iter: int = meanshift.DEFAULT_MAX_ITER
    grid: int = meanshift.DEFAULT_GRID
    tonemap: bool = True
    rho: float = -2.0
    a: float = strata.DEFAULT_A
    b: float = strata.DEFAULT_B
    zeta: float = strata.DEFAULT_ZETA
    alpha: float = strata.DEFAULT_ALPHA
    epsilon: float = strata.DEFAULT_EPSILON
    canonical_seam: bool = True
    fusion: str = meanshift.DEFAULT_FUSION
    cache: bool = True
    placement: str = "energy"
    prune: str = "boundary"
    meanshift: bool = True
    split: bool = True
    extra_split: bool = True
    merge: bool = True

    def __post_init__(self):
        for name in ("h_s", "h_r", "truncation", "tolerance", "a", "alpha", "epsilon"):
            _check_number(name, getattr(self, name))
        for name in ("b", "zeta", "rho"):
            _check_number(name, getattr(self, name), positive=False)
        if self.placement not in ("centre", "energy"):
            raise EnvstrataError(
                f"{self.METHOD} parameter placement must be 'centre' or 'energy', got {self.placement!r}"
            )
        if self.fusion not in meanshift.FUSION_RULES:
            raise EnvstrataError(
                f"{self.METHOD} parameter fusion must be one of {', '.join(meanshift.FUSION_RULES)}, "
                f"got {self.fusion!r}"
            )
        if self.prune not in PRUNE_RULES:
            raise EnvstrataError(
                f"{self.METHOD} parameter prune must be one of {', '.join(PRUNE_RULES)}, got {self.prune!r}"
            )

    def segmentation(self) -> Segmentation:
        """The parameters of steps 1–2 (the segmentation cache's key)."""
        return Segmentation(
            float(self.h_s),
            float(self.h_r),
            float(self.truncation),
            float(self.tolerance),
            int(self.max_iter),
            int(self.grid),
            bool(self.tonemap),
            float(self.rho),
            bool(self.canonical_seam),
            str(self.fusion),
            bool(self.meanshift),
        )

    def record(self) -> dict:
        """The parameters a LightSet records: tmms's, as given, without ``cache``."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(TmmsParams) if f.name != "cache"}


def sample_tmms(batch: EnvMapBatch, n: int, *, seed: int = 0, params: TmmsParams = TmmsParams()) -> list[LightSet]:
    """Exactly ``n`` lights per frame of ``batch`` (steps 1–4 of the module docstring)."""
    clock = time.perf_counter
    frames = batch.radiance
    shifts = [canonical_shift(f) if params.canonical_seam else 0 for f in frames]
    canon = torch.stack([torch.roll(f, -s, dims=-1) for f, s in zip(frames, shifts)])
    segments, timings = segment(canon, params)
    results = []
    for i, frame in enumerate(canon):
        timing = dict(timings[i])
        terms = PixelTerms(frame)
        pix = pixel_data(terms)
        stats: list[StageStats] = []
        labels = stratify(segments[i], pix, n, params, frame, timing, stats)
        t0 = clock()
        lights = lights_at_seam(frame, labels, shifts[i], params.METHOD, params.placement, terms)
        timing["lights"] = clock() - t0
        lights.params = params.record()
        lights.timing_s = timing
        lights.stats = stats[0]
        results.append(lights)
    return results


class MergeLadder:
    """tmms's lights of one frame for any N, its N-independent work done once.

    Steps 1–2, pruning and Algorithm 1 do not depend on N; they give R strata. Algorithm 2 is
    greedy, so the merges that leave N < R strata are the first R − N of one merge order run
    down to a single stratum (:func:`strata.apply_merges`); split-to-count's splits for N > R
    do not depend on N either, so they are made once, as far as the largest N asked
    (:class:`strata.SplitLadder`). :meth:`lights` then costs a relabelling, the few merges of
    a split that overshot N, and step 4; each result is bit-identical to :func:`sample_tmms`
    at that N. ``frame``: (3, H, W), as tmms gets it.
    """

    def __init__(self, frame: torch.Tensor, params: TmmsParams = TmmsParams()):
        self.params = params
        self.shift = canonical_shift(frame) if params.canonical_seam else 0
        self.canon = torch.roll(frame, -self.shift, dims=-1)
        segments, timings = segment(self.canon[None], params)
        self.segments = segments[0]
        self.timing = dict(timings[0])
        self.terms = PixelTerms(self.canon)  # the placement's per-pixel terms, shared by every N
        self.pix = pixel_data(self.terms)
        p = params
        # a stage switched off: every N is stratified afresh (:func:`stratify`)
        self.staged = not (p.split and p.extra_split and p.merge)
        if self.staged:
            return
        clock = time.perf_counter
        t0 = clock()
        labels = strata.split_disconnected(self.segments)
        self.pieces = int(labels.max()) + 1
        labels = strata.prune(labels, self.pix, p.zeta, colour=prune_features(self.canon, p))
        self.pruned = int(labels.max()) + 1
        t1 = clock()
        self.base = strata.adaptive_split(labels, self.pix, p.a, p.b, p.alpha, p.epsilon)
        self.timing.update(prune=t1 - t0, split=clock() - t1)
        self.count = int(self.base.max()) + 1
        reg = strata.Regions(self.base, self.pix)
        u, v, _ = strata.region_adjacency(self.base)
        self.order = strata.merge_order(reg.lum, reg.omega, (u, v), 1, p.a, p.b)
        self.splits: strata.SplitLadder | None = None  # split-to-count's splits, made as larger N ask

    def lights(self, n: int) -> LightSet:
        """Exactly ``n`` lights, as :func:`sample_tmms` gives them for this frame."""
        p, clock = self.params, time.perf_counter
        timing = dict(self.timing)
        if self.staged:
            stats: list[StageStats] = []
            labels = stratify(self.segments, self.pix, n, p, self.canon, timing, stats)
            t1 = clock()
        else:
            t0 = clock()
            if self.count - len(self.order) <= n <= self.count:
                labels = strata.apply_merges(self.base, self.order[: self.count - n], self.count)
                extra = 0
            else:  # more strata than Algorithm 1 made (or a merge order cut short: let Algorithm 2 say why)
                if self.splits is None:
                    self.splits = strata.SplitLadder(self.base, self.pix, p.a, p.b)
                more = self.splits.labels(n)
                extra = int(more.max()) + 1 - self.count
                labels = strata.adaptive_merge(more, self.pix, n, p.a, p.b)
            t1 = clock()
            timing.update(extra_split=0.0, merge=t1 - t0)
            strata_left = int(labels.max()) + 1
            merged = self.count + extra - strata_left
            stats = [StageStats(self.pieces, self.pruned, self.count, extra, merged, strata_left, timing)]
        lights = lights_at_seam(self.canon, labels, self.shift, p.METHOD, p.placement, self.terms)
        timing["lights"] = clock() - t1
        lights.params = p.record()
        lights.timing_s = timing
        lights.stats = stats[0]
        return lights


register(
    "tmms",
    sample_tmms,
    TmmsParams,
    rank=1,
    paper_column=5,
    description="tone-mapped mean-shift segmentation + adaptive split and merge (the paper's method)",
    reference="Feng et al., Tone-Mapped Mean-shift Based Environment Map Sampling, IEEE TVCG 2016",
)
