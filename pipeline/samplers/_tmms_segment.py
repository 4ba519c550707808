"""Steps 1–2 of tmms (tone map and mean-shift segments, cached per frame content) and the
content-defined seam they are computed at (:mod:`pipeline.samplers.tmms`)."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import torch

from pipeline.core.envmap import content_hash
from pipeline.core.kept import Kept
from pipeline.core.tonemap import tone_map
from pipeline.numerics import meanshift

if TYPE_CHECKING:
    from .tmms import TmmsParams


@dataclass(frozen=True)
class Segmentation:
    """What steps 1–2 depend on, in the types they use: with the frame's content hash, the
    key of the segmentation cache."""

    h_s: float
    h_r: float
    truncation: float
    tolerance: float
    max_iter: int
    grid: int
    tonemap: bool
    rho: float
    canonical_seam: bool
    fusion: str
    meanshift: bool = True


#: The segmentations of the last frames (a frame seen again, e.g. by the target search, is not re-segmented).
_segment_cache: "Kept[np.ndarray]" = Kept(16)


def clear_cache() -> None:
    """Forget every cached segmentation."""
    _segment_cache.clear()


def canonical_shift(radiance: torch.Tensor) -> int:
    """Column s such that rolling the (3, H, W) map by −s puts it in its canonical position.

    The key of a column is the float64 sum of its radiance values, computed over a
    contiguous copy so the same column always sums to the same bits. s starts the
    lexicographically largest rotation of the key sequence; a periodic map has several
    such starts, which all give the same rolled map, and the lowest is taken.
    """
    # the (W, 3·H) columns transposed in float32, then widened: the same float64 array as
    # widening first, for a quarter of the copying
    cols = radiance.detach().cpu().permute(2, 0, 1).contiguous().double().numpy().reshape(radiance.shape[-1], -1)
    keys = cols.sum(axis=1)
    w = len(keys)
    candidates = np.arange(w)
    for offset in range(w):
        values = keys[(candidates + offset) % w]
        candidates = candidates[values == values.max()]
        if len(candidates) == 1:
            break
    return int(candidates[0])


def segment(canon: torch.Tensor, params: TmmsParams) -> tuple[list[np.ndarray], dict]:
    """Steps 1–2 for a (B, 3, H, W) batch of canonically rolled frames: mean-shift segments
    per frame (cached), and the seconds per frame of "tonemap" and "meanshift" (0 when cached)."""
    seg = params.segmentation()
    keys = [(content_hash(f), seg) for f in canon]
    # Read what is kept first: the frames computed below may push it out.
    cached = {i: v for i, k in enumerate(keys) if params.cache and (v := _segment_cache.peek(k)) is not None}
    todo = [i for i in range(len(keys)) if i not in cached]
    timing = {"tonemap": 0.0, "meanshift": 0.0}
    fresh: dict[int, np.ndarray] = {}
    if todo:
        clock = time.perf_counter
        t0 = clock()
        if not seg.meanshift:  # the ablation: one segment, no tone mapping needed
            feats = None
        elif params.tonemap:
            feats = tone_map(canon[todo], rho=params.rho)
        else:
            feats = canon[todo]
        t1 = clock()
        if feats is None:
            labels = torch.zeros((len(todo), *canon.shape[-2:]), dtype=torch.int64)
        else:
            labels, _ = meanshift.mean_shift_segments(
                feats,
                h_s=seg.h_s,
                h_r=seg.h_r,
                truncation=seg.truncation,
                tolerance=seg.tolerance,
                max_iter=seg.max_iter,
                grid=seg.grid,
                fusion=params.fusion,
            )
        t2 = clock()
        timing = {"tonemap": (t1 - t0) / len(todo), "meanshift": (t2 - t1) / len(todo)}
        for slot, i in enumerate(todo):
            fresh[i] = labels[slot].cpu().numpy()
            if params.cache:
                _segment_cache.put(keys[i], fresh[i])
    segments = [fresh[i] if i in fresh else cached[i] for i in range(len(keys))]
    return segments, {i: (timing if i in fresh else {"tonemap": 0.0, "meanshift": 0.0}) for i in range(len(keys))}


def segment_in_place(frame: torch.Tensor, params: TmmsParams, shift: int | None = None) -> tuple[np.ndarray, dict]:
    """Mean-shift segments of one (3, H, W) frame in its own column order (computed at the
    canonical seam ``shift`` — found here when None — then rolled back), and the timings."""
    if shift is None:
        shift = canonical_shift(frame) if params.canonical_seam else 0
    segments, timing = segment(torch.roll(frame, -shift, dims=-1)[None], params)
    return np.roll(segments[0], shift, axis=1), timing[0]
