"""``hilbridge sweep``: bad input stops before any run; a run, a resume, CSV, the report."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest
from sweep_fixtures import canonical, free_port, tiny_spec

from hilbridge.cli import main
from hilbridge.sweep.spec import load_spec
from hilbridge.sweep.store import ResultStore, read_rows


def _one_error_line(capsys: pytest.CaptureFixture[str]) -> str:
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 1, err
    assert err[0].startswith("hilbridge sweep: error: ")
    return err[0]


@pytest.mark.parametrize(
    ("grid", "needle"),
    [
        (
            '"controller.observer.l_oo" = [1.0]',
            "controller.observer.l_oo: unknown key; did you mean l_o?",
        ),
        ('"drive.tau_speed" = [0.1, -0.5]', "drive.tau_speed: must be finite and >= 0, got -0.5"),
        ('"drive.tau_speed" = []', "grid.drive.tau_speed: empty list"),
        ("", "grid: empty grid"),
    ],
)
def test_bad_spec_is_one_error_and_nothing_runs(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], grid: str, needle: str
) -> None:
    out = tmp_path / "r.parquet"
    spec = tmp_path / "s.toml"
    spec.write_text(f'[sweep]\nseeds = 3\noutput = "{out}"\n[grid]\n{grid}\n')
    assert main(["sweep", str(spec)]) == 2
    line = _one_error_line(capsys)
    assert needle in line and str(spec) in line
    assert not out.exists() and not ResultStore(out).journal.exists()


def test_unreachable_scheduler_is_one_error_before_any_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    spec = tiny_spec(tmp_path)
    addr = f"tcp://127.0.0.1:{free_port()}"  # nothing listens there
    t0 = time.monotonic()
    rc = main(["sweep", str(spec), "--scheduler", addr, "--connect-timeout", "1"])
    assert rc == 2
    line = _one_error_line_after_info(capsys)
    assert f"--scheduler {addr}: cannot connect within 1 s" in line
    assert time.monotonic() - t0 < 30
    out = load_spec(spec).output
    assert not out.exists() and not ResultStore(out).journal.exists()


def _one_error_line_after_info(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.splitlines()
    errors = [ln for ln in err if ln.startswith("hilbridge sweep: error: ")]
    assert len(errors) == 1, err
    assert not any(ln.startswith("hilbridge sweep: running") for ln in err)
    return errors[0]


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (
            ["--scheduler", "not an address"],
            "--scheduler: expected an address like tcp://HOST:8786",
        ),
        (["--workers", "0"], "--workers: expected 1..1024, got 0"),
        (["--out", "r.txt"], "--out: must end in .parquet or .csv"),
    ],
)
def test_bad_options(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str], needle: str
) -> None:
    spec = tiny_spec(tmp_path)
    assert main(["sweep", str(spec), *argv]) == 2
    assert needle in _one_error_line(capsys)


@pytest.mark.parametrize("value", ["0", "-1", "nan"])
def test_bad_connect_timeout_is_refused_by_its_parser(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], value: str
) -> None:
    """A number option is checked by its parser (issue 13: one rule for every command)."""
    with pytest.raises(SystemExit) as exc:
        main(["sweep", str(tiny_spec(tmp_path)), "--connect-timeout", value])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert (
        err.startswith("hilbridge sweep: error: --connect-timeout: must be")
        and err.count("\n") == 1
    )


def test_missing_spec(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["sweep", str(tmp_path / "none.toml")]) == 2
    assert "none.toml: no such file" in _one_error_line(capsys)


def test_dry_run_counts_and_runs_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    spec = tiny_spec(tmp_path)
    assert main(["sweep", str(spec), "--dry-run"]) == 0
    cap = capsys.readouterr()
    assert "4 runs (sim, 4 s each), 0 already in" in cap.err and "4 to run" in cap.err
    assert len(cap.out.splitlines()) == 4
    assert not load_spec(spec).output.exists()


def test_config_and_set_change_the_base_configuration(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Like every command that runs the controller (issue 13): --config / --set."""
    spec = tiny_spec(tmp_path)
    assert main(["sweep", str(spec), "--dry-run"]) == 0
    plain = capsys.readouterr().out.splitlines()
    assert main(["sweep", str(spec), "--dry-run", "--set", "controller.smc.k1=2.5"]) == 0
    changed = capsys.readouterr().out.splitlines()
    assert len(changed) == len(plain) == 4 and not set(changed) & set(plain)  # other rows
    assert main(["sweep", str(spec), "--dry-run", "--set", "controller.no_such=1"]) == 2
    assert "controller.no_such" in _one_error_line(capsys)


