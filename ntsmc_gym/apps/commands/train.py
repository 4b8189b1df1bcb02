"""``ntsmc-gym train``: train (or resume) an SB3 baseline on the task."""

from __future__ import annotations

import argparse
import json

from ntsmc_gym.apps.errors import user_errors

from ._common import nonnegative_int, positive_float, positive_int

NAME = "train"
HELP = "train an SB3 baseline (PPO, SAC, TD3) on the task"


def hyperparam(text: str) -> tuple[str, object]:
    """``NAME=VALUE`` -> ``(NAME, value)``; VALUE is JSON (``0.999``, ``true``,
    ``{"net_arch":[64,64]}``) or else a plain string."""
    name, sep, value = text.partition("=")
    if not sep or not name.strip():
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}")
    try:
        parsed = json.loads(value)
    except json.JSONDecodeError:
        parsed = value
    return name.strip(), parsed


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--algo", required=True, choices=("ppo", "sac", "td3"))
    p.add_argument("--scenario", default="full",
                   help="nominal, noise, disturbance, mismatch, full (default)")
    p.add_argument("--observer", default="adaptive",
                   help="none, fd, fixed, adaptive (default), oracle or a tuned .json")
    p.add_argument("--robot", default="puma560", help="puma560 (default), ur5 or a URDF path")
    p.add_argument("--timesteps", type=positive_int, required=True,
                   help="total environment steps (with --resume: the total to reach)")
    p.add_argument("--out", required=True,
                   help="output directory: new or empty (or the run's own with --resume)")
    p.add_argument("--seed", type=nonnegative_int, default=0,
                   help="seed of the learner and of the training episodes (0)")
    p.add_argument("--n-envs", type=positive_int, default=1,
                   help="parallel environments (SubprocVecEnv when > 1)")
    p.add_argument("--resume", default=None,
                   help="checkpoint .zip to continue from (statistics beside it)")
    p.add_argument("--episode-seconds", type=positive_float, default=None,
                   help="episode length, s (default: the scenario's, 4 s)")
    p.add_argument("--eval-freq", type=nonnegative_int, default=20_000,
                   help="steps between evaluations, best model kept (20000; 0: none)")
    p.add_argument("--eval-episodes", type=positive_int, default=5,
                   help="episodes per evaluation, seeds 10000, 10001, ... (5)")
    p.add_argument("--checkpoint-freq", type=nonnegative_int, default=50_000,
                   help="steps between checkpoints (50000; 0: none)")
    p.add_argument("--hyperparam", type=hyperparam, action="append", default=[],
                   metavar="NAME=VALUE",
                   help="override one hyper-parameter (repeatable; VALUE as JSON), e.g. "
                        "gamma=0.999")
    p.add_argument("--reward-error-scale", type=positive_float, default=0.1,
                   help="reward error scale, rad (0.1)")
    p.add_argument("--reward-effort-weight", type=float, default=0.01,
                   help="reward effort weight (0.01)")
    p.add_argument("--torch-threads", type=positive_int, default=1,
                   help="torch intra-op threads (1)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from ntsmc_gym.apps.training import TrainConfig, check_inputs, train

    cfg = TrainConfig(algo=args.algo, out=args.out, timesteps=args.timesteps,
                      scenario=args.scenario, observer=args.observer, robot=args.robot,
                      seed=args.seed, n_envs=args.n_envs, resume=args.resume,
                      episode_seconds=args.episode_seconds, eval_freq=args.eval_freq,
                      eval_episodes=args.eval_episodes, checkpoint_freq=args.checkpoint_freq,
                      reward_error_scale=args.reward_error_scale,
                      reward_effort_weight=args.reward_effort_weight,
                      hyperparams=dict(args.hyperparam), progress=not args.no_progress,
                      torch_threads=args.torch_threads)
    user_errors(check_inputs, cfg)  # config, output directory, env, checkpoint: before work
    res = train(cfg, check=False)
    print(f"trained {cfg.algo} for {res.timesteps} steps in {res.wall_time_s:.1f} s")
    print(f"final model: {res.model_path}")
    if res.best_model_path is not None:
        print(f"best model:  {res.best_model_path}")
    return 0
