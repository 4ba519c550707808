"""``envstrata paper``'s tables: the paper's tables and figures as CSVs, the noise and the claims.

Everything here is computed from the experiments' ``metrics.csv`` rows (and the rows of
:mod:`pipeline.experiments.paper_direct`), so a table can be rebuilt from a result folder at any time.
Ranks are among the paper's six methods (:func:`pipeline.experiments.paper.paper_methods`), 1 = best,
ties sharing the better rank; the extra rows (tmms_paper, median cut, MCIS, tmms_temporal) carry their
values, no rank. The claims are judged for each of :data:`CANDIDATES` in turn, ranked among the
paper's baselines with the other candidate left out (:func:`ranked_for`).
"""

from __future__ import annotations

import statistics
from collections import defaultdict

import numpy as np

from . import metric_table
from .metric_table import value as _value
from .paper import PAPER_TABLE3, PAPER_TABLE4_AVERAGE_RANK, PAPER_TABLE5_S, paper_methods

#: The metrics a verdict is taken on: the paper's image metrics, then the renderer-free one.
IMAGE_METRICS = metric_table.names(paper=True)
LIGHTING_METRICS = metric_table.names("lighting")
#: A method's average rank within this of the best one counts as comparable.
COMPARABLE_RANKS = 0.5
#: The methods the claims are judged for: the tuned default and the paper's pipeline as stated.
CANDIDATES = ("tmms", "tmms_paper")


def ranked_for(candidate: str) -> tuple[str, ...]:
    """The methods ranked when judging ``candidate``: the paper's baselines and ``candidate`` in tmms's
    column, the other candidates left out (neither is "the state of the art" the other is judged against)."""
    return tuple(candidate if m == "tmms" else m for m in paper_methods())  # tmms_paper is not in the paper


def table_metrics() -> tuple[str, ...]:
    """The metrics of the tables: every entry of the metric table but the times (the paper's three,
    with JOD standing in for HDR-VDP2's MOS, the exact lighting error and, in a time sequence, the flicker)."""
    return tuple(m.name for m in metric_table.table() if m.kind != "time")


def present(rows: list[dict], keys=None) -> list[str]:
    """The metrics of ``keys`` (default: :func:`table_metrics`) that some row has."""
    return [k for k in (table_metrics() if keys is None else keys) if any(_value(r, k) is not None for r in rows)]


def methods_of(rows: list[dict]) -> list[str]:
    """The methods of ``rows``: the paper's first, in its order, then the others."""
    seen = list(dict.fromkeys(r["method"] for r in rows))
    return [m for m in paper_methods() if m in seen] + [m for m in seen if m not in paper_methods()]


def ranks(means: dict[str, float], larger: bool, ranked_methods: tuple[str, ...] | None = None) -> dict[str, int]:
    """1 + how many of the ranked methods (default: the paper's) are strictly better; only they are ranked."""
    ranked_methods = paper_methods() if ranked_methods is None else ranked_methods
    ranked = {m: v for m, v in means.items() if m in ranked_methods}
    sign = -1.0 if larger else 1.0
    return {m: 1 + sum(sign * w < sign * v for w in ranked.values()) for m, v in ranked.items()}


def aggregate(
    rows: list[dict], group: str, spread: bool = True, ranked_methods: tuple[str, ...] | None = None
) -> list[dict]:
    """Per ``group`` value (e.g. map) and method: the mean (and sample variance, with ``spread``)
    of each metric over its rows, and its rank among ``ranked_methods`` (default: the paper's) on the mean."""
    keys = present(rows)
    methods = methods_of(rows)
    cells = defaultdict(lambda: defaultdict(list))
    for r in rows:
        for key in keys:
            if (v := _value(r, key)) is not None:
                cells[r.get(group, ""), r["method"]][key].append(v)
    out = []
    for g in dict.fromkeys(r.get(group, "") for r in rows):
        means = {key: {m: float(np.mean(cells[g, m][key])) for m in methods if cells[g, m][key]} for key in keys}
        order = {key: ranks(means[key], metric_table.get(key).larger_is_better, ranked_methods) for key in keys}
        for m in methods:
            row = {group: g, "method": m, "in_paper": "yes" if m in paper_methods() else "no"}
            for key in keys:
                values = cells[g, m][key]
                row[key] = f"{means[key][m]:.6g}" if values else ""
                if spread:
                    row[f"{key}_var"] = f"{np.var(values, ddof=1):.3g}" if len(values) > 1 else ""
                row[f"{key}_rank"] = str(order[key].get(m, ""))
            out.append(row)
    return out


