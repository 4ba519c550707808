"""The sampler interface and the registry of samplers.

A sampler turns a batch of environment maps into one :class:`LightSet` per frame
(:class:`Sampler`, or :class:`TemporalSampler` for one that carries state from frame to
frame). Its parameters are a frozen dataclass whose fields are documented as a table at
the top of its module; one :func:`register` call at the end of the module adds it here.
:func:`methods` imports every public module of this package (pkgutil), so a new sampler
module needs no list to be added to; samplers are listed by their ``rank``.
"""

from __future__ import annotations

import dataclasses
import importlib
import pkgutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Protocol

import torch

from pipeline.core.envmap import EnvMapBatch
from pipeline.core.errors import EnvstrataError
from pipeline.core.lights import LightSet


class Sampler(Protocol):
    """Every sampler: ``n`` lights per frame of ``batch``.

    ``sample`` validates the request once for all methods (1 ≤ n ≤ H·W, finite non-negative
    radiance, parameters converted to the sampler's dataclass), so a sampler may trust its
    inputs. ``seed`` seeds randomised methods: same input and seed, bit-identical lights.
    """

    def __call__(self, batch: EnvMapBatch, n: int, *, seed: int, params: Any) -> list[LightSet]: ...


class TemporalSampler(Protocol):
    """A sampler whose frames are consecutive frames of one sequence.

    ``previous`` is the frame just before the batch as ``(radiance (3, H, W), LightSet)`` —
    the lights this method gave that frame, labels included — or None at the start of a
    sequence. Its state is exactly that pair, so a resumed or distributed run that reloads
    frame t−1 and its lights gives the same lights.
    """

    def __call__(
        self, batch: EnvMapBatch, n: int, *, seed: int, params: Any, previous: tuple[torch.Tensor, LightSet] | None
    ) -> list[LightSet]: ...


@dataclass(frozen=True)
class NoParams:
    """The parameters of a sampler that has none besides ``n`` (and ``seed``)."""


@dataclass(frozen=True)
class SamplerInfo:
    """A registered sampler: its function, parameter type and what ``envstrata methods`` says."""

    name: str
    fn: Sampler | TemporalSampler
    #: A frozen dataclass: its fields are the method's parameters, with their defaults.
    params: type
    description: str
    reference: str
    #: Listing position (lowest first) of ``methods()`` and ``envstrata methods``.
    rank: int
    #: True when the lights' powers sum to the map's power exactly (float64), False for
    #: unbiased estimators whose total is right only in expectation.
    conserves_power: bool = True
    #: True when the method draws random numbers (and so takes ``seed``).
    randomised: bool = False
    #: True when the method carries state across the frames of a sequence (a :class:`TemporalSampler`).
    temporal: bool = False

    def make_params(self, overrides: Mapping[str, Any]) -> Any:
        """The method's parameters: its defaults with ``overrides`` (e.g. ``{"h_r": 0.2}``).

        Args:
            overrides: parameter name → value, as the CLI and experiments pass them.

        Returns:
            An instance of :attr:`params`, checked by its own ``__post_init__``.
        """
        unknown = set(overrides) - {f.name for f in dataclasses.fields(self.params)}
        if unknown:
            raise EnvstrataError(f"{self.name}: unknown parameter(s) {', '.join(sorted(unknown))}")
        return self.params(**overrides)


_REGISTRY: dict[str, SamplerInfo] = {}


def register(
    name: str,
    fn: Sampler | TemporalSampler,
    params: type,
    *,
    rank: int,
    description: str,
    reference: str,
    conserves_power: bool = True,
    randomised: bool = False,
    temporal: bool = False,
) -> None:
    """Add a sampler to the registry under ``name`` (one call at the end of its module)."""
    if name in _REGISTRY:
        raise RuntimeError(f"sampler {name!r} registered twice")
    _REGISTRY[name] = SamplerInfo(name, fn, params, description, reference, rank, conserves_power, randomised, temporal)


def _load_all() -> None:
    """Import every sampler module of the package (helpers start with ``_``)."""
    for module in pkgutil.iter_modules([str(Path(__file__).parent)]):
        if not module.name.startswith("_") and module.name != "base":
            importlib.import_module(f"{__package__}.{module.name}")


def methods() -> dict[str, SamplerInfo]:
    """All registered samplers by name, in listing order (``rank``)."""
    _load_all()
    return {info.name: info for info in sorted(_REGISTRY.values(), key=lambda info: (info.rank, info.name))}


def get(name: str) -> SamplerInfo:
    """The sampler registered as ``name``; an unknown name lists the known ones."""
    registry = methods()
    if name not in registry:
        raise EnvstrataError(f"unknown method {name!r}; known methods: {', '.join(registry)}")
    return registry[name]
