"""Bounded, preallocated numeric histories of the nodes' loops (for plots and summaries).

A node that records keeps one row of floats per tick in a buffer allocated (and written
once, so its memory is resident) before its loop starts. Writing a row creates no Python
object that outlives the call, so a long run neither grows the heap nor gives the garbage
collector anything to scan; when the buffer is full the oldest rows are overwritten. Records
(:class:`RobotSample`, the controller's ticks) are built only when someone reads the
history, after or outside the loop.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from typing import Any, Generic, TypeVar, overload

import numpy as np
from numpy.typing import NDArray

__all__ = ["History", "HistoryView"]

R = TypeVar("R")


class History:
    """Rows of named float64 columns in a preallocated ring buffer.

    Parameters
    ----------
    columns : sequence of str
        Column names, in row order.
    capacity : int
        Rows kept (>= 1); the oldest are overwritten beyond that.

    Attributes
    ----------
    written : int
        Rows written since the start (``written - len(self)`` were overwritten).
    """

    def __init__(self, columns: Sequence[str], capacity: int) -> None:
        if not (isinstance(capacity, int) and capacity >= 1):
            raise ValueError(f"capacity: must be an integer >= 1, got {capacity!r}")
        self.columns = tuple(columns)
        self.width = len(self.columns)
        self._index = {name: i for i, name in enumerate(self.columns)}
        if len(self._index) != self.width:
            raise ValueError(f"columns: names repeat: {self.columns}")
        self.capacity = capacity
        # filled (not np.empty): the pages are touched now, not while the loop runs
        self._data: NDArray[np.float64] = np.full((capacity, self.width), np.nan)
        # item writes without numpy scalars (typeshed types memoryview items as int)
        self._flat: Any = memoryview(self._data.reshape(-1))  # type: ignore[arg-type]
        self.written = 0

    def row_slot(self) -> int:
        """Claim the next row; return the flat index of its first value (for :meth:`put`)."""
        i = self.written % self.capacity
        self.written += 1
        return i * self.width

    def put(self, base: int, values: Sequence[float]) -> None:
        """Write ``values`` (one per column, in order) at flat index ``base``."""
        flat = self._flat
        for j, v in enumerate(values):
            flat[base + j] = v

    @property
    def flat(self) -> Any:
        """The buffer as one flat, writable sequence of floats (row-major)."""
        return self._flat

    def __len__(self) -> int:
        return min(self.written, self.capacity)

    @property
    def dropped(self) -> int:
        """Rows overwritten because the buffer was full."""
        return max(0, self.written - self.capacity)

    def array(self) -> NDArray[np.float64]:
        """The rows kept, oldest first (a copy), shape ``(len(self), width)``."""
        n = len(self)
        if self.written <= self.capacity:
            return self._data[:n].copy()
        i = self.written % self.capacity
        return np.concatenate((self._data[i:], self._data[:i]))

    def column(self, name: str) -> NDArray[np.float64]:
        """One column over the rows kept, oldest first (a copy)."""
        j = self._index[name]
        n = len(self)
        if self.written <= self.capacity:
            return self._data[:n, j].copy()
        i = self.written % self.capacity
        return np.concatenate((self._data[i:, j], self._data[:i, j]))

    def row(self, i: int) -> NDArray[np.float64]:
        """Row ``i`` of the rows kept (0 = oldest; negative from the newest), a view."""
        n = len(self)
        if not -n <= i < n:
            raise IndexError(f"history row {i} out of range ({n} rows)")
        if i < 0:
            i += n
        start = self.written - n
        return self._data[(start + i) % self.capacity]


class HistoryView(Sequence[R], Generic[R]):
    """A read-only sequence of records built on access from a :class:`History`."""

    def __init__(self, history: History, make: Callable[[NDArray[np.float64]], R]) -> None:
        self.history = history
        self._make = make

    def __len__(self) -> int:
        return len(self.history)

    @overload
    def __getitem__(self, i: int) -> R: ...
    @overload
    def __getitem__(self, i: slice) -> list[R]: ...
    def __getitem__(self, i: int | slice) -> R | list[R]:
        if isinstance(i, slice):
            return [self._make(self.history.row(j)) for j in range(*i.indices(len(self)))]
        return self._make(self.history.row(i))

    def __iter__(self) -> Iterator[R]:
        for j in range(len(self)):
            yield self._make(self.history.row(j))

    def column(self, name: str) -> NDArray[np.float64]:
        """One column of the underlying history (see :meth:`History.column`)."""
        return self.history.column(name)
