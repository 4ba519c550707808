"""The metric table: every scored column of ``metrics.csv`` in one place, with how it is computed,
written, labelled and ranked.

The units compute the entries that have a ``compute`` function; the result folder takes its fixed
columns from the ``standard`` ones; the report, the paper's tables and ``bench`` take labels, formats
and the better direction from here. A new metric is one :func:`register` call (or one entry below):
its column then appears in ``metrics.csv``, the report's summary and the paper's tables.

The table's order is the order of the columns in a row of ``metrics.csv`` (image metrics, the
lighting error, the times, then the flicker the runner fills in).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING, Callable

import torch

from pipeline import metrics

if TYPE_CHECKING:
    from pipeline.core.lights import LightSet

    from .spec import RunSettings

#: Lobes of the lighting-error columns (diffuse, a Phong-like cos^20) and their names.
LIGHTING_LOBES = (1, 20)
LIGHTING_COLUMNS = ("lighting_diffuse", "lighting_cos20")

#: The kinds of metric: scored from the renders against the ground truth, from the lights against
#: the map (renderer-free), a wall time, or against the previous frame (filled in by the runner).
KINDS = ("image", "lighting", "time", "temporal")


@dataclass
class Scoring:
    """What a metric's ``compute`` sees for one frame: S renders of its methods' lights.

    ``ours`` (S, 3, H, W) and ``reference`` (3, H, W) are linear radiance, ``mask`` (H, W) bool
    the object's pixels, ``radiance`` (3, h, w) the map (scene-aware runs: the directions the
    scene receives), ``lights`` the S light sets rendered,
    ``settings`` the run's RunSettings.
    """

    ours: torch.Tensor
    reference: torch.Tensor
    mask: torch.Tensor
    radiance: torch.Tensor
    lights: list[LightSet]
    settings: RunSettings

    @cached_property
    def lighting_errors(self) -> list[dict]:
        """Per render, {lobe: relative error} of :func:`pipeline.metrics.lighting_error` against one
        exact reference (every pixel of the map at its full resolution), shared by the lobes' columns;
        the lights scored as the run's light model shades them."""
        reference = metrics.lighting_reference(self.radiance, lobes=LIGHTING_LOBES)
        model = self.settings.light_model
        return [
            metrics.lighting_error(ls, self.radiance, lobes=LIGHTING_LOBES, reference=reference, light_model=model)
            for ls in self.lights
        ]


@dataclass(frozen=True)
class Metric:
    """One entry of the table.

    ``compute(scoring)`` returns one value per render, shape (S,), or None where the run has no
    value (e.g. JOD with ``--no-jod``); entries without it are filled in elsewhere (times, flicker).
    """

    name: str  # the metrics.csv column
    label: str  # axis and table label
    unit: str  # "" for a ratio or score
    better: str  # "higher" or "lower"
    fmt: str  # format spec of the value in metrics.csv
    kind: str  # one of KINDS
    compute: Callable[[Scoring], torch.Tensor | None] | None = None
    standard: bool = False  # a fixed column of metrics.csv, "" when the run has no value
    always: bool = False  # every run has it: the report's summary shows its column even empty
    paper: bool = False  # one of the paper's metrics (SSIM, RMSE, MOS ~ JOD): rankings and verdicts
    summary: bool = True  # a column of the report's summary
    short: str = ""  # heading in narrow text tables (bench)
    decimals: int = 4  # decimals in narrow text tables

    def __post_init__(self):
        if self.better not in ("higher", "lower") or self.kind not in KINDS:
            raise ValueError(f"metric {self.name}: better must be higher/lower and kind one of {KINDS}")

    @property
    def larger_is_better(self) -> bool:
        return self.better == "higher"


def _ssim_paper(c: Scoring):
    # Wang's protocol has no value for images smaller than its window.
    return metrics.ssim_paper(c.ours, c.reference).score if min(c.ours.shape[-2:]) >= metrics.SSIM_WINDOW else None


