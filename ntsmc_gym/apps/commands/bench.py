"""``ntsmc-gym bench``: list the benchmarks; ``ntsmc-gym bench NAME [args]`` runs one."""

from __future__ import annotations

import argparse

from ntsmc_gym.apps import bench
from ntsmc_gym.apps.errors import UserError

from . import COMMANDS

NAME = "bench"
HELP = COMMANDS[NAME][1]
def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("name", nargs="?", default=None, metavar="NAME",
                   help="benchmark to run (omit to list them)")
    p.add_argument("bench_args", nargs=argparse.REMAINDER, metavar="...",
                   help="the benchmark's own options (ntsmc-gym bench NAME --help)")


def run(args: argparse.Namespace) -> int:
    if args.name is None:
        print(bench.listing())
        return 0
    if args.name not in bench.BENCHMARKS:
        raise UserError(f"unknown benchmark {args.name!r}: expected one of "
                        f"{list(bench.BENCHMARKS)} (ntsmc-gym bench lists them)")
    return bench.run(args.name, args.bench_args)
