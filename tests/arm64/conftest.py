"""The emulated arm64 board (hil/with-arm64): its tests run only when selected by marker.

``-m arm64`` selects the full set (one board boot: the deployment guide, the systemd
checks, bench and a 20 Hz run inside), ``-m arm64_smoke`` the smoke test (one boot: the
guide up to one controller start under systemd). Unselected, they are skipped with that
hint: a board boot under software emulation takes many minutes. Selected, they run or fail:
missing tools are an error, not a skip.
"""

from __future__ import annotations

import pytest

MARKERS = ("arm64", "arm64_smoke")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    markexpr = config.getoption("markexpr") or ""
    for item in items:
        # the marker itself, not item.keywords: those hold the directory's name (arm64) too
        mark = next((m for m in MARKERS if item.get_closest_marker(m)), None)
        if mark is not None and mark not in markexpr.replace("(", " ").replace(")", " ").split():
            item.add_marker(
                pytest.mark.skip(
                    reason=f"boots an emulated arm64 board (many minutes): run "
                    f"`python -m pytest -m {mark} tests/arm64` (as root; see docs/deploy.md)"
                )
            )
