"""The report's figures: every metric over frames or a swept column, error against sampling
time, the temporal change of renderings against the ground truth, and a grid of renderings."""

from __future__ import annotations

import math
from collections import defaultdict

import numpy as np
import torch

from pipeline import metrics

from . import metric_table
from .metric_table import value as _value
from .report_html import colour, heading, img, png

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
                color=colour(method),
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
        figures.append(img(png(fig), f"{m.label} over {x_column or 'frames'}"))
    return figures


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
        ax.plot(ts, es, marker="o", label=method, color=colour(method), **style)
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
    return img(png(fig), "error against sampling time")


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
        ax.plot(xs, ys, label=name, color="black" if name == "ground truth" else colour(name), **style)
    ax.set_xlabel("frame")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ylabel = "mean |change from the previous frame| (radiance)"
    if any(y > 0 for points in series.values() for _, y in points):  # frames that never change: linear
        ax.set_yscale("log")
        ylabel += ", log scale"
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7, ncol=1, loc="center left", bbox_to_anchor=(1.01, 0.5))
    return img(png(fig), "temporal change of renderings vs ground truth")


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
            axes[2 * r, m + 1].title.set_color(colour(method))
            shown = axes[2 * r + 1, m + 1].imshow(ssim.ssim_map[m].numpy(), cmap="jet_r", vmin=0.5, vmax=1.0)
            axes[2 * r + 1, m + 1].set_title(f"SSIM {float(ssim.score[m]):.4f}", fontsize=7)
    for ax in axes.flat:
        ax.axis("off")
    bar = fig.colorbar(shown, ax=[axes[2 * r + 1, -1] for r in range(len(chosen))], fraction=0.05, pad=0.02)
    bar.set_label("SSIM", fontsize=7)
    bar.ax.tick_params(labelsize=6)
    return img(png(fig), "renderings and SSIM maps")