@pytest.mark.slow
def test_local_run_resume_csv_and_report(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    spec = tiny_spec(tmp_path)
    out = tmp_path / "r.csv"
    report = tmp_path / "report"
    argv = ["sweep", str(spec), "--workers", "1", "--out", str(out), "--no-progress"]
    assert main([*argv, "--report", str(report)]) == 0
    err = capsys.readouterr().err
    assert "running on a local cluster (1 workers)" in err and "wrote 4 rows" in err
    rows = read_rows(out)
    assert len(rows) == 4 and all(r["error"] == "" for r in rows)
    assert {r["controller.controller"] for r in rows} == {"smc", "dfl"}
    assert all(0 < r["rms_ss"] < 1.0 and r["ticks"] == 401 for r in rows)
    summary = (report / "summary.md").read_text()
    assert "model_error.wheel_radius_error" in summary and "| smc |" in summary
    assert "SMC - DFL" in summary
    assert sorted(p.suffix for p in report.iterdir()) == [".md", ".png"]
    # the same spec again: nothing to run, no cluster started, the rows unchanged
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert "4 already in" in err and "0 to run" in err and "running on" not in err
    assert canonical(read_rows(out)) == canonical(rows)


@pytest.mark.slow
def test_an_interrupted_sweep_keeps_its_rows_and_resumes(tmp_path: Path) -> None:
    spec = tmp_path / "s.toml"
    out = tmp_path / "s.parquet"
    spec.write_text(
        f'[sweep]\nduration = 6.0\nt_ss = 2.0\nseeds = 24\noutput = "{out}"\n'
        '[set]\n"noise.sigma" = 0.01\n'
    )
    journal = ResultStore(out).journal
    cmd = [sys.executable, "-m", "hilbridge", "sweep", str(spec), "--workers", "1", "--no-progress"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if journal.exists() and len(journal.read_text().splitlines()) >= 3:
                break
            time.sleep(0.05)
        proc.terminate()  # SIGTERM: as a systemd stop or a kill would end it
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    kept = ResultStore(out).done_ids()
    assert 3 <= len(kept) < 24, err
    assert "finished rows kept in" in err
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    assert f"{len(kept)} already in" in run.stderr and f"{24 - len(kept)} to run" in run.stderr
    rows = read_rows(out)
    assert len(rows) == 24 and kept <= {r["row_id"] for r in rows}


@pytest.mark.slow
def test_the_controller_never_imports_dask_or_pyarrow() -> None:
    # the sweep modules add no dask / pyarrow import to the controller's (pandas, which
    # the dev extra's asammdf brings in, may load pyarrow on its own: not on a board)
    heavy = "('dask', 'distributed', 'pyarrow')"
    code = (
        "import sys; from hilbridge.cli import build_parser; build_parser();"
        "import hilbridge.nodes.controller, hilbridge.commands.controller;"
        "before = set(sys.modules);"
        "import hilbridge.commands.sweep, hilbridge.sweep.spec, hilbridge.sweep.run;"
        "import hilbridge.sweep.execute, hilbridge.sweep.store, hilbridge.sweep.report;"
        f"print(sorted(m for m in set(sys.modules) - before if m.split('.')[0] in {heavy}),"
        "sorted(m for m in sys.modules if m.split('.')[0] in ('dask', 'distributed')))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[] []"
