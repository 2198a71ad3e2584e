"""Results store: journal written as rows arrive, resume, Parquet and CSV round trips."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from hilbridge.sweep.store import ResultStore, StoreError, read_rows, write_rows


def row(i: int, **kw: object) -> dict[str, object]:
    return {"row_id": f"r{i}", "seed": i, "rms_ss": 0.001 * i, "name": "smc", "ok": True, **kw}


@pytest.mark.parametrize("suffix", [".parquet", ".csv"])
def test_round_trip_keeps_types(tmp_path: Path, suffix: str) -> None:
    path = tmp_path / f"out{suffix}"
    rows = [row(1), row(2, rms_ss=math.nan)]
    write_rows(path, rows)
    back = read_rows(path)
    assert [r["row_id"] for r in back] == ["r1", "r2"]
    assert back[0]["seed"] == 1 and back[0]["rms_ss"] == 0.001 and back[0]["ok"] is True
    assert math.isnan(back[1]["rms_ss"])


def test_rows_are_durable_before_finalize_and_resume_skips_them(tmp_path: Path) -> None:
    path = tmp_path / "out.parquet"
    store = ResultStore(path, flush_rows=1)
    store.add(row(1))
    store.add(row(2))
    # a crash here (no close, no finalize): the journal holds both rows
    again = ResultStore(path)
    assert again.done_ids() == {"r1", "r2"}
    store.close()
    again.add(row(3))
    assert again.finalize(order=["r3", "r1", "r2"]) == 3
    assert not again.journal.exists()
    assert [r["row_id"] for r in read_rows(path)] == ["r3", "r1", "r2"]
    assert ResultStore(path).done_ids() == {"r1", "r2", "r3"}


def test_a_line_cut_short_by_a_kill_is_only_that_row(tmp_path: Path) -> None:
    path = tmp_path / "out.csv"
    store = ResultStore(path)
    store.journal.write_text(json.dumps(row(1)) + "\n" + json.dumps(row(2))[:15])
    assert store.done_ids() == {"r1"}


def test_error_rows_can_be_retried(tmp_path: Path) -> None:
    path = tmp_path / "out.parquet"
    write_rows(path, [row(1, error=""), row(2, error="RuntimeError: boom")])
    store = ResultStore(path)
    assert store.done_ids() == {"r1", "r2"}
    assert store.done_ids(retry_errors=True) == {"r1"}


def test_finalize_keeps_rows_of_an_earlier_spec_and_new_columns(tmp_path: Path) -> None:
    path = tmp_path / "out.parquet"
    write_rows(path, [row(1)])
    store = ResultStore(path)
    store.add(row(2, extra=5.0))
    store.finalize(order=["r2"])
    back = {r["row_id"]: r for r in read_rows(path)}
    assert set(back) == {"r1", "r2"} and back["r2"]["extra"] == 5.0 and back["r1"]["extra"] is None


def test_unwritable_output_is_an_error_before_any_run(tmp_path: Path) -> None:
    (tmp_path / "file").write_text("")
    with pytest.raises(StoreError, match="cannot create the directory"):
        ResultStore(tmp_path / "file" / "out.parquet").check_writable()
    (tmp_path / "d.parquet").mkdir()
    with pytest.raises(StoreError, match="is a directory"):
        ResultStore(tmp_path / "d.parquet").check_writable()


def test_corrupt_results_file_is_a_clear_error(tmp_path: Path) -> None:
    path = tmp_path / "out.parquet"
    path.write_bytes(b"not parquet")
    with pytest.raises(StoreError, match=r"out\.parquet: cannot read results"):
        ResultStore(path).done_ids()
