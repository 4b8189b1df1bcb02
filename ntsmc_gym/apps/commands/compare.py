"""``ntsmc-gym compare``: every policy on every scenario with the same seeds, one report."""

from __future__ import annotations

import argparse
import os

from ntsmc_gym.apps.errors import user_errors
from ntsmc_gym.apps.evaluation import EvalSettings, compare_command
from ntsmc_gym.apps.evaluation.predictors import set_trust_checkpoints
from ntsmc_gym.apps.evaluation.runs import check_inputs
from ntsmc_gym.apps.outputs import OutputSet
from ntsmc_gym.apps.registry import AGENTS, CONTROLLERS, SCENARIOS

from . import COMMANDS
from ._common import (
    EPISODES,
    add_agent_arguments,
    add_backend_arguments,
    add_env_arguments,
    add_env_option_argument,
    add_gains_argument,
    backend_options,
    command_line,
    csv_list,
    env_options,
    observer_help,
    policy_help,
    resolve_workers,
)

NAME = "compare"
HELP = COMMANDS[NAME][1]
#: every controller and the pure RL agents (the residual agents on request)
DEFAULT_POLICIES = ",".join([*CONTROLLERS, *(a.name for a in AGENTS.entries() if not a.base)])
DEFAULT_SCENARIOS = ",".join(SCENARIOS)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--policies", type=csv_list, default=csv_list(DEFAULT_POLICIES),
                   help=f"comma-separated (default {DEFAULT_POLICIES}); each "
                        + policy_help())
    p.add_argument("--scenarios", type=csv_list, default=csv_list(DEFAULT_SCENARIOS),
                   help=f"comma-separated, from {', '.join(SCENARIOS)} (default: all)")
    p.add_argument("--episodes", type=EPISODES, default=None,
                   help=f"episodes per policy and scenario, {EPISODES.text} (5; 2 with "
                        "--quick)")
    p.add_argument("--observer", default="adaptive",
                   help="the one observer of every policy; " + observer_help())
    p.add_argument("--quick", action="store_true",
                   help="2 episodes of 2 s per cell unless given: a few minutes")
    p.add_argument("--out", default="results/compare",
                   help="output directory (results/compare), replaced whole")
    add_gains_argument(p)
    add_agent_arguments(p)
    add_env_arguments(p)
    add_env_option_argument(p)
    add_backend_arguments(p)


def run(args: argparse.Namespace) -> int:
    episodes = args.episodes if args.episodes is not None else (2 if args.quick else 5)
    seconds = args.episode_seconds
    if seconds is None and args.quick:
        seconds = 2.0

    set_trust_checkpoints(args.trust_checkpoint)
    opts = backend_options(args)  # --backend/--address, checked before any work
    workers = resolve_workers(args.workers, opts["backend"],
                              min(2, os.cpu_count() or 1) if args.quick else 1)
    settings = user_errors(EvalSettings, robot=args.robot, observer=args.observer,
                           episode_seconds=seconds, gains=args.gains,
                           env_options=env_options(args.env, args.scenarios),
                           **({"delta": args.delta} if args.delta else {}))
    output = user_errors(OutputSet, args.out, command="compare")  # checks the path
    resolved = user_errors(check_inputs, args.policies, args.scenarios, args.seed, settings,
                           episodes=episodes, allow_mismatch=args.allow_agent_mismatch)
    compare_command(policies=args.policies, scenarios=args.scenarios, episodes=episodes,
                    seed=args.seed, out=output, settings=settings, workers=workers,
                    command=command_line(args.argv), resolved=resolved, batch=args.batch,
                    progress=not args.no_progress, **opts)
    return 0
