"""The sampler interface and the registry of samplers.

A sampler turns a batch of environment maps into one :class:`LightSet` per frame
(:class:`Sampler`, or :class:`TemporalSampler` for one that carries state from frame to
frame). Its parameters are a frozen dataclass whose fields are documented as a table at
the top of its module; one :func:`register` call at the end of the module adds it here,
with what the experiments' method lists are made of (``paper_column``, ``randomised``,
``temporal``, ``is_reference``).

Discovery (:func:`pipeline.core.plugins.load_modules`): :func:`methods` imports every public module
of this package (every folder of ``pipeline.samplers.__path__``) and every module named by an
``envstrata.samplers`` entry point of an installed distribution (``[project.entry-points."envstrata.samplers"]``
``mine = "my_package.my_sampler"`` in its pyproject.toml). A new sampler module, in the
package or in a plug-in, needs no list to be added to: ``envstrata methods``, the default
``--methods`` of ``sequence``/``sweep``/``bench``, the paper's sweeps and the reports take it
from here. Samplers are listed by ``rank``, then name.
"""

from __future__ import annotations

import dataclasses
import re
import types
import typing
from dataclasses import dataclass
from typing import Any, Mapping, Protocol

import torch

from pipeline.core.envmap import EnvMapBatch
from pipeline.core.errors import EnvstrataError
from pipeline.core.lights import LightSet
from pipeline.core.plugins import load_modules

#: The entry-point group of sampler plug-ins: each entry names a module that calls :func:`register`.
ENTRY_POINT_GROUP = "envstrata.samplers"
#: The rank of a sampler registered without one: after the built-in ones, by name.
DEFAULT_RANK = 1000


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
    """A registered sampler: its function, parameter type, what ``envstrata methods`` says, and the
    flags the experiments' method lists are derived from."""

    name: str
    fn: Sampler | TemporalSampler
    #: A frozen dataclass: its fields are the method's parameters, with their defaults.
    params: type
    description: str
    #: The citation (paper, book) the method follows.
    reference: str
    #: Listing position (lowest first) of ``methods()`` and ``envstrata methods``: the row order of
    #: every ``metrics.csv``.
    rank: int = DEFAULT_RANK
    #: True when the lights' powers sum to the map's power exactly (float64), False for
    #: unbiased estimators whose total is right only in expectation.
    conserves_power: bool = True
    #: True when the method draws random numbers (and so takes ``seed``).
    randomised: bool = False
    #: True when the method carries state across the frames of a sequence (a :class:`TemporalSampler`).
    temporal: bool = False
    #: The method's column in the paper's tables (Feng et al., Tables 2–5; 0 first), or None for a
    #: method the paper does not compare (an extra row of the tables, unranked).
    paper_column: int | None = None
    #: True for the reference the others are scored against (the ground truth): listed and
    #: sampled like any method, never one of the compared methods.
    is_reference: bool = False
    #: The method's colour in every plot of every report (a matplotlib colour; default: :func:`colour_of`).
    colour: str = ""

    @property
    def in_paper(self) -> bool:
        """True for one of the paper's methods (ranked in its tables)."""
        return self.paper_column is not None

    def make_params(self, overrides: Mapping[str, Any]) -> Any:
        """The method's parameters: its defaults with ``overrides`` (e.g. ``{"h_r": 0.2}``).

        Args:
            overrides: parameter name → value, as the CLI and experiments pass them.

        Returns:
            An instance of :attr:`params`, checked by its own ``__post_init__``.
        """
        unknown = set(overrides) - set(self.parameter_names)
        if unknown:
            raise EnvstrataError(f"{self.name}: unknown parameter(s) {', '.join(sorted(unknown))}")
        return self.params(**overrides)

    @property
    def parameter_names(self) -> tuple[str, ...]:
        """The names of the method's parameters (the fields of :attr:`params`), in declaration order."""
        return tuple(f.name for f in dataclasses.fields(self.params))

    def parse_value(self, key: str, text: str) -> Any:
        """Parameter ``key`` from its text, as its field's type says (the CLI's ``--param``).

        ``bool``: true/false, yes/no, on/off, 1/0; ``int``, ``float``, ``str``; ``tuple[int, int]``: ``AxB``
        or ``A,B``; a ``... | None`` field also takes ``none``. The value's range is checked by
        :meth:`make_params` (the dataclass's ``__post_init__``), not here.
        """
        if key not in self.parameter_names:
            raise EnvstrataError(f"{self.name}: unknown parameter {key!r} (its parameters: {self._listing()})")
        kind = typing.get_type_hints(self.params)[key]
        try:
            return _from_text(kind, text.strip())
        except ValueError:
            raise EnvstrataError(f"{self.name} parameter {key} must be {_type_name(kind)}, got {text!r}") from None

    def _listing(self) -> str:
        return ", ".join(self.parameter_names) or "none"


