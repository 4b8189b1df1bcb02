"""The ``ntsmc-gym`` command: evaluate, compare, train, tune-ukf, bench.

Every subcommand returns an exit code; bad input (unknown policy, scenario or observer,
missing or corrupt checkpoint) prints ``ntsmc-gym: error: ...`` and exits with code 2,
without a traceback.
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
from collections.abc import Sequence

DEFAULT_POLICIES = "pd,ctc,smc,ntsmc,nn-ntsmc,ppo,sac,td3"
DEFAULT_SCENARIOS = "nominal,noise,disturbance,mismatch,full"


class CLIError(Exception):
    """A user error: printed without traceback, exit code 2."""


def _csv_list(text: str) -> list[str]:
    items = [s.strip() for s in text.split(",") if s.strip()]
    if not items:
        raise argparse.ArgumentTypeError(f"expected a comma-separated list, got {text!r}")
    return items


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if v <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return v


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}") from None
    if not v > 0 or v == float("inf"):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return v


def _add_env_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--robot", default="puma560", help="puma560 (default), ur5 or a URDF path")
    p.add_argument("--episode-seconds", type=_positive_float, default=None,
                   help="episode length, s (default: the scenario's, 4 s)")
    p.add_argument("--seed", type=int, default=0, help="first episode seed (0)")
    p.add_argument("--workers", type=_positive_int, default=None,
                   help="parallel processes (1; 2 with compare --quick); results do not "
                        "depend on it")
    p.add_argument("--delta", type=_positive_float, default=None,
                   help="settling band, rad (0.01)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ntsmc-gym",
        description="NN-NTSMC, classical controllers and SB3 baselines on a simulated 6-DOF arm.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    ev = sub.add_parser("evaluate", help="run one policy over seeds on one scenario")
    ev.add_argument("--policy", required=True,
                    help="pd, ctc, smc, ntsmc, ntsmc-sat, nn-ntsmc, ppo, sac, td3 or an SB3 .zip")
    ev.add_argument("--observer", default="adaptive",
                    help="none, fd, fixed, adaptive (default), oracle or a tuned .json")
    ev.add_argument("--scenario", default="full",
                    help="nominal, noise, disturbance, mismatch, full (default)")
    ev.add_argument("--episodes", type=_positive_int, default=10)
    ev.add_argument("--out", default="results", help="output directory (results/)")
    ev.add_argument("--render", action="store_true",
                    help="also write a GIF of the first episode (render_mode='rgb_array')")
    _add_env_args(ev)

    cp = sub.add_parser("compare", help="every policy on every scenario, with a Markdown report")
    cp.add_argument("--policies", type=_csv_list, default=_csv_list(DEFAULT_POLICIES))
    cp.add_argument("--scenarios", type=_csv_list, default=_csv_list(DEFAULT_SCENARIOS))
    cp.add_argument("--episodes", type=_positive_int, default=None,
                    help="episodes per policy and scenario (5; 2 with --quick)")
    cp.add_argument("--observer", default="adaptive")
    cp.add_argument("--quick", action="store_true",
                    help="2 episodes of 2 s per cell unless given: a few minutes")
    cp.add_argument("--out", default="results/compare")
    _add_env_args(cp)

    tr = sub.add_parser("train", help="train an SB3 baseline (PPO, SAC, TD3)")
    tr.add_argument("--algo", required=True, choices=("ppo", "sac", "td3"))
    tr.add_argument("--scenario", default="full")
    tr.add_argument("--observer", default="adaptive")
    tr.add_argument("--robot", default="puma560")
    tr.add_argument("--timesteps", type=_positive_int, required=True,
                    help="total environment steps (with --resume: the total to reach)")
    tr.add_argument("--out", required=True, help="output directory")
    tr.add_argument("--seed", type=int, default=0)
    tr.add_argument("--n-envs", type=_positive_int, default=1,
                    help="parallel environments (SubprocVecEnv when > 1)")
    tr.add_argument("--resume", default=None, help="checkpoint .zip to continue from")
    tr.add_argument("--episode-seconds", type=_positive_float, default=None)
    tr.add_argument("--eval-freq", type=int, default=20_000,
                    help="steps between evaluations, best model kept (20000; 0: none)")
    tr.add_argument("--eval-episodes", type=_positive_int, default=5)
    tr.add_argument("--checkpoint-freq", type=int, default=50_000,
                    help="steps between checkpoints (50000; 0: none)")
    tr.add_argument("--no-progress", action="store_true")

    tu = sub.add_parser("tune-ukf", help="tune the UKF's Q/R with MCSS")
    try:
        from ntsmc_gym.apps import tuning  # lazy: only to describe its options

        tuning.add_cli_arguments(tu)
    except ImportError as exc:  # pragma: no cover - tuning module missing
        tu.set_defaults(_tuning_error=str(exc))

    be = sub.add_parser("bench", help="run a benchmark (ntsmc_gym/bench/<NAME>.py)")
    be.add_argument("name", nargs="?", default=None,
                    help="benchmark name (omit to list them)")
    be.add_argument("bench_args", nargs=argparse.REMAINDER, help="arguments of the benchmark")
    return parser


# ---------------------------------------------------------------------------- commands
def _cmd_evaluate(args: argparse.Namespace, argv: Sequence[str]) -> int:
    from ntsmc_gym.apps.evaluation import EvalSettings, evaluate_command

    settings = EvalSettings(robot=args.robot, observer=args.observer,
                            episode_seconds=args.episode_seconds,
                            **({"delta": args.delta} if args.delta else {}))
    evaluate_command(policy=args.policy, scenario=args.scenario, episodes=args.episodes,
                     seed=args.seed, out=args.out, settings=settings, workers=args.workers or 1,
                     render=args.render, command=_command_line(argv))
    return 0


def _cmd_compare(args: argparse.Namespace, argv: Sequence[str]) -> int:
    from ntsmc_gym.apps.evaluation import EvalSettings, compare_command

    episodes = args.episodes if args.episodes is not None else (2 if args.quick else 5)
    seconds = args.episode_seconds
    if seconds is None and args.quick:
        seconds = 2.0
    workers = args.workers
    if workers is None:
        workers = min(2, os.cpu_count() or 1) if args.quick else 1
    settings = EvalSettings(robot=args.robot, observer=args.observer, episode_seconds=seconds,
                            **({"delta": args.delta} if args.delta else {}))
    compare_command(policies=args.policies, scenarios=args.scenarios, episodes=episodes,
                    seed=args.seed, out=args.out, settings=settings, workers=workers,
                    command=_command_line(argv))
    return 0


def _cmd_train(args: argparse.Namespace, argv: Sequence[str]) -> int:
    from ntsmc_gym.apps.training import TrainConfig, train

    for name in ("eval_freq", "checkpoint_freq"):
        if getattr(args, name) < 0:
            raise CLIError(f"--{name.replace('_', '-')} must be >= 0, got {getattr(args, name)}")
    _check_observer(args.observer)
    cfg = TrainConfig(algo=args.algo, out=args.out, timesteps=args.timesteps,
                      scenario=args.scenario, observer=args.observer, robot=args.robot,
                      seed=args.seed, n_envs=args.n_envs, resume=args.resume,
                      episode_seconds=args.episode_seconds, eval_freq=args.eval_freq,
                      eval_episodes=args.eval_episodes, checkpoint_freq=args.checkpoint_freq,
                      progress=not args.no_progress)
    if args.resume is not None:
        from ntsmc_gym.apps.evaluation.predictors import check_checkpoint

        check_checkpoint(args.resume)
    res = train(cfg)
    print(f"trained {args.algo} for {res.timesteps} steps in {res.wall_time_s:.1f} s")
    print(f"final model: {res.model_path}")
    if res.best_model_path is not None:
        print(f"best model:  {res.best_model_path}")
    return 0


def _cmd_tune(args: argparse.Namespace, argv: Sequence[str]) -> int:
    if getattr(args, "_tuning_error", None):
        raise CLIError(f"tune-ukf is unavailable: {args._tuning_error}")
    from ntsmc_gym.apps import tuning

    return int(tuning.run_from_args(args) or 0)


def _cmd_bench(args: argparse.Namespace, argv: Sequence[str]) -> int:
    try:
        from ntsmc_gym.apps import bench
    except ImportError as exc:
        raise CLIError(f"benchmarks are unavailable: {exc}") from None
    if not hasattr(bench, "main"):
        raise CLIError("ntsmc_gym.apps.bench has no main(argv)")
    argv_b = [] if args.name is None else [args.name, *args.bench_args]
    return int(bench.main(argv_b) or 0)


def _check_observer(name: str) -> None:
    from pathlib import Path

    from ntsmc_gym.wrappers import OBSERVERS

    if name in OBSERVERS:
        return
    if Path(name).suffix == ".json":
        if not Path(name).is_file():
            raise CLIError(f"tuned-covariance file {name!r} does not exist")
        return
    raise CLIError(f"unknown observer {name!r}: expected one of {list(OBSERVERS)} or a tuned "
                   ".json file")


def _command_line(argv: Sequence[str]) -> str:
    return "ntsmc-gym " + " ".join(shlex.quote(a) for a in argv)


_COMMANDS = {"evaluate": _cmd_evaluate, "compare": _cmd_compare, "train": _cmd_train,
             "tune-ukf": _cmd_tune, "bench": _cmd_bench}


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code (2 on a user error)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)  # argparse itself exits with 2 on bad syntax
    try:
        if args.command in ("evaluate", "compare"):
            _check_observer(args.observer)
        return _COMMANDS[args.command](args, argv)
    except CLIError as exc:
        print(f"ntsmc-gym: error: {exc}", file=sys.stderr)
        return 2
    except (ValueError, FileNotFoundError) as exc:
        print(f"ntsmc-gym: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("ntsmc-gym: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
