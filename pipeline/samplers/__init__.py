"""Sampler registry: every method of the paper's comparison behind one ``sample`` call.

A sampler module defines a function ``(batch: EnvMapBatch, n: int, seed: int, **params)
-> list[LightSet]`` and registers it with :func:`register`, giving its registry name, a
one-line description and its literature reference. ``sample`` validates the request
once for all methods, so samplers may trust their inputs.

A *temporal* sampler (``temporal=True``) treats the frames of a batch as consecutive
frames of one sequence and also takes ``previous``: the frame just before the batch as
``(radiance (3, H, W), LightSet)`` — the LightSet this method gave that frame, labels
included — or None at the start of a sequence. Its state is exactly that pair, so a
resumed or distributed run that reloads frame t−1 and its lights gives the same lights.
"""

from __future__ import annotations

import importlib
import time
from dataclasses import dataclass
from typing import Callable

import torch

from pipeline.core.envmap import EnvMapBatch
from pipeline.core.errors import EnvstrataError
from pipeline.core.lights import LightSet

SamplerFn = Callable[..., "list[LightSet]"]


@dataclass(frozen=True)
class SamplerInfo:
    name: str
    fn: SamplerFn
    description: str
    reference: str
    #: True when the lights' powers sum to the map's power exactly (float64), False for
    #: unbiased estimators whose total is right only in expectation.
    conserves_power: bool = True
    #: True when the method draws random numbers (and so takes ``seed``).
    randomised: bool = False
    #: True when the method carries state across the frames of a sequence (takes ``previous``).
    temporal: bool = False


_REGISTRY: dict[str, SamplerInfo] = {}

#: Modules that register samplers when imported; import order is listing order.
_SAMPLER_MODULES = ("tmms", "tmms_temporal", "median_cut", "structured", "q2tree", "hsw", "lightcuts", "fhis", "mcis", "ground_truth")


def register(name: str, description: str, reference: str, *, conserves_power: bool = True,
             randomised: bool = False, temporal: bool = False) -> Callable[[SamplerFn], SamplerFn]:
    """Decorator: add a sampler function to the registry under ``name``."""

    def deco(fn: SamplerFn) -> SamplerFn:
        if name in _REGISTRY:
            raise RuntimeError(f"sampler {name!r} registered twice")
        _REGISTRY[name] = SamplerInfo(name, fn, description, reference, conserves_power, randomised, temporal)
        return fn

    return deco


def _load_all() -> None:
    for module in _SAMPLER_MODULES:
        importlib.import_module(f"{__name__}.{module}")


def methods() -> dict[str, SamplerInfo]:
    """All registered samplers by name, in listing order."""
    _load_all()
    # Listing order is _SAMPLER_MODULES order, whatever order the modules were imported in.
    rank = {f"{__name__}.{module}": k for k, module in enumerate(_SAMPLER_MODULES)}
    ordered = sorted(_REGISTRY.values(), key=lambda info: rank.get(info.fn.__module__, len(rank)))
    return {info.name: info for info in ordered}


def get(name: str) -> SamplerInfo:
    registry = methods()
    if name not in registry:
        raise EnvstrataError(f"unknown method {name!r}; known methods: {', '.join(registry)}")
    return registry[name]


def _check_radiance(batch: EnvMapBatch) -> None:
    """Samplers need finite, non-negative radiance: say which frame is not, and how."""
    x = batch.radiance
    finite = torch.isfinite(x)
    if bool(finite.all()) and not bool((x < 0).any()):
        return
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
    return radiance.to(batch.radiance.device, torch.float32), lights


def sample(envmap_batch, n: int, method: str = "tmms", seed: int = 0, previous=None, **params) -> list[LightSet]:
    """Sample ``n`` directional lights from each frame of ``envmap_batch``.

    Args:
        envmap_batch: an :class:`EnvMapBatch`, a (B, 3, H, W) or (3, H, W) radiance tensor.
        n: lights per frame, 1 ≤ n ≤ H·W.
        method: registry name (see :func:`methods`).
        seed: seed of randomised methods; same input + seed → bit-identical lights.
        previous: temporal methods only: ``(radiance, LightSet)`` of the frame before the
            batch, or None at the start of a sequence (see the module docstring).
        **params: the method's own parameters.

    Returns:
        One :class:`LightSet` per frame, with ``timing_s["total"]`` set.
    """
    info = get(method)
    batch = EnvMapBatch.of(envmap_batch)
    if isinstance(n, bool) or not isinstance(n, int):
        raise EnvstrataError(f"the light count n must be an integer, got {n!r}")
    pixels = batch.height * batch.width
    if n < 1 or n > pixels:
        raise EnvstrataError(f"n = {n} lights requested, but a {batch.width}x{batch.height} map allows 1..{pixels}")
    _check_radiance(batch)
    if info.temporal:
        params["previous"] = _check_previous(previous, batch, method)
    elif previous is not None:
        raise EnvstrataError(f"{method} samples every frame alone; only temporal methods take previous=")
    start = time.perf_counter()
    results = info.fn(batch, n, seed=seed, **params)
    elapsed = time.perf_counter() - start
    for lights in results:
        lights.method = lights.method or method
        lights.width, lights.height = batch.width, batch.height
        lights.timing_s.setdefault("total", elapsed / len(results))
    return results
