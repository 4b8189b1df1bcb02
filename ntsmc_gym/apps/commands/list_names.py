"""``ntsmc-gym list``: every name the commands accept, with what it is (the registry)."""

from __future__ import annotations

import argparse

from ntsmc_gym.apps.registry import AGENTS, CONTROLLERS, FAMILIES, OBSERVERS, ROBOTS, SCENARIOS

from . import COMMANDS

NAME = "list"
HELP = COMMANDS[NAME][1]
_TABLES = ("controllers", "agents", "observers", "scenarios", "robots")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("what", nargs="?", choices=_TABLES, default=None,
                   help="one table only (default: all)")


def lines(what: str | None = None) -> list[str]:
    """The listing as text lines (``what``: one of the tables, ``None``: all)."""
    out: list[str] = []
    if what in (None, "controllers"):
        out.append("controllers (model-based; --policy/--policies):")
        for family, meaning in FAMILIES.items():
            members = [e for e in CONTROLLERS.entries() if e.family == family]
            out.append(f"  {family}: {meaning}")
            out += [f"    {e.name:<12} {e.summary}"
                    + ("" if e.search_space else f" [not tunable: {e.untunable}]")
                    for e in members]
    if what in (None, "agents"):
        out.append("shipped RL agents (--policy/--policies; any SB3 checkpoint path too):")
        out += [f"  {e.name:<14} {e.algo.upper():<4} {e.family:<12} {e.summary}"
                for e in AGENTS.entries()]
    if what in (None, "observers"):
        out.append("observers (--observer; a tuned-covariance .json too):")
        out += [f"  {e.name:<10} {e.summary}"
                + (f" [tuned by tune-ukf --filter {e.tuned_by}]" if e.tuned_by else "")
                for e in OBSERVERS.entries()]
    if what in (None, "scenarios"):
        out.append("scenarios (--scenario/--scenarios):")
        out += [f"  {e.name:<12} {e.summary}" for e in SCENARIOS.entries()]
    if what in (None, "robots"):
        out.append("robots (--robot; a URDF path too):")
        out += [f"  {e.name:<10} {e.summary}" for e in ROBOTS.entries()]
    return out


def run(args: argparse.Namespace) -> int:
    print("\n".join(lines(args.what)))
    return 0
