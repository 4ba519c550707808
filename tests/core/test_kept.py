"""The in-memory keep of recent results: least recently used dropped first, copies handed out."""

from __future__ import annotations

import torch

from pipeline.core.kept import Kept


def test_the_least_recently_used_goes_first():
    calls = []
    kept = Kept(2)

    def get(key):
        return kept.get(key, lambda: calls.append(key) or key * 10)

    assert [get(1), get(2), get(1)] == [10, 20, 10] and calls == [1, 2]
    get(3)  # drops 2, the least recently used (1 was used after it)
    assert len(kept) == 2
    get(1)
    get(2)
    assert calls == [1, 2, 3, 2]


def test_copies_keep_the_kept_value_unchanged():
    kept = Kept(4, copy=torch.Tensor.clone)
    first = kept.get("a", lambda: torch.zeros(3))
    first += 1.0
    again = kept.get("a", lambda: torch.full((3,), 7.0))
    assert torch.equal(again, torch.zeros(3))
    again += 2.0
    assert torch.equal(kept.get("a", lambda: torch.ones(3)), torch.zeros(3))


def test_a_failed_computation_keeps_nothing():
    kept = Kept(4)

    def fail():
        raise ValueError("no")

    try:
        kept.get("a", fail)
    except ValueError:
        pass
    assert len(kept) == 0 and kept.get("a", lambda: 5) == 5
