"""``ntsmc-gym compare``: every policy on every scenario with the same seeds, one report."""

from __future__ import annotations

import argparse
import os

from ntsmc_gym.apps.errors import user_errors

from ._common import add_env_arguments, add_gains_argument, command_line, csv_list, positive_int

NAME = "compare"
HELP = "every policy on every scenario with the same seeds (Markdown report, plots)"

DEFAULT_POLICIES = "pd,ctc,smc,ntsmc,nn-ntsmc,ppo,sac,td3"
DEFAULT_SCENARIOS = "nominal,noise,disturbance,mismatch,full"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--policies", type=csv_list, default=csv_list(DEFAULT_POLICIES),
                   help=f"comma-separated ({DEFAULT_POLICIES})")
    p.add_argument("--scenarios", type=csv_list, default=csv_list(DEFAULT_SCENARIOS),
                   help=f"comma-separated ({DEFAULT_SCENARIOS})")
    p.add_argument("--episodes", type=positive_int, default=None,
                   help="episodes per policy and scenario (5; 2 with --quick)")
    p.add_argument("--observer", default="adaptive",
                   help="the one state observer of every policy (adaptive)")
    p.add_argument("--quick", action="store_true",
                   help="2 episodes of 2 s per cell unless given: a few minutes")
    p.add_argument("--out", default="results/compare",
                   help="output directory (results/compare), replaced whole")
    add_gains_argument(p)
    add_env_arguments(p)


def run(args: argparse.Namespace) -> int:
    from ntsmc_gym.apps.evaluation import EvalSettings, compare_command
    from ntsmc_gym.apps.evaluation.runs import check_inputs
    from ntsmc_gym.apps.outputs import OutputSet

    episodes = args.episodes if args.episodes is not None else (2 if args.quick else 5)
    seconds = args.episode_seconds
    if seconds is None and args.quick:
        seconds = 2.0
    workers = args.workers
    if workers is None:
        workers = min(2, os.cpu_count() or 1) if args.quick else 1
    settings = user_errors(EvalSettings, robot=args.robot, observer=args.observer,
                           episode_seconds=seconds, gains=args.gains,
                           **({"delta": args.delta} if args.delta else {}))
    output = user_errors(OutputSet, args.out)  # the path is checked before any work
    user_errors(check_inputs, args.policies, args.scenarios, args.seed, settings)
    compare_command(policies=args.policies, scenarios=args.scenarios, episodes=episodes,
                    seed=args.seed, out=output, settings=settings, workers=workers,
                    command=command_line(args.argv), check=False)
    return 0
