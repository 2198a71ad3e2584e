"""Sweeps on real Dask clusters: a `dask scheduler` + two `dask worker` processes, and a
worker killed mid-sweep. Kept tiny: the point is scheduling, not simulation."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from sweep_fixtures import canonical, free_port, tiny_spec

from hilbridge.cli import main
from hilbridge.sweep.execute import connect, run_tasks
from hilbridge.sweep.run import Task, run_row
from hilbridge.sweep.spec import load_spec
from hilbridge.sweep.store import ResultStore, read_rows

pytestmark = pytest.mark.slow


def _stop(procs: list[subprocess.Popen[bytes]]) -> None:
    for p in procs:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGTERM)
    deadline = time.monotonic() + 15
    for p in procs:
        try:
            p.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()


@pytest.fixture
def dask_cluster(tmp_path: Path) -> Iterator[str]:
    """`dask scheduler` and two single-threaded `dask worker` processes on 127.0.0.1."""
    port = free_port()
    addr = f"tcp://127.0.0.1:{port}"
    dask = [sys.executable, "-m", "dask"]
    procs: list[subprocess.Popen[bytes]] = []
    logs = [(tmp_path / f"dask{i}.log").open("wb") for i in range(3)]
    try:
        procs.append(
            subprocess.Popen(
                [*dask, "scheduler", "--host", "127.0.0.1", "--port", str(port)]
                + ["--no-dashboard", "--dashboard-address", "127.0.0.1:0"],
                stdout=logs[0],
                stderr=subprocess.STDOUT,
                start_new_session=True,  # its own process group: killed as a whole
            )
        )
        for i in (1, 2):
            procs.append(
                subprocess.Popen(
                    [*dask, "worker", addr, "--host", "127.0.0.1", "--nthreads", "1"]
                    + ["--no-dashboard", "--dashboard-address", "127.0.0.1:0", "--name", f"w{i}"]
                    + ["--local-directory", str(tmp_path)],
                    stdout=logs[i],
                    stderr=subprocess.STDOUT,
                    start_new_session=True,
                )
            )
        from distributed import Client

        with Client(addr, timeout="60s") as client:
            client.wait_for_workers(2, timeout=90)
        yield addr
    finally:
        _stop(procs)
        for log in logs:
            log.close()


def test_scheduler_and_two_workers_give_the_rows_of_one_local_worker(
    dask_cluster: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    spec = tiny_spec(tmp_path)
    remote = tmp_path / "remote.parquet"
    local = tmp_path / "local.parquet"
    assert main(["sweep", str(spec), "--scheduler", dask_cluster, "--out", str(remote)]) == 0
    err = capsys.readouterr().err
    assert f"running on {dask_cluster} (2 workers)" in err
    # the reference: one local worker (a thread of this process: no second process start-up)
    rows = load_spec(spec).rows()
    tasks = [Task(r.row_id, r.seed, "sim", 4.0, 2.0, 0.05, r.config) for r in rows]
    store = ResultStore(local)
    with connect(None, 1, processes=False, dashboard=False) as client:
        run_tasks(client, tasks, store, progress=False)
    store.finalize()
    a, b = read_rows(remote), read_rows(local)
    assert len(a) == 4 and canonical(a) == canonical(b)
    # the spec's order, whatever order the two workers finished in
    assert [r["row_id"] for r in a] == [r.row_id for r in load_spec(spec).rows()]


def test_a_worker_killed_mid_sweep_loses_no_finished_row(tmp_path: Path) -> None:
    spec = tmp_path / "s.toml"
    spec.write_text(
        '[sweep]\nduration = 3.0\nt_ss = 1.0\nseeds = 10\n[set]\n"noise.sigma" = 0.01\n'
    )
    rows = load_spec(spec).rows()
    tasks = [Task(r.row_id, r.seed, "sim", 3.0, 1.0, 0.05, r.config) for r in rows]
    store = ResultStore(tmp_path / "out.parquet", flush_rows=1)
    seen: list[str] = []
    with connect(None, 2, dashboard=False) as client:
        pids = client.run(os.getpid)
        victim = sorted(pids.values())[0]

        def on_row(row: dict[str, object]) -> None:
            seen.append(str(row["row_id"]))
            if len(seen) == 2:
                os.kill(victim, signal.SIGKILL)  # the nanny starts a new worker

        outcome = run_tasks(client, tasks, store, progress=False, on_row=on_row)
        assert victim not in client.run(os.getpid).values()  # it did die mid-sweep
    assert outcome.completed == 10 and not outcome.failed
    store.finalize(order=[t.row_id for t in tasks])
    got = read_rows(store.path)
    assert canonical(got) == canonical([run_row(t) for t in tasks])
    assert set(seen[:2]) <= {r["row_id"] for r in got}


def test_rows_do_not_depend_on_the_number_of_workers(tmp_path: Path) -> None:
    spec = tiny_spec(tmp_path)
    rows = load_spec(spec).rows()
    tasks = [Task(r.row_id, r.seed, "sim", 4.0, 2.0, 0.05, r.config) for r in rows]
    results = []
    for n in (1, 3):
        store = ResultStore(tmp_path / f"w{n}.parquet")
        with connect(None, n, processes=False, dashboard=False) as client:
            run_tasks(client, tasks, store, progress=False)
        store.finalize()
        results.append(canonical(read_rows(store.path)))
    assert results[0] == results[1]
