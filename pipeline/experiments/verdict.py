"""Who won: paired tests over a result folder's rows, and the one-line verdict of the report.

Each metric is compared between methods *pairwise over the rows they share* (the same frame,
sweep cell or view: a row of ``metrics.csv`` is one (frame, method)), so the variation between
frames, which every method shares, cancels. The test is the two-sided Wilcoxon signed-rank test
of the paired differences (:func:`scipy.stats.wilcoxon`; exact for up to 50 pairs, zero
differences dropped), at :data:`ALPHA` = 0.05.

For one metric, the *leader* is the method of the best mean. Every other method is tested
against it; one whose difference is not significant (or whose paired differences point the
other way than the means) is *tied* with it. The leader alone is the winner when it beats every
other method: requiring every one of those tests to reject at α keeps the chance of wrongly
naming a sole winner at α, with no multiplicity correction (an intersection–union test). With
fewer than six pairs the test cannot reach α = 0.05 (its smallest two-sided p is 2/2ⁿ), so a
short run ties everything, honestly.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Iterable, Sequence

import numpy as np

from . import metric_table
from .metric_table import value as _value

#: The significance level of every comparison.
ALPHA = 0.05
#: The test, in words, for the report.
TEST = "two-sided Wilcoxon signed-rank test over paired rows"
#: Columns that identify a row's pairing besides its frame (the paper's report stacks the scenes).
PAIR_COLUMNS = ("scene", "frame")
#: Metric kinds the verdict looks at (not the times: they are reported, not won).
VERDICT_KINDS = ("image", "temporal", "lighting")
#: Paired differences this small relative to the values count as zero (the CSV's rounding).
ZERO = 1e-12


def paired_test(a: Sequence[float], b: Sequence[float]) -> tuple[float, int]:
    """(two-sided p, direction) of the Wilcoxon signed-rank test of ``a − b`` (paired, equal lengths).

    The direction is the sign of the signed-rank sum: +1 when ``a`` tends to be the larger, −1
    when ``b``, 0 when neither. Zero differences are dropped; with none left, (1, 0): identical
    methods tie.
    """
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.shape != b.shape:
        raise ValueError(f"paired samples must have one length, got {a.shape} and {b.shape}")
    d = a - b
    scale = np.maximum(np.abs(a), np.abs(b))
    d = d[np.abs(d) > ZERO * np.maximum(scale, 1e-300)]
    if d.size == 0:
        return 1.0, 0
    from scipy import stats

    ranks = stats.rankdata(np.abs(d))
    direction = int(np.sign(float(np.sum(np.sign(d) * ranks))))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # scipy's notes on ties and the normal approximation
        p = float(stats.wilcoxon(d, zero_method="wilcox", alternative="two-sided").pvalue)
    return (p if math.isfinite(p) else 1.0), direction


def pair_key(row: dict) -> tuple:
    return tuple(row.get(k, "") for k in PAIR_COLUMNS)


def paired_values(rows: Iterable[dict], metric: str, methods: Sequence[str]) -> dict[str, dict[tuple, float]]:
    """Per method, {pair key: value of ``metric``}, rows without a value left out (several rows of
    one key and method are averaged)."""
    sums: dict[str, dict[tuple, list[float]]] = {m: {} for m in methods}
    for r in rows:
        method = r.get("method")
        if method in sums and (v := _value(r, metric)) is not None and math.isfinite(v):
            sums[method].setdefault(pair_key(r), []).append(v)
    return {m: {k: float(np.mean(v)) for k, v in by_key.items()} for m, by_key in sums.items()}


@dataclass(frozen=True)
class Comparison:
    """One metric's outcome: the leader (best mean), the methods tied with it, and each one's p."""

    metric: str
    leader: str | None
    tied: tuple[str, ...]  # the methods not significantly different from the leader
    beaten: tuple[str, ...]  # the methods the leader beats significantly
    p: dict  # method -> p against the leader
    means: dict  # method -> mean over its rows

    @property
    def sole_winner(self) -> str | None:
        """The leader when it beats every other method significantly, else None."""
        return self.leader if self.leader is not None and not self.tied and self.beaten else None

    @property
    def best_group(self) -> tuple[str, ...]:
        """The leader and the methods tied with it; empty when every method ties (no winner at all)."""
        if self.leader is None or not self.beaten:
            return ()
        return (self.leader, *self.tied)


def compare(rows: Sequence[dict], metric: str, methods: Sequence[str], alpha: float = ALPHA) -> Comparison:
    """The leader of ``metric`` among ``methods`` and, per other method, the paired test against it."""
    larger = metric_table.get(metric).larger_is_better
    values = paired_values(rows, metric, methods)
    means = {m: float(np.mean(list(v.values()))) for m, v in values.items() if v}
    if not means:
        return Comparison(metric, None, (), (), {}, {})
    leader = max(means, key=means.get) if larger else min(means, key=means.get)
    tied, beaten, ps = [], [], {}
    for method in means:
        if method == leader:
            continue
        shared = sorted(set(values[leader]) & set(values[method]))
        a = [values[leader][k] for k in shared]
        b = [values[method][k] for k in shared]
        p, direction = paired_test(a, b) if shared else (1.0, 0)
        ps[method] = p
        if p < alpha and direction == (1 if larger else -1):
            beaten.append(method)
        else:
            tied.append(method)
    return Comparison(metric, leader, tuple(tied), tuple(beaten), ps, means)


def verdict_metrics(rows: Sequence[dict]) -> list[metric_table.Metric]:
    """The metrics a verdict is given on: the summary's quality metrics (not the times) that the rows have."""
    return [
        m
        for m in metric_table.table()
        if m.summary and m.kind in VERDICT_KINDS and any(_value(r, m.name) is not None for r in rows)
    ]


def compare_all(rows: Sequence[dict], methods: Sequence[str], alpha: float = ALPHA) -> list[Comparison]:
    return [compare(rows, m.name, methods, alpha) for m in verdict_metrics(rows)]


def short_label(metric: str) -> str:
    """A metric's label without its parenthesis, "JOD (ColorVideoVDP)" → "JOD", unless another
    metric's label starts alike ("SSIM (Wang 2004 on the 8-bit frame)" stays whole beside "SSIM")."""
    label = metric_table.get(metric).label
    short = label.split(" (")[0]
    others = [m.label for m in metric_table.table() if m.name != metric]
    return label if short != label and any(o.split(" (")[0] == short for o in others) else short


def _and(items: Sequence[str]) -> str:
    items = list(items)
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " and " + items[-1]


def verdict_line(comparisons: Sequence[Comparison]) -> str:
    """One line: "best: tmms on RMSE and JOD; tied within noise on SSIM: tmms, q2tree; no difference
    outside the noise on flicker"."""
    wins: dict[str, list[str]] = {}
    ties: dict[tuple, list[str]] = {}
    none: list[str] = []
    for c in comparisons:
        if c.leader is None:
            continue
        label = short_label(c.metric)
        if c.sole_winner:
            wins.setdefault(c.sole_winner, []).append(label)
        elif c.best_group:
            ties.setdefault(c.best_group, []).append(label)
        else:
            none.append(label)
    parts = [f"{method} on {_and(labels)}" for method, labels in wins.items()]
    text = "best: " + "; ".join(parts) if parts else "no sole winner"
    for group, labels in ties.items():
        text += f"; tied within noise on {_and(labels)}: {', '.join(group)}"
    if none:
        text += f"; no difference outside the noise on {_and(none)}"
    return text
