"""The errors hilbridge raises for bad input, and the exit codes of the ``hilbridge`` command.

Every error that bad input causes (a parameter, a configuration file, a DBC, a log, a bus
that cannot be opened, an option value) is a :class:`HilbridgeError` whose ``str`` is one
line naming the field, file or bus. The command line prints it as
``hilbridge CMD: error: MESSAGE`` and exits with its :attr:`~HilbridgeError.exit_code`;
``--debug`` adds the traceback. Any other exception is a bug: it is not caught, so its
traceback is printed.

Exit codes of every subcommand:

==  ==========================================================================
0   done; every check passed
1   a check failed (``rerun`` mismatches, a failed scenario, ``bench --check``,
    ``config --check`` of an invalid file, an ``idplan`` overlap, an overloaded
    ``busload``, a log that could not be closed cleanly)
2   bad input or usage (an option, a file, a configuration, a DBC, a bus)
==  ==========================================================================

This module imports nothing, so every layer (``core`` included) can raise these errors.
"""

from __future__ import annotations

__all__ = [
    "EXIT_BAD_INPUT",
    "EXIT_CHECK_FAILED",
    "EXIT_OK",
    "CheckFailedError",
    "CommandError",
    "HilbridgeError",
]

EXIT_OK = 0
EXIT_CHECK_FAILED = 1
EXIT_BAD_INPUT = 2


class HilbridgeError(Exception):
    """Base of the errors bad input causes; ``str(err)`` is the one-line message.

    Subclasses: :class:`hilbridge.core.params.ParameterError`,
    :class:`hilbridge.config.ConfigError`, :class:`hilbridge.codec.CodecError`,
    :class:`hilbridge.logs.LogError`, :class:`hilbridge.rerun.RerunError`,
    :class:`hilbridge.transport.BusError`, :class:`CommandError`, :class:`CheckFailedError`.
    """

    #: exit status of the command line for this error
    exit_code: int = EXIT_BAD_INPUT


class CommandError(HilbridgeError):
    """A command cannot run as asked: a bad option value, or an output path it cannot use."""


class CheckFailedError(HilbridgeError):
    """A check the user asked for failed; the message says which (exit status 1)."""

    exit_code = EXIT_CHECK_FAILED
