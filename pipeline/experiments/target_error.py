"""N chosen for a target error: the smallest light count whose exact lighting error meets it.

:func:`sample_to_target` searches N for one frame: the error of N lights is
:func:`pipeline.metrics.lighting_error` of that lobe (1: diffuse, 20, 100: glossy) against
every pixel of the map — of the map as sampled, so with a receptance the directions the
scene cannot receive are left out of both sums. The search doubles N from 1 until the error
is ≤ E (or ``max_n`` is passed), then bisects between the last N above E and the first at
or below it, each N's error computed once. It assumes the error falls with N; where it does
not, the N returned still meets E and N − 1 does not.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from pipeline.core.envmap import EnvMapBatch
from pipeline.core.errors import EnvstrataError
from pipeline.core.lights import LightSet
from pipeline.metrics import lighting_error, lighting_reference
from pipeline.samplers import sample

#: The lobes a target may be set for (:data:`pipeline.metrics.DEFAULT_LOBES`).
LOBES = (1, 20, 100)

#: Largest N searched unless the caller says otherwise.
DEFAULT_MAX_N = 2000


@dataclass
class TargetResult:
    """The lights found, their count, their error and how many light counts were tried."""

    lights: LightSet
    n: int
    error: float
    tries: int


def check_target(target_error, lobe: int, max_n: int | None) -> None:
    """Refuse a target that is not a positive number, an unknown lobe or a max_n < 1."""
    if isinstance(target_error, bool) or not isinstance(target_error, (int, float)) or not target_error > 0:
        raise EnvstrataError(f"--target-error must be a positive number, got {target_error!r}")
    if not math.isfinite(target_error):
        raise EnvstrataError(f"--target-error must be finite, got {target_error!r}")
    if lobe not in LOBES:
        raise EnvstrataError(f"--lobe must be one of {', '.join(map(str, LOBES))}, got {lobe!r}")
    if max_n is not None and (isinstance(max_n, bool) or not isinstance(max_n, int) or max_n < 1):
        raise EnvstrataError(f"--max-n must be a whole number >= 1, got {max_n!r}")


def sample_to_target(
    radiance: torch.Tensor,
    target_error: float,
    method: str = "tmms",
    lobe: int = 1,
    max_n: int | None = None,
    receptance: torch.Tensor | None = None,
    **kwargs,
) -> TargetResult:
    """The fewest lights of ``method`` for one (3, H, W) map whose lighting error is ≤ ``target_error``.

    Args:
        radiance: the frame, (3, H, W) float32 (or a one-frame batch).
        target_error: E > 0, relative RMSE of the lobe's integrals (see module docstring).
        lobe: 1, 20 or 100.
        max_n: the largest N tried (default :data:`DEFAULT_MAX_N`, at most H·W).
        receptance: (H, W) scene receptance (:func:`pipeline.samplers.sample`), or None.
        **kwargs: seed and the method's parameters, as :func:`pipeline.samplers.sample` takes them.

    Raises:
        EnvstrataError: a bad target, a method whose light count is not N, or E not reached
            within max_n (the message gives the best error reached and its N).
    """
    check_target(target_error, lobe, max_n)
    batch = EnvMapBatch.of(radiance)
    if len(batch) != 1:
        raise EnvstrataError(f"a target error is met one frame at a time, got a batch of {len(batch)}")
    limit = min(max_n or DEFAULT_MAX_N, batch.height * batch.width)
    tried: dict[int, tuple[float, LightSet]] = {}
    reference = None

    def error(n: int) -> float:
        nonlocal reference
        if n not in tried:
            lights = sample(batch, n, method=method, receptance=receptance, **kwargs)[0]
            if len(lights) != n:
                raise EnvstrataError(f"{method} cannot honour a target error: it gives {len(lights)} lights, not N")
            sampled = batch.radiance[0] if receptance is None else batch.radiance[0] * (receptance > 0)
            if reference is None:
                reference = lighting_reference(sampled, lobes=(lobe,))
            tried[n] = (lighting_error(lights, sampled, lobes=(lobe,), reference=reference)[lobe], lights)
        return tried[n][0]

    lo, hi = 0, 1  # error(lo) > E (lo = 0: no lights), error(hi) to be tested
    while error(hi) > target_error:
        if hi >= limit:
            best = min(tried, key=lambda k: tried[k][0])
            raise EnvstrataError(
                f"target error {target_error:g} not reached within --max-n {limit}: "
                f"best error {tried[best][0]:.6g} at N = {best}"
            )
        lo, hi = hi, min(2 * hi, limit)
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if error(mid) <= target_error:
            hi = mid
        else:
            lo = mid
    return TargetResult(tried[hi][1], hi, tried[hi][0], len(tried))
