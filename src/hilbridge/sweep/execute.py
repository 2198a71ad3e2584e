"""Run sweep rows on Dask (``dask.distributed``): a local cluster, or ``--scheduler ADDR``.

The embedded default is a :class:`distributed.LocalCluster` with one single-threaded worker
process per core; ``--scheduler tcp://HOST:8786`` submits to an existing cluster (``dask
scheduler`` / ``dask worker`` elsewhere, or any deployment Dask supports). Each row is one
task (:func:`hilbridge.sweep.run.run_row`, keyed by its row id); results are written to the
store the moment they arrive (:func:`distributed.as_completed`), so a worker that dies
loses only the row it was running, which Dask reschedules on another worker.

Dask is imported inside the functions: importing this module costs nothing.
"""

from __future__ import annotations

import contextlib
import logging
import os
import re
import sys
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

from hilbridge.sweep.run import Task, run_row
from hilbridge.sweep.store import ResultStore

__all__ = ["ClusterError", "Outcome", "connect", "run_tasks", "check_scheduler_address"]

_ADDRESS = re.compile(r"^(tcp|tls|inproc|ucx|ws|wss)://[^\s/]+(:\d+)?$|^[\w.\-\[\]:]+:\d+$")


class ClusterError(RuntimeError):
    """The Dask cluster cannot be reached or cannot run hilbridge rows."""


@dataclass
class Outcome:
    """What a sweep run did."""

    submitted: int = 0
    completed: int = 0
    failed: list[tuple[str, str]] = field(default_factory=list)  # (row_id, error)
    workers: int = 0
    dashboard: str | None = None


def check_scheduler_address(address: str) -> str:
    """Return ``address`` if it looks like a Dask scheduler address, else raise."""
    if not _ADDRESS.match(address):
        raise ClusterError(
            f"--scheduler: expected an address like tcp://HOST:8786, got {address!r}"
        )
    return address


@contextlib.contextmanager
def connect(
    scheduler: str | None = None,
    workers: int | None = None,
    *,
    processes: bool = True,
    timeout: float = 10.0,
    dashboard: bool = True,
) -> Iterator[Any]:
    """A :class:`distributed.Client` on a local cluster or on ``scheduler``; closed on exit.

    Parameters
    ----------
    scheduler : str, optional
        Address of a running scheduler (``tcp://HOST:8786``); None: start a local cluster.
    workers : int, optional
        Local cluster: worker processes (default: one per core), one thread each.
    processes : bool
        Local cluster: worker processes (True) or threads in this process (tests).
    timeout : float
        Seconds to wait for ``scheduler`` to answer.
    dashboard : bool
        Local cluster: serve Dask's dashboard on a free port.

    Raises
    ------
    ClusterError
        The scheduler does not answer, has no workers that can import hilbridge, or the
        local cluster cannot start.
    """
    from distributed import Client, LocalCluster

    cluster = None
    try:
        if scheduler is not None:
            check_scheduler_address(scheduler)
            try:
                client = Client(scheduler, timeout=f"{timeout}s")
            except (OSError, TimeoutError) as exc:
                raise ClusterError(
                    f"--scheduler {scheduler}: cannot connect within {timeout:g} s ({exc})"
                ) from None
        else:
            n = workers if workers is not None else (os.cpu_count() or 1)
            try:
                cluster = LocalCluster(
                    n_workers=n,
                    threads_per_worker=1,
                    processes=processes,
                    dashboard_address=":0" if dashboard else None,
                    silence_logs=logging.ERROR,
                )
            except (OSError, RuntimeError) as exc:
                raise ClusterError(f"cannot start a local Dask cluster: {exc}") from None
            client = Client(cluster)
    except BaseException:
        if cluster is not None:
            cluster.close()
        raise
    try:
        yield client
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def dashboard_link(client: Any) -> str | None:
    """Dask's dashboard address, when the scheduler serves one."""
    try:
        services = client.scheduler_info().get("services", {})
    except Exception:  # noqa: BLE001 - no dashboard is not an error
        return None
    if "dashboard" not in services:
        return None
    link = client.dashboard_link
    return str(link) if link else None


def check_workers(client: Any, wait: float = 10.0) -> int:
    """Wait for at least one worker and check each can import this hilbridge; return their count.

    Raises
    ------
    ClusterError
        No worker within ``wait`` s, or a worker without hilbridge / with another version.
    """
    from hilbridge import __version__

    try:
        client.wait_for_workers(1, timeout=wait)
    except (TimeoutError, OSError):
        raise ClusterError(f"the scheduler has no worker (waited {wait:g} s)") from None
    try:
        versions = client.run(_hilbridge_version)
    except Exception as exc:  # noqa: BLE001 - a worker that cannot even run a function
        raise ClusterError(f"the workers cannot run hilbridge: {exc}") from None
    for worker, version in sorted(versions.items()):
        if version != __version__:
            raise ClusterError(
                f"worker {worker}: hilbridge {version or 'not installed'}, this is "
                f"{__version__} (install the same hilbridge on every worker)"
            )
    return len(versions)


def _hilbridge_version() -> str | None:
    try:
        from hilbridge import __version__
    except ImportError:
        return None
    return __version__


def run_tasks(
    client: Any,
    tasks: Sequence[Task],
    store: ResultStore,
    *,
    progress: bool | None = None,
    on_row: Callable[[dict[str, Any]], None] | None = None,
) -> Outcome:
    """Submit ``tasks`` and write each row to ``store`` as it completes.

    Parameters
    ----------
    progress : bool, optional
        Show a progress bar on stderr (default: when stderr is a terminal).
    on_row : callable, optional
        Called with every row written (tests).
    """
    from distributed import as_completed

    out = Outcome(submitted=len(tasks))
    if not tasks:
        return out
    show = sys.stderr.isatty() if progress is None else progress
    bar: Any = None
    if show:
        from tqdm import tqdm

        bar = tqdm(total=len(tasks), unit="run", file=sys.stderr, dynamic_ncols=True)
    keys = [f"hilbridge-row-{t.row_id}" for t in tasks]
    futures = client.map(run_row, tasks, key=keys, pure=False)
    by_key = {f.key: t for f, t in zip(futures, tasks, strict=True)}
    try:
        for fut in as_completed(futures):
            task = by_key[fut.key]
            try:
                row = fut.result()
            except Exception as exc:  # noqa: BLE001 - e.g. KilledWorker: report, go on
                out.failed.append((task.row_id, f"{type(exc).__name__}: {exc}"))
            else:
                store.add(row)
                out.completed += 1
                if on_row is not None:
                    on_row(row)
            fut.release()
            if bar is not None:
                bar.update(1)
    finally:
        store.close()
        if bar is not None:
            bar.close()
        for fut in futures:
            if not fut.done():
                fut.cancel()
    return out
