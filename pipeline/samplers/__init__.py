"""Samplers: every method of the paper's comparison behind one ``sample`` call.

The interface (:class:`~pipeline.samplers.base.Sampler`), the parameter dataclasses and
the registry are in :mod:`pipeline.samplers.base`; each sampler module documents its
parameters in a table at its top and registers itself at its end. ``sample`` validates
the request once for all methods and turns the caller's parameter overrides (a dict such
as ``{"h_r": 0.2}``) into the method's dataclass, so samplers may trust their inputs.
"""

from __future__ import annotations

import time
from typing import Callable

import torch

from pipeline.core.envmap import EnvMapBatch
from pipeline.core.errors import EnvstrataError
from pipeline.core.lights import LightSet
from pipeline.core.scene_cut import check_receptance, cut, place_received

from .base import NoParams, Sampler, SamplerInfo, TemporalSampler, get, methods, register

__all__ = ["NoParams", "Sampler", "SamplerInfo", "TemporalSampler", "get", "methods", "register", "sample", "ladder"]


def _check_radiance(batch: EnvMapBatch) -> None:
    """Samplers need finite, non-negative radiance: say which frame is not, and how."""
    x = batch.radiance
    # Two reductions and no mask on the common, clean path: a NaN propagates through amin, an
    # infinity shows in amin (-inf) or amax (+inf).
    if bool(x.amin() >= 0) and bool(torch.isfinite(x.amax())):
        return
    finite = torch.isfinite(x)
    for k, name in enumerate(batch.names):
        bad = int((~finite[k]).any(dim=0).sum())
        negative = int(((x[k] < 0) & finite[k]).any(dim=0).sum())
        if bad or negative:
            raise EnvstrataError(
                f"frame {name}: {bad} non-finite and {negative} negative pixel(s); "
                "clean the map first (pipeline.core.hdr_io.sanitize_map, or --sanitize when reading files)"
            )


def _check_previous(previous, batch: EnvMapBatch, method: str):
    """``previous`` must be None or (radiance of the batch's size, LightSet with labels)."""
    if previous is None:
        return None
    try:
        radiance, lights = previous
    except (TypeError, ValueError):
        raise EnvstrataError(f"{method}: previous must be (radiance, LightSet) or None") from None
    size = (3, batch.height, batch.width)
    if not isinstance(radiance, torch.Tensor) or tuple(radiance.shape) != size:
        got = tuple(radiance.shape) if isinstance(radiance, torch.Tensor) else type(radiance).__name__
        raise EnvstrataError(f"{method}: the previous frame must be a {size} radiance tensor, got {got}")
    if not isinstance(lights, LightSet) or lights.labels is None or tuple(lights.labels.shape) != size[1:]:
        raise EnvstrataError(f"{method}: the previous frame's lights must carry a {size[1]}x{size[2]} strata map")
    if not bool(torch.isfinite(radiance).all()):
        raise EnvstrataError(f"{method}: the previous frame's radiance holds non-finite pixels")
    labels = lights.labels
    if bool((labels < 0).any()) or bool((labels >= len(lights)).any()):
        raise EnvstrataError(f"{method}: the previous frame's strata labels must lie in 0..{len(lights) - 1}")
    return radiance.to(batch.radiance.device, torch.float32), lights


