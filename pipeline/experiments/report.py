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

from . import gt_adequacy, metric_table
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


def summary_table(rows: list[dict], methods: list[str]) -> str:
    """Mean ± sample standard deviation of each metric per method; best in bold, second best in italics.
    Metrics no row has (e.g. the lighting error outside ``bench``) get no column."""
    shown = [m for m in summary_metrics() if m.always or any(_value(r, m.name) is not None for r in rows)]
    head = "".join(f"<th>{m.label}</th>" for m in shown)
    stats = {}
    for key in (m.name for m in shown):
        for method in methods:
            values = [v for r in rows if r["method"] == method and (v := _value(r, key)) is not None]
            spread = float(np.std(values, ddof=1)) if len(values) > 1 else None
            stats[key, method] = (float(np.mean(values)), spread) if values else None
    ranks = {}
    for key, larger in ((m.name, m.larger_is_better) for m in shown):
        present = [m for m in methods if stats[key, m] is not None]
        ordered = sorted(present, key=lambda m: stats[key, m][0], reverse=larger)
        for place, method in enumerate(ordered[:2]):
            ranks[key, method] = place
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
            place = ranks.get((key, method))
            cls = ' class="best"' if place == 0 else ' class="second"' if place == 1 else ""
            cells.append(f"<td{cls}>{text}</td>")
        body.append(f"<tr><th>{html.escape(method)}</th>{''.join(cells)}</tr>")
    return f'<table id="summary"><tr><th>method</th>{head}</tr>{"".join(body)}</table>'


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


def metric_plots(rows: list[dict], methods: list[str], frames: list[str], x_column: str = "") -> list[str]:
    """One figure per metric: the metric against the frame (or swept variable) per method,
    averaged over the rows sharing an x (e.g. over the maps of a sweep)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    xs_all, labels = _x_values(rows, x_column, frames)
    figures = []
    for key, label in ((m.name, m.label) for m in metric_table.table() if m.kind == "image"):
        fig, ax = plt.subplots(figsize=(6.4, 3.2))
        drawn = False
        for method in methods:
            buckets = defaultdict(list)
            for x, r in zip(xs_all, rows):
                if r["method"] == method and (v := _value(r, key)) is not None:
                    buckets[x].append(v)
            if buckets:
                xs = sorted(buckets)
                # Categories (materials) are not a continuum: markers only, no joining lines.
                ax.plot(
                    xs,
                    [float(np.mean(buckets[x])) for x in xs],
                    marker="o",
                    markersize=2.5 if not labels else 4,
                    linestyle="none" if labels else "-",
                    label=method,
                )
                drawn = True
        if not drawn:
            plt.close(fig)
            continue
        ax.set_xlabel(x_column or "frame")
        if labels:
            ax.set_xticks(range(len(labels)), labels, rotation=60, ha="right", fontsize=6)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, ncol=4)
        figures.append(_img(_png(fig), f"{label} over {x_column or 'frames'}"))
    return figures


def rankings_table(rows: list[dict], methods: list[str]) -> str:
    """Per map (Table 3/4 style): the rank of each method on mean SSIM / RMSE / JOD, 1 = best."""
    maps = list(dict.fromkeys(r.get("map") or "all" for r in rows))
    keys = [(m.name, m.larger_is_better) for m in metric_table.table() if m.paper]
    head = "".join(f"<th>{html.escape(m)}</th>" for m in methods)
    body = []
    for map_name in maps:
        ranks = {}
        for key, larger in keys:
            means = {}
            for method in methods:
                values = [
                    v
                    for r in rows
                    if (r.get("map") or "all") == map_name
                    and r["method"] == method
                    and (v := _value(r, key)) is not None
                ]
                if values:
                    means[method] = float(np.mean(values))
            for place, method in enumerate(sorted(means, key=means.get, reverse=larger), start=1):
                ranks[key, method] = place
        # One mark per map: the method of the best (lowest) mean rank over the metrics it has.
        mean_rank = {
            m: float(np.mean(r)) for m in methods if (r := [ranks[key, m] for key, _ in keys if (key, m) in ranks])
        }
        best = min(mean_rank.values()) if mean_rank else None
        cells = []
        for method in methods:
            parts = [str(ranks.get((key, method), "–")) for key, _ in keys]
            cls = ' class="best"' if best is not None and mean_rank.get(method) == best else ""
            cells.append(f"<td{cls}>{' / '.join(parts)}</td>")
        body.append(f"<tr><th>{html.escape(map_name)}</th>{''.join(cells)}</tr>")
    caption = " / ".join(k.upper() for k, _ in keys)
    return (
        f'<table id="rankings"><caption>rank by {caption} (1 = best); bold: the best mean rank</caption>'
        f"<tr><th>map</th>{head}</tr>{''.join(body)}</table>"
    )


def pareto_plot(rows: list[dict], methods: list[str], error: str = "rel_rmse") -> str | None:
    """Error against sampling time, one curve per method over its light counts (mean over maps).

    MCIS, the estimator most renderers use, is drawn as the dashed reference line.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    drawn = False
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
        style = dict(color="black", linestyle="--") if method == "mcis" else {}
        ax.plot(ts, es, marker="o", label=method, **style)
        for n, t, e in zip(ns, ts, es):
            ax.annotate(str(n), (t, e), fontsize=6, xytext=(2, 2), textcoords="offset points")
        drawn = True
    if not drawn:
        plt.close(fig)
        return None
    ax.set_xscale("log")
    ax.set_xlabel("sampling time per frame (s)")
    ax.set_ylabel(metric_table.get(error).label)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7, ncol=3)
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

    fig, ax = plt.subplots(figsize=(6.4, 3.2))
    for name, points in series.items():
        xs, ys = zip(*points)
        style = dict(color="black", linewidth=2.5) if name == "ground truth" else dict(linewidth=1)
        ax.plot(xs, ys, label=name, **style)
    ax.set_xlabel("frame")
    ax.set_ylabel("mean |frame-to-frame change|")
    if any(y > 0 for points in series.values() for _, y in points):  # frames that never change: linear
        ax.set_yscale("log")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=3)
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
            shown = axes[2 * r + 1, m + 1].imshow(ssim.ssim_map[m].numpy(), cmap="jet_r", vmin=0.5, vmax=1.0)
            axes[2 * r + 1, m + 1].set_title(f"SSIM {float(ssim.score[m]):.4f}", fontsize=7)
    for ax in axes.flat:
        ax.axis("off")
    bar = fig.colorbar(shown, ax=[axes[2 * r + 1, -1] for r in range(len(chosen))], fraction=0.05, pad=0.02)
    bar.set_label("SSIM", fontsize=7)
    bar.ax.tick_params(labelsize=6)
    return _img(_png(fig), "renderings and SSIM maps")


