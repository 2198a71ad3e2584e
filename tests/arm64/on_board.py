#!/usr/bin/env python3
"""On the emulated arm64 board: run docs/deploy.md step by step, then exercise the units.

Run by tests/arm64/test_board.py through ``hil/with-arm64`` (as root, systemd is PID 1), in
a directory holding what one copies to a board: the hilbridge wheel, a wheelhouse of its
aarch64 dependencies (the board has no network), ``hil/`` and ``docs/deploy.md``. Debian's
python3, standard library only: hilbridge is not installed until the guide installs it.

The guide's shell blocks marked ``<!-- arm64-vm: NAME -->`` run verbatim with bash, with
``can0`` read as ``vcan0`` (the VM has no CAN controller: the guide's bench rig). This script
only acts and records (systemd's properties and journal, a ``candump -L`` of the bus, its
own event times on the same clock); the host decodes the frames with the DBC and asserts.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

CONTROLLER = "hilbridge-controller@vcan0.service"
ROBOT = "hilbridge-robot@vcan0.service"
HILBRIDGE = "/opt/hilbridge/venv/bin/hilbridge"
PROPS = (
    "MainPID",
    "ActiveState",
    "SubState",
    "Result",
    "NRestarts",
    "Type",
    "WatchdogUSec",
    "ExecMainStartTimestampMonotonic",
    "ExecMainExitTimestampMonotonic",
    "ExecMainCode",
    "ExecMainStatus",
    "ActiveEnterTimestampMonotonic",
    "InactiveEnterTimestampMonotonic",
    "StatusText",
)
# CAN IDs from the DBC, passed by the host (--ids): DriveStatus FL FR RL RR, controller heartbeat
DRIVE_STATUS: tuple[int, ...] = ()
HEARTBEAT_CONTROLLER = -1
WAIT_S = 900.0  # longest wait for one state (a Python start-up under emulation is ~1 min)

T0 = time.time()
LOG: list[str] = []


def log(msg: str) -> None:
    line = f"[{time.time() - T0:8.1f} s] {msg}"
    LOG.append(line)
    print(line, flush=True)


def sh(cmd: str, check: bool = True, timeout: float = 1800) -> str:
    r = subprocess.run(
        ["bash", "-c", cmd], capture_output=True, text=True, timeout=timeout, check=False
    )
    if check and r.returncode != 0:
        raise RuntimeError(f"`{cmd}` exited {r.returncode}:\n{r.stdout}\n{r.stderr}")
    return r.stdout


def guide_blocks(path: Path) -> dict[str, str]:
    """The guide's ```sh blocks preceded by ``<!-- arm64-vm: NAME -->``, by NAME."""
    text = path.read_text()
    blocks = {}
    for m in re.finditer(r"<!-- arm64-vm: ([\w-]+) -->\s*```sh\n(.*?)```", text, re.S):
        blocks[m.group(1)] = m.group(2)
    return blocks


def run_step(blocks: dict[str, str], name: str, steps: list[dict[str, Any]]) -> None:
    """Run one of the guide's blocks, as written, can0 read as vcan0; fail on any error."""
    script = re.sub(r"\bcan0\b", "vcan0", blocks[name])
    log(f"guide step {name}:\n{script.rstrip()}")
    t = time.monotonic()
    # each traced command with the wall clock: where a step spends its time (bash takes
    # no PS4 from the environment as root)
    timed = "PS4='+ [${EPOCHREALTIME}] '\n" + script
    r = subprocess.run(
        ["bash", "-euxo", "pipefail", "-c", timed],
        capture_output=True,
        text=True,
        timeout=3600,
        check=False,
    )
    took = time.monotonic() - t
    steps.append({"name": name, "script": script, "s": took, "rc": r.returncode})
    out = (r.stdout + r.stderr).rstrip()
    log(f"guide step {name}: exit {r.returncode} in {took:.1f} s\n{out[-3000:]}")
    if r.returncode != 0:
        raise RuntimeError(f"guide step {name} failed (exit {r.returncode})")


def show(unit: str) -> dict[str, str]:
    out = sh(f"systemctl show {unit} -p {','.join(PROPS)}")
    return dict(line.split("=", 1) for line in out.splitlines() if "=" in line)


def mono_offset() -> float:
    """realtime - monotonic, to put systemd's monotonic timestamps on candump's clock."""
    return time.time() - time.monotonic()


