"""``ntsmc-gym train``: train (or resume) an SB3 baseline on the task."""

from __future__ import annotations

import argparse
import json
from typing import TYPE_CHECKING, Any

from ntsmc_gym.apps.errors import UserError, user_errors
from ntsmc_gym.apps.registry import ALGORITHMS
from ntsmc_gym.apps.training import TrainConfig, check_inputs, train
from ntsmc_gym.apps.training.config import HYPERPARAMS, check_hyperparam
from ntsmc_gym.apps.training.sweep import seed_configs, train_seeds
from ntsmc_gym.wrappers import TrackingConfig
from ntsmc_gym.wrappers.reward import TrackingRewardConfig

from . import COMMANDS
from ._common import (
    ACTION_REPEAT,
    EPISODE_SECONDS,
    EPISODES,
    N_ENVS,
    SEED,
    STEP_COUNT,
    TIMESTEPS,
    Ranged,
    add_backend_arguments,
    add_env_option_argument,
    add_progress_argument,
    backend_options,
    env_options,
    observer_help,
    robot_help,
    scenario_help,
)
from .tune_ukf import seed_list

if TYPE_CHECKING:
    from ntsmc_gym.apps.training import TrainConfig

NAME = "train"
HELP = COMMANDS[NAME][1]
#: the env's reward knobs and the residual authority, as the CLI accepts them
REWARD_ERROR_SCALE = Ranged(float, 0.0, 10.0, lo_open=True, unit="rad")
REWARD_EFFORT_WEIGHT = Ranged(float, 0.0, 100.0)
ALPHA = Ranged(float, 0.0, 1.0, lo_open=True)
TORCH_THREADS = Ranged(int, 1, 64)
#: defaults of the options that only apply with another one (``None`` = not given)
DEFAULT_ALPHA = 0.1
DEFAULT_BASE_GAINS = "tuned"
DEFAULT_EVAL_EPISODES = 5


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
    p.add_argument("--algo", required=True, choices=ALGORITHMS)
    p.add_argument("--scenario", default="full", help=scenario_help("full"))
    p.add_argument("--observer", default="adaptive", help=observer_help())
    p.add_argument("--robot", default="puma560", help=robot_help())
    p.add_argument("--timesteps", type=TIMESTEPS, required=True,
                   help=f"total agent steps, {TIMESTEPS.text}, each --action-repeat control "
                        "steps (with --resume: the total to reach)")
    p.add_argument("--out", required=True,
                   help="output directory: new or empty (or the run's own with --resume)")
    p.add_argument("--seed", type=SEED, default=None,
                   help=f"seed of the learner and of the training episodes, {SEED.text} (0)")
    p.add_argument("--n-envs", type=N_ENVS, default=1,
                   help=f"training environments, stepped in lockstep as rows of one vector "
                        f"env in this process when > 1, {N_ENVS.text} ({N_ENVS.why})")
    p.add_argument("--resume", default=None,
                   help="checkpoint .pt to continue from (its .json record, statistics and "
                        "agent record beside it; a legacy SB3 .zip too)")
    p.add_argument("--episode-seconds", type=EPISODE_SECONDS, default=None,
                   help=f"episode length, {EPISODE_SECONDS.text} (default: the scenario's, "
                        "4 s)")
    p.add_argument("--eval-freq", type=STEP_COUNT, default=20_000,
                   help=f"steps between evaluations, best model kept, {STEP_COUNT.text} "
                        "(20000; 0: none)")
    p.add_argument("--eval-episodes", type=EPISODES, default=None,
                   help=f"episodes per evaluation, seeds 10000, 10001, ..., {EPISODES.text} "
                        f"({DEFAULT_EVAL_EPISODES}; not with --eval-freq 0)")
    p.add_argument("--checkpoint-freq", type=STEP_COUNT, default=50_000,
                   help=f"steps between checkpoints, {STEP_COUNT.text} (50000; 0: none)")
    p.add_argument("--hyperparam", type=hyperparam, action="append", default=[],
                   metavar="NAME=VALUE",
                   help="override one hyper-parameter (repeatable, each name once; VALUE "
                        "as JSON, checked against the algorithm's range), e.g. gamma=0.999")
    p.add_argument("--reward-error-scale", type=REWARD_ERROR_SCALE, default=0.1,
                   help=f"reward error scale, {REWARD_ERROR_SCALE.text} (0.1)")
    p.add_argument("--reward-effort-weight", type=REWARD_EFFORT_WEIGHT, default=0.01,
                   help=f"reward effort weight, {REWARD_EFFORT_WEIGHT.text} (0.01)")
    p.add_argument("--torch-threads", type=TORCH_THREADS, default=1,
                   help=f"torch intra-op threads, {TORCH_THREADS.text} (1)")
    p.add_argument("--base", default=None,
                   help="residual RL: the base controller (pd, pid, ctc, ...); the agent "
                        "adds alpha·a·tau_max to its torque (default: pure torque agent)")
    p.add_argument("--base-gains", default=None,
                   help="with --base: the base's gains: tuned (shipped file if any; "
                        "default), default, or a directory of gains files; recorded in the "
                        "checkpoint")
    p.add_argument("--alpha", type=ALPHA, default=None,
                   help=f"with --base: residual authority, fraction of tau_max, {ALPHA.text} "
                        f"({DEFAULT_ALPHA})")
    p.add_argument("--action-repeat", type=ACTION_REPEAT, default=4,
                   help=f"control steps per agent decision, {ACTION_REPEAT.text} and at most "
                        "one episode's steps (4: 125 Hz at 500 Hz control)")
    p.add_argument("--tracking", type=hyperparam, action="append", default=[],
                   metavar="NAME=VALUE",
                   help="TrackingObservation option (repeatable, each name once), e.g. "
                        "e_scale=0.005")
    p.add_argument("--reward", type=hyperparam, action="append", default=[],
                   metavar="NAME=VALUE",
                   help="TrackingReward option (repeatable, each name once), e.g. "
                        "action_rate_weight=0.1")
    add_progress_argument(p)
    add_env_option_argument(p)
    p.add_argument("--seeds", type=seed_list, default=None, metavar="SEEDS",
                   help="one training per seed (0,1,2 or 0-2, each once) into "
                        "OUT/seed_<seed>, instead of --seed; with --backend ray the runs are "
                        "Ray tasks")
    add_backend_arguments(p)


