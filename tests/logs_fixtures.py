"""Helpers for the log tests: small logs with a sidecar, and logs recorded by the real nodes
(``hilbridge demo --lockstep``).

The demo logs come from the real nodes; 3 s of simulated time (301 controller
ticks) takes well under a second per format.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from hilbridge.cli import main as cli
from hilbridge.codec import Codec, PositionFrame
from hilbridge.logs import RunLog, sidecar_path

DEMO_SECONDS = 3.0
DEMO_TICKS = 301  # positions k = 0 .. 300

#: A 3 s lockstep demo log recorded by hilbridge 302f049, before robot.sensor_rate_hz and
#: safety.sensor_period retired (tests/data/runlog1-302f049/README.md).
OLD_LOG = Path(__file__).parent / "data" / "runlog1-302f049" / "run.blf"


def record_demo(path: Path, *extra: str, seconds: float = DEMO_SECONDS) -> dict[str, object]:
    """Run a lockstep demo on a private virtual channel, logging to ``path``; its summary."""
    import contextlib
    import io

    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        rc = cli(
            [
                "demo",
                "--lockstep",
                "--duration",
                str(seconds),
                "--log",
                str(path),
                "--no-plot",
                "--json",
                "--interface",
                "virtual",
                "--channel",
                f"hilbridge-test-logs-{path.name}",
                *extra,
            ]
        )
    assert rc == 0, out.getvalue()
    return json.loads(out.getvalue())


def small_log(path: Path, n: int = 5) -> Path:
    """A log of ``n`` position frames with a hilbridge sidecar."""
    codec = Codec()
    with RunLog(path, {"command": "test"}, dbc_path=codec.dbc_path) as log:
        for k in range(n):
            msg = codec.encode(PositionFrame(1.0 + 0.01 * k, 2.0)).message
            msg.timestamp = 1.0 + 0.01 * k
            log(msg)
    return path


def edit_sidecar(path: Path, **changes: Any) -> None:
    side = sidecar_path(path)
    data = json.loads(side.read_text())
    for key, value in changes.items():
        if isinstance(value, dict) and isinstance(data.get(key), dict):
            data[key].update(value)
        else:
            data[key] = value
    side.write_text(json.dumps(data))
