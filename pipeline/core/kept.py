"""A few recent results kept in memory by key, the least recently used dropped first.

Several steps are asked the same question many times in one process — a view's receptance
or shown normals for every frame of a sequence, a map's lighting reference for every N of a
bench — and keep their last answers here. Thread-safe: Dask's threaded workers share them.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable
from typing import Generic, TypeVar

Value = TypeVar("Value")


class Kept(Generic[Value]):
    """The last ``size`` values of :meth:`get`, by key.

    ``copy`` is applied to a value as it is kept and as it is handed out (e.g.
    ``torch.Tensor.clone``), for values a caller may change in place.
    """

    def __init__(self, size: int, copy: Callable[[Value], Value] | None = None):
        self.size = size
        self.copy = copy or (lambda value: value)
        self._values: OrderedDict[Hashable, Value] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, key: Hashable, compute: Callable[[], Value]) -> Value:
        """The value kept under ``key``, or ``compute()``'s, then kept (computed outside the lock)."""
        with self._lock:
            if key in self._values:
                self._values.move_to_end(key)
                return self.copy(self._values[key])
        value = compute()
        with self._lock:
            self._values[key] = self.copy(value)
            while len(self._values) > self.size:
                self._values.popitem(last=False)
        return value

    def clear(self) -> None:
        with self._lock:
            self._values.clear()

    def __len__(self) -> int:
        return len(self._values)
