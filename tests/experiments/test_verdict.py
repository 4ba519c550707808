"""The verdict's paired tests on synthetic rows whose answer is known."""

import numpy as np
import pytest

from pipeline.experiments import verdict


def _rows(values: dict[str, list[float]], metric: str = "rmse") -> list[dict]:
    return [
        {"frame": f"f{k:02d}", "method": method, metric: repr(float(v))}
        for method, series in values.items()
        for k, v in enumerate(series)
    ]


def test_a_clear_winner_is_named_alone():
    g = np.random.default_rng(1)
    base = g.uniform(0.01, 0.1, 20)  # per-frame difficulty, shared by every method
    rows = _rows({"a": base * 0.8, "b": base, "c": base * 1.3})
    c = verdict.compare(rows, "rmse", ["a", "b", "c"])
    assert c.leader == "a" and c.sole_winner == "a" and set(c.beaten) == {"b", "c"}
    assert verdict.verdict_line([c]) == "best: a on RMSE"


def test_identical_methods_tie_and_nothing_is_won():
    base = list(np.linspace(0.01, 0.05, 12))
    c = verdict.compare(_rows({"a": base, "b": base}), "rmse", ["a", "b"])
    assert c.sole_winner is None and c.best_group == () and c.p["b" if c.leader == "a" else "a"] == 1.0
    assert "no difference outside the noise on RMSE" in verdict.verdict_line([c])


def test_noise_only_differences_tie():
    g = np.random.default_rng(7)
    base = g.uniform(0.5, 1.0, 30)
    rows = _rows({m: base + g.normal(0, 1e-3, 30) for m in ("a", "b", "c")}, metric="ssim")
    c = verdict.compare(rows, "ssim", ["a", "b", "c"])
    assert c.sole_winner is None and c.best_group == ()


def test_two_leaders_tied_with_each_other_beat_the_rest():
    g = np.random.default_rng(3)
    base = g.uniform(0.9, 0.95, 25)
    rows = _rows(
        {"a": base + 0.01 + g.normal(0, 1e-4, 25), "b": base + 0.01 + g.normal(0, 1e-4, 25), "c": base},
        metric="ssim",
    )
    c = verdict.compare(rows, "ssim", ["a", "b", "c"])
    assert set(c.best_group) == {"a", "b"} and c.beaten == ("c",) and c.sole_winner is None
    line = verdict.verdict_line([c])
    assert line.startswith("no sole winner; tied within noise on SSIM: ") and "c" not in line.split(": ")[1]


def test_a_lower_mean_from_one_outlier_against_the_pairs_is_no_win():
    # b is better on 19 of 20 frames, but one huge error of b gives a the lower mean.
    base = np.full(20, 0.10)
    b = base - 0.01
    b[0] = 5.0
    c = verdict.compare(_rows({"a": base, "b": b}), "rmse", ["a", "b"])
    assert c.leader == "a" and c.sole_winner is None and c.tied == ("b",)


def test_too_few_pairs_cannot_be_significant():
    # 5 pairs: the smallest two-sided p of the signed-rank test is 2/32 > 0.05.
    rows = _rows({"a": [0.1, 0.2, 0.3, 0.4, 0.5], "b": [1.1, 1.2, 1.3, 1.4, 1.5]})
    c = verdict.compare(rows, "rmse", ["a", "b"])
    assert c.p["b"] == pytest.approx(0.0625) and c.sole_winner is None


def test_pairs_are_matched_by_frame_not_by_order():
    a = [{"frame": f"f{k}", "method": "a", "rmse": str(0.1 * (k + 1))} for k in range(8)]
    b = [{"frame": f"f{k}", "method": "b", "rmse": str(0.1 * (k + 1) + 0.01)} for k in reversed(range(8))]
    c = verdict.compare(a + b, "rmse", ["a", "b"])
    assert c.sole_winner == "a" and c.p["b"] == pytest.approx(2 / 2**8)


def test_verdict_line_groups_metrics_per_winner():
    g = np.random.default_rng(5)
    base = g.uniform(0.01, 0.1, 16)
    rows = _rows({"a": base * 0.5, "b": base}, "rmse")
    for r, v in zip(rows, list(base * 0.5) + list(base)):
        r["rel_rmse"] = repr(float(v))
        r["ssim"] = "0.99"
    line = verdict.verdict_line(verdict.compare_all(rows, ["a", "b"]))
    assert line == "best: a on RMSE and relative RMSE; no difference outside the noise on SSIM"
