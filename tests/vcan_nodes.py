"""Node processes for the multi-process vcan tests (tests/vcan/): forked or as commands.

Under software emulation (TCG) a fresh Python process spends ~30 s importing numpy,
python-can, cantools and filterpy, so most nodes are forked from a multiprocessing forkserver
that has imported hilbridge once (the ``forkserver`` fixture of tests/vcan/conftest.py): each
node is still its own OS process (own PID, own SocketCAN sockets, ``kill -9``-able) running
``hilbridge.cli.main(argv)`` with the real command line. Plus can-utils helpers (candump).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

BUS = ["-i", "socketcan", "-c", "vcan0"]
RATE_HZ = 20.0  # real-time runs: a rate the emulated machine keeps up with
RT_SETS = ["--set", f"controller.rate_hz={RATE_HZ}"]
NODE_TIMEOUT = 300.0  # s: longest a node process may take (emulated, loaded machine)
PRELOAD = [
    "hilbridge.cli",
    "hilbridge.commands.controller",
    "hilbridge.commands.robot",
    "hilbridge.commands.demo",
    "hilbridge.commands.rerun",
    "hilbridge.nodes.controller",
    "hilbridge.nodes.robot",
    "hilbridge.nodes.runner",
    "hilbridge.codec",
    "hilbridge.config",
    "hilbridge.transport",
    "hilbridge.rerun",
    "can.interfaces.socketcan",
    __name__,
]


def _node_main(argv: list[str], out: str, err: str) -> None:
    """Forked node: ``hilbridge ARGV`` with stdout / stderr to files; exit status = its own."""
    for fd, path in ((1, out), (2, err)):
        f = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        os.dup2(f, fd)
        os.close(f)
    from hilbridge.cli import main

    sys.exit(main(argv))


@dataclass
class Node:
    """A node process: forked (``proc``) or started as a command (``popen``)."""

    name: str
    out: Path
    err: Path
    proc: Any = None  # multiprocessing.Process
    popen: subprocess.Popen[bytes] | None = None

    @property
    def pid(self) -> int:
        return int(self.proc.pid if self.proc is not None else self.popen.pid)  # type: ignore[union-attr]

    def alive(self) -> bool:
        if self.proc is not None:
            return bool(self.proc.is_alive())
        return self.popen is not None and self.popen.poll() is None

    def signal(self, signum: int) -> None:
        if self.alive():
            os.kill(self.pid, signum)

    def wait(self, timeout: float) -> int | None:
        if self.proc is not None:
            self.proc.join(timeout)
            return self.proc.exitcode  # type: ignore[no-any-return]
        assert self.popen is not None
        try:
            return self.popen.wait(timeout)
        except subprocess.TimeoutExpired:
            return None

    def result(self, timeout: float = NODE_TIMEOUT) -> dict[str, Any]:
        """Wait for a clean exit (status 0) and return the node's JSON summary."""
        status = self.wait(timeout)
        if status is None:
            self.signal(signal.SIGKILL)
            self.wait(10)
        err = self.err.read_text(errors="replace")[-3000:]
        assert status == 0, f"{self.name} exited with {status}; stderr:\n{err}"
        lines = self.out.read_text().strip().splitlines()
        assert lines, f"{self.name} printed no JSON; stderr:\n{err}"
        summary: dict[str, Any] = json.loads(lines[-1])
        return summary


@dataclass
class Nodes:
    """Starts node processes and kills whatever is left at teardown."""

    ctx: Any
    tmp: Path
    started: list[Node] = field(default_factory=list)

    def fork(self, name: str, argv: list[str]) -> Node:
        node = Node(name, self.tmp / f"{name}.out", self.tmp / f"{name}.err")
        node.proc = self.ctx.Process(
            target=_node_main, args=(argv, str(node.out), str(node.err)), name=name
        )
        node.proc.start()
        self.started.append(node)
        return node

    def command(self, name: str, argv: list[str]) -> Node:
        exe = Path(sys.executable).with_name("hilbridge")
        cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "hilbridge"]
        node = Node(name, self.tmp / f"{name}.out", self.tmp / f"{name}.err")
        with node.out.open("wb") as out, node.err.open("wb") as err:
            node.popen = subprocess.Popen([*cmd, *argv], stdout=out, stderr=err)
        self.started.append(node)
        return node

    def kill_all(self) -> None:
        for node in self.started:
            node.signal(signal.SIGKILL)
            node.wait(10)


def _noop() -> None:
    pass


def can_util(name: str) -> str:
    path = shutil.which(name)
    if path is None:
        pytest.fail(f"{name} not found: install the Debian package can-utils")
    return path


def start_candump(log: Path) -> subprocess.Popen[bytes]:
    """``candump -L vcan0 > log``, returned once it is capturing."""
    candump, cansend = can_util("candump"), can_util("cansend")
    with log.open("wb") as out:
        dump = subprocess.Popen([candump, "-L", "vcan0"], stdout=out, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 10.0
    while "7FF#" not in log.read_text():  # candump has no ready signal
        assert dump.poll() is None and time.monotonic() < deadline, "candump did not start"
        subprocess.run([cansend, "vcan0", "7FF#"], check=True, timeout=10)
        time.sleep(0.1)
    return dump


def stop_process(proc: subprocess.Popen[bytes]) -> None:
    proc.terminate()
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
