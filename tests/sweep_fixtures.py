"""Helpers of the sweep tests (``from sweep_fixtures import ...``)."""

from __future__ import annotations

import json
import socket
from pathlib import Path
from typing import Any

TINY = """
[sweep]
duration = 4.0
t_ss = 2.0
seeds = 2
output = "{out}"
[set]
"noise.sigma" = 0.01
[grid]
"controller.controller" = ["smc", "dfl"]
[random]
"model_error.wheel_radius_error" = {{ uniform = [-0.01, 0.01], size = 4 }}
"""


def tiny_spec(tmp_path: Path) -> Path:
    """A spec of 4 runs of 4 s (about 0.1 s each), results under ``tmp_path``."""
    path = tmp_path / "tiny.toml"
    path.write_text(TINY.format(out=tmp_path / "tiny.parquet"))
    return path


def canonical(rows: list[dict[str, Any]]) -> list[str]:
    """Rows as sorted JSON text (NaN compares equal to NaN here)."""
    return sorted(json.dumps(r, sort_keys=True, default=str) for r in rows)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])
