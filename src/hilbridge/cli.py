"""The ``hilbridge`` command: one module per subcommand under :mod:`hilbridge.commands`.

Each command module exposes ``add_subparser(subparsers)``, which registers its parser and
sets ``func`` (a callable taking the parsed namespace and returning an exit code).
Command modules import their heavy dependencies inside ``func`` so that, for example,
``hilbridge controller`` never imports matplotlib.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from hilbridge import __version__

#: Subcommands, in the order ``--help`` lists them.
COMMANDS = (
    "demo",
    "sim",
    "controller",
    "robot",
    "busload",
    "idplan",
    "replay",
    "rerun",
    "report",
    "scenarios",
    "faults",
    "bench",
    "sweep",
    "config",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="hilbridge",
        description="Hardware-in-the-loop bridge over CAN for four-wheel-steered robots.",
    )
    parser.add_argument("--version", action="version", version=f"hilbridge {__version__}")
    subparsers = parser.add_subparsers(title="commands", dest="command", metavar="COMMAND")
    for name in COMMANDS:
        try:
            module = importlib.import_module(f"hilbridge.commands.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"hilbridge.commands.{name}":
                continue  # command not built in this checkout
            raise
        module.add_subparser(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    func = getattr(args, "func", None)
    if func is None:
        parser.print_help()
        return 2
    try:
        return int(func(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    raise SystemExit(main())
