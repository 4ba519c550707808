"""A few recent results kept in memory by key, the least recently used dropped first.

Several steps are asked the same question many times in one process — a view's receptance
or shown normals for every frame of a sequence, a map's lighting reference for every N of a
bench, a frame's segmentation — and keep their last answers here. Thread-safe: Dask's
threaded workers share them, and threads that ask for a key being computed wait for it
instead of computing it again.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable
from typing import Generic, TypeVar

Value = TypeVar("Value")


class Kept(Generic[Value]):
    """The last ``size`` values put or computed, by key (values are never None).

    ``copy`` is applied to a value as it is kept and as it is handed out (e.g.
    ``torch.Tensor.clone``), for values a caller may change in place.
    """

    def __init__(self, size: int, copy: Callable[[Value], Value] | None = None):
        self.size = size
        self.copy = copy or (lambda value: value)
        self._values: OrderedDict[Hashable, Value] = OrderedDict()
        self._lock = threading.Lock()
        self._computing: dict[Hashable, threading.Lock] = {}

    def peek(self, key: Hashable) -> Value | None:
        """The value kept under ``key`` (now the most recently used), or None."""
        with self._lock:
            if key not in self._values:
                return None
            self._values.move_to_end(key)
            return self.copy(self._values[key])

    def put(self, key: Hashable, value: Value) -> None:
        """Keep ``value`` under ``key``, dropping the least recently used beyond ``size``."""
        with self._lock:
            self._values[key] = self.copy(value)
            self._values.move_to_end(key)
            while len(self._values) > self.size:
                self._values.popitem(last=False)

    def get(self, key: Hashable, compute: Callable[[], Value]) -> Value:
        """The value kept under ``key``, or ``compute()``'s, then kept. One thread computes a key
        at a time (others asking for it wait, then read it); other keys go on meanwhile."""
        value = self.peek(key)
        if value is not None:
            return value
        with self._lock:
            computing = self._computing.setdefault(key, threading.Lock())
        try:
            with computing:
                value = self.peek(key)  # computed by the thread this one waited for
                if value is None:
                    value = compute()
                    self.put(key, value)
        finally:
            with self._lock:
                if self._computing.get(key) is computing:
                    del self._computing[key]
        return value

    def clear(self) -> None:
        with self._lock:
            self._values.clear()

    def __len__(self) -> int:
        with self._lock:
            return len(self._values)
