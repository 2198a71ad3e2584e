"""Every subcommand's parser, walked from ``hilbridge.cli.build_parser`` (issue 13).

The rules hold for every subcommand that exists, including ones added later: a command
missing from :data:`KINDS` fails here until its author says what it does.

* ``--help`` is plain text (no reST: ````x````, ``:class:`x```, ``Examples::``), and the
  command has a one-line help in the command list and a description;
* every option and positional argument has a help line; an option with a default value
  shows it (``default`` in its help, or the value itself);
* an unknown option prints that subcommand's usage and ``hilbridge CMD: error: ...``
  (exit 2), not the top level's;
* a command that runs the controller takes ``--config FILE`` and ``--set KEY=VALUE``;
* a command that opens a bus or works at a bit rate takes python-can's bus options
  ``-i/--interface``, ``-c/--channel``, ``-b/--bitrate`` (``can.cli.add_bus_arguments``);
  one between two buses takes them for each, prefixed (``--a-channel``, ``--b-channel``).
"""

from __future__ import annotations

import argparse
import re
from collections.abc import Iterator

import pytest

from hilbridge.cli import build_parser, main

#: What each subcommand does, which decides the options it must take:
#: "controller": runs the controller (--config, --set); "config": reads the configuration
#: (--config, --set); "bus": opens a bus or works at a bit rate (-i/-c/-b); "bus-pair": two
#: buses (--a-*/--b-* bus options).
KINDS: dict[str, set[str]] = {
    "demo": {"controller", "bus"},
    "sim": {"controller"},
    "controller": {"controller", "bus"},
    "robot": {"config", "bus"},
    "busload": {"bus"},
    "idplan": {"config", "bus"},
    "replay": {"bus"},
    "rerun": {"controller"},
    "report": set(),
    "scenarios": {"controller"},
    "faults": {"bus-pair"},
    "bench": {"controller"},
    "sweep": {"controller"},
    "config": set(),
}

_MARKUP = re.compile(r"``|:(class|func|meth|mod|data|attr|exc|ref|doc):`|::\s*$", re.M)


def _walk(
    parser: argparse.ArgumentParser, path: tuple[str, ...] = ()
) -> Iterator[tuple[tuple[str, ...], argparse.ArgumentParser, str | None]]:
    """``(command path, parser, its help in the parent's list)`` for every subcommand."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            helps = {a.dest: a.help for a in action._choices_actions}
            for name, sub in action.choices.items():
                yield (*path, name), sub, helps.get(name)
                yield from _walk(sub, (*path, name))


COMMANDS = {" ".join(p): (sub, h) for p, sub, h in _walk(build_parser())}


def _options(parser: argparse.ArgumentParser) -> set[str]:
    return {s for a in parser._actions for s in a.option_strings}


def _required_arguments(parser: argparse.ArgumentParser) -> list[str]:
    """Arguments that satisfy ``parser``'s required ones (dummy values), so that only the
    unknown option is wrong."""
    argv: list[str] = []
    for group in parser._mutually_exclusive_groups:
        if group.required:
            first = group._group_actions[0]
            argv += [first.option_strings[0]] + (["x"] if first.nargs != 0 else [])
    for action in parser._actions:
        if not action.option_strings and action.required and action.nargs in (None, 1):
            argv.append("x")
    return argv


def test_every_command_is_classified() -> None:
    unknown = sorted(set(COMMANDS) - set(KINDS))
    assert not unknown, (
        f"new subcommand(s) {unknown}: add them to KINDS in {__file__} (does it run the "
        "controller? open a bus or use a bit rate?) and give them the options that requires"
    )
    assert not sorted(set(KINDS) - set(COMMANDS)), "KINDS names a command that is gone"


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_help_is_plain_text_with_a_help_line_for_everything(name: str) -> None:
    parser, listed = COMMANDS[name]
    assert listed and listed.strip(), f"{name}: no one-line help in `hilbridge --help`"
    assert parser.description, f"{name}: no description"
    text = parser.format_help()
    assert not _MARKUP.search(text), f"{name} --help has reST markup: {_MARKUP.search(text)}"
    formatter = parser._get_formatter()
    for action in parser._actions:
        if isinstance(action, argparse._HelpAction | argparse._SubParsersAction):
            continue
        label = "/".join(action.option_strings) or action.dest
        assert action.help and action.help is not argparse.SUPPRESS, f"{name} {label}: no help"
        shown = formatter._expand_help(action)  # as --help prints it (the formatter's additions)
        default = action.default
        if default in (None, False, True, [], argparse.SUPPRESS) or not action.option_strings:
            continue
        assert "default" in shown or str(default) in shown, (
            f"{name} {label}: the default {default!r} is not shown in {shown!r}"
        )


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_an_unknown_option_shows_the_commands_usage(
    name: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exc:
        main([*name.split(), *_required_arguments(COMMANDS[name][0]), "--no-such-option"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith(f"usage: hilbridge {name} "), err
    assert f"hilbridge {name}: error: unrecognized arguments: --no-such-option" in err, err


@pytest.mark.parametrize(
    "name", sorted(n for n, kinds in KINDS.items() if kinds & {"controller", "config"})
)
def test_controller_and_config_commands_take_config_and_set(name: str) -> None:
    options = _options(COMMANDS[name][0])
    assert {"--config", "--set"} <= options, f"{name}: no --config FILE / --set KEY=VALUE"


@pytest.mark.parametrize("name", sorted(n for n, kinds in KINDS.items() if "bus" in kinds))
def test_bus_commands_take_python_cans_bus_options(name: str) -> None:
    options = _options(COMMANDS[name][0])
    wanted = {"-i", "--interface", "-c", "--channel", "-b", "--bitrate"}
    assert wanted <= options, f"{name}: missing {sorted(wanted - options)}"


@pytest.mark.parametrize("name", sorted(n for n, kinds in KINDS.items() if "bus-pair" in kinds))
def test_two_bus_commands_take_them_per_bus(name: str) -> None:
    options = _options(COMMANDS[name][0])
    for side in ("a", "b"):
        wanted = {f"--{side}-interface", f"--{side}-channel", f"--{side}-bitrate"}
        assert wanted <= options, f"{name}: missing {sorted(wanted - options)}"


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_numbers_go_through_a_validating_type(name: str) -> None:
    """Issue 13: "report --t-ss nan" ran. A bare ``type=float`` takes nan, inf and any
    sign; every number option uses a type that says its range (commands.common.number)."""
    bare = [
        "/".join(a.option_strings)
        for a in COMMANDS[name][0]._actions
        if a.type is float and a.option_strings
    ]
    assert not bare, f"{name}: bare float options {bare}: use hilbridge.commands.common.number"
