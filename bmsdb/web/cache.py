"""A least-recently-used cache bounded by the bytes its values hold.

The browser's pictures and poses are derived data, cheap to make again and
large (a 5,000-frame clip holds ~15 MB of them), so the server keeps a bounded
number of bytes of them in memory rather than a fixed number of clips.
"""
from __future__ import annotations

import threading
from collections import OrderedDict
from typing import Callable, Generic, Hashable, TypeVar

V = TypeVar("V")


class ByteBudgetLRU(Generic[V]):
    """``get``/``put`` by key; ``size_of(value)`` says how many bytes a value holds.
    Past ``max_bytes`` the least recently used values go (never the one just put)."""

    def __init__(self, max_bytes: int, size_of: Callable[[V], int]):
        self.max_bytes = int(max_bytes)
        self._size_of = size_of
        self._items: OrderedDict[Hashable, V] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, key: Hashable) -> V | None:
        with self._lock:
            value = self._items.get(key)
            if value is not None:
                self._items.move_to_end(key)
            return value

    def put(self, key: Hashable, value: V) -> V:
        with self._lock:
            self._items[key] = value
            self._items.move_to_end(key)
            self._evict(keep=key)
        return value

    def pop(self, key: Hashable) -> V | None:
        with self._lock:
            return self._items.pop(key, None)

    def touch(self) -> None:
        """Re-check the budget after values grew in place."""
        with self._lock:
            self._evict(keep=None)

    def _evict(self, keep) -> None:
        total = sum(self._size_of(v) for v in self._items.values())
        for key in list(self._items):
            if total <= self.max_bytes:
                break
            if key == keep:
                continue
            total -= self._size_of(self._items.pop(key))

    @property
    def nbytes(self) -> int:
        with self._lock:
            return sum(self._size_of(v) for v in self._items.values())

    def __len__(self) -> int:
        with self._lock:
            return len(self._items)

    def __contains__(self, key: Hashable) -> bool:
        with self._lock:
            return key in self._items
