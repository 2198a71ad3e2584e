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

from hilbridge.errors import CommandError
from hilbridge.jsonable import jsonable

if TYPE_CHECKING:
    from hilbridge.core.params import SimParams

CONTROLLERS = ("smc", "dfl", "pid")
NOISES = ("none", "slow", "fast")


def add_subparser(subparsers: Any) -> None:
    """Register ``sim`` on the dispatcher's subparsers."""
    p = subparsers.add_parser(
        "sim",
        help="offline closed-loop simulation of the paper (no CAN)",
        description="Sampled-data closed loop: ControllerCore at --rate, RK4 unicycle plant "
        "under zero-order hold, the paper's noise cases. Errors are TRUE position errors "
        "against ground truth over t >= 10 s unless noted.",
    )
    p.add_argument("--controller", choices=CONTROLLERS, default="smc")
    p.add_argument("--noise", choices=NOISES, default="none")
    p.add_argument("--rate", type=float, default=100.0, metavar="HZ", help="controller rate")
    p.add_argument("--duration", type=float, default=30.0, metavar="S")
    p.add_argument("--seed", type=int, default=0, help="seed of the Gaussian noise")
    p.add_argument("--sigma", type=float, default=0.0, metavar="M", help="Gaussian noise (m)")
    p.add_argument("--prefilter", choices=("motion", "cv", "none"), default="motion")
    p.add_argument("--observer-form", choices=("corrected", "literal"), default="corrected")
    p.add_argument("--discretisation", choices=("exact", "euler"), default="exact")
    p.add_argument(
        "--trajectory",
        choices=("paper_circle", "circle", "figure_eight", "straight_turn"),
        default="paper_circle",
    )
    p.add_argument(
        "--twist-from-wheels",
        action="store_true",
        help="feed the plant the least-squares twist of the wheel setpoints",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object of metrics")
    p.add_argument("--plot", metavar="FILE.png", help="write a 2x2 summary figure")
    p.add_argument(
        "--paper-figures",
        metavar="DIR",
        help="run all nine controller x noise cases; write fig02..fig11 PNG and summary.md",
    )
    p.set_defaults(func=run)


def _params(args: argparse.Namespace, controller: str, noise: str) -> SimParams:
    from hilbridge.core.params import (
        ControllerParams,
        NoiseParams,
        ObserverParams,
        PrefilterParams,
        SimParams,
        TrajectorySpec,
    )

    cp = ControllerParams(
        controller=controller,
        rate_hz=args.rate,
        observer=ObserverParams(form=args.observer_form, discretisation=args.discretisation),
        prefilter=PrefilterParams(model=args.prefilter),
        trajectory=TrajectorySpec(kind=args.trajectory),
    )
    return SimParams(
        duration=args.duration,
        twist_from_wheels=args.twist_from_wheels,
        controller=cp,
        noise=NoiseParams(kind=noise, sigma=args.sigma, seed=args.seed),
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
    }
    m.update(summary(res))
    return m


def _mm(v: float) -> str:
    return "n/a" if math.isnan(v) else f"{v * 1000:.1f}"


def _progress(label: str) -> Any:
    def report(frac: float) -> None:
        print(f"\r{label}: {frac * 100:3.0f} %", end="", file=sys.stderr, flush=True)
        if frac >= 1.0:
            print(file=sys.stderr)

    return report


def run(args: argparse.Namespace) -> int:
    """Run the simulation(s); 0 on success (errors: :mod:`hilbridge.errors`)."""
    from hilbridge.core.simulate import simulate

    if args.paper_figures:
        return _paper_figures(args)
    sp = _params(args, args.controller, args.noise)
    res = simulate(sp)
    m = _metrics(args, sp, res)
    if args.json:
        print(json.dumps(jsonable(m), sort_keys=True))
    else:
        print(
            f"{m['controller']} noise={m['noise']} rate={m['rate_hz']:g} Hz "
            f"prefilter={m['prefilter']}: true rms_ss={_mm(m['rms_ss'])} mm "
            f"max_ss={_mm(m['max_ss'])} mm; measured rms_meas_ss="
            f"{_mm(m['rms_meas_ss'])} mm; est_rms_ss={m['est_rms_ss']:.4f} (t >= 10 s)"
        )
    if args.plot:  # after the metrics: a figure that cannot be written loses no result
        from hilbridge.plots.paper import plot_run

        try:
            plot_run(res, args.plot)
        except (OSError, ValueError) as exc:  # no such directory, unknown image format
            raise CommandError(f"--plot {args.plot}: {exc}") from exc
    return 0


def _paper_figures(args: argparse.Namespace) -> int:
    from hilbridge.core.simulate import simulate
    from hilbridge.plots.paper import paper_figures

    out = Path(args.paper_figures)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:  # e.g. the path is a file
        raise CommandError(f"--paper-figures {out}: {exc}") from exc
    results = {}
    rows = []
    for noise in NOISES:
        for ctrl in CONTROLLERS:
            sp = _params(args, ctrl, noise)
            res = simulate(sp, progress=_progress(f"sim {ctrl}/{noise}"))
            results[(ctrl, noise)] = res
            rows.append(_metrics(args, sp, res))
    try:
        files = paper_figures(results, out)
    except OSError as exc:  # e.g. no write permission
        raise CommandError(f"--paper-figures {out}: {exc}") from exc
    lines = [
        "# Reproduction of Section 5: steady-state errors (t >= 10 s)",
        "",
        f"rate {args.rate:g} Hz, duration {args.duration:g} s, prefilter {args.prefilter}, "
        f"observer {args.observer_form}/{args.discretisation}, seed {args.seed}, "
        f"sigma {args.sigma:g} m.",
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
    lines += ["", "Figures: " + ", ".join(p.name for p in files), ""]
    try:
        (out / "summary.md").write_text("\n".join(lines))
    except OSError as exc:
        raise CommandError(f"--paper-figures {out}: {exc}") from exc
    print(f"wrote {len(files)} figures and summary.md to {out}", file=sys.stderr)
    if args.json:
        print(json.dumps([jsonable(m) for m in rows], sort_keys=True))
    return 0
