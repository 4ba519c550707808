"""report.html: built from a real (small) sequence run, opened in headless Chromium."""

import shutil
import subprocess

import pytest

from cli.main import main
from pipeline.experiments.report import write_report

CHROMIUM_FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


@pytest.fixture(scope="module")
def result_folder(tmp_path_factory):
    from pipeline.samplers import methods

    folder = tmp_path_factory.mktemp("report") / "run"
    wanted = ",".join(m for m in ("tmms", "median_cut", "q2tree") if m in methods())
    code = main(
        [
            "sequence",
            "synthetic:flame:16",
            "--frames",
            "4",
            "--scene",
            "ball",
            "-n",
            "8",
            "--width",
            "32",
            "--height",
            "32",
            "--gt-resolution",
            "32x16",
            "--methods",
            wanted,
            "--no-progress",
            "--save-images",
            "--cache-dir",
            str(folder.parent / "gt"),
            "--out",
            str(folder),
        ]
    )
    assert code == 0
    return folder


def test_report_holds_verdict_toc_summary_table_plots_and_renderings(result_folder):
    page = write_report(result_folder).read_text()
    assert '<table id="summary">' in page and '<p id="verdict" class="verdict">' in page
    assert '<nav id="toc">' in page and '<a href="#summary">Summary</a>' in page
    assert page.count('<div class="scroll"><table') == 2  # the tables scroll inside the page
    for alt in (
        "SSIM over frames",
        "RMSE over frames",
        "temporal change of renderings vs ground truth",
        "renderings and SSIM maps",
    ):
        assert f'alt="{alt}"' in page


def test_save_images_writes_the_ground_truth_beside_every_method(result_folder):
    import numpy as np
    import OpenImageIO as oiio

    from pipeline.experiments.result_folder import ResultFolder

    folder = ResultFolder(result_folder)
    frame = folder.read_metrics()[0]["frame"]
    methods, renders, gt, _ = folder.read_renders(frame)
    file = oiio.ImageInput.open(str(folder.gt_image_exr(frame)))
    saved = file.read_image("float")[..., :3]
    file.close()
    np.testing.assert_array_equal(saved, gt)  # the GT the methods are scored against, as it is
    assert folder.gt_image_exr(frame).with_suffix(".png").is_file()
    for method in methods:
        assert folder.image_exr(method, frame).is_file()