def write_report(folder: str | Path, title: str | None = None) -> Path:
    """Write ``folder/report.html`` from ``folder/metrics.csv`` and return its path."""
    folder = ResultFolder(folder)
    rows = folder.read_metrics()
    methods = list(dict.fromkeys(r["method"] for r in rows))
    frames = list(dict.fromkeys(r["frame"] for r in rows))
    renders = load_renders(folder, frames)
    parts = [
        f"<h1>{html.escape(title or folder.root.name)}</h1>",
        f"<p>{len(frames)} frame(s) × {len(methods)} method(s), {len(rows)} result row(s).</p>",
    ]
    errors = folder.errors()
    if errors.strip():
        parts.append("<h2>Frames that failed</h2><pre>" + html.escape(errors) + "</pre>")
    adequacy = gt_adequacy.read(folder.root)
    if adequacy:
        parts.append(gt_adequacy.html_note(adequacy))
    parts.append("<h2>Summary</h2>" + (summary_table(rows, methods) if rows else "<p>No results yet.</p>"))
    parts.append(
        '<p class="note">Each cell: the mean over the rows ± their sample standard deviation. '
        "<b>bold</b>: best, <i>italics</i>: second best per metric. "
        "SSIM and JOD: higher is better; RMSE: lower is better.</p>"
    )
    settings = folder.read_settings()
    x_column = settings.get("x_column", "")
    if rows:
        parts.append("<h2>Rankings</h2>" + rankings_table(rows, methods))
    if len(frames) > 1:
        heading = f"Metrics against {x_column}" if x_column else "Metrics over frames"
        parts.append(f"<h2>{heading}</h2>" + "".join(metric_plots(rows, methods, frames, x_column)))
        # Frame-to-frame change means something only in a time sequence (not across sweep cells).
        flicker = flicker_plot(temporal_change(renders, frames)) if settings.get("temporal", True) else None
        if flicker:
            parts.append(
                "<h2>Temporal change</h2><p>Frame-to-frame change of each method's rendering; the "
                "thick black line is the ground truth's. Lines far above it flicker.</p>" + flicker
            )
    if x_column == "n":
        pareto = pareto_plot(rows, methods)
        if pareto:
            parts.append(
                "<h2>Error against time</h2><p>Each point is one light count (labelled), averaged over "
                "the maps; lower left is better. Dashed: Monte Carlo importance sampling.</p>" + pareto
            )
        exact = pareto_plot(rows, methods, error="lighting_diffuse")
        if exact:
            parts.append(
                "<p>The same against the exact, renderer-free lighting error (diffuse irradiance for 256 "
                "normals from every pixel of the map against the lights').</p>" + exact
            )
    grid = image_grid(renders, frames)
    if grid:
        parts.append("<h2>Renderings and SSIM maps</h2>" + grid)
    page = (
        "<!doctype html><html><head><meta charset='utf-8'><title>envstrata report</title><style>"
        "body{font-family:sans-serif;max-width:1100px;margin:2em auto;color:#222}"
        "table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:4px 8px;text-align:right}"
        "td.best{font-weight:bold;background:#e6f4e6}td.second{font-style:italic;background:#f4f4e0}"
        "img{max-width:100%;display:block;margin:1em 0}.note{color:#666;font-size:90%}</style></head><body>"
        + "".join(parts)
        + "</body></html>"
    )
    write_text_atomic(folder.report_html, page)
    return folder.report_html