def average_rank_row(table: list[dict], group: str) -> list[dict]:
    """Table 4's last row: each paper method's rank averaged over the groups, per metric."""
    keys = [k[: -len("_rank")] for k in table[0] if k.endswith("_rank")] if table else []
    out = []
    for m in paper_methods():
        mine = [r for r in table if r["method"] == m]
        if not mine:
            continue
        row = {group: "average rank", "method": m, "in_paper": "yes"}
        for key in keys:
            values = [int(r[f"{key}_rank"]) for r in mine if r.get(f"{key}_rank")]
            row[f"{key}_rank"] = f"{np.mean(values):.3g}" if values else ""
        out.append(row)
    return out


def average_ranks(table: list[dict], ranked_methods: tuple[str, ...] | None = None) -> dict[str, dict[str, float]]:
    """{metric: {method: average rank}} of an :func:`aggregate` table (the ranked methods, default the paper's)."""
    keys = [k[: -len("_rank")] for k in table[0] if k.endswith("_rank")] if table else []
    return {
        key: {
            m: float(np.mean(v))
            for m in (paper_methods() if ranked_methods is None else ranked_methods)
            if (v := [int(r[f"{key}_rank"]) for r in table if r["method"] == m and r.get(f"{key}_rank")])
        }
        for key in keys
    }


def cell_ranks(
    rows: list[dict], cell_keys: tuple[str, ...], ranked_methods: tuple[str, ...] | None = None
) -> dict[str, dict[str, float]]:
    """{metric: {method: rank averaged over the cells}}: each cell (a frame: a view, an N, ...)
    ranks the ranked methods (default: the paper's) on its own."""
    cells = [dict(r, _cell="|".join(r.get(k, "") for k in cell_keys)) for r in rows]
    return average_ranks(aggregate(cells, "_cell", spread=False, ranked_methods=ranked_methods), ranked_methods)


def candidate_ranks(rows: list[dict], group: str | None = None, cell_keys: tuple[str, ...] = ()) -> dict:
    """{candidate: {metric: {method: average rank}}} for the claims: per :data:`CANDIDATES` entry with rows,
    the ranks among :func:`ranked_for` it — averaged over the ``group`` values of :func:`aggregate`
    (Tables 3–4: per map), or over the cells of ``cell_keys`` (:func:`cell_ranks`: per view, N, frame)."""
    out = {}
    for candidate in CANDIDATES:
        if not any(r["method"] == candidate for r in rows):
            continue
        ranked = ranked_for(candidate)
        if group is not None:
            out[candidate] = average_ranks(aggregate(rows, group, spread=False, ranked_methods=ranked), ranked)
        else:
            out[candidate] = cell_ranks(rows, cell_keys, ranked)
    return out


def paper_average_ranks_table3() -> dict[str, dict[str, float]]:
    """Table 3's ranks averaged over its seven maps, per metric (MOS under ``jod``)."""
    out = {}
    for slot, key in enumerate(("ssim", "rmse", "jod")):
        out[key] = {m: float(np.mean([PAPER_TABLE3[g][m][slot] for g in PAPER_TABLE3])) for m in paper_methods()}
    return out


def paper_average_ranks_table4() -> dict[str, dict[str, float]]:
    return {
        key: {m: PAPER_TABLE4_AVERAGE_RANK[m][slot] for m in paper_methods()}
        for slot, key in enumerate(("ssim", "rmse", "jod"))
    }


def side_by_side(ours: dict, paper: dict) -> list[dict]:
    """Our average ranks next to the paper's, per paper method (metrics both have)."""
    keys = [k for k in ("ssim", "ssim_paper", "rmse", "jod") if k in ours or k in paper] + [
        k for k in LIGHTING_METRICS if k in ours
    ]
    out = []
    for m in paper_methods():
        row = {"method": m}
        for key in keys:
            if key in ours:
                row[f"ours_{key}"] = f"{ours[key][m]:.3g}" if m in ours[key] else ""
            if key in paper:
                row[f"paper_{key if key != 'jod' else 'mos'}"] = f"{paper[key][m]:.3g}"
        out.append(row)
    return out


