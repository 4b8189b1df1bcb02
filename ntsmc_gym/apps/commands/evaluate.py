"""``ntsmc-gym evaluate``: one policy over seeds on one scenario, with a report."""

from __future__ import annotations

import argparse

from ntsmc_gym.apps.errors import user_errors
from ntsmc_gym.apps.evaluation import EvalSettings, evaluate_command
from ntsmc_gym.apps.evaluation.predictors import set_trust_checkpoints
from ntsmc_gym.apps.evaluation.runs import check_inputs
from ntsmc_gym.apps.outputs import OutputSet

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
    env_options,
    observer_help,
    policy_help,
    resolve_workers,
    scenario_help,
)

NAME = "evaluate"
HELP = COMMANDS[NAME][1]
def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--policy", required=True, help=policy_help())
    p.add_argument("--observer", default="adaptive", help=observer_help())
    p.add_argument("--scenario", default="full", help=scenario_help("full"))
    p.add_argument("--episodes", type=EPISODES, default=10,
                   help=f"episodes (seeds --seed, --seed + 1, ...), {EPISODES.text} (10)")
    p.add_argument("--out", default="results/evaluate",
                   help="output directory (results/evaluate), replaced whole")
    p.add_argument("--render", action="store_true",
                   help="also write a GIF of the first episode (render_mode='rgb_array')")
    add_gains_argument(p)
    add_agent_arguments(p)
    add_env_arguments(p)
    add_env_option_argument(p)
    add_backend_arguments(p)


def run(args: argparse.Namespace) -> int:
    set_trust_checkpoints(args.trust_checkpoint)
    opts = backend_options(args)  # --backend/--address, checked before any work
    settings = user_errors(EvalSettings, robot=args.robot, observer=args.observer,
                           episode_seconds=args.episode_seconds, gains=args.gains,
                           env_options=env_options(args.env, [args.scenario]),
                           **({"delta": args.delta} if args.delta else {}))
    output = user_errors(OutputSet, args.out, command="evaluate")  # checks the path
    resolved = user_errors(check_inputs, [args.policy], [args.scenario], args.seed, settings,
                           episodes=args.episodes, allow_mismatch=args.allow_agent_mismatch)
    evaluate_command(policy=args.policy, scenario=args.scenario, episodes=args.episodes,
                     seed=args.seed, out=output, settings=settings,
                     workers=resolve_workers(args.workers, opts["backend"]),
                     render=args.render, command=command_line(args.argv), resolved=resolved,
                     batch=args.batch, progress=not args.no_progress, **opts)
    return 0
