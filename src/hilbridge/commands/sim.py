"""``hilbridge sim``: offline sampled-data closed-loop simulation of Section 5 (no CAN).

Examples::

    hilbridge sim --controller smc --noise fast --json
    hilbridge sim --controller pid --noise slow --plot pid_slow.png
    hilbridge sim --paper-figures out/figures      # Figures 2-11 analogues + summary.md
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from hilbridge.commands.common import (
    CONTROLLERS,
    NOISES,
    TRAJECTORIES,
    add_quiet_argument,
    note,
    number,
    plain_text,
    progress_wanted,
    steady_state_text,
)
from hilbridge.errors import CommandError
from hilbridge.jsonable import jsonable

if TYPE_CHECKING:
    from hilbridge.config import Config
    from hilbridge.core.params import SimParams


def add_subparser(subparsers: Any) -> None:
    """Register ``sim`` on the dispatcher's subparsers."""
    from hilbridge.config import add_config_arguments

    p = subparsers.add_parser(
        "sim",
        help="offline closed-loop simulation of the paper (no CAN)",
        description=plain_text(__doc__)
        + "\n\nSampled-data closed loop: the controller at --rate, RK4 unicycle plant under "
        "zero-order hold, the paper's noise cases. Errors are TRUE position errors against "
        "ground truth over t >= 10 s unless noted. Every option below overrides the same "
        "setting of --config / --set (one TOML file sets every parameter).",
    )
    p.add_argument(
        "--controller",
        choices=CONTROLLERS,
        default=None,
        help="control law (default smc, or controller.controller of --config)",
    )
    p.add_argument(
        "--noise",
        choices=NOISES,
        default=None,
        help="the paper's measurement noise case (default none, or noise.kind)",
    )
    p.add_argument(
        "--rate",
        type=number(),  # finite; the range is controller.rate_hz's, named in its error
        default=None,
        metavar="HZ",
        help="controller (= sensor) rate (default 100, or controller.rate_hz)",
    )
    p.add_argument(
        "--duration",
        type=number(),  # finite; > 0 is sim.duration's check
        default=30.0,
        metavar="S",
        help="simulated time (s)",
    )
    p.add_argument(
        "--seed",
        type=int,
        default=None,
        help="seed of the Gaussian noise (default 0, or noise.seed)",
    )
    p.add_argument(
        "--sigma",
        type=number(),  # finite; >= 0 is noise.sigma's check
        default=None,
        metavar="M",
        help="standard deviation of extra Gaussian noise (m; default 0, or noise.sigma)",
    )
    p.add_argument(
        "--prefilter",
        choices=("motion", "cv", "none"),
        default=None,
        help="Kalman prefilter model of the positions (default motion, or "
        "controller.prefilter.model)",
    )
    p.add_argument(
        "--observer-form",
        choices=("corrected", "literal"),
        default=None,
        help="observer equations: corrected or as printed in the paper "
        "(default corrected, or controller.observer.form)",
    )
    p.add_argument(
        "--discretisation",
        choices=("exact", "euler"),
        default=None,
        help="discretisation of the observer (default exact, or "
        "controller.observer.discretisation)",
    )
    p.add_argument(
        "--trajectory",
        choices=TRAJECTORIES,
        default=None,
        help="reference path (default paper_circle, or controller.trajectory.kind)",
    )
    p.add_argument(
        "--twist-from-wheels",
        action="store_true",
        help="feed the plant the least-squares twist of the wheel setpoints",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object of metrics")
    p.add_argument(
        "--plot",
        metavar="FILE.png",
        help="write a 2x2 summary figure (format by suffix: .png, .svg, .pdf, ...)",
    )
    p.add_argument(
        "--paper-figures",
        metavar="DIR",
        help="run all nine controller x noise cases; write fig02..fig11 PNG and summary.md",
    )
    add_quiet_argument(p)
    add_config_arguments(p)
    p.set_defaults(func=run)


_FLAGS = (
    ("controller", "controller.controller"),
    ("noise", "noise.kind"),
    ("rate", "controller.rate_hz"),
    ("seed", "noise.seed"),
    ("sigma", "noise.sigma"),
    ("prefilter", "controller.prefilter.model"),
    ("observer_form", "controller.observer.form"),
    ("discretisation", "controller.observer.discretisation"),
    ("trajectory", "controller.trajectory.kind"),
)


def _config(args: argparse.Namespace, **cases: str) -> Config:
    """``--config`` + ``--set`` + this command's flags (+ ``cases``: a paper case)."""
    from hilbridge.config import config_from_args

    dotted: dict[str, object] = {
        key: getattr(args, flag) for flag, key in _FLAGS if getattr(args, flag) is not None
    }
    dotted.update(cases)
    return config_from_args(args, **dotted)


def _params(args: argparse.Namespace, config: Config) -> SimParams:
    """The offline simulation of ``config``: the paper's plant, the robot's initial pose."""
    from hilbridge.core.params import SimParams

    r = config.robot
    return SimParams(
        duration=args.duration,
        x0=r.x0,
        y0=r.y0,
        beta0=r.beta0,
        substeps=r.substeps,
        twist_from_wheels=args.twist_from_wheels,
        controller=config.controller,
        noise=config.noise,
        model_error=config.model_error,
    )


def _check_plot_path(path: str) -> None:
    """Refuse a ``--plot`` format matplotlib cannot write, before the simulation runs (a
    directory that cannot be written to is found after it, the metrics printed first)."""
    from matplotlib.backend_bases import FigureCanvasBase

    formats = FigureCanvasBase.get_supported_filetypes()
    suffix = Path(path).suffix.lower().lstrip(".")
    if suffix not in formats:
        raise CommandError(
            f"--plot {path}: unknown image format {suffix or '(no suffix)'!r} "
            f"(use one of: {', '.join(sorted(formats))})"
        )


def _metrics(args: argparse.Namespace, sp: SimParams, res: Any) -> dict[str, Any]:
    from hilbridge.core.metrics import summary

    m: dict[str, Any] = {
        "controller": sp.controller.controller,
        "noise": sp.noise.kind,
        "rate_hz": sp.controller.rate_hz,
        "seed": sp.noise.seed,
        "sigma": sp.noise.sigma,
        "duration": sp.duration,
        "prefilter": sp.controller.prefilter.model,
        "observer_form": sp.controller.observer.form,
        "discretisation": sp.controller.observer.discretisation,
        "trajectory": sp.controller.trajectory.kind,
        "t_ss": sp.t_ss,
    }
    m.update(summary(res))
    return m


def _mm(v: float) -> str:
    return "n/a" if math.isnan(v) else f"{v * 1000:.1f}"


def _progress(args: argparse.Namespace, label: str) -> Any:
    if not progress_wanted(args):
        return None

    def report(frac: float) -> None:
        print(f"\r{label}: {frac * 100:3.0f} %", end="", file=sys.stderr, flush=True)
        if frac >= 1.0:
            print(file=sys.stderr)

    return report


def _text(m: dict[str, Any]) -> str:
    steady = steady_state_text(
        m["duration"],
        m["t_ss"],
        f"true rms_ss={_mm(m['rms_ss'])} mm max_ss={_mm(m['max_ss'])} mm; measured "
        f"rms_meas_ss={_mm(m['rms_meas_ss'])} mm; est_rms_ss={m['est_rms_ss']:.4f} "
        f"(t >= {m['t_ss']:g} s)",
    )
    return (
        f"{m['controller']} noise={m['noise']} rate={m['rate_hz']:g} Hz "
        f"prefilter={m['prefilter']} trajectory={m['trajectory']}: {steady}"
    )


def run(args: argparse.Namespace) -> int:
    """Run the simulation(s); 0 on success (errors: :mod:`hilbridge.errors`)."""
    from hilbridge.core.simulate import simulate

    if args.paper_figures:
        return _paper_figures(args)
    sp = _params(args, _config(args))
    if args.plot:
        _check_plot_path(args.plot)
    res = simulate(sp)
    m = _metrics(args, sp, res)
    if args.json:
        print(json.dumps(jsonable(m), sort_keys=True))
    else:
        print(_text(m))
    if args.plot:  # after the metrics: a figure that cannot be written loses no result
        from hilbridge.plots.paper import plot_run

        try:
            plot_run(res, args.plot)
        except (OSError, ValueError) as exc:  # e.g. no write permission
            raise CommandError(f"--plot {args.plot}: {exc}") from exc
    return 0


def _paper_figures(args: argparse.Namespace) -> int:
    from hilbridge.core.simulate import simulate
    from hilbridge.plots.paper import paper_figures

    out = Path(args.paper_figures)
    if out.exists() and not out.is_dir():
        raise CommandError(f"--paper-figures {out}: is a file, not a directory")
    base = _config(args)  # a bad configuration is refused before the nine runs
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CommandError(f"--paper-figures {out}: {exc}") from exc
    results = {}
    rows = []
    for noise in NOISES:
        for ctrl in CONTROLLERS:
            sp = _params(
                args, _config(args, **{"controller.controller": ctrl, "noise.kind": noise})
            )
            res = simulate(sp, progress=_progress(args, f"sim {ctrl}/{noise}"))
            results[(ctrl, noise)] = res
            rows.append(_metrics(args, sp, res))
    try:
        files = paper_figures(results, out)
    except OSError as exc:  # e.g. no write permission
        raise CommandError(f"--paper-figures {out}: {exc}") from exc
    cp = base.controller
    lines = [
        f"# Reproduction of Section 5: steady-state errors (t >= {rows[0]['t_ss']:g} s)",
        "",
        f"rate {cp.rate_hz:g} Hz, duration {args.duration:g} s, prefilter "
        f"{cp.prefilter.model}, observer {cp.observer.form}/{cp.observer.discretisation}, "
        f"trajectory {cp.trajectory.kind}, seed {base.noise.seed}, sigma {base.noise.sigma:g} m.",
        "True = against ground truth; measured = what the controller sees.",
        "",
        "| noise | controller | true rms (mm) | true max (mm) | measured rms (mm) "
        "| est. rms (sin/cos) |",
        "|---|---|---:|---:|---:|---:|",
    ]
    for m in rows:
        lines.append(
            f"| {m['noise']} | {m['controller']} | {_mm(m['rms_ss'])} | "
            f"{_mm(m['max_ss'])} | {_mm(m['rms_meas_ss'])} | "
            f"{m['est_rms_ss']:.4f} |"
        )
    if args.duration < rows[0]["t_ss"]:
        lines += ["", steady_state_text(args.duration, rows[0]["t_ss"], "")]
    lines += ["", "Figures: " + ", ".join(p.name for p in files), ""]
    try:
        (out / "summary.md").write_text("\n".join(lines))
    except OSError as exc:
        raise CommandError(f"--paper-figures {out}: {exc}") from exc
    note(args, f"wrote {len(files)} figures and summary.md to {out}")
    if args.json:
        print(json.dumps([jsonable(m) for m in rows], sort_keys=True))
    return 0