def curves(rows: list[dict], columns: tuple[str, ...], extra: dict | None = None) -> list[dict]:
    """The rows of a figure: its x columns, the method and the metrics, plus ``extra`` columns."""
    keys = present(rows)
    return [
        {
            **(extra or {}),
            **{c: r.get(c, "") for c in columns},
            "method": r["method"],
            "in_paper": "yes" if r["method"] in paper_methods() else "no",
            **{k: r.get(k, "") for k in keys},
        }
        for r in rows
    ]


def parse_stage_seconds(text: str) -> dict[str, float]:
    """A timing row's ``stage_s`` ("tonemap=0.010 meanshift=0.420 ...") as {stage: seconds}."""
    return {k: float(v) for k, v in (item.split("=", 1) for item in text.split())}


def timing_table(rows: list[dict], machine: str) -> list[dict]:
    """Table 5: median (and max) seconds per method over the maps, beside the paper's; the median
    process CPU seconds (all threads) and CPU / wall ratio, the threads, and for samplers that time
    their stages (tmms, tmms_paper) each stage's median seconds over the maps."""
    per, cpu, ratio, threads = defaultdict(list), defaultdict(list), defaultdict(list), defaultdict(set)
    stages = defaultdict(lambda: defaultdict(list))
    for r in rows:
        per[r["method"]].append(float(r["sample_s"]))
        if r.get("cpu_s"):  # rows of a run before the fresh-process timing have none
            cpu[r["method"]].append(float(r["cpu_s"]))
            ratio[r["method"]].append(float(r["cpu_s"]) / max(float(r["sample_s"]), 1e-9))
            threads[r["method"]].add(r["threads"])
        for stage, seconds in parse_stage_seconds(r.get("stage_s") or "").items():
            stages[r["method"]][stage].append(seconds)
    loads = [float(r["load_average"]) for r in rows if r.get("load_average")]
    return [
        {
            "method": m,
            "in_paper": "yes" if m in paper_methods() else "no",
            "maps": str(len(per[m])),
            "median_s": f"{statistics.median(per[m]):.4f}",
            "max_s": f"{max(per[m]):.4f}",
            "median_cpu_s": f"{statistics.median(cpu[m]):.4f}" if cpu[m] else "",
            "median_cpu_over_wall": f"{statistics.median(ratio[m]):.2f}" if ratio[m] else "",
            "threads": "/".join(sorted(threads[m])),
            "median_stage_s": " ".join(f"{k}={statistics.median(v):.3f}" for k, v in stages[m].items()),
            "paper_s": f"{PAPER_TABLE5_S[m]:.3f}" if m in PAPER_TABLE5_S else "",
            "machine": machine,
            "load_average": f"{min(loads):.2f}-{max(loads):.2f}" if loads else "",
        }
        for m in methods_of(rows)
    ]


def ablation_table(rows: list[dict]) -> list[dict]:
    """Mean lighting error per tmms variant over the maps, and its change against tmms."""
    per = defaultdict(lambda: defaultdict(list))
    for r in rows:
        for key in LIGHTING_METRICS:
            per[r["variant"]][key].append(float(r[key]))
    base = {key: float(np.mean(per["tmms"][key])) for key in LIGHTING_METRICS} if "tmms" in per else {}
    out = []
    for variant, values in per.items():
        row = {"variant": variant, "maps": str(len(values[LIGHTING_METRICS[0]]))}
        for key in LIGHTING_METRICS:
            mean = float(np.mean(values[key]))
            row[key] = f"{mean:.6g}"
            row[f"{key}_vs_tmms"] = f"{mean / base[key] - 1:+.1%}" if base.get(key) else ""
        out.append(row)
    return out


