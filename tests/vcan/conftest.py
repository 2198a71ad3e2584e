"""Fixtures of the multi-process vcan tests: the forkserver, the node processes, figure lines."""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from vcan_nodes import NODE_TIMEOUT, PRELOAD, Nodes, _noop  # tests/ is on pythonpath

TESTS = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def forkserver() -> Any:
    """A forkserver that has imported hilbridge (the first fork waits for its imports)."""
    ctx: Any = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload(PRELOAD)
    t0 = time.monotonic()
    # the forkserver imports the node entry point (vcan_nodes) from tests/, which pytest put
    # on this process's sys.path only: it gets it through PYTHONPATH
    saved = os.environ.get("PYTHONPATH")
    os.environ["PYTHONPATH"] = os.pathsep.join(p for p in (str(TESTS), saved) if p)
    try:
        p = ctx.Process(target=_noop)
        p.start()
    finally:
        if saved is None:
            del os.environ["PYTHONPATH"]
        else:
            os.environ["PYTHONPATH"] = saved
    p.join(NODE_TIMEOUT)
    assert p.exitcode == 0, "forkserver did not start"
    ctx.warmup_s = time.monotonic() - t0
    return ctx


@pytest.fixture
def nodes(forkserver: Any, tmp_path: Path) -> Iterator[Nodes]:
    n = Nodes(forkserver, tmp_path)
    try:
        yield n
    finally:
        n.kill_all()


@pytest.fixture
def report(request: pytest.FixtureRequest) -> Callable[[str], None]:
    """Print a figure line in the test output (shown even when output is captured)."""
    tr = request.config.pluginmanager.getplugin("terminalreporter")
    capman = request.config.pluginmanager.getplugin("capturemanager")

    def write(line: str) -> None:
        if tr is None:
            return
        with capman.global_and_fixture_disabled() if capman else contextlib.nullcontext():
            tr.ensure_newline()
            tr.write_line(f"[hil-vcan] {line}")

    return write
