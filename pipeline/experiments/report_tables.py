"""The report's tables: the summary (mean ± spread, the best marked only outside the noise), the
rankings, and the verdict line on top."""

from __future__ import annotations

import html

import numpy as np

from . import metric_table, verdict
from .metric_table import value as _value
from .report_html import colour, heading, scroll

#: The summary's order of the metric kinds: the renders' scores, the flicker, the renderer-free
#: lighting error, then the time.
SUMMARY_KINDS = ("image", "temporal", "lighting", "time")


def summary_metrics() -> list[metric_table.Metric]:
    """The metric table's entries of the summary, in its order."""
    shown = [m for m in metric_table.table() if m.summary]
    return sorted(shown, key=lambda m: SUMMARY_KINDS.index(m.kind))


def compared(methods: list[str]) -> list[str]:
    """``methods`` less the reference the others are scored against (the ``ground_truth`` sampler)."""
    from pipeline.samplers import methods as registry

    known = registry()
    return [m for m in methods if not (m in known and known[m].is_reference)]


def summary_table(rows: list[dict], methods: list[str], alpha: float = verdict.ALPHA) -> str:
    """Mean ± sample standard deviation of each metric per method. Bold: the best mean, and the
    methods tied with it, where the paired test (:mod:`pipeline.experiments.verdict`) finds a
    difference outside the noise; nothing is bold on a metric where every method ties. Metrics
    no row has (e.g. the lighting error outside ``bench``) get no column."""
    shown = [m for m in summary_metrics() if m.always or any(_value(r, m.name) is not None for r in rows)]
    head = "".join(f"<th>{html.escape(heading(m))}</th>" for m in shown)
    stats = {}
    for key in (m.name for m in shown):
        for method in methods:
            values = [v for r in rows if r["method"] == method and (v := _value(r, key)) is not None]
            spread = float(np.std(values, ddof=1)) if len(values) > 1 else None
            stats[key, method] = (float(np.mean(values)), spread) if values else None
    contenders = compared(methods)
    best = {m.name: set(verdict.compare(rows, m.name, contenders, alpha).best_group) for m in shown if m.kind != "time"}
    body = []
    for method in methods:
        cells = []
        for key in (m.name for m in shown):
            stat = stats[key, method]
            if stat is None:
                cells.append("<td>–</td>")
                continue
            # Six significant digits: enough to tell 9.99997 from 10 and SSIMs apart.
            text = f"{stat[0]:.6g}" + ("" if stat[1] is None else f" <small>± {stat[1]:.2g}</small>")
            cls = ' class="best"' if method in best.get(key, ()) else ""
            cells.append(f"<td{cls}>{text}</td>")
        style = f' style="border-left:6px solid {colour(method)}"'
        body.append(f"<tr><th{style}>{html.escape(method)}</th>{''.join(cells)}</tr>")
    return scroll(f'<table id="summary"><tr><th>method</th>{head}</tr>{"".join(body)}</table>')


def _rank_keys(rows: list[dict]) -> list[metric_table.Metric]:
    """The metrics ranked: the paper's (SSIM, RMSE, JOD), and the flicker of a time sequence."""
    return [
        m
        for m in metric_table.table()
        if (m.paper or m.kind == "temporal") and (m.paper or any(_value(r, m.name) is not None for r in rows))
    ]


def rankings_table(rows: list[dict], methods: list[str], alpha: float = verdict.ALPHA) -> str:
    """Per map (Table 3/4 style): the rank of each method on each ranked metric's mean, 1 = best;
    a rank 1 in bold where the paired test over the map's rows finds it outside the noise
    (better than every other method)."""
    maps = list(dict.fromkeys(r.get("map") or "all" for r in rows))
    keys = _rank_keys(rows)
    contenders = compared(methods)
    head = "".join(f"<th>{html.escape(m)}</th>" for m in methods)
    body = []
    for map_name in maps:
        mine = [r for r in rows if (r.get("map") or "all") == map_name]
        ranks, sole = {}, {}
        for m in keys:
            c = verdict.compare(mine, m.name, contenders, alpha)
            sole[m.name] = c.sole_winner
            ordered = sorted(c.means, key=c.means.get, reverse=m.larger_is_better)
            for place, method in enumerate(ordered, start=1):
                ranks[m.name, method] = place
        cells = []
        for method in methods:
            parts = []
            for m in keys:
                text = str(ranks.get((m.name, method), "–"))
                parts.append(f"<b>{text}</b>" if sole[m.name] == method else text)
            cells.append(f"<td>{' / '.join(parts)}</td>")
        body.append(f"<tr><th>{html.escape(map_name)}</th>{''.join(cells)}</tr>")
    caption = " / ".join(verdict.short_label(m.name) for m in keys)
    return scroll(
        f'<table id="rankings"><caption>rank by {html.escape(caption)} (1 = best); bold: a first place outside '
        f"the noise ({verdict.TEST}, α = {alpha:g})</caption>"
        f"<tr><th>map</th>{head}</tr>{''.join(body)}</table>"
    )


def verdict_html(rows: list[dict], methods: list[str], alpha: float = verdict.ALPHA) -> str:
    """The report's first line: who won, on which metrics, and how that was decided."""
    contenders = compared(methods)
    comparisons = verdict.compare_all(rows, contenders, alpha)
    pairs = max((len({verdict.pair_key(r) for r in rows if r["method"] == m}) for m in contenders), default=0)
    return (
        f'<p id="verdict" class="verdict">{html.escape(verdict.verdict_line(comparisons))}.</p>'
        f'<p class="note">Decided per metric by a {verdict.TEST} (the {pairs} frame(s) or cell(s) each pair of '
        f"methods shares) of the best mean against every other method, α = {alpha:g}: a difference that is not "
        "significant is a tie; a method is best alone when it beats every other one.</p>"
    )
