"""The sampling-time benchmark (``envstrata bench``, Table 5): its frames and its untimed warm-up."""

from __future__ import annotations

from typing import Sequence

import torch

from pipeline.samplers import sample

from .spec import Frame
from .sweeps import sweep_frames


def timed_sampler_params() -> dict:
    """The sampler parameters of timed units: the whole sampler at every N, no reuse of tmms's segmentation."""
    return {"tmms": {"cache": False}}


#: (method, map size, N, device) already warmed up in this process (a Dask worker outlives a run).
WARMED: set[tuple] = set()


def bench_frames(maps: list[tuple[str, torch.Tensor]], counts: Sequence[int]) -> list[Frame]:
    """The cells of a benchmark: every map at each light count, count by count."""
    return [frame for n in counts for frame in sweep_frames("samples", maps, counts=(n,))[0]]


def warm_up(radiance: torch.Tensor, n: int, methods: list[str], sampler_params: dict, device: str) -> None:
    """Sample ``radiance`` once, untimed, with every method: the timed units start warm.

    Args:
        radiance: (3, H, W) a map of the size the timed units sample.
        n: the light count.
        methods: sampler names.
        sampler_params: extra parameters per method, as the timed units get them.
        device: where the timed units sample.
    """
    for method in methods:
        key = (method, tuple(radiance.shape), n, device)
        if key not in WARMED:
            sample(radiance.to(device), n, method=method, **sampler_params.get(method, {}))
            WARMED.add(key)
