"""``report.html``: one self-contained page per result folder that shows who won.

Reads ``metrics.csv`` (and, when present, the per-frame renders in ``frames/*.npz``)
and writes plots of every metric over frames (the paper's Fig. 12), a temporal-flicker
figure (time sequences only), a table of mean ± standard deviation per method with the best
and second best marked, and a grid of renderings and SSIM maps. Images are embedded as base64 PNG, so the file
can be mailed or opened anywhere.
"""

from __future__ import annotations

import base64
import html
import io as stdio
import math
from collections import defaultdict
from pathlib import Path

import numpy as np
import torch

from pipeline import metrics
from pipeline.core.atomic import write_text_atomic

from . import gt_adequacy, metric_table, verdict
from .metric_table import value as _value
from .result_folder import ResultFolder

#: The summary's order of the metric kinds: the renders' scores, the flicker, the renderer-free
#: lighting error, then the time.
SUMMARY_KINDS = ("image", "temporal", "lighting", "time")


def summary_metrics() -> list[metric_table.Metric]:
    """The metric table's entries of the summary, in its order."""
    shown = [m for m in metric_table.table() if m.summary]
    return sorted(shown, key=lambda m: SUMMARY_KINDS.index(m.kind))


def _png(fig) -> str:
    buffer = stdio.BytesIO()
    fig.savefig(buffer, format="png", dpi=90, bbox_inches="tight")
    import matplotlib.pyplot as plt

    plt.close(fig)
    return base64.b64encode(buffer.getvalue()).decode("ascii")


def _img(data: str, alt: str) -> str:
    return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{data}">'


def _colour(method: str) -> str:
    """A method's colour in every report: the sampler registry's (:func:`pipeline.samplers.base.colour_of`)."""
    from pipeline.samplers import methods
    from pipeline.samplers.base import colour_of

    methods()  # plug-ins registered, so their own colours are known
    return colour_of(method)


def heading(m: metric_table.Metric) -> str:
    """A metric's column or axis label with its unit: "RMSE (radiance)", "sampling time (s)"."""
    return m.label if not m.unit or m.label.endswith(f"({m.unit})") else f"{m.label} ({m.unit})"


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
        style = f' style="border-left:6px solid {_colour(method)}"'
        body.append(f"<tr><th{style}>{html.escape(method)}</th>{''.join(cells)}</tr>")
    return _scroll(f'<table id="summary"><tr><th>method</th>{head}</tr>{"".join(body)}</table>')


def _scroll(table: str) -> str:
    """A table in a box that scrolls sideways when it is wider than the page."""
    return f'<div class="scroll">{table}</div>'


#: x-axis labels, with their unit, by the column a sweep varies ("": the frames of a sequence).
X_LABELS = {"": "frame", "angle": "rotation angle (degrees)", "n": "light count N", "view": "view (index)"}
#: Columns whose values are whole numbers: integer ticks.
INTEGER_X = ("", "n", "view")
#: Upper bounds of higher-is-better scores: such a score is plotted as its distance to the bound.
CEILINGS = {"ssim": 1.0, "ssim_paper": 1.0, "jod": 10.0}


def _x_values(rows: list[dict], x_column: str, frames: list[str]):
    """x of each row: the frame index, or the swept column (numbers as numbers, labels as categories)."""
    if not x_column:
        index = {f: k for k, f in enumerate(frames)}
        return [index[r["frame"]] for r in rows], None
    raw = [r.get(x_column, "") for r in rows]
    try:
        return [float(v) for v in raw], None
    except ValueError:
        labels = list(dict.fromkeys(raw))
        return [labels.index(v) for v in raw], labels


def _error_axis(m: metric_table.Metric, ys: list[float]) -> tuple[list[float], str]:
    """The plotted values of metric ``m`` and the y label: an error on a log scale; a bounded score
    (SSIM, JOD) as its distance to the bound, on a log scale (so that 0.999 and 0.998 separate);
    linear where a value is not positive."""
    ceiling = CEILINGS.get(m.name)
    if ceiling is not None:
        ys, label = [ceiling - y for y in ys], f"{ceiling:g} − {m.label}" + (f" ({m.unit})" if m.unit else "")
    else:
        label = heading(m)
    return ys, label


