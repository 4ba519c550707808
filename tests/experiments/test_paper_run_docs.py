"""The README's verdict tables of the committed runs are their claims.csv, row for row: the full
protocol's (docs/paper_run/) and the reduced one's (docs/paper_run/quick/)."""

import csv
import json
import re

import pytest

from tests.conftest import REPO

#: README marker → the committed run's folder
RUNS = {"paper_run": REPO / "docs" / "paper_run", "paper_run/quick": REPO / "docs" / "paper_run" / "quick"}


def _claims(folder) -> list[dict]:
    path = folder / "claims.csv"
    if not path.is_file():
        pytest.fail(f"{path.relative_to(REPO)} is missing")
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


@pytest.mark.parametrize("marker", sorted(RUNS))
def test_the_readme_verdict_table_is_the_committed_claims_csv(marker):
    start, end = f"<!-- {marker} claims -->", f"<!-- /{marker} claims -->"
    text = (REPO / "README.md").read_text(encoding="utf-8")
    assert start in text and end in text, f"the README has no verdict table for {marker}"
    block = text[text.index(start) + len(start) : text.index(end)]
    rows = [line for line in block.strip().splitlines() if line.startswith("|")][2:]  # header, rule
    table = [[cell.strip() for cell in re.split(r"(?<!\\)\|", row)[1:-1]] for row in rows]
    want = [[c["claim"], c["method"], c["axis"], c["verdict"], c["numbers"]] for c in _claims(RUNS[marker])]
    assert table == want


@pytest.mark.parametrize("marker", sorted(RUNS))
def test_the_committed_run_says_what_protocol_machine_load_and_commit_it_is(marker):
    timing = json.loads((RUNS[marker] / "timing.json").read_text(encoding="utf-8"))
    assert timing["protocol"] and timing["experiments"] and timing["finished"]
    for run in timing["provenance"]:
        assert run["machine"] and len(run["load_average"]) == 3
        assert run["commit"] is None or re.fullmatch(r"[0-9a-f]{40}", run["commit"]["commit"])
