"""``report.html``: one self-contained page per result folder that shows who won.

Reads ``metrics.csv`` (and, when present, the per-frame renders in ``frames/*.npz``)
and writes plots of every metric over frames (the paper's Fig. 12), a temporal-flicker
figure (time sequences only), a table of mean ± standard deviation per method with the best
and second best marked, and a grid of renderings and SSIM maps. Images are embedded as base64 PNG, so the file
can be mailed or opened anywhere. Its tables are :mod:`.report_tables`, its figures
:mod:`.report_plots`, the HTML pieces :mod:`.report_html`.
"""

from __future__ import annotations

import html
from collections import defaultdict
from pathlib import Path

import numpy as np

from pipeline.core.atomic import write_text_atomic

from . import gt_adequacy, verdict
from .report_html import STYLE, figure
from .report_plots import X_LABELS, flicker_plot, image_grid, metric_plots, pareto_plot
from .report_tables import rankings_table, summary_table, verdict_html
from .result_folder import ResultFolder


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
            figure(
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
                    figure(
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
                figure(
                    pareto,
                    "Relative RMSE against sampling time; each point is one light count (labelled), averaged "
                    "over the maps; lower left is better. Dashed: Monte Carlo importance sampling.",
                )
            )
        exact = pareto_plot(rows, methods, error="lighting_diffuse")
        if exact:
            body.append(
                figure(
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
                figure(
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