_TRUE, _FALSE = ("true", "yes", "on", "1"), ("false", "no", "off", "0")


def _from_text(kind: Any, text: str) -> Any:
    """``text`` as a value of the type hint ``kind``; ValueError when it is not one."""
    args = typing.get_args(kind)
    if typing.get_origin(kind) in (typing.Union, types.UnionType):
        if type(None) in args and text.lower() in ("none", "null"):
            return None
        (inner,) = [a for a in args if a is not type(None)]
        return _from_text(inner, text)
    if kind is bool:
        if text.lower() not in _TRUE + _FALSE:
            raise ValueError(text)
        return text.lower() in _TRUE
    if kind in (int, float, str):
        return kind(text)
    if typing.get_origin(kind) is tuple:
        parts = re.split(r"\s*[x,]\s*", text)
        if len(parts) != len(args):
            raise ValueError(text)
        return tuple(_from_text(a, part) for a, part in zip(args, parts))
    raise ValueError(f"no text form for {kind}")


def _type_name(kind: Any) -> str:
    """How :func:`_from_text` wants a value of ``kind`` written, for an error message."""
    if typing.get_origin(kind) in (typing.Union, types.UnionType):
        return " or ".join(_type_name(a) for a in typing.get_args(kind))
    if typing.get_origin(kind) is tuple:
        return "AxB (" + ", ".join(_type_name(a) for a in typing.get_args(kind)) + ")"
    names = {bool: "true or false", int: "an integer", float: "a number", str: "text", type(None): "none"}
    return names.get(kind, str(kind))


_REGISTRY: dict[str, SamplerInfo] = {}

#: The built-in methods' colours (tab10's, the paper's method red); a plug-in without a colour of
#: its own gets one of :data:`PLUGIN_COLOURS` by a hash of its name, the same in every report.
BUILT_IN_COLOURS = {
    "tmms": "#d62728",
    "tmms_temporal": "#ff7f0e",
    "q2tree": "#1f77b4",
    "median_cut": "#2ca02c",
    "fhis": "#9467bd",
    "structured": "#8c564b",
    "lightcuts": "#e377c2",
    "hsw": "#bcbd22",
    "mcis": "#7f7f7f",
    "ground_truth": "#000000",
}
PLUGIN_COLOURS = (
    "#17becf", "#aec7e8", "#98df8a", "#ff9896", "#c5b0d5", "#c49c94",
    "#f7b6d2", "#dbdb8d", "#9edae5", "#393b79", "#637939", "#8c6d31",
)  # fmt: skip


def colour_of(name: str) -> str:
    """The plotting colour of method ``name``: its registered colour, a built-in one, or one of
    :data:`PLUGIN_COLOURS` chosen by the name's sha256 (stable across runs and processes)."""
    info = _REGISTRY.get(name)
    if info is not None and info.colour:
        return info.colour
    if name in BUILT_IN_COLOURS:
        return BUILT_IN_COLOURS[name]
    import hashlib

    return PLUGIN_COLOURS[int(hashlib.sha256(name.encode()).hexdigest(), 16) % len(PLUGIN_COLOURS)]


def register(
    name: str,
    fn: Sampler | TemporalSampler,
    params: type,
    *,
    description: str,
    reference: str,
    rank: int = DEFAULT_RANK,
    conserves_power: bool = True,
    randomised: bool = False,
    temporal: bool = False,
    paper_column: int | None = None,
    is_reference: bool = False,
    colour: str | None = None,
) -> None:
    """Add a sampler to the registry under ``name`` (one call at the end of its module; the fields
    are :class:`SamplerInfo`'s; ``colour`` None: :func:`colour_of`'s default for the name)."""
    if name in _REGISTRY:
        raise RuntimeError(f"sampler {name!r} registered twice")
    _REGISTRY[name] = SamplerInfo(
        name,
        fn,
        params,
        description,
        reference,
        rank=rank,
        conserves_power=conserves_power,
        randomised=randomised,
        temporal=temporal,
        paper_column=paper_column,
        is_reference=is_reference,
        colour=colour or colour_of(name),
    )


def methods() -> dict[str, SamplerInfo]:
    """All registered samplers by name, in listing order (``rank``, then name)."""
    load_modules(__package__, ENTRY_POINT_GROUP)
    return {info.name: info for info in sorted(_REGISTRY.values(), key=lambda info: (info.rank, info.name))}


def get(name: str) -> SamplerInfo:
    """The sampler registered as ``name``; an unknown name lists the known ones."""
    registry = methods()
    if name not in registry:
        raise EnvstrataError(f"unknown method {name!r}; known methods: {', '.join(registry)}")
    return registry[name]
