"""The ``ntsmc-gym`` command: one tree of subcommands (:mod:`ntsmc_gym.apps.commands`).

Exit codes: 0 success; 2 a user error (bad name, path, seed or option), printed as
``ntsmc-gym: error: ...`` without a traceback, before any work; 130 interrupted (Ctrl-C),
with worker processes terminated and no partial output set left behind. Any other exception
is a bug and keeps its traceback.
"""

from __future__ import annotations

import argparse
import importlib
import signal
import sys
import threading
from collections.abc import Sequence
from types import ModuleType
from typing import NoReturn

from ntsmc_gym import __version__
from ntsmc_gym.apps.commands import COMMANDS
from ntsmc_gym.apps.errors import UserError

__all__ = ["build_parser", "main"]


def _module(name: str) -> ModuleType:
    """The module of subcommand ``name`` (imported now: each command imports its own stack)."""
    module = importlib.import_module(f"ntsmc_gym.apps.commands.{COMMANDS[name][0]}")
    if module.NAME != name:
        raise RuntimeError(f"command module {module.__name__} declares {module.NAME!r}, "
                           f"registered as {name!r}")
    return module


class _Parser(argparse.ArgumentParser):
    """argparse with every error as ``ntsmc-gym: error: [SUBCOMMAND: ]...`` (exit 2), like
    the commands' own errors."""

    def error(self, message: str) -> NoReturn:
        self.print_usage(sys.stderr)
        command = self.prog.partition(" ")[2]
        self.exit(2, f"ntsmc-gym: error: {command + ': ' if command else ''}{message}\n")


def _command_in(argv: Sequence[str]) -> str | None:
    """The subcommand ``argv`` names (its first word that is not an option), if any."""
    for word in argv:
        if not word.startswith("-"):
            return word if word in COMMANDS else None
    return None


def build_parser(only: str | None = None
                 ) -> tuple[argparse.ArgumentParser, dict[str, ModuleType]]:
    """The parser and ``{subcommand: module}``: every subcommand's options, or with ``only``
    just that one's (the others are listed with their help but not imported)."""
    parser = _Parser(
        prog="ntsmc-gym",
        description="NN-NTSMC, classical controllers and SB3 baselines on a simulated 6-DOF arm "
                    "under hidden noise, disturbances and model errors.",
    )
    parser.add_argument("--version", action="version", version=f"ntsmc-gym {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    by_name = {}
    for name, (_, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        if only is None or name == only:
            module = _module(name)
            module.add_arguments(p)
            by_name[name] = module
    return parser, by_name


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        parser, commands = build_parser(only=_command_in(argv) or "")
        args = parser.parse_args(argv)  # argparse itself exits with 2 on bad syntax
        args.argv = argv
        return int(commands[args.command].run(args) or 0)
    except UserError as exc:
        print(f"ntsmc-gym: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        previous = _ignore_sigint()  # a second Ctrl-C while this prints is not a traceback
        try:
            print("\nntsmc-gym: interrupted", file=sys.stderr)
        finally:
            if previous is not None:
                signal.signal(signal.SIGINT, previous)
        return 130


def _ignore_sigint() -> object:
    """Ignore SIGINT (main thread only); the previous handler, or ``None`` if unchanged."""
    if threading.current_thread() is not threading.main_thread():
        return None
    return signal.signal(signal.SIGINT, signal.SIG_IGN) or signal.SIG_DFL


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
