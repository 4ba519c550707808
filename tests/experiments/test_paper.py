"""``envstrata paper --quick``: every table and figure of the paper's Section 4, the report, the claims."""

import csv
import re
import shutil
import subprocess

import numpy as np
import pytest

from cli.main import main
from pipeline.experiments import paper_tables as T
from pipeline.experiments.paper import ABLATIONS, PAPER_TABLE3, PAPER_TABLE4_AVERAGE_RANK, PAPER_TABLE5_S, paper_methods
from pipeline.experiments.paper_report import TABLES
from tests.experiments.test_report import CHROMIUM_FLAGS

SWEEP_METHODS = 9  # the paper's six, tmms_paper, median cut, MCIS
VERDICTS = {"holds", "holds partly", "does not hold"}


def _csv(path):
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper") / "run"
    assert main(["paper", "--quick", "--out", str(out), "--no-progress"]) == 0
    return out


def test_every_table_is_written_with_the_rows_of_the_quick_protocol(quick):
    tables = {name: _csv(quick / "tables" / f"{name}.csv") for name in TABLES}
    maps, paper = 2, len(paper_methods())
    assert len(tables["table2_materials"]) == maps * SWEEP_METHODS + paper
    assert len(tables["table3_rotation"]) == maps * SWEEP_METHODS + paper
    assert len(tables["table4_maps"]) == maps * SWEEP_METHODS + paper
    assert len(tables["fig8_rotation_curves"]) == 4 * SWEEP_METHODS  # one map, 4 angles
    assert len(tables["fig10_viewpoints"]) == 3 * 3 * SWEEP_METHODS  # 3 scenes x 3 views
    assert {(r["scene"], r["n"]) for r in tables["fig11_samples"]} == {
        (s, n) for s in ("girl", "tableset", "tree") for n in ("80", "300")
    }
    assert len(tables["fig12_sequence"]) == 6 * (SWEEP_METHODS + 1)  # + tmms_temporal
    assert {r["method"] for r in tables["fig12_sequence"] if r["in_paper"] == "no"} == {
        "tmms_paper",
        "median_cut",
        "mcis",
        "tmms_temporal",
    }
    summary = {r["method"]: r for r in tables["fig12_summary"]}
    assert summary["tmms_temporal"]["flicker"] and summary["tmms_temporal"]["flicker_rank"] == ""
    flicker = [float(r["flicker"]) for r in tables["fig12_sequence"] if r["method"] == "tmms" and r["flicker"]]
    assert float(summary["tmms"]["flicker"]) == pytest.approx(np.mean(flicker), rel=1e-5)
    assert [r["variant"] for r in tables["ablation_tmms"]] == [
        "tmms",
        "placement=centre",
        "grid=1",
        "fusion=bounded",
        "prune=colour",
        "tonemap=False h_r=1",
        "tmms_paper (h_r=0.03 placement=centre)",
        "h_r=0.03",
        "extra_split=False",
    ]
    assert len(tables["ablation_tmms_per_map"]) == len(ABLATIONS) * maps
    for name in ("table2_materials", "table3_rotation", "table4_maps", "fig10_viewpoints", "fig12_sequence"):
        assert all(
            r["lighting_diffuse"] and r["lighting_cos20"]
            for r in tables[name]
            if r["method"] != "" and r.get("map") != "average rank"
        ), name
    # One noise row per (source, metric), the spread over the noise computed from its two numbers.
    for r in tables["noise"]:
        assert r["source"] in ("rotation", "viewpoint")
        if r["spread_over_noise"]:
            assert float(r["spread_over_noise"]) == pytest.approx(float(r["spread"]) / float(r["noise_sd"]), rel=5e-3)


def test_table4_ranks_and_average_rank_row_follow_the_per_map_values(quick):
    rows = _csv(quick / "maps" / "metrics.csv")
    table = _csv(quick / "tables" / "table4_maps.csv")
    for map_name in {r["map"] for r in rows}:
        ssim = {r["method"]: float(r["ssim"]) for r in rows if r["map"] == map_name and r["method"] in paper_methods()}
        for r in table:
            if r["map"] == map_name and r["method"] in paper_methods():
                better = sum(v > ssim[r["method"]] for v in ssim.values())
                assert int(r["ssim_rank"]) == 1 + better
                assert float(r["ssim"]) == pytest.approx(ssim[r["method"]], rel=1e-5)
            elif r["map"] == map_name:
                assert r["ssim_rank"] == ""  # extra rows: values, no rank
    for r in (r for r in table if r["map"] == "average rank"):
        mine = [int(x["rmse_rank"]) for x in table if x["method"] == r["method"] and x["map"] != "average rank"]
        assert float(r["rmse_rank"]) == pytest.approx(np.mean(mine), abs=5e-3)


