"""The ``hilbridge`` command: one module per subcommand under :mod:`hilbridge.commands`.

Each command module exposes ``add_subparser(subparsers)``, which registers its parser and
sets ``func`` (a callable taking the parsed namespace and returning an exit code).
Command modules import their heavy dependencies inside ``func`` so that, for example,
``hilbridge controller`` never imports matplotlib.

One error policy for every command (:mod:`hilbridge.errors`): a
:class:`~hilbridge.errors.HilbridgeError` becomes one line ``hilbridge CMD: error: ...`` on
stderr and its exit code (2 bad input, 1 a failed check); ``--debug`` also prints its
traceback. Any other exception is a bug and propagates with its traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import traceback
from collections.abc import Sequence

from hilbridge import __version__
from hilbridge.errors import EXIT_BAD_INPUT, HilbridgeError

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

_DEBUG_HELP = "print the traceback of an error, not only its one-line message"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="hilbridge",
        description="Hardware-in-the-loop bridge over CAN for four-wheel-steered robots.",
    )
    parser.add_argument("--version", action="version", version=f"hilbridge {__version__}")
    parser.add_argument("--debug", action="store_true", help=_DEBUG_HELP)
    subparsers = parser.add_subparsers(title="commands", dest="command", metavar="COMMAND")
    for name in COMMANDS:
        importlib.import_module(f"hilbridge.commands.{name}").add_subparser(subparsers)
    for sub in subparsers.choices.values():
        # after the command's options; its own dest, or the subparser's default would hide
        # a --debug given before the command
        sub.add_argument("--debug", action="store_true", dest="debug_command", help=_DEBUG_HELP)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``hilbridge ARGV``; returns the exit code (see :mod:`hilbridge.errors`)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    func = getattr(args, "func", None)
    if func is None:
        parser.print_help()
        return EXIT_BAD_INPUT
    try:
        return int(func(args) or 0)
    except HilbridgeError as exc:
        if args.debug or args.debug_command:
            traceback.print_exc()
        print(f"hilbridge {args.command}: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    raise SystemExit(main())