class Candump:
    """``candump -L vcan0`` into a file, line-buffered so that this script can follow it."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.f = path.open("wb")
        self.proc = subprocess.Popen(
            ["stdbuf", "-oL", "candump", "-L", "vcan0"], stdout=self.f, stderr=subprocess.PIPE
        )
        self.pos = 0
        self.status: dict[int, tuple[float, float]] = {}  # unit -> (time, speed m/s)
        self.ids: set[int] = set()

    def poll(self) -> None:
        with self.path.open("rb") as f:
            f.seek(self.pos)
            data = f.read()
        end = data.rfind(b"\n") + 1
        self.pos += end
        for line in data[:end].decode(errors="replace").splitlines():
            m = re.match(r"\((\d+\.\d+)\) \S+ ([0-9A-F]{3})#([0-9A-F]*)", line)
            if not m:
                continue
            can_id = int(m.group(2), 16)
            self.ids.add(can_id)
            if can_id in DRIVE_STATUS and len(m.group(3)) >= 4:
                # DriveStatus.Speed: bits 0-15, little-endian, signed, 0.001 m/s
                raw = int.from_bytes(bytes.fromhex(m.group(3))[:2], "little", signed=True)
                self.status[DRIVE_STATUS.index(can_id)] = (float(m.group(1)), raw * 0.001)

    def seen(self, can_id: int) -> bool:
        self.poll()
        return can_id in self.ids

    def moving_since(self, t: float, speed: float = 0.3) -> bool:
        self.poll()
        return len(self.status) == 4 and all(
            ts > t and abs(v) > speed for ts, v in self.status.values()
        )

    def close(self) -> None:
        time.sleep(1.0)
        self.proc.send_signal(signal.SIGINT)
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self.f.close()


def wait_for(what: str, cond: Any, timeout: float = WAIT_S, every: float = 0.2) -> float:
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        if cond():
            log(f"{what}: yes")
            return time.time()
        time.sleep(every)
    raise RuntimeError(f"timed out after {timeout:g} s waiting for: {what}")


def restarted(unit: str, old_pid: str) -> Any:
    def cond() -> bool:
        p = show(unit)
        return p["MainPID"] not in ("0", old_pid) and p["SubState"] == "running"

    return cond


def process_facts(pid: int) -> dict[str, Any]:
    status = Path(f"/proc/{pid}/status").read_text()
    fields = dict(re.findall(r"^(\w+):\s+(.*)$", status, re.M))
    policy = os.sched_getscheduler(pid)
    # the drop-in's CPUSchedulingResetOnFork=yes: the policy carries SCHED_RESET_ON_FORK
    reset_on_fork = bool(policy & os.SCHED_RESET_ON_FORK)
    policy &= ~os.SCHED_RESET_ON_FORK
    names = {os.SCHED_OTHER: "SCHED_OTHER", os.SCHED_FIFO: "SCHED_FIFO", os.SCHED_RR: "SCHED_RR"}
    return {
        "policy": names.get(policy, str(policy)),
        "reset_on_fork": reset_on_fork,
        "priority": os.sched_getparam(pid).sched_priority,
        "affinity": sorted(os.sched_getaffinity(pid)),
        "rss_kb": int(fields["VmRSS"].split()[0]),
        "locked_kb": int(fields["VmLck"].split()[0]),
        "uid": int(fields["Uid"].split()[0]),
        "cap_eff": fields["CapEff"],
        "seccomp": int(fields.get("Seccomp", "-1")),
        "chrt": sh(f"chrt -p {pid}", check=False).strip(),
    }


def journal(units: list[str], since: float) -> list[dict[str, Any]]:
    args = " ".join(f"-u {u}" for u in units)
    # -u also matches systemd's own messages about the unit (watchdog, restarts)
    out = sh(f"journalctl {args} -o json --no-pager --since @{since:.0f}")
    entries = []
    for line in out.splitlines():
        e = json.loads(line)
        msg = e.get("MESSAGE")
        if isinstance(msg, list):  # non-UTF-8 messages come as byte lists
            msg = bytes(msg).decode(errors="replace")
        entries.append(
            {
                "t": int(e["__REALTIME_TIMESTAMP"]) / 1e6,
                # systemd's own messages about a unit carry UNIT=; the unit's, _SYSTEMD_UNIT=
                "unit": e.get("UNIT") or e.get("_SYSTEMD_UNIT", ""),
                "pid": e.get("_PID"),
                "msg": msg,
            }
        )
    return entries


def systemd_checks(blocks: dict[str, str], dump: Candump, res: dict[str, Any]) -> None:
    """SIGKILL, SIGSTOP (watchdog), the real-time drop-in, systemctl stop."""
    # Restart=always after SIGKILL; the drives stop meanwhile (the robot's drive watchdog)
    wait_for("drives moving", lambda: dump.moving_since(time.time() - 2))
    pid = show(CONTROLLER)["MainPID"]
    t_kill = time.time()
    os.kill(int(pid), signal.SIGKILL)
    log(f"SIGKILL to controller pid {pid}")
    wait_for("controller restarted after SIGKILL", restarted(CONTROLLER, pid))
    res["sigkill"] = {"t": t_kill, "pid": int(pid), "after": show(CONTROLLER)}
    wait_for("drives moving again", lambda: dump.moving_since(time.time() - 2))

    # the watchdog: a stopped (SIGSTOP) process sends no WATCHDOG=1; systemd aborts and
    # restarts it after WatchdogSec=
    pid = show(CONTROLLER)["MainPID"]
    t_stop = time.time()
    os.kill(int(pid), signal.SIGSTOP)
    log(f"SIGSTOP to controller pid {pid}")
    wait_for("controller restarted after SIGSTOP", restarted(CONTROLLER, pid))
    res["sigstop"] = {"t": t_stop, "pid": int(pid), "after": show(CONTROLLER)}
    wait_for("drives moving again", lambda: dump.moving_since(time.time() - 2))

    # the real-time drop-in, as the guide installs it
    run_step(blocks, "realtime", res["steps"])
    wait_for(
        "controller running with the drop-in", lambda: show(CONTROLLER)["SubState"] == "running"
    )
    wait_for("drives moving under SCHED_FIFO", lambda: dump.moving_since(time.time() - 2))
    pid = int(show(CONTROLLER)["MainPID"])
    res["realtime"] = {"pid": pid, "facts": process_facts(pid), "show": show(CONTROLLER)}
    log(f"with the real-time drop-in: {res['realtime']['facts']}")

    # systemctl stop: SIGINT, the loop sends brake commands, then exits
    t_req = time.time()
    sh(f"systemctl stop {CONTROLLER}")
    res["stop"] = {"t": t_req, "pid": pid, "after": show(CONTROLLER)}
    log(f"systemctl stop: {res['stop']['after']}")


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--part", choices=("smoke", "full"), default="full")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--bench-samples", type=int, default=2000)
    p.add_argument("--rt-duration", type=float, default=30.0)
    p.add_argument("--demo-duration", type=float, default=20.0)
    p.add_argument("--ids", required=True, help="DriveStatus FL,FR,RL,RR and heartbeat IDs")
    args = p.parse_args()
    global DRIVE_STATUS, HEARTBEAT_CONTROLLER
    *drives, HEARTBEAT_CONTROLLER = (int(x, 0) for x in args.ids.split(","))
    DRIVE_STATUS = tuple(drives)
    res: dict[str, Any] = {"part": args.part, "steps": [], "ok": False}
    out_dir = args.out.parent
    dump: Candump | None = None
    try:
        u = os.uname()
        res["uname"] = {"machine": u.machine, "release": u.release, "version": u.version}
        res["cpus"] = os.cpu_count()
        res["pid1"] = Path("/proc/1/comm").read_text().strip()
        res["boot"] = sh("systemd-analyze time", check=False).strip()
        res["is_system_running"] = sh("systemctl is-system-running", check=False).strip()
        log(f"board: {res['uname']['machine']} {res['uname']['release']}, PID 1 {res['pid1']}")
        blocks = guide_blocks(Path("docs/deploy.md"))
        for name in ("offline-pip", "install", "can-up", "config", "bench-config", "units"):
            run_step(blocks, name, res["steps"])
        save(args.out, res)
        if args.part == "full":
            # on the idle vcan0, before the bench rig's units use it
            res["demo_20hz"] = demo_pair(args.demo_duration)
            save(args.out, res)
        dump = Candump(out_dir / "candump.log")
        res["t_start"] = time.time()
        res["mono_offset"] = mono_offset()
        run_step(blocks, "bench-rig", res["steps"])  # systemctl enable --now robot + controller
        res["ready"] = {"controller": show(CONTROLLER), "robot": show(ROBOT)}
        pid = int(res["ready"]["controller"]["MainPID"])
        res["ready"]["facts"] = process_facts(pid)
        log(f"controller up: {res['ready']['controller']}")
        wait_for("drives moving", lambda: dump.moving_since(res["t_start"]))
        # (the current process: on a loaded host the emulated board can be slow enough for
        # systemd's watchdog to restart the controller meanwhile; NRestarts tells)
        now = show(CONTROLLER)
        res["ready"]["facts_tracking"] = process_facts(int(now["MainPID"]))
        res["ready"]["restarts_before_tracking"] = int(now["NRestarts"])
        save(args.out, res)
        if args.part == "full":
            # systemd's exposure figure on the board, for the unit as installed and running
            res["security"] = sh(f"systemd-analyze security --no-pager {CONTROLLER}", check=False)
            systemd_checks(blocks, dump, res)
            save(args.out, res)
        res["mono_offset_end"] = mono_offset()
        sh(f"systemctl stop {ROBOT} {CONTROLLER}")
        dump.close()
        dump = None
        res["journal"] = journal([CONTROLLER, ROBOT], res["t_start"] - 5)
        if args.part == "full":
            res["bench"] = bench(args.bench_samples)
            save(args.out, res)
            res["rt_run"] = rt_run(args.rt_duration)
        res["ok"] = True
        return 0
    except Exception as exc:  # recorded for the host, which reports it
        res["error"] = f"{type(exc).__name__}: {exc}"
        log(f"FAILED: {res['error']}")
        with_journal = sh("journalctl -b --no-pager -n 200", check=False)
        res["journal_tail"] = with_journal
        return 1
    finally:
        if dump is not None:
            dump.close()
        save(args.out, res)


def save(path: Path, res: dict[str, Any]) -> None:
    """Write the results so far (a run stopped part-way still leaves what it measured)."""
    res["log"] = LOG
    path.write_text(json.dumps(res, indent=1, default=str))


def bench(samples: int) -> dict[str, Any]:
    """``hilbridge bench`` in the production venv: ratios measured on this board."""
    log(f"hilbridge bench --json --samples {samples}")
    out = sh(
        f"{HILBRIDGE} bench --json --samples {samples} --warmup {samples // 10} --startup-runs 3",
        timeout=7200,
    )
    return json.loads(out)


def rt_run(duration: float) -> dict[str, Any]:
    """A 20 Hz real-time run of both nodes as processes on vcan0 (as in tests/vcan)."""
    sets = "--set controller.rate_hz=20"
    bus = "-i socketcan -c vcan0"
    log(f"real-time run at 20 Hz, {duration:g} s")
    ctl = subprocess.Popen(
        [*f"{HILBRIDGE} controller --realtime --json {sets} {bus}".split()],
        stdout=subprocess.PIPE,
        text=True,
    )
    # the controller listens (heartbeats in INIT) before the sensor's first frame
    dump = Candump(Path("/tmp/rt-candump.log"))
    try:
        wait_for("controller heartbeat", lambda: dump.seen(HEARTBEAT_CONTROLLER))
    finally:
        dump.close()
    robot = sh(
        f"{HILBRIDGE} robot --realtime --duration {duration:g} --json {sets} {bus}", timeout=1800
    )
    ctl.send_signal(signal.SIGTERM)
    c_out, _ = ctl.communicate(timeout=120)
    return {"controller": json.loads(c_out), "robot": json.loads(robot)}


def demo_pair(duration: float) -> dict[str, Any]:
    """``hilbridge demo`` at 20 Hz on vcan0 in real time, then the same case in lockstep.

    Each run's JSON, with the process's wall time and peak RSS (``wait4``). A failure is
    recorded, not raised: the rest of the board's figures stand without it.
    """
    out: dict[str, Any] = {"duration": duration}
    try:
        for mode in ("realtime", "lockstep"):
            cmd = [
                HILBRIDGE,
                "demo",
                f"--{mode}",
                "--json",
                "--no-plot",
                "-q",
                "--duration",
                f"{duration:g}",
                "--set",
                "controller.rate_hz=20",
                "--out",
                f"/tmp/demo-20hz-{mode}",
                *["-i", "socketcan", "-c", "vcan0"],
            ]
            log(" ".join(cmd))
            t = time.monotonic()
            proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
            assert proc.stdout is not None
            text = proc.stdout.read()
            proc.stdout.close()
            _, status, usage = os.wait4(proc.pid, 0)  # this child's own peak RSS
            took = time.monotonic() - t
            proc.returncode = os.waitstatus_to_exitcode(status)
            if proc.returncode != 0:
                raise RuntimeError(f"`{' '.join(cmd)}` exited {proc.returncode}:\n{text}")
            run = json.loads(text)
            run["process_s"] = took
            # what the process spent outside the run itself: start-up, set-up, log, exit
            run["outside_run_s"] = took - float(run["wall_s"])
            run["maxrss_kb"] = usage.ru_maxrss
            out[mode] = run
            log(
                f"demo {mode}: rms_ss {run['rms_ss']:.4g} m, safe stops {run['safe_stops']}, "
                f"process {took:.1f} s (run {run['wall_s']:.1f} s), RSS {usage.ru_maxrss} kB"
            )
        out["rms_ss_ratio"] = out["realtime"]["rms_ss"] / out["lockstep"]["rms_ss"]
        log(f"demo at 20 Hz: rms_ss real time / lockstep = {out['rms_ss_ratio']:.3f}")
    except Exception as exc:  # noqa: BLE001 - recorded for the host, which reports it
        out["error"] = f"{type(exc).__name__}: {exc}"
        log(f"demo at 20 Hz FAILED: {out['error']}")
    return out


if __name__ == "__main__":
    sys.exit(main())