def test_paper_numbers_beside_ours(quick):
    """The tables carry the paper's constants (checked against the paper's own text below)."""
    timing = {r["method"]: r for r in _csv(quick / "tables" / "table5_timing.csv")}
    for method, seconds in PAPER_TABLE5_S.items():
        assert float(timing[method]["paper_s"]) == pytest.approx(seconds, abs=5e-4)
    assert timing["mcis"]["paper_s"] == "" and timing["mcis"]["in_paper"] == "no"
    assert all(float(r["median_s"]) > 0 and "CPU cores" in r["machine"] for r in timing.values())
    for method in ("tmms", "tmms_paper"):  # timed in a fresh process: CPU seconds, threads, its stages
        stages = T.parse_stage_seconds(timing[method]["median_stage_s"])
        assert {"tonemap", "meanshift", "split", "merge", "lights"} <= set(stages), method
        assert float(timing[method]["median_cpu_s"]) > 0 and int(timing[method]["threads"]) >= 1
    t4 = {r["method"]: r for r in _csv(quick / "tables" / "table4_vs_paper.csv")}
    for method, row in PAPER_TABLE4_AVERAGE_RANK.items():
        got = tuple(float(t4[method][f"paper_{k}"]) for k in ("ssim", "rmse", "mos"))
        assert got == pytest.approx(row, abs=5e-3), method
    t3 = {r["method"]: r for r in _csv(quick / "tables" / "table3_vs_paper.csv")}
    for method in PAPER_TABLE4_AVERAGE_RANK:
        want = np.mean([PAPER_TABLE3[m][method][0] for m in PAPER_TABLE3])
        assert float(t3[method]["paper_ssim"]) == pytest.approx(want, abs=5e-3), method


def _paper_text() -> str:
    """The paper as plain text, beside the shared data (``$ENVSTRATA_DATA/../paper/``)."""
    import os
    from pathlib import Path

    root = os.environ.get("ENVSTRATA_DATA")
    found = sorted((Path(root).resolve().parent / "paper").glob("*.txt")) if root else []
    if not found:
        pytest.skip("the paper's text is not beside ENVSTRATA_DATA")
    return found[0].read_text(encoding="utf-8")


#: The paper's column order in Tables 3–5 (Structured, HSW, Q²-tree, Lightcuts, FHIS, Our).
PAPER_COLUMNS = ("structured", "hsw", "q2tree", "lightcuts", "fhis", "tmms")


def test_the_papers_constants_are_those_of_its_text():
    """PAPER_TABLE3 / 4 / 5 against the numbers in the paper's text (not against a copy)."""
    import re

    text = _paper_text()
    lines = text.splitlines()
    # Table 5: "Structured [2] (M)\t5.303" ... "Our (C)\t10.359+2.324"
    table5 = text[text.index("TABLE 5") :]
    for label, method in zip(("Structured", "HSW", "Q^2 -tree", "Lightcuts", "FHIS", "Our"), PAPER_COLUMNS):
        line = next(line for line in table5.splitlines() if line.startswith(label))
        seconds = sum(float(v) for v in re.findall(r"\d+\.\d+", line))
        assert PAPER_TABLE5_S[method] == pytest.approx(seconds, abs=1e-9), method
    # Table 4's last three rows: the average ranks of SSIM, RMSE and MOS, one column per method
    at = next(i for i, line in enumerate(lines) if line.startswith("Average"))
    rows = [[float(v) for v in re.findall(r"\d+(?:\.\d+)?", lines[i])] for i in (at - 1, at, at + 1)]
    for k, method in enumerate(PAPER_COLUMNS):
        assert PAPER_TABLE4_AVERAGE_RANK[method] == tuple(row[k] for row in rows), method
    # Table 3: per map, 18 ranks (three per method); the row's last 18 whole numbers
    table3 = text[text.index("TABLE 3") : text.index("Towards different environment maps")]
    for name, ranks in PAPER_TABLE3.items():
        line = next(line for line in table3.splitlines() if name in line or name.split("_")[0] + "_" in line)
        numbers = [int(v) for v in re.findall(r"\b[1-6]\b", line)][-18:]
        for k, method in enumerate(PAPER_COLUMNS):
            assert ranks[method] == tuple(numbers[3 * k : 3 * k + 3]), (name, method)