def sample(
    envmap_batch, n: int, method: str = "tmms", seed: int = 0, previous=None, receptance=None, **params
) -> list[LightSet]:
    """Sample ``n`` directional lights from each frame of ``envmap_batch``.

    Args:
        envmap_batch: an :class:`EnvMapBatch`, a (B, 3, H, W) or (3, H, W) radiance tensor.
        n: lights per frame, 1 ≤ n ≤ H·W.
        method: registry name (see :func:`methods`).
        seed: seed of randomised methods; same input + seed → bit-identical lights.
        previous: temporal methods only: ``(radiance, LightSet)`` of the frame before the
            batch, or None at the start of a sequence (:class:`~pipeline.samplers.base.TemporalSampler`).
        receptance: scene-aware sampling: an (H, W) or (B, H, W) tensor ≥ 0 per map pixel
            (:func:`renderers.receptance.receptance`); its zeros are cut out of the map
            first, and each LightSet's ``power_dropped`` says how much power that left out
            (:mod:`pipeline.core.scene_cut`). None: the whole map.
        **params: the method's own parameters (the table at the top of its module); an
            unknown name is an error.

    Returns:
        One :class:`LightSet` per frame, with ``timing_s["total"]`` set.
    """
    info = get(method)
    batch = EnvMapBatch.of(envmap_batch)
    _check_n(n, batch)
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise EnvstrataError(f"the seed must be an integer, got {seed!r}")
    _check_radiance(batch)
    if info.temporal:
        before = _check_previous(previous, batch, method)
    elif previous is not None:
        raise EnvstrataError(f"{method} samples every frame alone; only temporal methods take previous=")
    chosen = info.make_params(params)
    dropped = None
    if receptance is not None:
        mask = check_receptance(receptance, batch)
        batch, dropped = cut(batch, mask)
        if info.temporal and before is not None:  # the previous frame is cut alike, so it stays comparable
            before = (before[0] * mask[0], before[1])
    start = time.perf_counter()
    if info.temporal:
        results = info.fn(batch, n, seed=seed, params=chosen, previous=before)
    else:
        results = info.fn(batch, n, seed=seed, params=chosen)
    elapsed = time.perf_counter() - start
    for k, lights in enumerate(results):
        _finish(lights, method, batch, elapsed / len(results), None if dropped is None else (dropped[k], mask[k]))
    return results


def _finish(lights: LightSet, method: str, batch: EnvMapBatch, seconds: float, cut_out) -> None:
    """What every method's LightSet gets: the receptance's ``(power dropped, mask)`` where it has
    one, its method, map size and time."""
    if cut_out is not None:
        lights.power_dropped = cut_out[0]
        place_received(lights, cut_out[1])
    lights.method = lights.method or method
    lights.width, lights.height = batch.width, batch.height
    lights.timing_s.setdefault("total", seconds)


def _check_n(n, batch: EnvMapBatch) -> None:
    if isinstance(n, bool) or not isinstance(n, int):
        raise EnvstrataError(f"the light count n must be an integer, got {n!r}")
    pixels = batch.height * batch.width
    if n < 1 or n > pixels:
        raise EnvstrataError(f"n = {n} lights requested, but a {batch.width}x{batch.height} map allows 1..{pixels}")


def ladder(envmap, method: str = "tmms", seed: int = 0, receptance=None, **params) -> Callable[[int], LightSet]:
    """``n → sample(envmap, n, method, seed, receptance=receptance, **params)[0]`` for one frame
    (a (3, H, W) tensor or one-frame batch), bit-identical, for many n at less cost: tmms does
    its N-independent work once (:class:`pipeline.samplers.tmms.MergeLadder`); any other method
    (or ``previous=``) is sampled afresh for each n."""
    batch = EnvMapBatch.of(envmap)
    if method != "tmms" or len(batch) != 1 or "previous" in params:
        return lambda n: sample(batch, n, method=method, seed=seed, receptance=receptance, **params)[0]
    from .tmms import MergeLadder

    _check_radiance(batch)
    chosen = get(method).make_params(params)
    cut_out = None
    if receptance is not None:
        mask = check_receptance(receptance, batch)
        batch, dropped = cut(batch, mask)
        cut_out = (dropped[0], mask[0])
    steps = MergeLadder(batch.radiance[0], chosen)

    def at(n: int) -> LightSet:
        _check_n(n, batch)
        start = time.perf_counter()
        lights = steps.lights(n)
        _finish(lights, method, batch, time.perf_counter() - start, cut_out)
        return lights

    return at