def _options(pairs: list[tuple[str, object]], flag: str) -> dict[str, object]:
    """``NAME=VALUE`` pairs of a repeatable option as a dict; a name given twice is refused."""
    out: dict[str, object] = {}
    for name, value in pairs:
        if name in out:
            raise UserError(f"{flag} {name} given twice ({name}={json.dumps(out[name])} and "
                            f"{name}={json.dumps(value)}): give each name once")
        out[name] = value
    return out


def _check_combinations(args: argparse.Namespace) -> None:
    """Options that only mean something with another one, and the action repeat against the
    episode length: :class:`UserError` naming the flags."""
    for flag, value in (("--alpha", args.alpha), ("--base-gains", args.base_gains)):
        if value is not None and args.base is None:
            raise UserError(f"{flag} {value} only applies to a residual agent: give --base "
                            "(the base controller), or leave it out")
    if args.eval_episodes is not None and args.eval_freq == 0:
        raise UserError(f"--eval-episodes {args.eval_episodes} with --eval-freq 0: there are "
                        "no evaluations; leave one of them out")
    if args.seed is not None and args.seeds is not None:
        raise UserError(f"--seed {args.seed} and --seeds: give one (--seeds runs one training "
                        "per seed)")


def _check_hyperparams(algo: str, pairs: dict[str, object]) -> None:
    for name, value in pairs.items():
        try:
            check_hyperparam(algo, name, value)
        except ValueError as exc:
            raise UserError(f"--hyperparam {name}={json.dumps(value)}: {exc}") from None


def _check_agent_options(tracking: dict[str, object], reward: dict[str, object],
                         gamma: object) -> None:
    """``--tracking`` and ``--reward`` values through their wrappers' own checks
    (:class:`UserError` naming the flag and the option)."""

    for name, value in tracking.items():
        if name not in TrackingConfig.__dataclass_fields__:
            raise UserError(f"--tracking {name}: unknown option; valid: "
                            f"{sorted(TrackingConfig.__dataclass_fields__)}")
        try:
            TrackingConfig(**{name: value})
        except ValueError as exc:
            raise UserError(f"--tracking {name}={json.dumps(value)}: {exc}") from None
    if not reward or "gamma" in reward:  # gamma: the hyper-parameter's (TrainConfig says so)
        return
    fields = TrackingRewardConfig.__dataclass_fields__
    unknown = sorted(set(reward) - set(fields))
    if unknown:
        raise UserError(f"--reward {unknown[0]}: unknown option; valid: "
                        f"{sorted(set(fields) - {'gamma'})}")
    try:
        TrackingRewardConfig(**reward, gamma=gamma)
    except ValueError as exc:
        given = " ".join(f"{k}={json.dumps(v)}" for k, v in reward.items())
        raise UserError(f"--reward {given}: {exc}") from None


def run(args: argparse.Namespace) -> int:
    _check_combinations(args)
    hyperparams = _options(args.hyperparam, "--hyperparam")
    _check_hyperparams(args.algo, hyperparams)
    _check_agent_options(_options(args.tracking, "--tracking"), _options(args.reward, "--reward"),
                         hyperparams.get("gamma", HYPERPARAMS[args.algo]["gamma"]))
    cfg = TrainConfig(algo=args.algo, out=args.out, timesteps=args.timesteps,
                      scenario=args.scenario, observer=args.observer, robot=args.robot,
                      seed=0 if args.seed is None else args.seed, n_envs=args.n_envs,
                      resume=args.resume,
                      episode_seconds=args.episode_seconds, eval_freq=args.eval_freq,
                      eval_episodes=(DEFAULT_EVAL_EPISODES if args.eval_episodes is None
                                     else args.eval_episodes),
                      checkpoint_freq=args.checkpoint_freq,
                      reward_error_scale=args.reward_error_scale,
                      reward_effort_weight=args.reward_effort_weight,
                      hyperparams=hyperparams, progress=not args.no_progress,
                      torch_threads=args.torch_threads, base=args.base,
                      base_gains=DEFAULT_BASE_GAINS if args.base_gains is None
                      else args.base_gains,
                      alpha=DEFAULT_ALPHA if args.alpha is None else args.alpha,
                      action_repeat=args.action_repeat,
                      tracking=_options(args.tracking, "--tracking"),
                      reward=_options(args.reward, "--reward"),
                      env=dict(env_options(args.env, [args.scenario],
                                           reserved=("reward_error_scale",
                                                     "reward_effort_weight"))))
    steps = user_errors(cfg.episode_steps)
    if cfg.action_repeat > steps:
        raise UserError(f"--action-repeat {cfg.action_repeat} exceeds the {steps} control "
                        "steps of an episode (--episode-seconds x 500 Hz): give at most "
                        f"{steps}")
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

    for c in user_errors(seed_configs, cfg, list(seeds)):
        user_errors(check_inputs, c)
    results = train_seeds(cfg, list(seeds), check=False, **opts)
    for seed, res in zip(seeds, results, strict=True):
        print(f"seed {seed}: {res.timesteps} steps in {res.wall_time_s:.1f} s -> "
              f"{res.model_path}")
    return 0
