"""``ntsmc-gym export-baseline``: copy a run's model to a baseline directory."""

from __future__ import annotations

import argparse

from ntsmc_gym.apps.errors import UserError, user_errors
from ntsmc_gym.apps.training import baselines_table, prepare_export, write_export

from . import COMMANDS

NAME = "export-baseline"
HELP = COMMANDS[NAME][1]
def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("run_dir", nargs="?", default=None, metavar="RUN_DIR",
                   help="the training run's output directory (ntsmc-gym train --out)")
    p.add_argument("--dest", default=None,
                   help="baseline directory to write, e.g. my_baselines/sac (then evaluate "
                        "--policy my_baselines/sac/model.pt); not inside the installed "
                        "package unless --into-package")
    p.add_argument("--into-package", action="store_true",
                   help="maintainers: allow a --dest inside the installed package (replaces a "
                        "shipped agent and rewrites ntsmc_gym/baselines/MANIFEST.json)")
    p.add_argument("--which", default="best_model", choices=("best_model", "model"),
                   help="best periodic evaluation (default) or the final model")
    p.add_argument("--table", action="store_true",
                   help="print the Markdown table of the committed baselines and exit")


def run(args: argparse.Namespace) -> int:
    if args.table:
        if args.run_dir is not None or args.dest is not None or args.into_package:
            raise UserError("--table takes no RUN_DIR, --dest or --into-package")
        print(baselines_table())
        return 0
    if args.run_dir is None or args.dest is None:
        raise UserError("export-baseline needs RUN_DIR and --dest (or --table)")
    prepared = user_errors(prepare_export, args.run_dir, args.dest, args.which,
                           into_package=args.into_package)  # checks everything, loads it
    path = write_export(prepared)
    print(f"exported {args.which} of {args.run_dir} to {path}")
    return 0
