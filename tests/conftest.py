"""Shared fixtures: a test that leaves a python-can bus open fails; `vcan` tests need vcan0;
unique virtual buses; demo logs recorded by the real nodes."""

from __future__ import annotations

import itertools
import os
import socket
from collections.abc import Callable, Iterator
from pathlib import Path

import can
import pytest
from hypothesis import HealthCheck, settings

from hilbridge.transport import open_bus

# `pytest --hypothesis-profile=mutation` (the mutation run, pyproject [tool.mutmut]): the
# same examples every run and no deadline, so a verdict depends on the mutant alone, not on
# a loaded machine or the mutation tool's overhead
settings.register_profile("mutation", deadline=None, derandomize=True, database=None)
# every other run: hypothesis's defaults without its timing checks (a 200 ms deadline per
# example, "too slow" data generation): on a shared 2-core machine, or with the suite's two
# pytest-xdist workers beside other jobs, one slow example is the machine's, not the code's
# (speed is measured in benchmarks, never asserted in tests)
settings.register_profile("hilbridge", deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.load_profile("hilbridge")


def vcan_available(channel: str = "vcan0") -> bool:
    """True when SocketCAN works here and ``channel`` exists (real kernel CAN, not emulated)."""
    if not hasattr(socket, "AF_CAN") or not os.path.exists(f"/sys/class/net/{channel}"):
        return False
    try:
        s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    except OSError:
        return False
    s.close()
    return True


#: mutmut's names for its own phases (MUTANT_UNDER_TEST); any other value names a mutant
_MUTMUT_PHASES = {"", "stats", "fail", "list_all_tests", "mutant_generation"}


def _mutation_test_paths(mutant: str) -> tuple[str, ...] | None:
    """The test paths of ``[tool.hilbridge.mutation.tests]`` for the module of ``mutant``.

    A mutmut mutant is named ``<module>.x_<function>__mutmut_<n>`` (``xǁClassǁmethod`` for
    a method); the longest configured module that is it or contains it wins. None: no entry.
    """
    import re
    import tomllib

    match = re.match(r"^(.*?)\.x(?:_|\u01c1)", mutant)
    if match is None:
        return None
    module = match.group(1)
    root = Path(__file__).resolve().parents[1]
    table = tomllib.loads((root / "pyproject.toml").read_text())
    tests = table.get("tool", {}).get("hilbridge", {}).get("mutation", {}).get("tests", {})
    keys = [k for k in tests if module == k or module.startswith(k + ".")]
    return tuple(tests[max(keys, key=len)]) if keys else None


def _deselect_for_mutant(config: pytest.Config, items: list[pytest.Item]) -> None:
    """While mutmut runs a mutant, keep only the tests configured for its module."""
    mutant = os.environ.get("MUTANT_UNDER_TEST", "")
    if mutant in _MUTMUT_PHASES:
        return
    paths = _mutation_test_paths(mutant)
    if paths is None:
        return
    keep = [i for i in items if i.nodeid.split("::")[0].startswith(paths)]
    if len(keep) < len(items):
        config.hook.pytest_deselected(items=[i for i in items if i not in keep])
        items[:] = keep


@pytest.hookimpl(tryfirst=True)
def pytest_cmdline_main(config: pytest.Config) -> None:
    """``-n N``/``-n auto`` without ``--dist``: pytest-xdist's work stealing, not ``load``.

    ``load`` hands each worker fixed batches, so one worker can be left with the long tests
    queued while the other is idle; an idle worker steals half of the other's queue.
    """
    option = config.option
    if getattr(option, "numprocesses", None) and getattr(option, "dist", "no") == "no":
        option.dist = "worksteal"


@pytest.hookimpl(trylast=True)  # after pytest's own ordering (by fixture parameters)
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    _deselect_for_mutant(config, items)
    # the files with a test marked slow first (whole files, so that their module fixtures are
    # made once; a stable sort: the order is otherwise unchanged): the suite's last tests are
    # short, and no worker waits on one long test at the end
    slow = {item.path for item in items if item.get_closest_marker("slow") is not None}
    items.sort(key=lambda item: item.path not in slow)
    if vcan_available():
        return
    skip = pytest.mark.skip(
        reason="needs SocketCAN vcan0; this kernel has none: run `hil/with-vcan pytest -m vcan`"
    )
    for item in items:
        if "vcan" in item.keywords:
            item.add_marker(skip)


@pytest.fixture(autouse=True)
def _no_bus_left_open(monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    """Fail a test that creates a python-can bus and does not shut it down."""
    # strong references: a bus dropped without shutdown() must still be seen at teardown
    created: list[can.BusABC] = []
    original_init = can.BusABC.__init__

    def tracking_init(self: can.BusABC, *args: object, **kwargs: object) -> None:
        created.append(self)
        original_init(self, *args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(can.BusABC, "__init__", tracking_init)
    yield
    left_open = [bus for bus in created if not getattr(bus, "_is_shutdown", True)]
    for bus in left_open:
        bus.shutdown()
    if left_open:
        pytest.fail(f"test left {len(left_open)} CAN bus(es) open: {left_open!r}")


_ids = itertools.count()


@pytest.fixture
def channel() -> str:
    """A virtual channel name no other test uses."""
    return f"test-nodes-{os.getpid()}-{next(_ids)}"


@pytest.fixture
def make_bus(channel: str) -> Iterator[Callable[[], can.BusABC]]:
    """Open virtual buses on the test's channel; all are shut down at teardown."""
    buses: list[can.BusABC] = []

    def make() -> can.BusABC:
        bus = open_bus(interface="virtual", channel=channel)
        buses.append(bus)
        return bus

    yield make
    for bus in buses:
        bus.shutdown()


@pytest.fixture
def pair() -> Iterator[tuple[can.BusABC, can.BusABC]]:
    channel = f"faults-test-{next(_ids)}"
    a = can.Bus(interface="virtual", channel=channel)
    b = can.Bus(interface="virtual", channel=channel)
    yield a, b
    a.shutdown()
    b.shutdown()


@pytest.fixture(scope="session")
def demo_logs(tmp_path_factory: pytest.TempPathFactory) -> Callable[[str], Path]:
    """``demo_logs(".blf")``: a lockstep demo log in that format, recorded once per session
    (per pytest-xdist worker); read-only: a test that edits one edits a copy."""
    cache: dict[str, Path] = {}
    base = tmp_path_factory.mktemp("demo")

    def get(suffix: str) -> Path:
        if suffix not in cache:
            from logs_fixtures import record_demo  # tests/ is on pythonpath (pyproject)

            path = base / f"run{suffix}"
            record_demo(path)
            cache[suffix] = path
        return cache[suffix]

    return get
