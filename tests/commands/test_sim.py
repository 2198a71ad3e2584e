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


def test_sim_plot_and_paper_figures(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    png = tmp_path / "run.png"
    assert main(["sim", "--duration", "3", "--plot", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    out = tmp_path / "figs"
    assert main(["sim", "--duration", "2", "--paper-figures", str(out)]) == 0
    names = sorted(p.name for p in out.glob("fig*.png"))
    assert len(names) == 10 and names[0].startswith("fig02") and names[-1].startswith("fig11")
    summary = (out / "summary.md").read_text()
    assert summary.count("| smc |") == 3 and "| fast | pid |" in summary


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
