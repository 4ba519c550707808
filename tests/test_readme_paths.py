"""Every test file the README names exists (the README is read by people checking its claims)."""

import re

from tests.conftest import REPO


def test_every_test_path_the_readme_names_exists():
    text = (REPO / "README.md").read_text(encoding="utf-8")
    named = sorted(set(re.findall(r"tests/[\w/]+\.py", text)))
    assert named, "the README names no test file"
    missing = [path for path in named if not (REPO / path).is_file()]
    assert not missing, f"README.md names test files that do not exist: {missing}"
