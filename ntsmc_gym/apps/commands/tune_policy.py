"""``ntsmc-gym tune-policy``: tune a controller's gains with MCSS (or CSS) on training seeds.

``ntsmc-gym tune-policy --policy ctc --scenario full --observer adaptive --budget 60
--seeds 1000,1001,1002 --episode-seconds 2 --workers 1 --out gains.json`` writes a gains file
(:mod:`ntsmc_gym.apps.tuning.gains`). Search spaces and cost:
:mod:`ntsmc_gym.apps.tuning.policy`. Evaluate the gains on other seeds than ``--seeds``.
"""

from __future__ import annotations

import argparse

from ntsmc_gym.apps.errors import UserError, user_errors

from ._common import (
    add_backend_arguments,
    backend_options,
    nonnegative_int,
    positive_float,
    positive_int,
    resolve_workers,
)
from .tune_ukf import flatten_seeds, seed_list

NAME = "tune-policy"
HELP = "tune a controller's gains with MCSS on training seeds"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``tune-policy``."""
    parser.add_argument("--policy", required=True,
                        help="pd, pid, ctc, smc, sta, ntsmc, ntsmc-sat, nn-ntsmc or nn-off")
    parser.add_argument("--scenario", default="full", help="environment scenario (full)")
    parser.add_argument("--observer", default="adaptive",
                        help="none, fd, fixed, adaptive (default), oracle or a tuned .json")
    parser.add_argument("--budget", type=positive_int, default=60,
                        help="candidate evaluations, >= 4 (60); each runs every seed")
    parser.add_argument("--seeds", type=seed_list, nargs="+", default=[(1000, 1001, 1002)],
                        metavar="SEEDS",
                        help="training episode seeds: 1000,1001,1002 or 1000-1002 (default); "
                             "keep them apart from the evaluation seeds")
    parser.add_argument("--episode-seconds", type=positive_float, default=2.0,
                        help="training episode length, s (2)")
    parser.add_argument("--workers", type=positive_int, default=None,
                        help="parallel processes (1; with --backend ray: the local Ray's CPUs, "
                             "all by default); the result does not depend on it")
    parser.add_argument("--out", default="gains.json", help="output gains JSON (gains.json)")
    parser.add_argument("--robot", default="puma560", help="puma560 (default), ur5 or a URDF")
    parser.add_argument("--method", choices=("mcss", "css", "cma", "de"), default="mcss",
                        help="optimizer: mcss (default), css, cma (CMA-ES) or de "
                             "(differential evolution); same budget for each")
    parser.add_argument("--optimizer-seed", type=nonnegative_int, default=0,
                        help="optimizer seed (0)")
    parser.add_argument("--chattering-weight", type=float, default=None,
                        help="λ of the cost RMSE + λ·chattering/τmax, rad·s (1e-4)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_backend_arguments(parser)


def run(args: argparse.Namespace) -> int:
    """Validate every option, tune, write ``--out``, print a summary; 0 on success."""
    from ntsmc_gym.apps.outputs import check_output_path
    from ntsmc_gym.apps.tuning.policy import (
        PolicyTuningConfig,
        check_policy_setup,
        tune_policy,
    )

    config = user_errors(
        PolicyTuningConfig, policy=args.policy, scenario=args.scenario,
        observer=args.observer, budget=args.budget, seeds=flatten_seeds(args.seeds),
        robot=args.robot, episode_seconds=args.episode_seconds, method=args.method,
        optimizer_seed=args.optimizer_seed,
        **({} if args.chattering_weight is None
           else {"chattering_weight": args.chattering_weight}))
    if not args.out:
        raise UserError("--out must name a file")
    user_errors(check_output_path, args.out, kind="file")
    user_errors(check_policy_setup, config)
    opts = backend_options(args)  # --backend/--address, checked before any work
    res = tune_policy(config, workers=resolve_workers(args.workers, opts["backend"]),
                      progress=not args.no_progress, out=args.out, **opts)
    print(f"{config.policy} on {config.scenario} ({config.observer}), seeds "
          f"{list(config.seeds)}: cost (RMSE + λ·chattering/τmax) {res.cost:.6g} rad after "
          f"{res.optimizer.nfev} evaluations (defaults {res.default_cost:.6g} rad)")
    if res.source == "defaults":
        print("  no candidate beat the defaults: the defaults are kept")
    for name, value in res.params.items():
        print(f"  {name} = {value:.6g}")
    print(f"wrote {res.path}")
    return 0
