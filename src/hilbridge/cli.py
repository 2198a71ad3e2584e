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
from typing import Any, NoReturn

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


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """``--help`` of every command: descriptions keep their line breaks (examples), and an
    option with a default value shows it unless its help already says ``default``."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help
        if not text or text is argparse.SUPPRESS or not action.option_strings:
            return text
        if "default" in text.lower() or action.default in (None, False, True, [], ()):
            return text
        if action.default is argparse.SUPPRESS:
            return text
        return f"{text} (default: %(default)s)"


class CommandParser(argparse.ArgumentParser):
    """The parser of one subcommand: plain-text help (:class:`HelpFormatter`), and an
    unknown option is this command's error, with this command's usage.

    argparse lets a subcommand's parser pass unknown arguments up, and the top-level parser
    then reports them with the top-level usage ("usage: hilbridge [-h] COMMAND ...").
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", HelpFormatter)
        super().__init__(*args, **kwargs)

    #: argparse errors that are about the command line's shape: they show the usage
    _USAGE_ERRORS = (
        "unrecognized arguments",
        "the following arguments are required",
        "one of the arguments",
        "expected ",
        "not allowed with argument",
    )

    def error(self, message: str) -> NoReturn:
        """``hilbridge CMD: error: ...``, exit 2; the usage first only for a malformed command
        line (unknown option, missing argument), not for a bad value, which is one line like
        every other error (``--duration: must be > 0 s, got -1``)."""
        if message.startswith("argument "):
            message = message.removeprefix("argument ")
        if any(key in message for key in self._USAGE_ERRORS):
            self.print_usage(sys.stderr)
        self.exit(2, f"{self.prog}: error: {message}\n")

    def parse_known_args(  # type: ignore[override]
        self, args: Sequence[str] | None = None, namespace: argparse.Namespace | None = None
    ) -> tuple[argparse.Namespace, list[str]]:
        ns, extras = super().parse_known_args(args, namespace)
        if extras:
            self.error(f"unrecognized arguments: {' '.join(extras)}")
        return ns, extras


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="hilbridge",
        description="Hardware-in-the-loop bridge over CAN for four-wheel-steered robots.",
        formatter_class=HelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"hilbridge {__version__}")
    parser.add_argument("--debug", action="store_true", help=_DEBUG_HELP)
    subparsers = parser.add_subparsers(
        title="commands", dest="command", metavar="COMMAND", parser_class=CommandParser
    )
    for name in COMMANDS:
        importlib.import_module(f"hilbridge.commands.{name}").add_subparser(subparsers)
    for sub in subparsers.choices.values():
        # after the command's options; its own dest, or the subparser's default would hide
        # a --debug given before the command
        sub.add_argument("--debug", action="store_true", dest="debug_command", help=_DEBUG_HELP)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``hilbridge ARGV``; returns the exit code (see :mod:`hilbridge.errors`)."""
    try:  # importing the commands' modules takes a moment: Ctrl-C there is no traceback
        parser = build_parser()
    except KeyboardInterrupt:
        print("hilbridge: interrupted", file=sys.stderr)
        return 130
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
        print(f"hilbridge {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    raise SystemExit(main())
