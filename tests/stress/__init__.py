"""Numerical-stability and bad-input stress suite (issue 7).

Every test module here counts the cases it checks in :data:`CASES` (one case = one
sampler × map × N, one renderer configuration, one bad file or argument, ...) and prints
the count at the end of the module through pytest's terminal reporter, so the number of
cases run shows in the test output even under ``-q``.
"""

from __future__ import annotations

from collections import Counter

import pytest

#: Cases checked so far, by module label.
CASES: Counter = Counter()


def case_counter(label: str):
    """A module-scoped autouse fixture that prints ``CASES[label]`` when the module ends."""

    @pytest.fixture(scope="module", autouse=True)
    def _report(request):
        yield
        plugins = request.config.pluginmanager
        reporter = plugins.get_plugin("terminalreporter")
        capture = plugins.get_plugin("capturemanager")
        line = f"stress/{label}: {CASES[label]} cases checked"
        if reporter is None or capture is None:  # pragma: no cover - pytest without its plugins
            print(line)
            return
        # Teardown output is captured; the count must reach the terminal even under -q.
        with capture.global_and_fixture_disabled():
            reporter.write_line(line)

    return _report


def assert_clear_error(call, names: str, what: str) -> str:
    """Call ``call()``; it must raise a one-line EnvstrataError whose message holds ``names``.

    Any other exception fails the test naming the leaked type (the bug to route), and so
    does returning normally. Returns the message.
    """
    from pipeline.core.errors import EnvstrataError

    try:
        call()
    except EnvstrataError as exc:
        message = str(exc)
        assert names in message and "\n" not in message, f"{what}: unclear error {message!r}"
        return message
    except Exception as exc:  # noqa: BLE001 - the point is to name the leak
        pytest.fail(f"{what} leaked {type(exc).__module__}.{type(exc).__name__}: {exc}")
    pytest.fail(f"{what} was accepted without an error")
