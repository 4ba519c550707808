"""Temporally coherent tmms: carry the previous frame's strata forward, re-stratify only
where the importance balance of Algorithm 1 broke.

The paper samples every frame of a sequence on its own and notes that its sequence
results "still suffer from flickering artifacts" (Section 5, future work). Per-frame tmms
flickers because a change anywhere moves strata everywhere: the tone-mapping statistics,
Γ_a of Algorithm 1 and the merge order of Algorithm 2 are global, so a flame flaring in
one corner redraws strata — and moves lights — over the whole sky. And where the map did
change, re-segmenting from scratch moves the lights of a flame that only flickered in
brightness, which the shadows show.

``tmms_temporal`` carries the strata of frame t−1 into frame t:

1. **Motion.** The map may have turned about +Y by whole pixels (a panning camera, a
   turned probe): the candidate rolls are 0 and the difference of the two frames'
   canonical seams (:func:`samplers.tmms.canonical_shift`, exact for a whole-pixel turn);
   the previous strata are rolled by the latter only when that explains the change, i.e.
   leaves no more than rounding of the frames' difference. A map that moved in any other
   way — a day sky, whose glow turns with the sun's azimuth while the sun climbs, a
   sub-pixel turn — keeps its strata where they are: a partition that stays put in the
   world changes the render only as smoothly as the map does, where a roll moves every
   light, and so the pattern of every light's error over the object, by a pixel or more.
2. **Balance.** With frame t's radiance, a carried stratum is released when Algorithm 1
   would split it now, with a margin: Γ_k > h · α Γ_a (hysteresis h = 1.5) and
   ⌊Γ_k / Γ_a⌋ ≥ 2 parts possible (Eq. 6–8; tmms's own output passes this test, so a
   static map releases nothing). A flame that brightens in place keeps its strata and
   its lights, and only their power follows; a light source that moved into a dim stratum
   makes it unbalanced and gets it re-split.
3. **Re-stratify the released strata only.** The released strata go through Algorithm 1
   and split-to-count with the carried strata frozen (:mod:`pipeline.numerics.strata`,
   ``frozen=``); Algorithm 2 then merges over the whole map down to exactly N, so lights
   move from where importance fell (the least important strata merge first) to where it
   rose. ``resegment=True`` starts the released area from frame t's mean-shift segments
   instead of the released strata themselves; by default Algorithm 1's k-centre alone
   splits them (README, "Sequences without flicker", says why).
   N may differ from the previous frame's (``sequence --target-error`` picks N per frame):
   with fewer lights Algorithm 2's merges over the whole map take the count down; with more
   than the previous N₀, the N − N₀ carried strata of largest Γ (those split-to-count would
   split first) are released too. Either way the other strata stay as they were (a stratum
   carried unchanged keeps its index where that index is below the new N).
4. **Lights.** One light per stratum with power Σ radiance × Δω of frame t, so power is
   conserved per frame as in tmms, at the stratum's luminance-weighted mean direction
   (``placement="energy"``, tmms's default too): a carried stratum's light then follows a
   source that moves inside it, where a geometric centre would stay put while the power
   slides across. (With ``placement="centre"`` the carried lights keep their directions
   exactly.) A stratum carried unchanged keeps its light index:
   light k of one frame is light k of the next.

After the first frame there is no tone mapping or mean-shift at all (unless
``resegment``), and when nothing is released no strata work either. The first frame of a
sequence (``previous=None``) is sampled by tmms. The state is exactly (radiance of t−1,
its LightSet), so a resumed run that reloads frame t−1 and its lights reproduces an
uninterrupted one.

Parameters (:class:`TmmsTemporalParams`): every tmms parameter
(:class:`pipeline.samplers.tmms.TmmsParams`, the same defaults), and

    ============== ===== ============ ==========================================================
    name           type  default      meaning
    ============== ===== ============ ==========================================================
    hysteresis     float 1.5          a carried stratum is released when Γ_k > hysteresis · α Γ_a
                                      (≥ 1)
    resegment      bool  False        released strata start from frame t's mean-shift segments
                                      (True) or are split by Algorithm 1's k-centre alone
    ============== ===== ============ ==========================================================
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import torch

from pipeline.core.envmap import EnvMapBatch, degrees_for_roll, luminance, rotation_matrix_y
from pipeline.core.errors import EnvstrataError
from pipeline.core.lights import LightSet
from pipeline.numerics import strata

from .base import register
from .tmms import TmmsParams, canonical_shift, lights_at_seam, sample_tmms, segment_in_place, stratify

METHOD = "tmms_temporal"
#: Release a carried stratum at 1.5× Algorithm 1's split threshold, not at it: a stratum
#: whose importance hovers near the threshold then does not flip between frames.
DEFAULT_HYSTERESIS = 1.5
#: A turn is followed only when rolling leaves at most this share of the frames' difference
#: (a map turned by whole pixels, up to rounding). A map that changed in other ways keeps its
#: strata where they are: a day sky's glow turns with the sun's azimuth, and following that
#: turn would move every stratum, and so every light's error, by a pixel or more each frame,
#: where a partition that stays put changes the render only as smoothly as the map.
TURN_RESIDUAL = 1e-6


@dataclass(frozen=True)
class TmmsTemporalParams(TmmsParams):
    """tmms's parameters and the two of the temporal scheme (the module docstring's table)."""

    METHOD: ClassVar[str] = METHOD

    hysteresis: float = DEFAULT_HYSTERESIS
    resegment: bool = False

    def __post_init__(self):
        super().__post_init__()
        h = self.hysteresis
        if isinstance(h, bool) or not isinstance(h, (int, float)) or not h >= 1:
            raise EnvstrataError(f"{METHOD} parameter hysteresis must be a number >= 1, got {h!r}")


def sample_tmms_temporal(
    batch: EnvMapBatch,
    n: int,
    *,
    seed: int = 0,
    params: TmmsTemporalParams = TmmsTemporalParams(),
    previous: tuple[torch.Tensor, LightSet] | None = None,
) -> list[LightSet]:
    """Exactly ``n`` lights per frame; the frames of ``batch`` are consecutive, ``previous``
    is (radiance, LightSet) of the frame before the batch, or None."""
    results = []
    for frame in batch.radiance:
        if previous is None:
            lights = sample_tmms(EnvMapBatch(frame[None], names=["frame"]), n, params=params)[0]
            lights.timing_s.update(kept=0.0, shift_px=0.0)
        else:
            lights = follow(frame, previous, n, params)
        lights.method = METHOD
        lights.params = {**lights.params, "hysteresis": float(params.hysteresis), "resegment": params.resegment}
        results.append(lights)
        previous = (frame, lights)
    return results


def follow(
    frame: torch.Tensor, previous: tuple[torch.Tensor, LightSet], n: int, params: TmmsTemporalParams
) -> LightSet:
    """Frame t's lights from frame t−1's strata: steps 1–4 of the module docstring."""
    clock = time.perf_counter
    t0 = clock()
    before, before_lights = previous
    if before_lights.labels is None:
        raise EnvstrataError(f"{METHOD}: the previous frame's lights carry no strata")
    w = frame.shape[-1]
    content_seam = canonical_shift(frame)  # also the motion estimate's, whatever canonical_seam says
    shift = turn(frame, before, content_seam)
    seam = content_seam if params.canonical_seam else 0
    old = np.roll(before_lights.labels.cpu().numpy().astype(np.int64), shift, axis=1)
    pix = strata.PixelData.from_radiance(frame)
    regions = strata.Regions(old, pix)
    released = unbalanced(regions, params.a, params.b, float(params.hysteresis) * params.alpha)
    if n > before_lights.n:  # more lights: free the strata that split-to-count would split first
        gamma = regions.gamma(params.a, params.b)
        order = np.lexsort((np.arange(len(gamma)), -gamma))
        released[order[: n - before_lights.n]] = True
        # A small map may hold too few free pixels for n strata beside the kept ones: free more, in the same order.
        for k in order[n - before_lights.n :]:
            if int((~released).sum()) + int(released[old].sum()) >= n:
                break
            released[k] = True
    frozen = ~released[old]
    timing = {"carry": clock() - t0, "tonemap": 0.0, "meanshift": 0.0, "prune": 0.0, "split": 0.0, "merge": 0.0}
    if frozen.all() and n == before_lights.n:
        labels, unchanged = old, np.ones(n, bool)
    else:
        if params.resegment:
            segments, seg_timing = segment_in_place(frame, params, seam)
            timing.update(seg_timing)
            # Kept strata keep their pixels (offset past the segment labels); released pixels
            # take frame t's segments, cut along the released area's border by build_strata.
            seeded = np.where(frozen, old + int(segments.max()) + 1, segments)
        else:
            seeded = old
        labels, unchanged = keep_numbering(
            stratify(seeded, pix, n, params, frame, timing, frozen=frozen, merge_frozen=True), old
        )
    t1 = clock()
    lights = lights_at_seam(
        torch.roll(frame, -seam, dims=-1), np.roll(labels, -seam, axis=1), seam, METHOD, params.placement
    )
    # With centre placement a stratum carried unchanged has the same direction as before
    # (turned with the map): take it from frame t−1 rather than recompute it, so that
    # neither rounding nor the closest-pixel tie-break of a non-convex stratum moves it.
    carried = torch.from_numpy(unchanged).to(lights.directions.device)
    if params.placement == "centre" and carried.any():
        directions = before_lights.directions.to(lights.directions.device)
        if shift:
            directions = directions @ rotation_matrix_y(degrees_for_roll(shift, w), device=directions.device).T
        lights.directions[carried] = directions[carried]
    timing["lights"] = clock() - t1
    lights.params = params.record()
    lights.timing_s = {**timing, "kept": float(unchanged[labels].mean()), "shift_px": float(shift)}
    return lights


def unbalanced(regions: strata.Regions, a: float, b: float, alpha: float) -> np.ndarray:
    """Strata that Algorithm 1 would split on this frame: Γ_k > α Γ_a with at least two parts."""
    gamma = regions.gamma(a, b)
    mean = gamma.mean()
    if mean <= 0:
        return np.zeros(regions.count, bool)
    return (gamma > alpha * mean) & (np.minimum(np.floor(gamma / mean), regions.size) >= 2)


def strata_unchanged(labels: np.ndarray, old: np.ndarray) -> np.ndarray:
    """(count,) bool: which new strata have exactly the pixels of one old stratum."""
    flat, before = labels.reshape(-1), old.reshape(-1)
    count, old_count = int(flat.max()) + 1, int(before.max()) + 1
    pairs = np.unique(flat * old_count + before, return_counts=True)[0]
    pieces_new = np.bincount(pairs // old_count, minlength=count)  # old strata each new one touches
    pieces_old = np.bincount(pairs % old_count, minlength=old_count)  # new strata each old one touches
    first_old = np.zeros(count, np.int64)
    first_old[flat] = before  # the old label of some pixel of each new stratum (all alike where it matters)
    return (pieces_new == 1) & (pieces_old[first_old] == 1)


def keep_numbering(labels: np.ndarray, old: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Renumber strata so that one with exactly the pixels of an old stratum keeps that
    stratum's light index, and the others take the indices left over (in order of their
    first pixel): light k of one frame is light k of the next wherever the strata held.
    Returns the new labels and, per new index, whether that stratum was carried unchanged."""
    flat, before = labels.reshape(-1), old.reshape(-1)
    count = int(flat.max()) + 1
    first = np.full(count, flat.size, np.int64)
    np.minimum.at(first, flat, np.arange(flat.size, dtype=np.int64))
    same = strata_unchanged(labels, old)
    same[same] = before[first[same]] < count  # with fewer strata than before, an old index may be gone
    index = np.full(count, -1, np.int64)
    index[same] = before[first[same]]
    free = np.setdiff1d(np.arange(count), index[same])
    fresh = np.nonzero(~same)[0]
    index[fresh[np.argsort(first[fresh], kind="stable")]] = free
    carried = np.zeros(count, bool)
    carried[index[same]] = True
    return index[flat].reshape(labels.shape), carried