def _lighting(lobe: int):
    def compute(c: Scoring):
        if not c.settings.lighting_error:
            return None
        return torch.tensor([e[lobe] for e in c.lighting_errors])

    return compute


_TABLE: list[Metric] = [
    Metric(
        "ssim",
        "SSIM",
        "",
        "higher",
        ".6f",
        "image",
        lambda c: metrics.ssim(c.ours, c.reference, c.mask).score,
        standard=True,
        always=True,
        paper=True,
        short="SSIM",
        decimals=5,
    ),
    # SSIM as Wang et al.'s code applies it to saved 8-bit renderings, whole frame: the paper's protocol.
    Metric(
        "ssim_paper", "SSIM (Wang 2004 on the 8-bit frame)", "", "higher", ".6f", "image", _ssim_paper, standard=True
    ),
    Metric(
        "rmse",
        "RMSE",
        "radiance",
        "lower",
        ".6g",
        "image",
        lambda c: metrics.rmse(c.ours, c.reference, c.mask),
        standard=True,
        always=True,
        paper=True,
    ),
    Metric(
        "rel_rmse",
        "relative RMSE",
        "",
        "lower",
        ".6g",
        "image",
        lambda c: metrics.relative_rmse(c.ours, c.reference, c.mask),
        standard=True,
        always=True,
        short="rel RMSE",
    ),
    Metric(
        "jod",
        "JOD (ColorVideoVDP)",
        "JOD",
        "higher",
        ".4f",
        "image",
        lambda c: metrics.jod(c.ours, c.reference, c.mask) if c.settings.jod else None,
        standard=True,
        paper=True,
    ),
    Metric(
        LIGHTING_COLUMNS[0],
        "lighting error, diffuse (exact)",
        "",
        "lower",
        ".6g",
        "lighting",
        _lighting(LIGHTING_LOBES[0]),
        short="light diff",
        decimals=5,
    ),
    Metric(
        LIGHTING_COLUMNS[1],
        "lighting error, cos^20 (exact)",
        "",
        "lower",
        ".6g",
        "lighting",
        _lighting(LIGHTING_LOBES[1]),
        short="light cos20",
        decimals=5,
    ),
    Metric("sample_s", "sampling time (s)", "s", "lower", ".4f", "time", standard=True, short="sample s"),
    Metric("render_s", "rendering time (s)", "s", "lower", ".4f", "time", standard=True, summary=False),
    Metric("flicker", "flicker (relative)", "", "lower", ".6g", "temporal"),
]


def table() -> tuple[Metric, ...]:
    """The entries, in the order of the columns of a ``metrics.csv`` row."""
    return tuple(_TABLE)


def get(name: str) -> Metric:
    for metric in _TABLE:
        if metric.name == name:
            return metric
    raise KeyError(f"no metric {name!r}; known: {', '.join(m.name for m in _TABLE)}")


def register(metric: Metric) -> Metric:
    """Add ``metric`` at the end of the table (its column follows the built-in ones)."""
    if any(m.name == metric.name for m in _TABLE):
        raise ValueError(f"a metric {metric.name!r} is already registered")
    _TABLE.append(metric)
    return metric


def unregister(name: str) -> None:
    _TABLE.remove(get(name))


def names(kind: str | None = None, **flags: bool) -> tuple[str, ...]:
    """Names of the entries of ``kind`` (any when None) whose fields equal ``flags``, e.g. ``paper=True``."""
    return tuple(
        m.name for m in _TABLE if (kind is None or m.kind == kind) and all(getattr(m, k) == v for k, v in flags.items())
    )


def value(row: dict, key: str) -> float | None:
    """The number in ``row[key]`` (a row of ``metrics.csv``), or None when it is empty or not a number."""
    text = row.get(key, "")
    try:
        return float(text) if text not in ("", None) else None
    except ValueError:
        return None
