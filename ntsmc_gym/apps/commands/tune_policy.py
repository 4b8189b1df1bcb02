"""``ntsmc-gym tune-policy``: tune a controller's gains with MCSS (or CSS) on training seeds.

``ntsmc-gym tune-policy --policy ctc --scenario full --observer adaptive --budget 60
--episode-seeds 1000,1001,1002 --episode-seconds 2 --workers 1 --out gains.json`` writes a
gains file (:mod:`ntsmc_gym.apps.gains`). Search spaces and cost:
:mod:`ntsmc_gym.apps.tuning.policy`. Evaluate the gains on other seeds than ``--episode-seeds``.
"""

from __future__ import annotations

import argparse
import sys

from ntsmc_gym.apps.errors import UserError, user_errors
from ntsmc_gym.apps.outputs import check_output_path
from ntsmc_gym.apps.registry import CONTROLLERS
from ntsmc_gym.apps.tuning.policy import PolicyTuningConfig, check_policy_setup, tune_policy

from . import COMMANDS
from ._common import (
    BUDGET,
    EPISODE_SECONDS,
    MAX_SEEDS,
    SEED,
    WORKERS,
    Ranged,
    add_backend_arguments,
    add_env_option_argument,
    add_progress_argument,
    backend_options,
    env_options,
    observer_help,
    resolve_workers,
    robot_help,
    scenario_help,
)
from .tune_ukf import (
    SeedGroups,
    budget_help,
    check_population,
    distinct_seeds,
    rounding_note,
    seed_list,
)

#: λ of the tuning cost, rad·s (the default 1e-4 weighs 10 τmax/s of chattering as 1 mrad)
CHATTERING_WEIGHT = Ranged(float, 0.0, 1.0, unit="rad·s")

NAME = "tune-policy"
HELP = COMMANDS[NAME][1]
def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``tune-policy``."""
    parser.add_argument("--policy", required=True,
                        help="a tunable controller: "
                        + ", ".join(e.name for e in CONTROLLERS.entries() if e.search_space))
    parser.add_argument("--scenario", default="full", help=scenario_help("full"))
    parser.add_argument("--observer", default="adaptive", help=observer_help())
    parser.add_argument("--budget", type=BUDGET, default=60,
                        help=budget_help(60, "candidate evaluations, each one episode per "
                                             "seed"))
    parser.add_argument("--episode-seeds", type=seed_list, nargs="+",
                        default=[(1000, 1001, 1002)],
                        metavar="SEEDS", action=SeedGroups,
                        help="training episode seeds: 1000,1001,1002 or 1000-1002 (default); "
                             f"each from {SEED.text}, at most {MAX_SEEDS}, distinct; keep "
                             "them apart from the evaluation seeds")
    parser.add_argument("--episode-seconds", type=EPISODE_SECONDS, default=2.0,
                        help=f"training episode length, {EPISODE_SECONDS.text} (2)")
    parser.add_argument("--workers", type=WORKERS, default=None,
                        help=f"parallel processes, {WORKERS.text} (1; with --backend ray: the "
                             "local Ray's CPUs, all by default); the result does not depend "
                             "on it")
    parser.add_argument("--out", default="gains.json", help="output gains JSON (gains.json)")
    parser.add_argument("--robot", default="puma560", help=robot_help())
    parser.add_argument("--method", choices=("mcss", "css", "cma", "de"), default="mcss",
                        help="optimizer: mcss (default), css, cma (CMA-ES) or de "
                             "(differential evolution); same budget for each")
    parser.add_argument("--optimizer-seed", type=SEED, default=0,
                        help=f"optimizer seed, {SEED.text} (0)")
    parser.add_argument("--chattering-weight", type=CHATTERING_WEIGHT, default=None,
                        help="λ of the cost RMSE + λ·chattering/τmax, "
                             f"{CHATTERING_WEIGHT.text} (1e-4)")
    add_progress_argument(parser)
    add_env_option_argument(parser)
    add_backend_arguments(parser)


def run(args: argparse.Namespace) -> int:
    """Validate every option, tune, write ``--out``, print a summary; 0 on success."""

    config = user_errors(
        PolicyTuningConfig, policy=args.policy, scenario=args.scenario,
        observer=args.observer, budget=args.budget,
        seeds=distinct_seeds(args.episode_seeds, "--episode-seeds"),
        robot=args.robot, episode_seconds=args.episode_seconds, method=args.method,
        optimizer_seed=args.optimizer_seed,
        env_overrides=dict(env_options(args.env, [args.scenario])),
        **({} if args.chattering_weight is None
           else {"chattering_weight": args.chattering_weight}))
    if not args.out:
        raise UserError("--out must name a file")
    user_errors(check_output_path, args.out, kind="file")
    check_population(config.method, config.budget, int(config.n_agents))
    user_errors(check_policy_setup, config)
    opts = backend_options(args)  # --backend/--address, checked before any work
    note = rounding_note(NAME, config.budget, int(config.n_agents))
    if note:
        print(note, file=sys.stderr)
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
