"""``hilbridge sim`` command: JSON metrics, bad parameters, paper figures."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from hilbridge.cli import main


def test_sim_json_reports_true_and_measured_errors(capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["sim", "--controller", "dfl", "--noise", "fast", "--duration", "12", "--json"])
    assert rc == 0
    m = json.loads(capsys.readouterr().out)
    for key in ("rms_ss", "max_ss", "rms_meas_ss", "est_rms_ss", "seed", "duration"):
        assert key in m
    assert (m["controller"], m["noise"], m["rate_hz"]) == ("dfl", "fast", 100.0)
    assert m["rms_ss"] < m["rms_meas_ss"]  # the sensor's fast noise is not in the true path
    assert m["max_ss"] >= m["rms_ss"] > 0.0


def test_sim_is_deterministic_for_a_seed(capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["sim", "--duration", "11", "--sigma", "0.05", "--seed", "4", "--json"]
    main(argv)
    a = capsys.readouterr().out
    main(argv)
    assert capsys.readouterr().out == a


@pytest.mark.parametrize(
    ("argv", "field"),
    [
        (["--rate", "0"], "controller.rate_hz"),
        (["--sigma", "-1"], "noise.sigma"),
        (["--duration", "-3"], "sim.duration"),
    ],
)
def test_sim_bad_parameter_is_a_clear_error(
    argv: list[str], field: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["sim", *argv]) == 2
    assert field in capsys.readouterr().err


def test_sim_plot(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """--plot writes a PNG (the --paper-figures files: test_progress_and_wrote_lines_...)."""
    png = tmp_path / "run.png"
    assert main(["sim", "--duration", "3", "--plot", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_sim_unwritable_outputs_are_one_line_errors(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A bad --plot / --paper-figures path: exit 2 with the path named, the metrics kept."""
    bad = tmp_path / "no" / "such" / "dir" / "run.png"
    assert main(["sim", "--duration", "1", "--json", "--plot", str(bad)]) == 2
    cap = capsys.readouterr()
    assert json.loads(cap.out)["duration"] == 1.0  # the result was printed first
    assert cap.err.startswith("hilbridge sim: error: --plot ") and str(bad) in cap.err
    assert "Traceback" not in cap.err
    assert main(["sim", "--duration", "1", "--plot", str(tmp_path / "run.xyz")]) == 2
    assert "xyz" in capsys.readouterr().err
    a_file = tmp_path / "file.txt"
    a_file.write_text("x")
    assert main(["sim", "--duration", "1", "--paper-figures", str(a_file)]) == 2
    assert capsys.readouterr().err.startswith("hilbridge sim: error: --paper-figures ")


def test_sim_takes_config_and_set_and_its_flags_override_them(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Issue 13: sim took neither --config nor --set; one TOML file sets every parameter."""
    cfg = tmp_path / "c.toml"
    cfg.write_text('[controller]\ncontroller = "pid"\nrate_hz = 50.0\n[noise]\nkind = "slow"\n')
    assert main(["sim", "--config", str(cfg), "--duration", "2", "--json"]) == 0
    m = json.loads(capsys.readouterr().out)
    assert (m["controller"], m["rate_hz"], m["noise"]) == ("pid", 50.0, "slow")
    argv = ["sim", "--config", str(cfg), "--set", "controller.trajectory.kind=figure_eight"]
    assert main([*argv, "--controller", "dfl", "--duration", "2", "--json"]) == 0
    m = json.loads(capsys.readouterr().out)
    assert (m["controller"], m["rate_hz"], m["trajectory"]) == ("dfl", 50.0, "figure_eight")
    assert main(["sim", "--set", "controller.no_such=1", "--duration", "1"]) == 2
    assert "controller.no_such" in capsys.readouterr().err


def test_sim_says_why_the_steady_state_figures_are_missing(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert main(["sim", "--duration", "5"]) == 0
    out = capsys.readouterr().out
    assert "nan" not in out and "n/a" not in out
    assert "not measured: the run ended at t = 5 s, the steady-state window starts at 10 s" in out


def test_sim_refuses_an_unknown_plot_format_before_running(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    def must_not_run(*args: object, **kwargs: object) -> None:
        raise AssertionError("the simulation ran")

    monkeypatch.setattr("hilbridge.core.simulate.simulate", must_not_run)
    assert main(["sim", "--plot", "p.xyz"]) == 2
    cap = capsys.readouterr()
    assert cap.out == "" and "unknown image format 'xyz'" in cap.err and "png" in cap.err


@pytest.mark.slow
@pytest.mark.parametrize(("tty", "quiet"), [(False, False), (True, True), (True, False)])
def test_progress_and_wrote_lines_only_on_a_terminal(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    tty: bool,
    quiet: bool,
) -> None:
    """Issue 13: progress and "wrote N figures" went to a pipe too."""
    import sys

    monkeypatch.setattr(sys.stderr, "isatty", lambda: tty)
    out = tmp_path / "f"
    argv = ["sim", "--paper-figures", str(out), "--duration", "0.2"]
    assert main([*argv, "-q"] if quiet else argv) == 0
    err = capsys.readouterr().err
    # the figures and summary.md are written however the progress is shown (these runs
    # check them: 10 figures take most of a run's time)
    names = sorted(p.name for p in out.glob("fig*.png"))
    assert len(names) == 10 and names[0].startswith("fig02") and names[-1].startswith("fig11")
    summary = (out / "summary.md").read_text()
    assert summary.count("| smc |") == 3 and "| fast | pid |" in summary
    shown = tty and not quiet
    assert ("wrote 10 figures and summary.md" in err) is shown
    assert ("sim smc/none: " in err) is shown
    if not shown:
        assert err == ""