def turn(frame: torch.Tensor, before: torch.Tensor, seam: int) -> int:
    """The whole-pixel roll about +Y that best maps ``before`` onto ``frame``: 0, or the
    difference of their canonical seams (``seam``: the frame's) when that leaves at most
    :data:`TURN_RESIDUAL` of the difference of log luminance (log, so that a bright source
    that flickered cannot outvote the whole sky)."""
    turned = (seam - canonical_shift(before)) % frame.shape[-1]
    if not turned:
        return 0
    now, then = log_luminance(frame), log_luminance(before)
    still = float((now - then).abs().sum())
    rolled = float((now - torch.roll(then, turned, dims=-1)).abs().sum())
    return turned if rolled <= TURN_RESIDUAL * still else 0


def log_luminance(radiance: torch.Tensor) -> torch.Tensor:
    """log(Y + 1e-3·mean Y), float64, (H, W): a contrast measure that no pixel dominates."""
    y = luminance(radiance.double())
    return torch.log(y.clamp_min(0.0) + 1e-3 * float(y.mean()) + 1e-30)


register(
    METHOD,
    sample_tmms_temporal,
    TmmsTemporalParams,
    rank=2,
    temporal=True,
    description="tmms that keeps the previous frame's strata where the map has not changed (sequences)",
    reference="this project, after Feng et al., IEEE TVCG 2016 (their future work: temporal coherence)",
)
