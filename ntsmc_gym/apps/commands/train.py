"""``ntsmc-gym train``: train (or resume) an SB3 baseline on the task."""

from __future__ import annotations

import argparse
import json
from typing import TYPE_CHECKING, Any

from ntsmc_gym.apps.errors import UserError, user_errors

from ._common import (
    add_backend_arguments,
    backend_options,
    nonnegative_int,
    positive_float,
    positive_int,
)
from .tune_ukf import seed_list

if TYPE_CHECKING:
    from ntsmc_gym.apps.training import TrainConfig

NAME = "train"
HELP = "train an SB3 baseline (PPO, SAC, TD3; pure torque or residual on a controller)"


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
                   help="total agent steps, each --action-repeat control steps (with "
                        "--resume: the total to reach)")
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
    p.add_argument("--base", default=None,
                   help="residual RL: the base controller (pd, pid, ctc, ...); the agent "
                        "adds alpha·a·tau_max to its torque (default: pure torque agent)")
    p.add_argument("--base-gains", default="tuned",
                   help="the base's gains: tuned (shipped file if any; default), default, or "
                        "a directory of gains files; recorded in the checkpoint")
    p.add_argument("--alpha", type=positive_float, default=0.1,
                   help="residual authority, fraction of tau_max (0.1)")
    p.add_argument("--action-repeat", type=positive_int, default=4,
                   help="control steps per agent decision (4: 125 Hz at 500 Hz control)")
    p.add_argument("--tracking", type=hyperparam, action="append", default=[],
                   metavar="NAME=VALUE",
                   help="TrackingObservation option (repeatable), e.g. e_scale=0.005")
    p.add_argument("--reward", type=hyperparam, action="append", default=[],
                   metavar="NAME=VALUE",
                   help="TrackingReward option (repeatable), e.g. action_rate_weight=0.1")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--seeds", type=seed_list, default=None, metavar="SEEDS",
                   help="one training per seed (0,1,2 or 0-2) into OUT/seed_<seed>, instead "
                        "of --seed; with --backend ray the runs are Ray tasks")
    add_backend_arguments(p)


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
                      torch_threads=args.torch_threads, base=args.base,
                      base_gains=args.base_gains, alpha=args.alpha,
                      action_repeat=args.action_repeat, tracking=dict(args.tracking),
                      reward=dict(args.reward))
    opts = backend_options(args)  # --backend/--address, checked before any work
    if args.seeds is not None:
        return _run_seeds(cfg, args.seeds, opts)
    if opts["backend"] != "local":
        raise UserError("--backend ray runs one training per seed: give --seeds")
    user_errors(check_inputs, cfg)  # config, output directory, env, checkpoint: before work
    res = train(cfg, check=False)
    print(f"trained {cfg.algo} for {res.timesteps} agent steps "
          f"({res.timesteps * cfg.action_repeat} control steps) in {res.wall_time_s:.1f} s")
    print(f"final model: {res.model_path}")
    if res.best_model_path is not None:
        print(f"best model:  {res.best_model_path}")
    return 0


def _run_seeds(cfg: TrainConfig, seeds: tuple[int, ...], opts: dict[str, Any]) -> int:
    """``--seeds``: every run checked first, then one training per seed."""
    from ntsmc_gym.apps.training.sweep import seed_configs, train_seeds
    from ntsmc_gym.apps.training.train import check_inputs

    for c in user_errors(seed_configs, cfg, list(seeds)):
        user_errors(check_inputs, c)
    results = train_seeds(cfg, list(seeds), check=False, **opts)
    for seed, res in zip(seeds, results, strict=True):
        print(f"seed {seed}: {res.timesteps} steps in {res.wall_time_s:.1f} s -> "
              f"{res.model_path}")
    return 0
