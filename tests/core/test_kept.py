"""The in-memory keep of recent results: least recently used dropped first, copies handed out."""

from __future__ import annotations

import threading
import time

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


def test_threads_asking_for_one_key_compute_it_once():
    kept = Kept(4)
    calls, results = [], []

    def slow():
        calls.append(1)
        time.sleep(0.2)
        return 42

    threads = [threading.Thread(target=lambda: results.append(kept.get("a", slow))) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert calls == [1] and results == [42] * 4


def test_peek_and_put():
    kept = Kept(2)
    assert kept.peek("a") is None
    kept.put("a", 1)
    kept.put("b", 2)
    assert kept.peek("a") == 1  # now the most recently used
    kept.put("c", 3)
    assert kept.peek("b") is None and kept.peek("a") == 1 and kept.peek("c") == 3
