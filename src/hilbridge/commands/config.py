"""``hilbridge config``: print the commented default configuration, or check a file."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from hilbridge.errors import CheckFailedError


def add_subparser(subparsers: Any) -> None:
    """Register ``hilbridge config``."""
    parser = subparsers.add_parser(
        "config",
        help="print the default configuration (TOML) or check a configuration file",
        description=(
            "One TOML file configures bus, geometry, gains, prefilter, limits, timeouts and "
            "timing. --default prints every setting with its default and meaning; --check "
            "validates a file and names the offending field; --show prints the effective "
            "configuration (file + --set overrides, defaults filled in)."
        ),
    )
    what = parser.add_mutually_exclusive_group(required=True)
    what.add_argument(
        "--default", action="store_true", help="print the commented default configuration"
    )
    what.add_argument("--check", metavar="FILE", help="validate FILE; exit 1 on an error")
    what.add_argument("--show", metavar="FILE", help="print FILE's effective configuration")
    parser.add_argument(
        "--set",
        metavar="KEY=VALUE",
        action="append",
        default=[],
        dest="config_set",
        help="override one setting, e.g. --set bus.channel=can0 (repeatable)",
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run ``hilbridge config``; 0 ok; ``--check`` of an invalid file: 1, ``--show``: 2."""
    from hilbridge.config import ConfigError, config_from_args, default_toml

    if args.default:  # with --set: the defaults with those overrides applied
        config = config_from_args(argparse.Namespace(config=None, config_set=args.config_set))
        sys.stdout.write(default_toml(config))
        return 0
    path = args.check or args.show
    try:
        config = config_from_args(argparse.Namespace(config=path, config_set=args.config_set))
    except ConfigError as exc:
        if args.check:
            raise CheckFailedError(str(exc)) from exc
        raise
    if args.show:
        sys.stdout.write(default_toml(config))
    else:
        print(f"{path}: OK")
    return 0
