"""A stand-in for iproute2's ``ip`` (CAN subset), so hil/can-up's logic is tested on any host.

State lives in ``$FAKE_IP_STATE`` (JSON: interface -> settings); every invocation is
appended to ``$FAKE_IP_LOG``. Like the kernel, bit timing cannot change while the link is
up, and a bit rate the (fake) controller clock cannot make is refused.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path
from typing import Any


def _load() -> dict[str, dict[str, Any]]:
    path = Path(os.environ["FAKE_IP_STATE"])
    return json.loads(path.read_text()) if path.exists() else {}


def _save(state: dict[str, dict[str, Any]]) -> None:
    Path(os.environ["FAKE_IP_STATE"]).write_text(json.dumps(state))


def _show(name: str, link: dict[str, Any], details: bool) -> str:
    flags = "NOARP,UP,LOWER_UP,ECHO" if link["up"] else "NOARP,ECHO"
    state = ("UNKNOWN" if link["type"] == "vcan" else "UP") if link["up"] else "DOWN"
    lines = [
        f"3: {name}: <{flags}> mtu 16 qdisc pfifo_fast state {state} mode DEFAULT "
        f"group default qlen {link['qlen']}",
        "    link/can  promiscuity 0 allmulti 0 minmtu 0 maxmtu 0 ",
    ]
    if details and link["type"] == "vcan":
        lines.append("    vcan numtxqueues 1 numrxqueues 1 gso_max_size 65536 ")
    elif details:
        lines.append(
            f"    can state ERROR-ACTIVE (berr-counter tx 0 rx 0) restart-ms {link['restart_ms']} "
        )
        lines.append(f"\t  bitrate {link['bitrate']} sample-point {link['sample_point']} ")
        lines.append("\t  tq 125 prop-seg 6 phase-seg1 7 phase-seg2 2 sjw 1 brp 1")
        lines.append("\t  mcp251x: tseg1 3..16 tseg2 2..8 sjw 1..4 brp 1..64 brp-inc 1")
        if link.get("dbitrate"):
            lines.append(f"\t  dbitrate {link['dbitrate']} dsample-point 0.750 ")
        lines.append("\t  clock 8000000 numtxqueues 1 numrxqueues 1 ")
    return "\n".join(lines) + "\n"


def main(argv: list[str]) -> int:
    with open(os.environ["FAKE_IP_LOG"], "a") as log:
        log.write(" ".join(argv) + "\n")
    details = False
    while argv and argv[0].startswith("-"):
        details = details or argv[0] in ("-details", "-d")
        argv = argv[1:]
    state = _load()
    if argv[:1] != ["link"] or len(argv) < 2:
        print(f"fake ip: unsupported: {argv}", file=sys.stderr)
        return 255
    verb, rest = argv[1], argv[2:]
    if rest[:1] == ["dev"]:
        rest = rest[1:]
    name, opts = (rest[0], rest[1:]) if rest else ("", [])
    if verb == "add":
        if name in state:
            print("RTNETLINK answers: File exists", file=sys.stderr)
            return 2
        if opts != ["type", "vcan"]:
            print(f"fake ip: unsupported add {opts}", file=sys.stderr)
            return 255
        state[name] = {"type": "vcan", "up": False, "qlen": 10}
        _save(state)
        return 0
    if name not in state:
        print(f'Device "{name}" does not exist.', file=sys.stderr)
        return 1
    link = state[name]
    if verb == "show":
        sys.stdout.write(_show(name, link, details))
        return 0
    if verb in ("delete", "del"):
        del state[name]
        _save(state)
        return 0
    if verb != "set":
        return 255
    i = 0
    while i < len(opts):
        word = opts[i]
        if word in ("up", "down"):
            link["up"] = word == "up"
            i += 1
        elif word == "txqueuelen":
            link["qlen"] = int(opts[i + 1])
            i += 2
        elif word == "type" and opts[i + 1] == "can":
            if link["up"]:
                print("RTNETLINK answers: Device or resource busy", file=sys.stderr)
                return 2
            kv = opts[i + 2 :]
            j = 0
            while j < len(kv):
                key, value = kv[j], kv[j + 1]
                if key == "bitrate":
                    if 8_000_000 % int(value):  # the fake controller's clock: 8 MHz
                        print("RTNETLINK answers: Invalid argument", file=sys.stderr)
                        return 2
                    link["bitrate"] = int(value)
                elif key == "restart-ms":
                    link["restart_ms"] = int(value)
                elif key == "sample-point":
                    link["sample_point"] = value
                elif key == "dbitrate":
                    link["dbitrate"] = int(value)
                elif key == "fd" and value == "off":
                    link.pop("dbitrate", None)
                j += 2
            i = len(opts)
        else:
            print(f"fake ip: unsupported set {opts}", file=sys.stderr)
            return 255
    _save(state)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
