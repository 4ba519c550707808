"""Steps 3–4 of tmms on one frame at its canonical seam: the strata stage by stage, and one
light per stratum turned back to the frame's own orientation (:mod:`pipeline.samplers.tmms`)."""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import torch

from pipeline.core.envmap import degrees_for_roll, rotation_matrix_y
from pipeline.core.light_placement import PixelTerms
from pipeline.core.lights import LightSet, lights_from_labels
from pipeline.core.tonemap import tone_map
from pipeline.numerics import strata

if TYPE_CHECKING:
    from .tmms import TmmsParams


@dataclass
class StageStats:
    """How one frame's strata were made: the region count after each stage of step 3, and
    each stage's seconds (``lights.stats`` of every tmms / tmms_paper LightSet).

    ``segments``: 4-connected mean-shift segments (each segment's pieces apart);
    ``pruned``: regions after pruning (ζ); ``split``: after Algorithm 1; ``extra_split``:
    regions the split to at least N added (not in the paper; 0 when Algorithm 1 left ≥ N);
    ``merged``: merges Algorithm 2 made; ``strata``: the strata (lights) left.
    ``seconds``: "tonemap", "meanshift" (0 when the segmentation was cached), "prune",
    "split", "extra_split", "merge", "lights".
    """

    segments: int
    pruned: int
    split: int
    extra_split: int
    merged: int
    strata: int
    seconds: dict[str, float] = dataclasses.field(default_factory=dict)

    @property
    def merged_to_n(self) -> bool:
        """True when the paper's order held: no extra split, Algorithm 2 merged down to the count."""
        return self.extra_split == 0 and self.merged > 0

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


def stratify(
    segments: np.ndarray,
    pix: strata.PixelData,
    n: int,
    params: TmmsParams,
    frame: torch.Tensor,
    timing: dict,
    stats: list | None = None,
    frozen: np.ndarray | None = None,
    merge_frozen: bool = False,
) -> np.ndarray:
    """Step 3, stage by stage, with ``params``' pruning, Eq. 5 and Alg. 1 settings and stage
    switches: split disconnected segments, prune, Algorithm 1, split to at least ``n``,
    Algorithm 2 (:mod:`pipeline.numerics.strata`; with every stage on, the same calls as
    :func:`strata.build_strata`). ``timing`` receives each stage's seconds; ``stats``, when
    given, gets one :class:`StageStats` appended (its ``seconds`` that of ``timing``).
    ``frozen`` / ``merge_frozen``: as :func:`strata.build_strata` (the temporal sampler)."""
    clock, p = time.perf_counter, params
    count = lambda lab: int(lab.max()) + 1  # noqa: E731 (labels are compact 0..R−1)
    t0 = clock()
    labels = strata.split_disconnected(segments)
    pieces = count(labels)
    labels = strata.prune(labels, pix, p.zeta, frozen=frozen, colour=prune_features(frame, p))
    pruned = count(labels)
    t1 = clock()
    if p.split:
        labels = strata.adaptive_split(labels, pix, p.a, p.b, p.alpha, p.epsilon, frozen=frozen)
    after_split = count(labels)
    t2 = clock()
    if p.extra_split:
        labels = strata.split_to_count(labels, pix, n, p.a, p.b, frozen=frozen)
    before_merge = count(labels)
    t3 = clock()
    if p.merge and before_merge >= n:  # fewer only with extra_split off: nothing to merge
        labels = strata.adaptive_merge(labels, pix, n, p.a, p.b, frozen=None if merge_frozen else frozen)
    t4 = clock()
    timing.update(prune=t1 - t0, split=t2 - t1, extra_split=t3 - t2, merge=t4 - t3)
    if stats is not None:
        stats.append(
            StageStats(
                pieces,
                pruned,
                after_split,
                before_merge - after_split,
                before_merge - count(labels),
                count(labels),
                timing,
            )
        )
    return labels


def lights_at_seam(
    canon: torch.Tensor,
    labels: np.ndarray,
    shift: int,
    method: str,
    placement: str = "centre",
    terms: PixelTerms | None = None,
) -> LightSet:
    """One light per stratum of a frame rolled to its canonical seam (``canon``, with its
    ``labels``), returned in the frame's own orientation (rolled back by ``shift``).
    Computing at the canonical seam makes every tie-break of :func:`lights_from_labels`
    content-defined, so a whole-pixel turn of the map turns the lights exactly."""
    lab = torch.from_numpy(np.ascontiguousarray(labels, dtype=np.int32)).to(canon.device)
    lights = lights_from_labels(canon, lab, method=method, placement=placement, terms=terms)
    if not shift:
        return lights
    h, w = canon.shape[-2:]
    rot = rotation_matrix_y(degrees_for_roll(shift, w), device=canon.device)
    return LightSet(
        lights.directions @ rot.T,
        lights.power,
        torch.roll(lights.labels, shift, dims=-1),
        method=method,
        width=w,
        height=h,
        sharpness=lights.sharpness,  # a turn of the map leaves every spread as it is
    )


def pixel_data(terms: PixelTerms) -> strata.PixelData:
    """The strata's per-pixel inputs (:class:`strata.PixelData`, CPU numpy) from the placement's
    terms of the same map: the same values as ``PixelData.from_radiance`` (luminance × Δω, Δω,
    pixel directions), the luminance and the direction grid made once for both."""
    cpu = lambda t: t.detach().cpu().numpy()  # noqa: E731 (shares the terms' memory on the CPU; read only)
    return strata.PixelData(cpu(terms.energy), cpu(terms.omega), cpu(terms.dirs), terms.height, terms.width)


def prune_features(frame: torch.Tensor, params: TmmsParams) -> np.ndarray | None:
    """Per-pixel (H·W, 3) colours for colour-aware pruning (the clustering's own features:
    tone-mapped, or raw with ``tonemap=False``), or None for the boundary rule."""
    if params.prune != "colour":
        return None
    feats = tone_map(frame, rho=params.rho) if params.tonemap else frame
    return feats.detach().double().cpu().numpy().reshape(3, -1).T.copy()