def _verdict_from_numbers(numbers: str, method: str, need_best: bool) -> str:
    """A claim's verdict re-derived from its own ``numbers`` ("k: METHOD X vs best other Y NAME (…)";
    the rule of the README: within 0.5 rank is comparable)."""
    import re

    standing = []
    for mine, other in re.findall(rf"\b{method} (\d+\.\d+) vs best other (\d+\.\d+) \w+ \(", numbers):
        mine, other = float(mine), float(other)
        standing.append("best" if mine <= other else "comparable" if mine <= other + 0.5 else "behind")
    best, fine = standing.count("best"), len(standing) - standing.count("behind")
    if need_best:
        return (
            "holds" if best == len(standing) else "holds partly" if best or fine == len(standing) else "does not hold"
        )
    return "holds" if fine == len(standing) else "holds partly" if fine else "does not hold"


def test_report_has_every_section_claims_and_provisional_marks(quick):
    page = (quick / "report.html").read_text()
    assert {p.parent.name for p in quick.glob("*/gt_adequacy.json")} == {
        "materials",
        "rotation",
        "maps",
        "sequence",
        *(f"{e}_{s}" for e in ("viewpoint", "samples") for s in ("girl", "tableset", "tree")),
    }
    for heading in (
        "Claims — provisional (--quick)",
        "Ground truth adequacy",
        "Table 2, Fig. 6",
        "Table 3, Fig. 7, Fig. 8",
        "Table 4",
        "Fig. 10",
        "Fig. 11",
        "Fig. 12, Fig. 13",
        "Table 5",
        "Ablation",
        "Noise",
    ):
        assert re.search(f"<h2[^>]*>{re.escape(heading)}", page), heading
    assert '<nav id="toc">' in page and '<a href="#claims">Claims</a>' in page
    assert "<figcaption>Fig. 7: per map (x) and method (colour)" in page
    assert 'id="verdict"' in page and page.count('<div class="scroll"><table') >= 10  # no table widens the page
    assert "PROVISIONAL" in page and "Not run yet" not in page
    assert "(not in the paper)" in page
    claims = _csv(quick / "tables" / "claims.csv")
    assert len(claims) == 20  # five claims x (image metrics, lighting error) x (tmms, tmms_paper)
    assert [c["method"] for c in claims[:4]] == ["tmms", "tmms", "tmms_paper", "tmms_paper"]
    assert {c["verdict"] for c in claims} <= VERDICTS
    for c in claims:  # each verdict follows from the ranks it states, the other candidate not among them
        need_best = not c["claim"].startswith("Comparable")
        assert c["verdict"] == _verdict_from_numbers(c["numbers"], c["method"], need_best), c
        other = ({"tmms", "tmms_paper"} - {c["method"]}).pop()
        assert f" {other} " not in c["numbers"] + " ", c
    assert page.count("provisional: ") == len(claims)
    for name in TABLES:
        assert f'href="tables/{name}.csv"' in page
    figures = sorted(p.name for p in (quick / "figures").glob("*.png"))
    for stem in (
        "fig6_ssim_maps",
        "fig7_rotation",
        "fig8_ssim",
        "fig10_viewpoints_tree_ssim",
        "fig11_samples_tableset_rmse",
        "fig12_ssim",
        "fig13_sequence_frames",
    ):
        assert f"{stem}.png" in figures
    assert page.count("<img") >= len(figures)