def test_report_opens_in_headless_chromium(result_folder, tmp_path):
    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    if browser is None:
        pytest.skip("headless Chromium is not installed (.ci/run installs Debian's chromium)")
    report = write_report(result_folder)
    shot = tmp_path / "shot.png"
    profile = tmp_path / "profile"
    dom = subprocess.run(
        [browser, *CHROMIUM_FLAGS, f"--user-data-dir={profile}", "--dump-dom", report.as_uri()],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert dom.returncode == 0, dom.stderr[-2000:]
    # The browser parsed the page: the table and every embedded image are in its DOM.
    assert 'id="summary"' in dom.stdout and dom.stdout.count("<img") >= 4
    taken = subprocess.run(
        [
            browser,
            *CHROMIUM_FLAGS,
            f"--user-data-dir={profile}",
            f"--screenshot={shot}",
            "--window-size=1100,1600",
            report.as_uri(),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert taken.returncode == 0 and shot.stat().st_size > 20_000


# ------------------------------------------------------------------ what the tables and plots say (issue 17)


def _row(method, frame, **values):
    return {"frame": frame, "method": method, "n": "8", **{k: str(v) for k, v in values.items()}}


def test_summary_shows_mean_and_sample_standard_deviation_with_enough_digits():
    import re

    import numpy as np

    from pipeline.experiments.report_tables import summary_table

    ssim = [0.9981, 0.9987, 0.9979, 0.9990]
    rows = [_row("a", f"f{k}", ssim=v, jod=9.99997) for k, v in enumerate(ssim)] + [_row("b", "f0", ssim=0.5, jod=9.5)]
    table = summary_table(rows, ["a", "b"])
    cells = re.findall(r"<td[^>]*>(.*?)</td>", table)
    std = float(np.std(ssim, ddof=1))  # 4.9e-04, against a variance of 2.4e-07
    assert f"{np.mean(ssim):.6g} <small>± {std:.2g}</small>" == cells[0]
    assert cells[3].startswith("9.99997 ")  # not "10"
    assert "±" not in cells[len(cells) // 2]  # one row: no spread to show


def test_rankings_bold_only_a_first_place_outside_the_noise():
    import re

    from pipeline.experiments.report_tables import rankings_table

    # One row per method: no paired test can be significant, so nothing is bold.
    rows = [
        _row("a", "f", ssim=0.99, rmse=0.2, jod=9.0),
        _row("b", "f", ssim=0.98, rmse=0.1, jod=9.5),
        _row("c", "f", ssim=0.97, rmse=0.3, jod=8.0),
    ]
    cells = re.findall(r"<td([^>]*)>(.*?)</td>", rankings_table(rows, ["a", "b", "c"]))
    assert [text for _, text in cells] == ["1 / 2 / 2", "2 / 1 / 1", "3 / 3 / 3"] and "<b>" not in str(cells)
    # Twelve frames where b is better on RMSE every time and a, b tie on SSIM; with flicker ranked too.
    rows = []
    for k in range(12):
        rows += [
            _row("a", f"f{k}", ssim=0.99, rmse=0.2 + 0.01 * k, flicker=0.01),
            _row("b", f"f{k}", ssim=0.99, rmse=0.1 + 0.01 * k, flicker=0.02 + 0.001 * k),
        ]
    table = rankings_table(rows, ["a", "b"])
    assert "SSIM / RMSE / JOD / flicker" in table
    cells = re.findall(r"<td([^>]*)>(.*?)</td>", table)
    assert [text for _, text in cells] == ["1 / 2 / – / <b>1</b>", "2 / <b>1</b> / – / 2"]


def test_summary_bolds_only_differences_outside_the_noise():
    import re

    from pipeline.experiments.report_tables import summary_table

    rows = []
    for k in range(12):
        rows += [
            _row("a", f"f{k}", ssim=0.99, rmse=0.1 + 0.01 * k, rel_rmse=0.5),
            _row("b", f"f{k}", ssim=0.99, rmse=0.2 + 0.01 * k, rel_rmse=0.5),
        ]
    cells = re.findall(r"<td([^>]*)>", summary_table(rows, ["a", "b"]))
    # columns: SSIM, SSIM paper... only those present: ssim, rmse, rel_rmse (+ always-shown ones).
    assert sum("best" in c for c in cells) == 1  # a's RMSE only: SSIM and relative RMSE tie


def _folder(tmp_path, temporal: bool, x_column: str = "", identical: bool = False):
    import csv
    import json

    import numpy as np

    folder = tmp_path / "run"
    (folder / "frames").mkdir(parents=True)
    (folder / "run.json").write_text(json.dumps({"temporal": temporal, "x_column": x_column}))
    rows, g = [], np.random.default_rng(0)
    labels = ["diffuse", "phong ks=0.6 ns=10", "phong ks=0.3 ns=50"]
    for k in range(3):
        frame = f"m__{k}"
        for method in ("a", "b"):
            rows.append(_row(method, frame, ssim=0.9 + 0.01 * k, rmse=0.1, rel_rmse=0.1, material=labels[k]))
        gt = (np.ones((8, 8, 3)) if identical else g.random((8, 8, 3))).astype(np.float32)
        np.savez(
            folder / "frames" / f"{frame}.npz",
            methods=np.array(["a", "b"]),
            renders=np.stack([gt, gt * 0.9]),
            gt=gt,
            mask=np.ones((8, 8), bool),
        )
    with open(folder / "metrics.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    return folder


def test_temporal_change_is_shown_for_time_sequences_only(tmp_path):
    assert ">Temporal change</h2>" in write_report(_folder(tmp_path / "seq", temporal=True)).read_text()
    sweep = write_report(_folder(tmp_path / "sweep", temporal=False, x_column="material")).read_text()
    assert "Temporal change" not in sweep


def test_categories_are_not_joined_by_lines_and_ssim_maps_have_a_colour_bar(tmp_path, monkeypatch):
    from pipeline.experiments import report_plots

    figures = []
    real = report_plots.png
    monkeypatch.setattr(report_plots, "png", lambda fig: figures.append(fig) or real(fig))
    write_report(_folder(tmp_path, temporal=False, x_column="material"))
    plots = [f for f in figures if any(ax.get_xlabel() == "material" for ax in f.axes)]
    assert plots and all(line.get_linestyle() == "None" for f in plots for ax in f.axes for line in ax.get_lines())
    grid = figures[-1]
    assert any(ax.get_ylabel() == "SSIM" for ax in grid.axes)  # the colour bar's axis


def test_progress_bar_names_what_it_counts(capsys):
    from pipeline.experiments.progress import progress_bar

    for x_column, word in (("", "frames"), ("angle", "angles"), ("view", "views"), ("n", "light counts")):
        bar = progress_bar(3, 1, enabled=True, x_column=x_column)
        bar.close()
        assert bar.desc == word and not (x_column and "frame" in str(bar))


def test_a_sequence_of_identical_frames_reports_without_warnings(tmp_path):
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # matplotlib's "no positive values to log-scale" would fail here
        page = write_report(_folder(tmp_path, temporal=True, identical=True)).read_text()
    assert ">Temporal change</h2>" in page


def test_the_verdict_names_the_winner_of_a_constructed_folder(tmp_path):
    import csv
    import json
    import re

    folder = tmp_path / "run"
    folder.mkdir()
    (folder / "run.json").write_text(json.dumps({"temporal": False, "x_column": ""}))
    rows = []
    for k in range(12):  # b wins RMSE on every frame; a and b tie on SSIM; c is worst on both
        rows += [
            _row("a", f"f{k}", ssim=0.99, rmse=0.2 + 0.01 * k, rel_rmse=0.2),
            _row("b", f"f{k}", ssim=0.99, rmse=0.1 + 0.01 * k, rel_rmse=0.1),
            _row("c", f"f{k}", ssim=0.90 - 0.001 * k, rmse=0.5 + 0.01 * k, rel_rmse=0.5),
        ]
    with open(folder / "metrics.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    page = write_report(folder).read_text()
    verdict = re.search(r'<p id="verdict" class="verdict">(.*?)</p>', page).group(1)
    assert verdict == "best: b on RMSE and relative RMSE; tied within noise on SSIM: a, b."
    assert page.index('id="verdict"') < page.index('<nav id="toc">') < page.index('<h2 id="summary">')


def test_every_method_keeps_its_colour_across_reports():
    from pipeline.samplers.base import BUILT_IN_COLOURS, PLUGIN_COLOURS, colour_of

    assert colour_of("tmms") == BUILT_IN_COLOURS["tmms"] and len(set(BUILT_IN_COLOURS.values())) == len(
        BUILT_IN_COLOURS
    )
    assert colour_of("my_plugin") == colour_of("my_plugin") in PLUGIN_COLOURS  # by the name, not the order