def metric_plots(rows: list[dict], methods: list[str], frames: list[str], x_column: str = "") -> list[str]:
    """One figure per image metric: the metric against the frame (or swept variable) per method,
    averaged over the rows sharing an x (e.g. over the maps of a sweep), errors on a log scale."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    xs_all, labels = _x_values(rows, x_column, frames)
    figures = []
    for m in (m for m in metric_table.table() if m.kind in ("image", "temporal")):
        key = m.name
        fig, ax = plt.subplots(figsize=(7.0, 3.4))
        series = []
        for method in methods:
            buckets = defaultdict(list)
            for x, r in zip(xs_all, rows):
                if r["method"] == method and (v := _value(r, key)) is not None:
                    buckets[x].append(v)
            if buckets:
                xs = sorted(buckets)
                series.append((method, xs, [float(np.mean(buckets[x])) for x in xs]))
        if not series:
            plt.close(fig)
            continue
        positive = True
        y_label = heading(m)
        for method, xs, ys in series:
            ys, y_label = _error_axis(m, ys)
            positive &= all(y > 0 for y in ys)
            # Categories (materials) are not a continuum: markers only, no joining lines.
            ax.plot(
                xs,
                ys,
                marker="o",
                markersize=2.5 if not labels else 4,
                linestyle="none" if labels else "-",
                color=_colour(method),
                label=method,
            )
        if positive:
            ax.set_yscale("log")
            y_label += ", log scale"
        ax.set_xlabel(X_LABELS.get(x_column, x_column))
        if labels:
            ax.set_xticks(range(len(labels)), labels, rotation=60, ha="right", fontsize=6)
        elif x_column in INTEGER_X:
            ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_ylabel(y_label + (" (lower is better)" if m.name in CEILINGS or not m.larger_is_better else ""))
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7, ncol=2, loc="center left", bbox_to_anchor=(1.01, 0.5))
        figures.append(_img(_png(fig), f"{m.label} over {x_column or 'frames'}"))
    return figures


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
    return _scroll(
        f'<table id="rankings"><caption>rank by {html.escape(caption)} (1 = best); bold: a first place outside '
        f"the noise ({verdict.TEST}, α = {alpha:g})</caption>"
        f"<tr><th>map</th>{head}</tr>{''.join(body)}</table>"
    )


def pareto_plot(rows: list[dict], methods: list[str], error: str = "rel_rmse") -> str | None:
    """Error against sampling time, one curve per method over its light counts (mean over maps),
    both axes on a log scale.

    MCIS, the estimator most renderers use, is drawn dashed.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.0, 4.0))
    drawn, positive = False, True
    for method in methods:
        buckets = defaultdict(lambda: ([], []))
        for r in rows:
            t, e = _value(r, "sample_s"), _value(r, error)
            if r["method"] == method and t is not None and e is not None:
                buckets[int(r["n"])][0].append(t)
                buckets[int(r["n"])][1].append(e)
        if len(buckets) < 1:
            continue
        ns = sorted(buckets)
        ts = [float(np.mean(buckets[n][0])) for n in ns]
        es = [float(np.mean(buckets[n][1])) for n in ns]
        positive &= all(e > 0 for e in es) and all(t > 0 for t in ts)
        style = dict(linestyle="--") if method == "mcis" else {}
        ax.plot(ts, es, marker="o", label=method, color=_colour(method), **style)
        for n, t, e in zip(ns, ts, es):
            ax.annotate(str(n), (t, e), fontsize=6, xytext=(2, 2), textcoords="offset points")
        drawn = True
    if not drawn:
        plt.close(fig)
        return None
    m = metric_table.get(error)
    if positive:
        ax.set_xscale("log")
        ax.set_yscale("log")
    ax.set_xlabel("sampling time per frame (s)" + (", log scale" if positive else ""))
    ax.set_ylabel(heading(m) + (", log scale" if positive else ""))
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7, ncol=1, loc="center left", bbox_to_anchor=(1.01, 0.5))
    return _img(_png(fig), "error against sampling time")


def load_renders(folder: ResultFolder, frames: list[str]):
    """Per frame: (methods, renders (M, H, W, 3), gt (H, W, 3), mask) from the frame's stored renders."""
    return {frame: stored for frame in frames if (stored := folder.read_renders(frame)) is not None}


def temporal_change(renders: dict, frames: list[str]) -> dict[str, list[tuple[int, float]]]:
    """Mean |I_t − I_{t−1}| over the object for GT and each method, per consecutive frame pair."""
    series = defaultdict(list)
    for k in range(1, len(frames)):
        a, b = renders.get(frames[k - 1]), renders.get(frames[k])
        if a is None or b is None:
            continue
        mask = a[3] & b[3]
        if not mask.any():
            continue
        series["ground truth"].append((k, float(np.abs(b[2] - a[2])[mask].mean())))
        for m, method in enumerate(b[0]):
            if method in a[0]:
                prev = a[1][a[0].index(method)]
                series[method].append((k, float(np.abs(b[1][m] - prev)[mask].mean())))
    return series


