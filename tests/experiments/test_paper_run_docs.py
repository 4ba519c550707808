"""The README's verdict table of the committed run is docs/paper_run/claims.csv, row for row."""

import csv
import re

import pytest

from tests.conftest import REPO

START, END = "<!-- paper_run claims -->", "<!-- /paper_run claims -->"


def _claims() -> list[dict]:
    path = REPO / "docs" / "paper_run" / "claims.csv"
    if not path.is_file():
        pytest.fail("docs/paper_run/claims.csv is missing")
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def test_the_readme_verdict_table_is_docs_paper_run_claims_csv():
    text = (REPO / "README.md").read_text(encoding="utf-8")
    assert START in text and END in text, "the README has no committed-run verdict table"
    block = text[text.index(START) + len(START) : text.index(END)]
    rows = [line for line in block.strip().splitlines() if line.startswith("|")][2:]  # header, rule
    table = [[cell.strip() for cell in re.split(r"(?<!\\)\|", row)[1:-1]] for row in rows]
    want = [[c["claim"], c["method"], c["axis"], c["verdict"], c["numbers"]] for c in _claims()]
    assert table == want


def test_the_committed_run_says_what_protocol_machine_load_and_commit_it_is():
    import json

    timing = json.loads((REPO / "docs" / "paper_run" / "timing.json").read_text(encoding="utf-8"))
    assert timing["protocol"] and timing["experiments"]
    for run in timing["provenance"]:
        assert run["machine"] and len(run["load_average"]) == 3
        assert run["commit"] is None or re.fullmatch(r"[0-9a-f]{40}", run["commit"]["commit"])
