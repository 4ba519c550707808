"""N chosen for a target error: the smallest light count whose exact lighting error meets it.

:func:`sample_to_target` searches N for one frame: the error of N lights is
:func:`pipeline.metrics.lighting_error` of that lobe (1: diffuse, 20, 100: glossy) against
every pixel of the map — of the map as sampled, so with a receptance the directions the
scene cannot receive are left out of both sums. The search tries N = 64 (:data:`FIRST_N`),
doubles it until the error is ≤ E (or ``max_n`` is passed), and narrows the bracket between
the last N above E and the first at or below it: each round tries the N where the error's
log-log line between the bracket's ends meets E, and that N's neighbour; where a round
does not halve the bracket, and below the first N tried, it bisects. Each N's error is
computed once. Each N's lights are those of
:func:`pipeline.samplers.sample`, bit for bit, from :func:`pipeline.samplers.ladder`: for tmms
its N-independent work (mean-shift, pruning, Algorithm 1, one merge order, the splits) is
done once for the whole search, and each N costs only its relabelling and lights. It assumes the error falls with N; where it does
not, the N returned still meets E and N − 1 does not.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import torch

from pipeline.core.envmap import EnvMapBatch
from pipeline.core.errors import EnvstrataError
from pipeline.core.lights import LightSet
from pipeline.metrics import lighting_error, lighting_reference
from pipeline.samplers import get as get_sampler
from pipeline.samplers import ladder

#: The lobes a target may be set for (:data:`pipeline.metrics.DEFAULT_LOBES`).
LOBES = (1, 20, 100)

#: The first N tried.
FIRST_N = 64

#: Largest N searched unless the caller says otherwise.
DEFAULT_MAX_N = 2000


@dataclass
class TargetResult:
    """The lights found, their count, their error and how many light counts were tried."""

    lights: LightSet
    n: int
    error: float
    tries: int


def _interpolate(lo: int, hi: int, error_lo: float, error_hi: float, target: float) -> int | None:
    """The N in (lo, hi) where log error, linear in log N between the bracket's ends, meets the
    target (rounded up); None where that line does not exist (lo = 0, a zero error)."""
    if lo < 1 or not error_lo > error_hi > 0 or hi - lo < 2:
        return None
    t = (math.log(error_lo) - math.log(target)) / (math.log(error_lo) - math.log(error_hi))
    guess = math.ceil(math.exp(math.log(lo) + t * (math.log(hi) - math.log(lo))) - 1e-9)
    return min(max(guess, lo + 1), hi - 1)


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


def check_target_run(settings) -> None:
    """Refuse a run's target (:class:`pipeline.experiments.spec.RunSettings`) that is no valid
    target, that averages several runs, or that names a method whose light count is not N."""
    check_target(settings.target_error, settings.target_lobe, settings.target_max_n)
    if settings.runs > 1:
        raise EnvstrataError("--target-error picks one N per frame and method: runs must be 1")
    for method in settings.methods:
        if get_sampler(method).is_reference:  # every pixel a light, whatever N
            raise EnvstrataError(f"{method} cannot honour a target error: its light count is not N")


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
    at = ladder(batch, method, receptance=receptance, **kwargs)  # n → sample(batch, n, ...)[0]
    reference = None

    sampled = batch.radiance[0] if receptance is None else batch.radiance[0] * (receptance > 0)

    def error(n: int) -> float:
        nonlocal reference
        if n not in tried:
            lights = at(n)
            if len(lights) != n:
                raise EnvstrataError(f"{method} cannot honour a target error: it gives {len(lights)} lights, not N")
            if reference is None:
                reference = lighting_reference(sampled, lobes=(lobe,))
            tried[n] = (lighting_error(lights, sampled, lobes=(lobe,), reference=reference)[lobe], lights)
        return tried[n][0]

    lo, hi = 0, min(FIRST_N, limit)  # error(lo) > E (lo = 0: no lights), error(hi) to be tested
    while error(hi) > target_error:
        if hi >= limit:
            best = min(tried, key=lambda k: tried[k][0])
            raise EnvstrataError(
                f"target error {target_error:g} not reached within --max-n {limit}: "
                f"best error {tried[best][0]:.6g} at N = {best}"
            )
        lo, hi = hi, min(2 * hi, limit)

    def probe(n: int) -> None:
        nonlocal lo, hi
        if error(n) <= target_error:
            hi = n
        else:
            lo = n

    while hi - lo > 1:
        span, guess = hi - lo, _interpolate(lo, hi, tried[lo][0] if lo else 0.0, tried[hi][0], target_error)
        if guess is None:
            probe((lo + hi) // 2)
            continue
        probe(guess)  # the N where the error's log-log line between lo and hi meets E,
        if lo < (guess - 1 if hi == guess else guess + 1) < hi:  # and its neighbour, which may end it
            probe(guess - 1 if hi == guess else guess + 1)
        if hi - lo > 1 and hi - lo > span / 2:  # the bracket did not halve: bisect once
            probe((lo + hi) // 2)
    return TargetResult(tried[hi][1], hi, tried[hi][0], len(tried))


def sample_batch_to_target(
    batch: EnvMapBatch,
    target_error: float,
    method: str,
    lobe: int = 1,
    max_n: int | None = None,
    receptance: torch.Tensor | None = None,
    **kwargs,
) -> list[TargetResult]:
    """:func:`sample_to_target` for every frame of ``batch`` alone (``receptance``: (B, H, W) or
    None); each result's ``lights.timing_s["total"]`` is the seconds of its whole search. A
    temporal method's ``previous=`` is that of the first frame: give such a method one frame."""
    results = []
    for k in range(len(batch)):
        start = time.perf_counter()
        found = sample_to_target(
            batch.radiance[k],
            target_error,
            method,
            lobe,
            max_n,
            None if receptance is None else receptance[k],
            **kwargs,
        )
        found.lights.timing_s["total"] = time.perf_counter() - start
        results.append(found)
    return results