def flicker_plot(series: dict) -> str | None:
    if not series:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    fig, ax = plt.subplots(figsize=(7.0, 3.4))
    for name, points in series.items():
        xs, ys = zip(*points)
        style = dict(linewidth=2.5) if name == "ground truth" else dict(linewidth=1)
        ax.plot(xs, ys, label=name, color="black" if name == "ground truth" else _colour(name), **style)
    ax.set_xlabel("frame")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ylabel = "mean |change from the previous frame| (radiance)"
    if any(y > 0 for points in series.values() for _, y in points):  # frames that never change: linear
        ax.set_yscale("log")
        ylabel += ", log scale"
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7, ncol=1, loc="center left", bbox_to_anchor=(1.01, 0.5))
    return _img(_png(fig), "temporal change of renderings vs ground truth")


def image_grid(renders: dict, frames: list[str], picks: int = 3) -> str:
    """Renderings and SSIM maps of a few frames: one row per frame, GT first."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    chosen = [f for f in frames if f in renders]
    if not chosen:
        return ""
    step = max(1, math.ceil(len(chosen) / picks))
    chosen = chosen[::step][:picks]
    methods = renders[chosen[0]][0]
    fig, axes = plt.subplots(
        2 * len(chosen), len(methods) + 1, figsize=(1.6 * (len(methods) + 1), 3.2 * len(chosen)), squeeze=False
    )
    for r, frame in enumerate(chosen):
        names, images, gt, mask = renders[frame]
        reference = torch.from_numpy(gt).permute(2, 0, 1)
        mask_t = torch.from_numpy(mask)
        exposure = metrics.display_exposure(reference[None], mask_t[None])[0]

        def show(ax, image, title):
            shown = metrics.display_image(torch.from_numpy(image), exposure).numpy()
            ax.imshow(shown)
            ax.set_title(title, fontsize=7)

        show(axes[2 * r, 0], gt, f"{frame}\nground truth")
        axes[2 * r + 1, 0].imshow(mask, cmap="gray")
        axes[2 * r + 1, 0].set_title("object mask", fontsize=7)
        ours = torch.from_numpy(images).permute(0, 3, 1, 2)
        ssim = metrics.ssim(ours, reference, mask_t)
        for m, method in enumerate(names):
            show(axes[2 * r, m + 1], images[m], method)
            axes[2 * r, m + 1].title.set_color(_colour(method))
            shown = axes[2 * r + 1, m + 1].imshow(ssim.ssim_map[m].numpy(), cmap="jet_r", vmin=0.5, vmax=1.0)
            axes[2 * r + 1, m + 1].set_title(f"SSIM {float(ssim.score[m]):.4f}", fontsize=7)
    for ax in axes.flat:
        ax.axis("off")
    bar = fig.colorbar(shown, ax=[axes[2 * r + 1, -1] for r in range(len(chosen))], fraction=0.05, pad=0.02)
    bar.set_label("SSIM", fontsize=7)
    bar.ax.tick_params(labelsize=6)
    return _img(_png(fig), "renderings and SSIM maps")


def _figure(img: str, caption: str) -> str:
    return f"<figure>{img}<figcaption>{caption}</figcaption></figure>"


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


#: The report's phases, for its progress bar.
_PHASES = ("renders", "summary", "plots", "renderings")


def write_report(folder: str | Path, title: str | None = None, progress: bool = False) -> Path:
    """Write ``folder/report.html`` from ``folder/metrics.csv`` and return its path
    (``progress``: a bar over its phases on stderr)."""
    from .progress import phase_bar

    folder = ResultFolder(folder)
    bar = phase_bar(len(_PHASES), "report", enabled=progress, unit="phase")
    rows = folder.read_metrics()
    methods = list(dict.fromkeys(r["method"] for r in rows))
    frames = list(dict.fromkeys(r["frame"] for r in rows))
    renders = load_renders(folder, frames)
    bar.update(1)
    sections: list[tuple[str, str, str]] = []  # (id, title, body)
    errors = folder.errors()
    if errors.strip():
        sections.append(("failed", "Frames that failed", "<pre>" + html.escape(errors) + "</pre>"))
    adequacy = gt_adequacy.read(folder.root)
    summary = summary_table(rows, methods) if rows else "<p>No results yet.</p>"
    sections.append(
        (
            "summary",
            "Summary",
            summary + '<p class="note">Each cell: the mean over the rows ± their sample standard deviation. '
            "<b>Bold</b>: the best mean and the methods tied with it, where a difference outside the noise "
            f"exists ({verdict.TEST}, α = {verdict.ALPHA:g}); nothing is bold where every method ties. "
            "SSIM and JOD: higher is better; RMSE, relative RMSE, flicker and the lighting errors: lower is "
            "better. RMSE is in the map's radiance units; relative RMSE is RMSE over the GT's mean.</p>",
        )
    )
    settings = folder.read_settings()
    x_column = settings.get("x_column", "")
    if rows:
        sections.append(("rankings", "Rankings", rankings_table(rows, methods)))
    bar.update(1)
    if len(frames) > 1:
        over = f"against {X_LABELS.get(x_column, x_column)}" if x_column else "over frames"
        figures = [
            _figure(
                img,
                f"{html.escape(alt.split(' over')[0])} of each method {over}"
                + (f" (mean over the rows of each {html.escape(x_column)})" if x_column else "")
                + "; errors on a log scale, SSIM and JOD as their distance to 1 and 10 (lower is better).",
            )
            for img in metric_plots(rows, methods, frames, x_column)
            for alt in [img.split('alt="')[1].split('"')[0]]
        ]
        sections.append(("metrics", f"Metrics {over}", "".join(figures)))
        # Frame-to-frame change means something only in a time sequence (not across sweep cells).
        flicker = flicker_plot(temporal_change(renders, frames)) if settings.get("temporal", True) else None
        if flicker:
            sections.append(
                (
                    "temporal",
                    "Temporal change",
                    _figure(
                        flicker,
                        "Frame-to-frame change of each method's rendering, mean over the object; the thick "
                        "black line is the ground truth's. Lines far above it flicker.",
                    ),
                )
            )
    if x_column == "n":
        body = []
        pareto = pareto_plot(rows, methods)
        if pareto:
            body.append(
                _figure(
                    pareto,
                    "Relative RMSE against sampling time; each point is one light count (labelled), averaged "
                    "over the maps; lower left is better. Dashed: Monte Carlo importance sampling.",
                )
            )
        exact = pareto_plot(rows, methods, error="lighting_diffuse")
        if exact:
            body.append(
                _figure(
                    exact,
                    "The same against the exact, renderer-free lighting error (diffuse irradiance for 256 "
                    "normals from every pixel of the map against the lights').",
                )
            )
        if body:
            sections.append(("time", "Error against time", "".join(body)))
    bar.update(1)
    grid = image_grid(renders, frames)
    if grid:
        sections.append(
            (
                "renderings",
                "Renderings and SSIM maps",
                _figure(
                    grid,
                    "A few frames: the ground truth and each method's rendering (same exposure), "
                    "below each its SSIM map against the ground truth (colour bar: SSIM, 0.5–1).",
                ),
            )
        )
    bar.update(1)
    bar.close()
    toc = "".join(f'<li><a href="#{key}">{html.escape(name)}</a></li>' for key, name, _ in sections)
    parts = [
        f"<h1>{html.escape(title or folder.root.name)}</h1>",
        verdict_html(rows, methods) if rows else "",
        f"<p>{len(frames)} frame(s) × {len(methods)} method(s), {len(rows)} result row(s).</p>",
        gt_adequacy.html_note(adequacy) if adequacy else "",
        f'<nav id="toc"><b>Contents</b><ol>{toc}</ol></nav>',
        *(f'<h2 id="{key}">{html.escape(name)}</h2>{body}' for key, name, body in sections),
    ]
    page = (
        "<!doctype html><html><head><meta charset='utf-8'><title>envstrata report</title><style>"
        + STYLE
        + "</style></head><body>"
        + "".join(parts)
        + "</body></html>"
    )
    write_text_atomic(folder.report_html, page)
    return folder.report_html


#: The pages' style: at most 1100 px of text, tables scrolling inside their box when wider.
STYLE = (
    "body{font-family:sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}"
    ".scroll{overflow-x:auto;max-width:100%}"
    "table{border-collapse:collapse;margin:0.5em 0}td,th{border:1px solid #ccc;padding:4px 8px;text-align:right}"
    "caption{text-align:left;color:#555;font-size:90%;padding:2px 0}"
    "td.best{font-weight:bold;background:#e6f4e6}td.second{font-style:italic;background:#f4f4e0}"
    "img{max-width:100%;display:block;margin:0.5em 0}figure{margin:1em 0}"
    "figcaption{color:#555;font-size:90%}.note{color:#666;font-size:90%}"
    ".verdict{font-size:130%;font-weight:bold;background:#eef4ff;border-left:6px solid #36c;padding:0.5em}"
    "nav#toc{background:#f6f6f6;padding:0.3em 1em;display:inline-block}nav#toc ol{margin:0.3em 0}"
)
