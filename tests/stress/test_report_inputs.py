"""``envstrata report`` on a damaged result folder (issue 24, item 12): a gt_adequacy.json of the wrong
type or shape, a metrics.csv cut short (inside a row or at a line boundary), a frames/*.npz truncated
— one line naming the file and the problem, exit code 2, and report.html left byte for byte as it
was; rerunning the command that wrote the folder repairs each one."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from cli.main import main
from tests.stress import CASES, case_counter
from tests.stress.test_cli import error_line
from tests.stress.test_resume import TINY

LABEL = "report inputs"
_report = case_counter(LABEL)


def _sequence(out: Path, cache: Path) -> list[str]:
    return ["sequence", "synthetic:flame:8", *TINY, "--frames", "3", "--out", str(out), "--cache-dir", str(cache)]


@pytest.fixture(scope="module")
def whole(tmp_path_factory) -> tuple[Path, Path]:
    """A complete 3-frame result folder, and its ground-truth cache."""
    root = tmp_path_factory.mktemp("whole")
    assert main(_sequence(root / "o", root / "gt")) == 0
    return root / "o", root / "gt"


def _cut(path: Path, keep: int) -> None:
    data = path.read_bytes()
    path.write_bytes(data[:keep])


def _rows_cut_at_a_line(path: Path) -> None:
    lines = path.read_text().splitlines(keepends=True)
    path.write_text("".join(lines[:-1]))  # the last frame loses a row, the file still ends with a newline


DAMAGE = {
    "adequacy a list": (lambda o: (o / "gt_adequacy.json").write_text("[1, 2]"), "gt_adequacy.json", "JSON object"),
    "adequacy a number": (lambda o: (o / "gt_adequacy.json").write_text("17"), "gt_adequacy.json", "JSON object"),
    "adequacy not JSON": (lambda o: (o / "gt_adequacy.json").write_text('{"gt_'), "gt_adequacy.json", "not valid JSON"),
    "adequacy not UTF-8": (lambda o: (o / "gt_adequacy.json").write_bytes(b"\xff{}"), "gt_adequacy.json", "JSON"),
    "adequacy bad resolution": (
        lambda o: (o / "gt_adequacy.json").write_text('{"gt_resolution": [16]}'),
        "gt_adequacy.json",
        "gt_resolution",
    ),
    "adequacy error as text": (
        lambda o: (o / "gt_adequacy.json").write_text('{"gt_resolution": "full", "gt_error": "big"}'),
        "gt_adequacy.json",
        "gt_error must be a number",
    ),
    "adequacy map of text": (
        lambda o: (o / "gt_adequacy.json").write_text('{"gt_resolution": "full", "map": "16x8"}'),
        "gt_adequacy.json",
        "map must be",
    ),
    "metrics cut inside a row": (lambda o: _cut(o / "metrics.csv", -7), "metrics.csv", "cut short inside a row"),
    "metrics cut at a line": (lambda o: _rows_cut_at_a_line(o / "metrics.csv"), "metrics.csv", "flame_0002"),
    "metrics header only": (
        lambda o: (o / "metrics.csv").write_text((o / "metrics.csv").read_text().splitlines()[0] + "\n"),
        "metrics.csv",
        "0 row(s) of frame flame_0000",
    ),
    "metrics empty": (lambda o: (o / "metrics.csv").write_bytes(b""), "metrics.csv", "empty"),
    "metrics row of more fields": (
        lambda o: (o / "metrics.csv").write_text((o / "metrics.csv").read_text() + "x,y,z,1,2,3,4,5,6,7,8,9,0,1,2,3\n"),
        "metrics.csv",
        "field(s)",
    ),
    "renders truncated": (lambda o: _cut(o / "frames" / "flame_0001.npz", 200), "flame_0001.npz", "manifest"),
    "renders emptied": (lambda o: _cut(o / "frames" / "flame_0001.npz", 0), "flame_0001.npz", "0 bytes"),
    "renders truncated, no manifest": (
        lambda o: (_cut(o / "frames" / "flame_0001.npz", 200), (o / "frames" / "flame_0001.manifest.json").unlink()),
        "flame_0001.npz",
        "damaged renders",
    ),
}


@pytest.mark.parametrize("case", sorted(DAMAGE))
def test_report_on_a_damaged_file_is_one_line_naming_it_and_leaves_report_html(tmp_path, capsys, whole, case):
    CASES[LABEL] += 1
    damage, name, needle = DAMAGE[case]
    out = tmp_path / "o"
    shutil.copytree(whole[0], out)
    (out / "report.html").write_text("the old report")
    damage(out)
    capsys.readouterr()
    code = main(["report", str(out)])
    line = error_line(capsys.readouterr().err)
    assert code == 2, line
    assert name in line and needle in line, line
    assert (out / "report.html").read_text() == "the old report"
    assert not list(out.rglob(".*.tmp"))


def test_rerunning_the_command_that_wrote_the_folder_repairs_it(tmp_path, capsys, whole):
    CASES[LABEL] += 3
    out = tmp_path / "o"
    shutil.copytree(whole[0], out)
    for case in ("adequacy a list", "metrics cut at a line", "renders truncated"):  # one rerun repairs all three
        DAMAGE[case][0](out)
    assert main(_sequence(out, whole[1])) == 0
    assert (out / "metrics.csv").read_text().count("\n") == (whole[0] / "metrics.csv").read_text().count("\n")
    assert json.loads((out / "gt_adequacy.json").read_text()) == json.loads((whole[0] / "gt_adequacy.json").read_text())
    capsys.readouterr()
    assert main(["report", str(out)]) == 0


def test_report_on_a_whole_folder_still_works(tmp_path, capsys, whole):
    CASES[LABEL] += 1
    out = tmp_path / "o"
    shutil.copytree(whole[0], out)
    capsys.readouterr()
    assert main(["report", str(out)]) == 0
    assert "report:" in capsys.readouterr().out
    assert (out / "report.html").stat().st_size > 1000
