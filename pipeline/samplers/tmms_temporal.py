"""Temporally coherent tmms (work in progress: for now every frame is sampled by tmms)."""

from __future__ import annotations

from ..envmap import EnvMapBatch
from ..lights import LightSet
from . import register
from .tmms import sample_tmms


@register(
    "tmms_temporal",
    "tmms with strata kept across the frames of a sequence where the map has not changed",
    "this project; builds on Feng et al., IEEE TVCG 2016",
    temporal=True,
)
def sample_tmms_temporal(batch: EnvMapBatch, n: int, seed: int = 0, *, previous=None, **params) -> list[LightSet]:
    lights = sample_tmms(batch, n, seed, **params)
    for ls in lights:
        ls.method = "tmms_temporal"
    return lights
