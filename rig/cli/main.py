"""Entry point of the ``hil`` command: common options, subcommand dispatch, one-line errors.

Every error a user can act on is a protocol.errors.HilError, caught here and only here: one line
on stderr, exit code ``exit_code`` (2 for bad input, 1 when the rig is unreachable). Exit codes
otherwise: 0 success, 1 a run whose expectations failed, 130 interrupted.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from protocol.errors import HilError
from rig.process import die_with_parent, leave

SUBCOMMANDS = ("init", "run", "sim", "sweep", "replay", "rig", "emulator", "gateway",
               "controller", "console", "fault", "identify", "design", "bench", "keys")
"""The subcommands in --help order; each is the module rig.cli.<name> (``rig``: service)."""
MODULE = {"rig": "service"}


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The ``hil`` parser with every subcommand, or with ``only`` that one: a command loads the
    modules of its own subcommand, not those of all fifteen (the bus, Zenoh, plotting)."""
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--config", default=None, metavar="FILE",
                        help="configuration file (default ./hil.toml, else the bundled one)")
    common.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="KEY=VALUE", help="override a configuration key (repeatable)")
    parser = argparse.ArgumentParser(prog="hil", description="flexhil CAN HIL rig emulator")
    parser.add_argument("--version", action=_Version, help="print the version and exit")
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in SUBCOMMANDS if only is None else (only,):
        module = importlib.import_module(f"rig.cli.{MODULE.get(name, name)}")
        module.register(subparsers, common)
    return parser


def _command(argv: Sequence[str]) -> str | None:
    """The subcommand named on the command line, if it is the first word (else None: the whole
    parser, for --help, --version and errors)."""
    return argv[0] if argv and argv[0] in SUBCOMMANDS else None


class _Version(argparse.Action):
    """``--version``: looked up only when asked for, not at every start of a hil process."""

    def __init__(self, option_strings: list[str], dest: str, **kwargs: object) -> None:
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS,
                         help=str(kwargs.get("help", "")))

    def __call__(self, parser: argparse.ArgumentParser, *_: object) -> None:
        from rig.runs.folder import flexhil_version

        print(f"hil (flexhil) {flexhil_version()}")
        parser.exit()


def main(argv: Sequence[str] | None = None) -> int:
    """The ``hil`` command; as a program (``argv`` None) one that opened a Zenoh session ends
    without the interpreter's finalization (rig.process.leave)."""
    die_with_parent()
    words = list(sys.argv[1:] if argv is None else argv)
    args = build_parser(_command(words)).parse_args(words)
    try:
        status = int(args.func(args) or 0)
    except HilError as err:
        print(f"error: {err}", file=sys.stderr)
        status = err.exit_code
    except KeyboardInterrupt:
        status = 130
    if argv is None and "zenoh" in sys.modules:
        leave(status)
    return status


if __name__ == "__main__":
    sys.exit(main())
