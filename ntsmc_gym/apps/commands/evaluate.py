"""``ntsmc-gym evaluate``: one policy over seeds on one scenario, with a report."""

from __future__ import annotations

import argparse

from ntsmc_gym.apps.errors import user_errors

from ._common import (
    EPISODES,
    add_backend_arguments,
    add_env_arguments,
    add_gains_argument,
    backend_options,
    command_line,
    resolve_workers,
)

NAME = "evaluate"
HELP = "run one policy over seeds on one scenario (table, report, plots)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--policy", required=True,
                   help="pd, ctc, smc, ntsmc, ntsmc-sat, nn-ntsmc, ppo, sac, td3, "
                        "ppo-residual, sac-residual, td3-residual or an SB3 .zip")
    p.add_argument("--observer", default="adaptive",
                   help="none, fd, fixed, adaptive (default), oracle or a tuned .json")
    p.add_argument("--scenario", default="full",
                   help="nominal, noise, disturbance, mismatch, full (default)")
    p.add_argument("--episodes", type=EPISODES, default=10,
                   help=f"episodes (seeds --seed, --seed + 1, ...), {EPISODES.text} (10)")
    p.add_argument("--out", default="results/evaluate",
                   help="output directory (results/evaluate), replaced whole")
    p.add_argument("--render", action="store_true",
                   help="also write a GIF of the first episode (render_mode='rgb_array')")
    add_gains_argument(p)
    p.add_argument("--trust-checkpoint", action="store_true",
                   help="allow loading checkpoint formats that can run code (SB3 pickles, "
                        "VecNormalize .pkl); only for files you trust (README)")
    add_env_arguments(p)
    add_backend_arguments(p)


def run(args: argparse.Namespace) -> int:
    from ntsmc_gym.apps.evaluation import EvalSettings, evaluate_command
    from ntsmc_gym.apps.evaluation.predictors import set_trust_checkpoints
    from ntsmc_gym.apps.evaluation.runs import check_inputs
    from ntsmc_gym.apps.outputs import OutputSet

    set_trust_checkpoints(args.trust_checkpoint)
    opts = backend_options(args)  # --backend/--address, checked before any work
    settings = user_errors(EvalSettings, robot=args.robot, observer=args.observer,
                           episode_seconds=args.episode_seconds, gains=args.gains,
                           **({"delta": args.delta} if args.delta else {}))
    output = user_errors(OutputSet, args.out, command="evaluate")  # checks the path
    user_errors(check_inputs, [args.policy], [args.scenario], args.seed, settings)
    evaluate_command(policy=args.policy, scenario=args.scenario, episodes=args.episodes,
                     seed=args.seed, out=output, settings=settings,
                     workers=resolve_workers(args.workers, opts["backend"]),
                     render=args.render, command=command_line(args.argv), check=False,
                     batch=args.batch, **opts)
    return 0
