"""``ntsmc-gym tune-ukf``: tune the UKF's Q/R diagonals with MCSS (or CSS) on recorded episodes.

``ntsmc-gym tune-ukf --scenario noise --budget 400 --episode-seconds 4 --episode-seeds 0 1 2
--seed 0 --out tuned.json`` writes a tuned-covariance file (``--observer tuned.json`` of the
other commands); ``--filter augmented`` tunes the disturbance-augmented UKF instead. Method
and cost: :mod:`ntsmc_gym.apps.tuning.ukf`.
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

NAME = "tune-ukf"
HELP = "tune the UKF's Q/R with MCSS on recorded episodes"


def seed_list(text: str) -> tuple[int, ...]:
    """argparse type: ``"0,1,2"``, ``"100-109"`` or ``"5"`` -> seeds."""
    from ntsmc_gym.apps.tuning.checks import parse_seeds

    try:
        return parse_seeds(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def flatten_seeds(groups: list[tuple[int, ...]]) -> tuple[int, ...]:
    """Seeds given as several arguments (``0 1 2`` or ``0,1 2``), in order."""
    return tuple(s for group in groups for s in group)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``tune-ukf``."""
    parser.add_argument("--scenario", default="noise", help="environment scenario (noise)")
    parser.add_argument("--budget", type=positive_int, default=200,
                        help="cost evaluations, >= 4 (200); each replays every episode")
    parser.add_argument("--out", default="tuned.json", help="output JSON file (tuned.json)")
    parser.add_argument("--cost", choices=("rmse", "nis"), default="rmse",
                        help="rmse: against the simulator's truth (default); nis: truth-free")
    parser.add_argument("--method", choices=("mcss", "css", "cma", "de"), default="mcss",
                        help="optimizer: mcss (default), css, cma (CMA-ES) or de "
                             "(differential evolution); same budget for each")
    parser.add_argument("--workers", type=positive_int, default=None,
                        help="parallel processes (1; with --backend ray: the local Ray's CPUs, "
                             "all by default); the result does not depend on it")
    parser.add_argument("--seed", "--optimizer-seed", dest="optimizer_seed", type=nonnegative_int,
                        default=0, help="optimizer seed (0)")
    parser.add_argument("--robot", default="puma560", help="puma560 (default), ur5 or a URDF")
    parser.add_argument("--episode-seconds", type=positive_float, default=2.0,
                        help="tuning episode length, s (2)")
    parser.add_argument("--episode-seeds", type=seed_list, nargs="+", default=[(0, 1, 2)],
                        metavar="SEEDS",
                        help="seeds of the tuning episodes: 0 1 2, 0,1,2 or 0-2 (0 1 2)")
    parser.add_argument("--groups", choices=("arm", "joint", "one"), default="arm",
                        help="sharing of Q/R entries between joints (arm: joints 1-3, 4-6)")
    parser.add_argument("--filter", choices=("ukf", "augmented"), default="ukf",
                        help="ukf: state [q, dq] (default); augmented: [q, dq, d] with the "
                             "joint-torque disturbance d, whose random-walk std is tuned too")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_backend_arguments(parser)


def run(args: argparse.Namespace) -> int:
    """Validate every option, tune, write ``--out``, print a summary; 0 on success."""
    from ntsmc_gym.apps.outputs import check_output_path
    from ntsmc_gym.apps.tuning.ukf import UKFTuningConfig, check_ukf_setup, tune_ukf

    config = user_errors(
        UKFTuningConfig, scenario=args.scenario, budget=args.budget,
        seeds=flatten_seeds(args.episode_seeds), cost=args.cost, robot=args.robot,
        episode_seconds=args.episode_seconds, groups=args.groups, filter=args.filter,
        method=args.method,
        optimizer_seed=args.optimizer_seed)
    if not args.out:
        raise UserError("--out must name a file")
    user_errors(check_output_path, args.out, kind="file")
    user_errors(check_ukf_setup, config)
    opts = backend_options(args)  # --backend/--address, checked before any work
    res = tune_ukf(config, workers=resolve_workers(args.workers, opts["backend"]),
                   progress=not args.no_progress, out=args.out, **opts)
    print(f"best {config.cost} cost {res.cost:.6g} after {res.optimizer.nfev} evaluations "
          f"({config.method}, seeds {list(config.seeds)})")
    for name, v in zip(res.names, res.theta, strict=True):
        print(f"  {name} = {v:.3f}")
    print(f"wrote {res.path}")
    return 0
