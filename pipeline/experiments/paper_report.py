"""``DIR/report.html`` of ``envstrata paper``: every table and figure as a CSV / PNG, and one page.

:func:`build` reads the experiments' folders (whatever of them exists: a partial run gives a
partial report), writes ``DIR/tables/*.csv`` and ``DIR/figures/*.png`` and the page that
embeds them, with the paper's numbers beside ours and the verdict on each claim.
"""

from __future__ import annotations

import base64
import csv
import html
import io as stdio
import re
from pathlib import Path

from pipeline.core.atomic import write_bytes_atomic, write_text_atomic

from . import gt_adequacy
from . import paper_tables as T
from .paper import FIG6_MATERIAL, PAPER_MACHINE, SCENES3, paper_methods
from .paper_direct import gather
from .report import load_renders
from .report_html import STYLE, colour, scroll
from .report_plots import image_grid, metric_plots
from .report_tables import verdict_html
from .result_folder import ResultFolder
from .spec import compared_methods

#: Every table's CSV (under DIR/tables/) and what of the paper it is.
TABLES = {
    "table2_materials": "Table 2: per map, mean and variance over Table 1's materials (ball, no shadows)",
    "table3_rotation": "Table 3 / Fig. 7: per map, mean and variance over the rotations, rank (girl)",
    "table3_vs_paper": "Table 3: average rank over the maps, ours beside the paper's",
    "fig8_rotation_curves": "Fig. 8: one map's metrics over the rotation angles",
    "table4_maps": "Table 4: per map (tableset), best (rank 1) and second best (rank 2), average-rank rows",
    "table4_vs_paper": "Table 4: average rank, ours beside the paper's last row",
    "fig10_viewpoints": "Fig. 10: metrics per view, girl / tableset / tree",
    "fig11_samples": "Fig. 11: metrics against the sample number, three scenes",
    "fig12_sequence": "Fig. 12: metrics per frame of the sequence (girl)",
    "fig12_summary": "Fig. 12: per method, mean and variance over the frames (flicker too), rank",
    "table5_timing": "Table 5: seconds to sample 300 lights, median over the maps, beside the paper's",
    "ablation_tmms": "Ablation: tmms variants, exact lighting error, mean over the Table 4 maps",
    "ablation_tmms_per_map": "Ablation: every (variant, map)",
    "noise": "Noise: the best-worst spread of each metric against its spread over rotations / views",
    "claims": "Claims: the verdicts",
}


#: Tables whose rows the page does not repeat (their figures or summaries show them).
LINK_ONLY = ("fig8_rotation_curves", "fig10_viewpoints", "fig11_samples", "fig12_sequence", "ablation_tmms_per_map")


def write_csv(path: Path, rows: list[dict]) -> None:
    fields = list(dict.fromkeys(k for r in rows for k in r))
    buffer = stdio.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=fields, lineterminator="\n", restval="")
    writer.writeheader()
    writer.writerows(rows)
    write_text_atomic(path, buffer.getvalue())