def test_a_rerun_resumes_without_new_units_and_gives_the_same_tables(quick):
    before = {name: (quick / "tables" / f"{name}.csv").read_text() for name in TABLES}
    stamps = {p: p.stat().st_mtime_ns for p in quick.glob("*/frames/*.csv")}
    assert main(["paper", "--quick", "--out", str(quick), "--no-progress"]) == 0
    assert {p: p.stat().st_mtime_ns for p in quick.glob("*/frames/*.csv")} == stamps
    assert {name: (quick / "tables" / f"{name}.csv").read_text() for name in TABLES} == before


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--only", "rotation,bogus"], "--only"),
        (["--maps", "synthetic:nope"], "unknown built-in map"),
        (["--width", "0"], "image size"),
    ],
)
def test_bad_arguments_are_one_line_errors(tmp_path, capsys, argv, message):
    assert main(["paper", "--quick", "--out", str(tmp_path / "x"), *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("envstrata: error: ") and message in err[0]
    assert not (tmp_path / "x").exists()


def test_a_rerun_with_other_settings_is_refused(quick, capsys):
    assert main(["paper", "--quick", "--width", "16", "--out", str(quick), "--no-progress"]) == 2
    assert "other settings (width)" in capsys.readouterr().err


def test_report_opens_in_headless_chromium(quick, tmp_path):
    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    if browser is None:
        pytest.skip("headless Chromium is not installed (.ci/run installs Debian's chromium)")
    dom = subprocess.run(
        [
            browser,
            *CHROMIUM_FLAGS,
            f"--user-data-dir={tmp_path / 'profile'}",
            "--dump-dom",
            (quick / "report.html").as_uri(),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert dom.returncode == 0, dom.stderr[-2000:]
    assert "Claims" in dom.stdout and dom.stdout.count("<img") >= 20


# ------------------------------------------------------------------ the table arithmetic, on known rows


def test_ranks_share_ties_and_skip_methods_not_in_the_paper():
    means = {"tmms": 0.9, "hsw": 0.95, "q2tree": 0.9, "mcis": 0.99}
    assert T.ranks(means, larger=True) == {"hsw": 1, "tmms": 2, "q2tree": 2}
    assert T.ranks(means, larger=False) == {"tmms": 1, "q2tree": 1, "hsw": 3}


def test_verdict_rules():
    avg = {"ssim": {"tmms": 1.0, "hsw": 2.0}, "rmse": {"tmms": 2.4, "hsw": 2.0}, "jod": {"tmms": 3.0, "hsw": 1.0}}
    assert T.rank_verdict(avg, ("ssim", "rmse"), need_best=False)[0] == "holds"  # best, comparable
    assert T.rank_verdict(avg, ("ssim", "jod"), need_best=False)[0] == "holds partly"
    assert T.rank_verdict(avg, ("jod",), need_best=False)[0] == "does not hold"
    assert T.rank_verdict(avg, ("ssim",), need_best=True)[0] == "holds"
    assert T.rank_verdict(avg, ("ssim", "rmse"), need_best=True)[0] == "holds partly"
    assert T.rank_verdict(avg, ("rmse", "jod"), need_best=True)[0] == "does not hold"
    verdict, numbers = T.rank_verdict(avg, ("rmse",), need_best=False)
    assert numbers == "rmse: tmms 2.40 vs best other 2.00 hsw (comparable)"


def test_each_candidate_is_ranked_among_the_baselines_without_the_other():
    # Per map: tmms best, tmms_paper second, hsw third, the other baselines behind; SSIM, larger is better.
    order = ("tmms", "tmms_paper", "hsw", "structured", "q2tree", "lightcuts", "fhis", "mcis")
    rows = [
        {"map": g, "method": m, "ssim": str(1.0 - 0.01 * k - 0.001 * j)}
        for j, g in enumerate(("a", "b"))
        for k, m in enumerate(order)
    ]
    assert T.ranked_for("tmms_paper") == tuple("tmms_paper" if m == "tmms" else m for m in paper_methods())
    ranks = T.candidate_ranks(rows, "map")
    assert set(ranks) == {"tmms", "tmms_paper"}
    assert ranks["tmms"]["ssim"] == {
        "structured": 3.0,
        "hsw": 2.0,
        "q2tree": 4.0,
        "lightcuts": 5.0,
        "fhis": 6.0,
        "tmms": 1.0,
    }
    # tmms_paper is second only to tmms, which is left out of its ranking: it is first, hsw second.
    assert ranks["tmms_paper"]["ssim"]["tmms_paper"] == 1.0 and ranks["tmms_paper"]["ssim"]["hsw"] == 2.0
    assert "tmms" not in ranks["tmms_paper"]["ssim"] and "tmms_paper" not in ranks["tmms"]["ssim"]
    # Per view, as Fig. 10: hsw beats tmms_paper on view 2, so tmms_paper averages 1.5, hsw 1.5.
    views = [dict(r, scene="girl", view=r["map"]) for r in rows]
    for r in views:
        if r["view"] == "b" and r["method"] == "hsw":
            r["ssim"] = "1.5"
    cells = T.candidate_ranks(views, cell_keys=("scene", "view"))
    assert cells["tmms_paper"]["ssim"]["tmms_paper"] == 1.5 and cells["tmms_paper"]["ssim"]["hsw"] == 1.5
    table = T.claims({"quality": ("table4", ranks)})
    assert [(c["method"], c["verdict"]) for c in table] == [
        ("tmms", "holds"),
        ("tmms", "not measured"),
        ("tmms_paper", "holds"),
        ("tmms_paper", "not measured"),
    ]
    assert table[2]["numbers"] == "ssim: tmms_paper 1.00 vs best other 2.00 hsw (best)"
    assert (
        T.claims({"quality": ("table4", T.candidate_ranks([r for r in rows if r["method"] != "tmms_paper"], "map"))})[
            0
        ]["method"]
        == "tmms"
    )


def test_timing_table_medians_of_wall_cpu_and_stage_seconds_over_the_maps():
    def row(m, wall, cpu, stages=""):
        return {"method": m, "sample_s": str(wall), "cpu_s": str(cpu), "threads": "2", "stage_s": stages}

    rows = [
        row("tmms", 1.0, 1.9, "tonemap=0.010 meanshift=0.600 merge=0.300"),
        row("tmms", 2.0, 3.0, "tonemap=0.030 meanshift=1.400 merge=0.500"),
        row("tmms", 3.0, 3.3, "tonemap=0.020 meanshift=2.000 merge=0.800"),
        row("lightcuts", 0.5, 0.5),
    ]
    table = {r["method"]: r for r in T.timing_table(rows, "m")}
    assert (table["tmms"]["median_s"], table["tmms"]["median_cpu_s"]) == ("2.0000", "3.0000")
    assert table["tmms"]["median_cpu_over_wall"] == "1.50"  # 1.9, 1.5, 1.1
    assert table["tmms"]["median_stage_s"] == "tonemap=0.020 meanshift=1.400 merge=0.500"
    assert table["lightcuts"]["median_stage_s"] == "" and table["lightcuts"]["median_cpu_over_wall"] == "1.00"


def test_noise_spread_and_paired_t_on_known_rows():
    # tmms is 0.1 above hsw at every one of four angles; both vary by the same ±1 over the angles.
    rows = [
        {"map": "m", "angle": str(a), "method": m, "ssim": str(base + w)}
        for a, w in enumerate((-1.0, 1.0, -1.0, 1.0))
        for m, base in (("tmms", 0.1), ("hsw", 0.0))
    ]
    (row,) = T.noise(rows, ("map", "angle"), "rotation")
    sd = np.std([-1.0, 1.0, -1.0, 1.0], ddof=1)
    assert (row["best"], row["worst"], row["cells"]) == ("tmms", "hsw", "4")
    assert float(row["spread"]) == pytest.approx(0.1)
    assert float(row["noise_sd"]) == pytest.approx(sd, rel=1e-3)
    assert row["paired_t"] == ""  # a constant difference: no noise in it at all, t undefined


def test_only_some_experiments_on_a_local_dask_cluster_gives_the_same_table(quick, tmp_path):
    pytest.importorskip("distributed")
    out = tmp_path / "dask"
    assert (
        main(
            [
                "paper",
                "--quick",
                "--only",
                "maps",
                "--scheduler",
                "local",
                "--workers",
                "2",
                "--out",
                str(out),
                "--no-progress",
            ]
        )
        == 0
    )
    assert (out / "tables" / "table4_maps.csv").read_text() == (quick / "tables" / "table4_maps.csv").read_text()
    assert not (out / "rotation").exists() and not (out / "tables" / "table3_rotation.csv").exists()
    page = (out / "report.html").read_text()
    # Ten sections: all but the GT adequacy and Table 4 (run) and the noise (shown, empty) are not run.
    assert page.count("Not run yet") == 7


def test_a_timing_folder_of_other_settings_is_refused_before_any_work(quick, tmp_path, capsys):
    import json

    copy = tmp_path / "copy"
    shutil.copytree(quick, copy)
    stored = json.loads((copy / "timing" / "run.json").read_text())
    (copy / "timing" / "run.json").write_text(json.dumps(dict(stored, n=301)))
    before = (copy / "maps" / "metrics.csv").stat().st_mtime_ns
    assert main(["paper", "--quick", "--only", "maps,timing", "--out", str(copy), "--no-progress"]) == 2
    assert "timing: holds a run with other settings (n)" in capsys.readouterr().err
    assert (copy / "maps" / "metrics.csv").stat().st_mtime_ns == before


def test_default_maps_stand_in_for_the_papers():
    from pipeline.experiments.paper import default_maps

    names = ["a1k", "b1k", "c1k", "ennis", "grace", "pisa", "uffizi", "wells"]
    lists = default_maps(names)
    assert lists["seven"] == ["grace", "ennis", "pisa", "uffizi", "wells", "a1k", "b1k"]
    assert lists["all"] == names and lists["fig8"] == ["grace"]
    assert lists["views"] == ["grace", "ennis", "pisa"] and lists["timing"] == ["a1k", "b1k", "c1k"]