def noise(rows: list[dict], cell_keys: tuple[str, ...], source: str) -> list[dict]:
    """Per metric: how far the spread between the best and worst paper method (of the means over the
    cells) exceeds the noise — the methods' median standard deviation over the cells (rotations,
    views) — and the paired t of best against worst (mean per-cell difference / its standard error)."""
    out = []
    for key in present(rows):
        per = defaultdict(dict)
        for r in rows:
            if r["method"] in paper_methods() and (v := _value(r, key)) is not None:
                per[r["method"]]["|".join(r.get(k, "") for k in cell_keys)] = v
        if len(per) < 2:
            continue
        means = {m: float(np.mean(list(c.values()))) for m, c in per.items()}
        larger = metric_table.get(key).larger_is_better
        best, worst = (max if larger else min)(means, key=means.get), (min if larger else max)(means, key=means.get)
        spread = abs(means[best] - means[worst])
        sd = float(np.median([np.std(list(c.values()), ddof=1) for c in per.values() if len(c) > 1] or [0.0]))
        shared = sorted(set(per[best]) & set(per[worst]))
        diff = np.array([per[best][c] - per[worst][c] for c in shared])
        se = float(np.std(diff, ddof=1) / np.sqrt(len(diff))) if len(diff) > 1 else 0.0
        out.append(
            {
                "source": source,
                "metric": key,
                "cells": str(len(shared)),
                "best": best,
                "worst": worst,
                "spread": f"{spread:.4g}",
                "noise_sd": f"{sd:.4g}",
                "spread_over_noise": f"{spread / sd:.3g}" if sd > 0 else "",
                # A difference constant to rounding has no noise: t is undefined, not huge.
                "paired_t": f"{abs(diff.mean()) / se:.3g}" if se > 1e-9 * abs(diff.mean()) else "",
            }
        )
    return out


# ---------------------------------------------------------------------- claims


def _standing(avg: dict[str, float], candidate: str) -> tuple[str, float, float, str]:
    """('best' | 'comparable' | 'behind', the candidate's rank, the best other method's rank, its name)."""
    mine = avg[candidate]
    who = min((m for m in avg if m != candidate), key=avg.get)
    other = avg[who]
    standing = "best" if mine <= other else "comparable" if mine <= other + COMPARABLE_RANKS else "behind"
    return standing, mine, other, who


def rank_verdict(
    avg: dict[str, dict[str, float]], metrics: tuple[str, ...], need_best: bool, candidate: str = "tmms"
) -> tuple[str, str]:
    """A claim on average ranks (``candidate`` among the methods of ``avg``) over ``metrics``.

    ``need_best`` ("more robust", "best"): holds if the candidate has the best average rank on every
    metric, holds partly if on some or if it is comparable (within COMPARABLE_RANKS) on all; otherwise
    ("comparable or better"): holds if best or comparable on every metric, partly if on some."""
    metrics = [k for k in metrics if k in avg and candidate in avg[k] and len(avg[k]) > 1]
    if not metrics:
        return "not measured", "no rows"
    standing = {k: _standing(avg[k], candidate) for k in metrics}
    numbers = "; ".join(
        f"{k}: {candidate} {s[1]:.2f} vs best other {s[2]:.2f} {s[3]} ({s[0]})" for k, s in standing.items()
    )
    best = [k for k, s in standing.items() if s[0] == "best"]
    fine = [k for k, s in standing.items() if s[0] != "behind"]
    if need_best:
        verdict = (
            "holds"
            if len(best) == len(metrics)
            else "holds partly"
            if best or len(fine) == len(metrics)
            else "does not hold"
        )
    else:
        verdict = "holds" if len(fine) == len(metrics) else "holds partly" if fine else "does not hold"
    return verdict, numbers


def claims(sources: dict[str, tuple[str, dict]]) -> list[dict]:
    """The claims of the abstract and Section 4 with verdicts, per candidate (:data:`CANDIDATES`).
    ``sources``: claim key → (where the numbers come from, {candidate: {metric: {method: average
    rank}}}, as :func:`candidate_ranks` gives)."""
    wording = {
        "quality": ("Comparable or better SSIM / RMSE / MOS than the state of the art (abstract, Table 4)", False),
        "rotation": ("More robust to environment rotation (abstract, Sec. 4.2, Table 3)", True),
        "viewpoint": ("More robust to viewpoint (abstract, Sec. 4.4, Fig. 10)", True),
        "samples": ("More robust to the sample number (abstract, Sec. 4.5, Fig. 11)", True),
        "sequence": ("Best on the environment sequence (Sec. 4.6, Fig. 12)", True),
    }
    out = []
    for key, (claim, need_best) in wording.items():
        if key not in sources:
            continue
        source, per_candidate = sources[key]
        for candidate, avg in per_candidate.items():
            for axis, metrics in (
                ("image metrics (SSIM, RMSE, JOD)", IMAGE_METRICS),
                ("exact lighting error (not in the paper)", LIGHTING_METRICS),
            ):
                verdict, numbers = rank_verdict(avg, metrics, need_best, candidate)
                out.append(
                    {
                        "claim": claim,
                        "method": candidate,
                        "axis": axis,
                        "source": source,
                        "verdict": verdict,
                        "numbers": numbers,
                    }
                )
    return out