def html_table(rows: list[dict], skip=("sha256",)) -> str:
    """``rows`` as an HTML table; a value whose ``<column>_rank`` is 1 is bold, 2 italic."""
    if not rows:
        return "<p><i>No rows yet.</i></p>"
    fields = [k for k in dict.fromkeys(k for r in rows for k in r) if k not in skip]
    body = []
    for r in rows:
        cells = []
        for k in fields:
            rank = r.get(f"{k}_rank") or (r.get(k) if k.endswith("_rank") else "")
            cls = ' class="best"' if rank == "1" else ' class="second"' if rank == "2" else ""
            extra = ' class="extra"' if k == "method" and r.get("in_paper") == "no" else ""
            text = html.escape(str(r.get(k, "")))
            if k == "method" and r.get("in_paper") == "no":
                text += " <small>(not in the paper)</small>"
            cells.append(f"<td{cls or extra}>{text}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    head = "".join(f"<th>{html.escape(k)}</th>" for k in fields)
    return scroll(f"<table><tr>{head}</tr>{''.join(body)}</table>")


def _save_figure(img: str, path: Path) -> str:
    """Write the PNG embedded in an ``<img>`` tag of pipeline.experiments.report to ``path``; return the tag."""
    match = re.search(r'src="data:image/png;base64,([^"]+)"', img)
    if match:
        path.parent.mkdir(parents=True, exist_ok=True)
        write_bytes_atomic(path, base64.b64decode(match.group(1)))
    return img


def _rows(folder: Path, extra: dict | None = None) -> list[dict]:
    results = ResultFolder(folder)
    if not results.metrics_csv.is_file():
        return []
    return [{**r, **(extra or {})} for r in results.read_metrics()]


def _figures(rows: list[dict], x_column: str, stem: Path, title: str) -> list[str]:
    """pipeline.experiments.report's metric curves of ``rows``, saved as ``stem_<metric>.png``."""
    if not rows:
        return []
    methods = T.methods_of(rows)
    frames = list(dict.fromkeys(r["frame"] for r in rows))
    out = []
    for img in metric_plots(rows, methods, frames, x_column):
        metric = re.search(r'alt="([^"]*?) over', img).group(1)
        name = re.sub(r"[^a-z0-9]+", "_", metric.lower()).strip("_")
        out.append(
            f"<figure>{_save_figure(img, stem.with_name(f'{stem.name}_{name}.png'))}"
            f"<figcaption>{html.escape(title)}: {html.escape(metric)}</figcaption></figure>"
        )
    return out


def _fig7(table3: list[dict], path: Path) -> str:
    """Fig. 7: mean ± standard deviation over the rotations, per map and method (SSIM, RMSE)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from .report_html import png

    maps = list(dict.fromkeys(r["map"] for r in table3))
    methods = T.methods_of(table3)
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.6))
    for ax, key, label in zip(axes, ("ssim", "rmse"), ("SSIM", "RMSE (radiance)")):
        for k, method in enumerate(methods):
            cells = [next(r for r in table3 if r["map"] == g and r["method"] == method) for g in maps]
            mean = [float(c[key]) if c.get(key) else np.nan for c in cells]
            sd = [float(c[f"{key}_var"]) ** 0.5 if c.get(f"{key}_var") else 0.0 for c in cells]
            ax.errorbar(
                np.arange(len(maps)) + (k - len(methods) / 2) * 0.08,
                mean,
                yerr=sd,
                fmt="o",
                markersize=3,
                color=colour(method),
                label=method,
            )
        ax.set_xticks(range(len(maps)), maps, rotation=45, ha="right", fontsize=7)
        ax.set_xlabel("map")
        ax.set_ylabel(label + " over the rotations")
        ax.grid(alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, fontsize=7, loc="center left", bbox_to_anchor=(1.0, 0.5), title="method")
    fig.tight_layout()
    img = f'<img alt="Fig. 7: mean and standard deviation over rotations" src="data:image/png;base64,{png(fig)}">'
    caption = (
        "Fig. 7: per map (x) and method (colour), the mean of SSIM (left) and RMSE (right, radiance units) over "
        "the map's rotations; bars: ± one standard deviation over the rotations. Higher SSIM, lower RMSE is better."
    )
    return f"<figure>{_save_figure(img, path)}<figcaption>{html.escape(caption)}</figcaption></figure>"


def _link(name: str) -> str:
    return f'<p class="csv"><a href="tables/{name}.csv">tables/{name}.csv</a> — {html.escape(TABLES[name])}</p>'


def build(out: Path, *, quick: bool, machine: str, fig8_map: str | None, settings_note: str) -> Path:
    """Write every table, figure and ``out/report.html`` from the experiment folders under ``out``."""
    tables_dir, figures_dir = out / "tables", out / "figures"
    tables_dir.mkdir(parents=True, exist_ok=True)
    figures_dir.mkdir(parents=True, exist_ok=True)
    tables: dict[str, list[dict]] = {}
    sections: list[str] = []
    sources: dict[str, tuple[str, dict]] = {}
    noise: list[dict] = []

    toc: list[tuple[str, str]] = []

    def section(title: str, names: list[str], body: list[str], rows: list[dict] | None = None) -> None:
        key = f"s{len(toc) + 1}"
        toc.append((key, title))
        parts = [f'<h2 id="{key}">{html.escape(title)}</h2>']
        if rows:
            parts.append(verdict_html(rows, T.methods_of(rows)))
        for name in names:
            if name in tables:
                write_csv(tables_dir / f"{name}.csv", tables[name])
                parts.append(_link(name) + ("" if name in LINK_ONLY else html_table(tables[name])))
        sections.append(
            "".join(parts + body)
            if any(n in tables for n in names) or body
            else "".join(parts) + "<p><i>Not run yet.</i></p>"
        )

    # Table 2 / Fig. 6: materials on the ball.
    rows = _rows(out / "materials")
    body = []
    if rows:
        t2 = T.aggregate(rows, "map")
        tables["table2_materials"] = t2 + T.average_rank_row(t2, "map")
        frames = [r["frame"] for r in rows if r.get("material") == FIG6_MATERIAL and r["method"] == rows[0]["method"]]
        grid = image_grid(load_renders(ResultFolder(out / "materials"), frames), frames, picks=max(1, len(frames)))
        if grid:
            body.append(
                "<h3>Fig. 6: SSIM maps, Phong ks = 0.6, ns = 10</h3>"
                + _save_figure(grid, figures_dir / "fig6_ssim_maps.png")
            )
    section("Table 2, Fig. 6 — materials, no shadows (ball)", ["table2_materials"], body, rows)

    # Table 3 / Fig. 7 / Fig. 8: rotations.
    rows = _rows(out / "rotation")
    body = []
    if rows:
        t3 = T.aggregate(rows, "map")
        tables["table3_rotation"] = t3 + T.average_rank_row(t3, "map")
        tables["table3_vs_paper"] = T.side_by_side(T.average_ranks(t3), T.paper_average_ranks_table3())
        sources["rotation"] = ("table3_rotation.csv: average rank over the maps", T.candidate_ranks(rows, "map"))
        noise += T.noise(rows, ("map", "angle"), "rotation")
        body.append("<h3>Fig. 7</h3>" + _fig7(t3, figures_dir / "fig7_rotation.png"))
        chosen = fig8_map if fig8_map in {r["map"] for r in rows} else rows[0]["map"]
        fig8 = [r for r in rows if r["map"] == chosen]
        tables["fig8_rotation_curves"] = T.curves(fig8, ("map", "angle"))
        body += [
            f"<h3>Fig. 8: {html.escape(chosen)}</h3>",
            _link("fig8_rotation_curves"),
            *_figures(fig8, "angle", figures_dir / "fig8", f"Fig. 8, {chosen}"),
        ]
    section("Table 3, Fig. 7, Fig. 8 — rotating the maps (girl)", ["table3_rotation", "table3_vs_paper"], body, rows)
    if "fig8_rotation_curves" in tables:
        write_csv(tables_dir / "fig8_rotation_curves.csv", tables["fig8_rotation_curves"])

    # Table 4: every map, tableset.
    rows = _rows(out / "maps")
    if rows:
        t4 = T.aggregate(rows, "map", spread=False)
        tables["table4_maps"] = t4 + T.average_rank_row(t4, "map")
        tables["table4_vs_paper"] = T.side_by_side(T.average_ranks(t4), T.paper_average_ranks_table4())
        sources["quality"] = ("table4_maps.csv: average rank over the maps", T.candidate_ranks(rows, "map"))
    section("Table 4 — every map (tableset)", ["table4_maps", "table4_vs_paper"], [], rows)

    # Fig. 10 and Fig. 11: three scenes.
    for key, stem, x, title in (
        ("viewpoint", "fig10_viewpoints", "view", "Fig. 10 — viewpoints"),
        ("samples", "fig11_samples", "n", "Fig. 11 — sample number"),
    ):
        rows, body = [], []
        for scene in SCENES3:
            mine = _rows(out / f"{key}_{scene}", {"scene": scene})
            rows += mine
            body += _figures(mine, x, figures_dir / f"{stem}_{scene}", f"{title.split(' —')[0]}, {scene}")
        if rows:
            tables[stem] = T.curves(rows, ("scene", "map", x))
            sources[key] = (
                f"{stem}.csv: rank per (scene, {x}) averaged",
                T.candidate_ranks(rows, cell_keys=("scene", x)),
            )
            if key == "viewpoint":
                noise += T.noise(rows, ("scene", "view"), "viewpoint")
        section(title, [stem], body, rows)

    # Fig. 12 / 13: the sequence.
    rows = _rows(out / "sequence")
    body = []
    if rows:
        tables["fig12_sequence"] = T.curves(rows, ("frame",))
        tables["fig12_summary"] = [{k: v for k, v in r.items() if k != "_all"} for r in T.aggregate(rows, "_all")]
        sources["sequence"] = (
            "fig12_sequence.csv: rank per frame averaged",
            T.candidate_ranks(rows, cell_keys=("frame",)),
        )
        body += _figures(rows, "", figures_dir / "fig12", "Fig. 12")
        frames = list(dict.fromkeys(r["frame"] for r in rows))
        grid = image_grid(load_renders(ResultFolder(out / "sequence"), frames), frames, picks=3)
        if grid:
            body.append(
                "<h3>Fig. 13: three frames, renders and SSIM maps</h3>"
                + _save_figure(grid, figures_dir / "fig13_sequence_frames.png")
            )
    section("Fig. 12, Fig. 13 — the environment sequence (girl)", ["fig12_summary", "fig12_sequence"], body, rows)

    # Table 5 and the ablation (renderer-free).
    timing = gather(out / "timing", _map_names(out / "timing"))
    if timing:
        tables["table5_timing"] = T.timing_table(timing, machine)
    section(
        "Table 5 — sampling time",
        ["table5_timing"],
        [f"<p>Ours: {html.escape(machine)}. The paper's: {html.escape(PAPER_MACHINE)}.</p>"] if timing else [],
    )
    ablation = gather(out / "ablation", _map_names(out / "ablation"))
    if ablation:
        tables["ablation_tmms"] = T.ablation_table(ablation)
        tables["ablation_tmms_per_map"] = ablation
    section("Ablation — tmms variants (exact lighting error)", ["ablation_tmms", "ablation_tmms_per_map"], [])

    tables["noise"] = noise
    section(
        "Noise — does the spread between methods exceed the variation?",
        ["noise"],
        [
            '<p class="note">spread: best minus worst of the paper\'s methods (mean over the cells); noise_sd: the '
            "methods' median standard deviation over the cells (rotations × maps, views × scenes); paired_t: the "
            "best-minus-worst difference per cell over its standard error.</p>"
        ],
    )
    folders = sorted((ResultFolder(p) for p in out.iterdir() if p.is_dir()), key=lambda f: f.gt_adequacy_json)
    notes = [
        f"<tr><th>{html.escape(f.root.name)}</th><td style='text-align:left'>{gt_adequacy.html_note(d)}</td></tr>"
        for f in folders
        if (d := gt_adequacy.read(f.root))
    ]
    sections.insert(
        0,
        '<h2 id="gt">Ground truth adequacy</h2>'
        + (scroll(f"<table>{''.join(notes)}</table>") if notes else "<p><i>Not run yet.</i></p>"),
    )
    entries = [("claims", "Claims"), ("gt", "Ground truth adequacy"), *toc]
    contents = "".join(f'<li><a href="#{key}">{html.escape(name)}</a></li>' for key, name in entries)
    tables["claims"] = T.claims(sources)
    claims_html = _claims_html(tables["claims"], quick)
    write_csv(tables_dir / "claims.csv", tables["claims"])

    banner = (
        '<p class="provisional"><b>PROVISIONAL</b>: a <code>--quick</code> run (few maps, rotations and views, '
        "small renders and ground truth); these verdicts are no finding.</p>"
        if quick
        else ""
    )
    page = (
        "<!doctype html><html><head><meta charset='utf-8'><title>envstrata paper</title><style>"
        + STYLE
        + "table{font-size:85%}td,th{padding:3px 6px}td.extra{color:#777}.csv{color:#666;font-size:90%}"
        ".provisional{background:#fde;padding:0.6em;border:2px solid #c03}"
        "</style></head><body><h1>The paper's evaluation (Feng et al., Section 4)</h1>"
        + banner
        + f'<nav id="toc"><b>Contents</b><ol>{contents}</ol></nav>'
        + f"<p>{html.escape(settings_note)}</p><p>Machine: {html.escape(machine)}.</p>"
        + '<p class="note">Ranks are among the paper\'s six methods (1 = best; bold: best, italics: second). '
        + html.escape(", ".join(m for m in compared_methods(temporal=True) if m not in paper_methods()))
        + " are extra rows, not in the paper, unranked. JOD (ColorVideoVDP) "
        "stands in for HDR-VDP2's MOS. lighting_diffuse / lighting_cos20: the exact, renderer-free lighting "
        "error (pipeline.metrics.lighting_error).</p>" + claims_html + "".join(sections) + "</body></html>"
    )
    path = out / "report.html"
    write_text_atomic(path, page)
    return path


def _map_names(folder: Path) -> list[str]:
    return sorted(p.stem for p in (folder / "maps").glob("*.csv")) if (folder / "maps").is_dir() else []


def _claims_html(rows: list[dict], quick: bool) -> str:
    rule = (
        "<p class='note'>Rule: each claim is judged for tmms (the tuned default) and for tmms_paper (the "
        "paper's pipeline as stated), each ranked among the paper's five other methods in tmms's column "
        "(the other one left out), by its average rank against the best other's. "
        f'"Comparable or better" holds if it is best or within {T.COMPARABLE_RANKS} rank on every metric, '
        'partly if on some. "More robust" / "best" holds if it has the best average rank on every metric, '
        "partly if on some (or comparable on all).</p>"
    )
    title = '<h2 id="claims">Claims' + (" — provisional (--quick)" if quick else "") + "</h2>"
    if not rows:
        return title + "<p><i>No experiment has finished yet.</i></p>"
    marked = [dict(r, verdict=("provisional: " if quick else "") + r["verdict"]) for r in rows]
    return title + _link("claims") + rule + html_table(marked)
