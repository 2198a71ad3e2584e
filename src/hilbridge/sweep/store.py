"""Sweep results on disk: Parquet (pyarrow) or CSV, written as rows complete, resumable.

Rows are appended to a journal beside the output (``OUT.journal.jsonl``, one JSON object a
line, flushed and fsync'ed in small batches) the moment the client receives them; at the
end of the sweep the output file and the journal are merged into the output (written to a
temporary file and renamed over it) and the journal is removed. So a worker or the client
that dies mid-sweep loses no finished row, and the next run of the same spec reads the
output and any journal left behind and skips every row already done.
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

__all__ = ["ResultStore", "read_rows", "write_rows", "StoreError"]


class StoreError(OSError):
    """Results that cannot be read or written (the message names the file)."""


def _journal_path(path: Path) -> Path:
    return path.with_name(path.name + ".journal.jsonl")


def _from_text(value: str) -> Any:
    """A CSV cell back to a number / bool where it reads as one."""
    if value in ("True", "False"):
        return value == "True"
    if value == "":
        return ""
    try:
        return int(value)
    except ValueError:
        pass
    try:
        return float(value)
    except ValueError:
        return value


def read_rows(path: Path) -> list[dict[str, Any]]:
    """The rows of a results file (Parquet or CSV by suffix); [] if it does not exist."""
    path = Path(path)
    if not path.exists():
        return []
    try:
        if path.suffix.lower() == ".csv":
            with path.open(newline="", encoding="utf-8") as fh:
                return [{k: _from_text(v) for k, v in r.items()} for r in csv.DictReader(fh)]
        import pyarrow.parquet as pq

        return list(pq.read_table(path).to_pylist())
    except (OSError, ValueError, csv.Error) as exc:
        raise StoreError(f"{path}: cannot read results: {exc}") from None


def _journal_rows(path: Path) -> list[dict[str, Any]]:
    rows: list[dict[str, Any]] = []
    try:
        with path.open(encoding="utf-8") as fh:
            for line in fh:
                try:
                    row = json.loads(line)
                except json.JSONDecodeError:
                    continue  # a line cut short by a kill: that row runs again
                if isinstance(row, dict) and "row_id" in row:
                    rows.append(row)
    except FileNotFoundError:
        return []
    except OSError as exc:
        raise StoreError(f"{path}: cannot read the journal: {exc}") from None
    return rows


def write_rows(path: Path, rows: Iterable[dict[str, Any]]) -> None:
    """Write ``rows`` to ``path`` (Parquet or CSV by suffix) atomically (temp + rename)."""
    path = Path(path)
    rows = list(rows)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        if path.suffix.lower() == ".csv":
            columns: dict[str, None] = {}
            for r in rows:
                columns.update(dict.fromkeys(r))
            with tmp.open("w", newline="", encoding="utf-8") as fh:
                w = csv.DictWriter(fh, fieldnames=list(columns), restval="")
                w.writeheader()
                w.writerows(rows)
        else:
            import pyarrow as pa
            import pyarrow.parquet as pq

            pq.write_table(pa.Table.from_pylist(rows), tmp)
        os.replace(tmp, path)
    except OSError as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise StoreError(f"{path}: cannot write results: {exc.strerror or exc}") from None


class ResultStore:
    """The results of one sweep output file.

    Parameters
    ----------
    path : Path
        ``.parquet`` or ``.csv`` output.
    flush_rows, flush_s : int, float
        The journal is flushed and fsync'ed after this many rows or seconds.
    """

    def __init__(self, path: Path, *, flush_rows: int = 16, flush_s: float = 2.0) -> None:
        self.path = Path(path)
        self.journal = _journal_path(self.path)
        self.flush_rows = flush_rows
        self.flush_s = flush_s
        self._fh: Any = None
        self._pending = 0
        self._last_flush = time.monotonic()
        self.added = 0

    def check_writable(self) -> None:
        """Fail now (before any run) if the output's directory cannot be written."""
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise StoreError(f"{self.path}: cannot create the directory: {exc}") from None
        if self.path.is_dir():
            raise StoreError(f"{self.path}: is a directory")
        if not os.access(self.path.parent, os.W_OK):
            raise StoreError(f"{self.path.parent}: not writable")

    def rows(self) -> list[dict[str, Any]]:
        """Every row on disk (output + journal; the journal's copy wins on a repeat)."""
        out: dict[str, dict[str, Any]] = {}
        for r in read_rows(self.path):
            out[str(r.get("row_id"))] = r
        for r in _journal_rows(self.journal):
            out[str(r["row_id"])] = r
        return list(out.values())

    def done_ids(self, *, retry_errors: bool = False) -> set[str]:
        """Row ids already on disk (``retry_errors``: not those whose run raised)."""
        return {
            str(r["row_id"])
            for r in self.rows()
            if not (retry_errors and r.get("error") not in (None, ""))
        }

    def add(self, row: dict[str, Any]) -> None:
        """Append one finished row to the journal (flushed in small batches)."""
        if self._fh is None:
            try:
                self.journal.parent.mkdir(parents=True, exist_ok=True)
                self._fh = self.journal.open("a", encoding="utf-8")
            except OSError as exc:
                raise StoreError(f"{self.journal}: cannot write: {exc.strerror or exc}") from None
        self._fh.write(json.dumps(row, sort_keys=True) + "\n")
        self._pending += 1
        self.added += 1
        if self._pending >= self.flush_rows or time.monotonic() - self._last_flush > self.flush_s:
            self.flush()

    def flush(self) -> None:
        """Make every added row durable."""
        if self._fh is not None and self._pending:
            self._fh.flush()
            os.fsync(self._fh.fileno())
        self._pending = 0
        self._last_flush = time.monotonic()

    def close(self) -> None:
        """Flush and close the journal (it stays until :meth:`finalize`)."""
        self.flush()
        if self._fh is not None:
            self._fh.close()
            self._fh = None

    def finalize(self, order: list[str] | None = None) -> int:
        """Merge output + journal into the output file; remove the journal.

        Parameters
        ----------
        order : list of str, optional
            Row ids in spec order: those rows come first, in that order (any other rows,
            e.g. of an earlier version of the spec, follow in their file order).

        Returns
        -------
        int
            Rows in the output.
        """
        self.close()
        rows = self.rows()
        if order is not None:
            rank = {rid: i for i, rid in enumerate(order)}
            rows.sort(key=lambda r: rank.get(str(r["row_id"]), math.inf))
        if rows or self.journal.exists():
            write_rows(self.path, rows)
        with contextlib.suppress(FileNotFoundError):
            self.journal.unlink()
        return len(rows)
