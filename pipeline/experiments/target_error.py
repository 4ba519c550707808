"""N chosen for a target error: the smallest light count whose exact lighting error meets it.

:func:`sample_to_target` searches N for one frame: the error of N lights is
:func:`pipeline.metrics.lighting_error` of that lobe (1: diffuse, 20, 100: glossy) against
every pixel of the map — of the map as sampled, so with a receptance the directions the
scene cannot receive are left out of both sums — over the normals of a Fibonacci sphere, or
with a scene over the normals it shows, weighted by the image pixels showing them
(:func:`pipeline.experiments.scene_aware.scene_normals`). The search tries N = 64
(:data:`FIRST_N`); until it holds an N above E and one at or below it, the next N is where
the error, a power of N fitted to the last two tries (N^-1 after the first), meets E — at
most 4× away. It then narrows the bracket: each round tries the N where the error's log-log
line between the bracket's ends meets E, and the N on that one's other side that would end
the search; where a round does not halve the bracket it bisects. It stops when the N meeting
E is within :data:`TOLERANCE` (5 %) of the one below it that does not, so (where the error
falls with N) the N returned is at most 5 % above the smallest. Each N's error is computed
once. Each N's lights are those of :func:`pipeline.samplers.sample`, bit for bit, from
:func:`pipeline.samplers.ladder`: for tmms its N-independent work (mean-shift, pruning,
Algorithm 1, one merge order, the splits) is done once for the whole search, and each N
costs only its relabelling and lights. Where the error does not fall with N, the N returned
still meets E.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import torch

from pipeline.core.envmap import EnvMapBatch
from pipeline.core.errors import EnvstrataError
from pipeline.core.lights import LightSet
from pipeline.metrics import NormalSet, lighting_error, lighting_reference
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


#: The search stops once the N meeting E is within this fraction of the N below it that fails.
TOLERANCE = 0.05

#: Power of N the error falls with, where a search has no two tries to measure it (diffuse: about N^-1).
_SLOPE = 1.0


def _close_enough(lo: int, hi: int) -> bool:
    """Whether hi (meets E) is within :data:`TOLERANCE` of lo + 1 (lo fails), or next to it."""
    return hi - lo <= 1 or hi <= (1.0 + TOLERANCE) * (lo + 1)


def _partner(n: int, met: bool) -> int:
    """The N farthest from ``n`` that would end the search with it: below n when n meets E
    (the smallest lo that n is close enough to), above it when n fails (the largest hi)."""
    if met:
        other = max(0, math.ceil(n / (1.0 + TOLERANCE)) - 2)
        while not _close_enough(other, n):
            other += 1
        return other
    other = math.floor((1.0 + TOLERANCE) * (n + 1)) + 1
    while not _close_enough(n, other):
        other -= 1
    return other


def _extrapolate(tried: dict, n: int, target: float) -> int:
    """The N where the error, a power of N fitted to ``n``'s try and the try nearest it
    (slope :data:`_SLOPE` when there is one try, clamped to 0.5–2), meets ``target``;
    rounded away from ``n``, within a factor of 4 of it."""
    e = tried[n][0]
    if not e > 0:
        return max(1, n // 4)
    others = [k for k in tried if k != n and tried[k][0] > 0 and k > 0]
    slope = _SLOPE
    if others:
        k = min(others, key=lambda m: abs(math.log(m / n)))
        if tried[k][0] != e:
            slope = min(max((math.log(tried[k][0]) - math.log(e)) / (math.log(n) - math.log(k)), 0.5), 2.0)
    guess = n * (e / target) ** (1.0 / slope)
    if guess > n:
        return int(min(math.ceil(guess), 4 * n))
    return int(max(math.floor(guess), math.ceil(n / 4), 1))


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
    normals: "int | NormalSet" = 256,
    **kwargs,
) -> TargetResult:
    """The fewest lights of ``method`` for one (3, H, W) map whose lighting error is ≤ ``target_error``.

    Args:
        radiance: the frame, (3, H, W) float32 (or a one-frame batch).
        target_error: E > 0, relative RMSE of the lobe's integrals (see module docstring).
        lobe: 1, 20 or 100.
        max_n: the largest N tried (default :data:`DEFAULT_MAX_N`, at most H·W).
        receptance: (H, W) scene receptance (:func:`pipeline.samplers.sample`), or None.
        normals: the normals the error is taken over: a count on the Fibonacci sphere, or a
            :class:`pipeline.metrics.NormalSet` (with a scene, the normals it shows:
            :func:`pipeline.experiments.scene_aware.scene_normals`).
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
                reference = lighting_reference(sampled, normals, lobes=(lobe,))
            value = lighting_error(lights, sampled, normals, lobes=(lobe,), reference=reference)[lobe]
            tried[n] = (value, lights)
        return tried[n][0]

    # Bracket E: lo fails (lo = 0: no lights), hi meets it. Until both ends exist, the next N
    # extrapolates the error's power law from the last tries (at most 4× away).
    lo, hi = 0, None

    def probe(n: int) -> None:
        nonlocal lo, hi
        if error(n) <= target_error:
            hi = n
        else:
            lo = n

    n = min(FIRST_N, limit)
    probe(n)
    while hi is None:
        if n >= limit:
            best = min(tried, key=lambda k: tried[k][0])
            raise EnvstrataError(
                f"target error {target_error:g} not reached within --max-n {limit}: "
                f"best error {tried[best][0]:.6g} at N = {best}"
            )
        n = min(_extrapolate(tried, n, target_error), limit)
        probe(n)
    while lo == 0 and hi > 1:  # E met at the first N: find one that fails below it
        probe(max(1, min(_extrapolate(tried, hi, target_error), hi - 1)))

    while not _close_enough(lo, hi):
        span, guess = hi - lo, _interpolate(lo, hi, tried[lo][0] if lo else 0.0, tried[hi][0], target_error)
        if guess is None:
            probe((lo + hi) // 2)
            continue
        probe(guess)  # the N where the error's log-log line between lo and hi meets E,
        if not _close_enough(lo, hi):  # and the N just close enough on its other side, which may end it
            other = _partner(guess, hi == guess)
            if lo < other < hi:
                probe(other)
        if not _close_enough(lo, hi) and hi - lo > span / 2:  # the bracket did not halve: bisect once
            probe((lo + hi) // 2)
    return TargetResult(tried[hi][1], hi, tried[hi][0], len(tried))


def sample_batch_to_target(
    batch: EnvMapBatch,
    target_error: float,
    method: str,
    lobe: int = 1,
    max_n: int | None = None,
    receptance: torch.Tensor | None = None,
    normals: "list | None" = None,
    **kwargs,
) -> list[TargetResult]:
    """:func:`sample_to_target` for every frame of ``batch`` alone (``receptance``: (B, H, W) or
    None; ``normals``: one per frame, or None for the Fibonacci sphere's); each result's ``lights.timing_s["total"]`` is the seconds of its whole search. A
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
            256 if normals is None else normals[k],
            **kwargs,
        )
        found.lights.timing_s["total"] = time.perf_counter() - start
        results.append(found)
    return results
