"""``ntsmc-gym tune-ukf``: tune the UKF's Q/R diagonals with MCSS (or CSS) on recorded episodes.

``ntsmc-gym tune-ukf --scenario noise --budget 400 --episode-seconds 4 --episode-seeds 0 1 2
--seed 0 --out tuned.json`` writes a tuned-covariance file (``--observer tuned.json`` of the
other commands); ``--filter augmented`` tunes the disturbance-augmented UKF instead. Method
and cost: :mod:`ntsmc_gym.apps.tuning.ukf`.
"""

from __future__ import annotations

import argparse
import sys

from ntsmc_gym.apps.errors import UserError, user_errors
from ntsmc_gym.apps.outputs import check_output_path
from ntsmc_gym.apps.tuning.checks import parse_seeds
from ntsmc_gym.apps.tuning.ukf import UKFTuningConfig, check_ukf_setup, tune_ukf

from . import COMMANDS
from ._common import (
    BUDGET,
    EPISODE_SECONDS,
    MAX_SEEDS,
    SEED,
    WORKERS,
    add_backend_arguments,
    add_env_option_argument,
    add_progress_argument,
    backend_options,
    env_options,
    resolve_workers,
    robot_help,
)

NAME = "tune-ukf"
HELP = COMMANDS[NAME][1]
def seed_list(text: str) -> tuple[int, ...]:
    """argparse type: ``"0,1,2"``, ``"100-109"`` or ``"5"`` -> seeds."""

    try:
        return parse_seeds(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def flatten_seeds(groups: list[tuple[int, ...]]) -> tuple[int, ...]:
    """Seeds given as several arguments (``0 1 2`` or ``0,1 2``), in order."""
    return tuple(s for group in groups for s in group)


class SeedGroups(argparse.Action):
    """``nargs="+"`` action for :func:`seed_list` values: refuses more than ``MAX_SEEDS``
    seeds in all (a seed given twice is refused by the command, :func:`distinct_seeds`)."""

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: list[tuple[int, ...]], option_string: str | None = None) -> None:
        seeds = flatten_seeds(values)
        if len(seeds) > MAX_SEEDS:
            raise argparse.ArgumentError(self, f"{len(seeds)} seeds: at most {MAX_SEEDS}")
        setattr(namespace, self.dest, list(values))


def distinct_seeds(groups: list[tuple[int, ...]], flag: str) -> tuple[int, ...]:
    """The seeds of ``flag``, flattened; :class:`UserError` naming it if one is repeated."""
    seeds = flatten_seeds(groups)
    twice = sorted({s for s in seeds if seeds.count(s) > 1})
    if twice:
        raise UserError(f"{flag}: seeds must be distinct, got {twice[0]} twice in "
                        f"{list(seeds) if len(seeds) <= 20 else '...'}")
    return seeds


def budget_help(default: int, each: str) -> str:
    """The ``--budget`` help of the tuners: range and how a budget is rounded."""
    return (f"{each}, {BUDGET.text} ({default}); evaluated in whole populations of "
            "clip(N // 10, 6, 20) candidates (N // 2 if that leaves one population), so N "
            "rounds down to a multiple of that size, e.g. 40 -> 36 (6 x 6); the run says "
            "so when it rounds")


#: smallest population of each optimizer (scipy's differential evolution needs 5)
MIN_AGENTS = {"de": 5}


def check_population(method: str, budget: int, n_agents: int) -> None:
    """:class:`UserError` naming ``--method`` and ``--budget`` when the population the budget
    gives is too small for the optimizer."""
    need = MIN_AGENTS.get(method, 4)
    if n_agents < need:
        raise UserError(f"--method {method} needs populations of at least {need} candidates; "
                        f"--budget {budget} gives {n_agents}: give --budget {2 * need} or more")


def rounding_note(command: str, budget: int, n_agents: int) -> str | None:
    """The line printed before a tuner whose budget is not a whole number of populations."""
    used = budget // n_agents * n_agents
    if used == budget:
        return None
    return (f"{command}: --budget {budget} runs {used} evaluations ({budget // n_agents} "
            f"populations of {n_agents})")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``tune-ukf``."""
    parser.add_argument("--scenario", default="noise", help="environment scenario (noise)")
    parser.add_argument("--budget", type=BUDGET, default=200,
                        help=budget_help(200, "cost evaluations, each a replay of every "
                                              "episode"))
    parser.add_argument("--out", default="tuned.json", help="output JSON file (tuned.json)")
    parser.add_argument("--cost", choices=("rmse", "nis"), default="rmse",
                        help="rmse: against the simulator's truth (default); nis: truth-free")
    parser.add_argument("--method", choices=("mcss", "css", "cma", "de"), default="mcss",
                        help="optimizer: mcss (default), css, cma (CMA-ES) or de "
                             "(differential evolution); same budget for each")
    parser.add_argument("--workers", type=WORKERS, default=None,
                        help=f"parallel processes, {WORKERS.text} (1; with --backend ray: the "
                             "local Ray's CPUs, all by default); the result does not depend "
                             "on it")
    parser.add_argument("--optimizer-seed", dest="optimizer_seed", type=SEED,
                        default=0, help=f"optimizer seed, {SEED.text} (0)")
    parser.add_argument("--robot", default="puma560", help=robot_help())
    parser.add_argument("--episode-seconds", type=EPISODE_SECONDS, default=2.0,
                        help=f"tuning episode length, {EPISODE_SECONDS.text} (2)")
    parser.add_argument("--episode-seeds", type=seed_list, nargs="+", default=[(0, 1, 2)],
                        metavar="SEEDS", action=SeedGroups,
                        help=f"seeds of the tuning episodes: 0 1 2, 0,1,2 or 0-2 (0 1 2); "
                             f"each from {SEED.text}, at most {MAX_SEEDS}, distinct")
    parser.add_argument("--groups", choices=("arm", "joint", "one"), default="arm",
                        help="sharing of Q/R entries between joints (arm: joints 1-3, 4-6)")
    parser.add_argument("--filter", choices=("ukf", "augmented"), default="ukf",
                        help="ukf: state [q, dq] (default); augmented: [q, dq, d] with the "
                             "joint-torque disturbance d, whose random-walk std is tuned too")
    add_progress_argument(parser)
    add_env_option_argument(parser)
    add_backend_arguments(parser)


def run(args: argparse.Namespace) -> int:
    """Validate every option, tune, write ``--out``, print a summary; 0 on success."""

    config = user_errors(
        UKFTuningConfig, scenario=args.scenario, budget=args.budget,
        seeds=distinct_seeds(args.episode_seeds, "--episode-seeds"), cost=args.cost,
        robot=args.robot,
        episode_seconds=args.episode_seconds, groups=args.groups, filter=args.filter,
        method=args.method,
        optimizer_seed=args.optimizer_seed,
        env_overrides=dict(env_options(args.env, [args.scenario])))
    if not args.out:
        raise UserError("--out must name a file")
    user_errors(check_output_path, args.out, kind="file")
    check_population(config.method, config.budget, int(config.n_agents))
    user_errors(check_ukf_setup, config)
    opts = backend_options(args)  # --backend/--address, checked before any work
    note = rounding_note(NAME, config.budget, int(config.n_agents))
    if note:
        print(note, file=sys.stderr)
    res = tune_ukf(config, workers=resolve_workers(args.workers, opts["backend"]),
                   progress=not args.no_progress, out=args.out, **opts)
    print(f"best {config.cost} cost {res.cost:.6g} after {res.optimizer.nfev} evaluations "
          f"({config.method}, seeds {list(config.seeds)})")
    for name, v in zip(res.names, res.theta, strict=True):
        print(f"  {name} = {v:.3f}")
    print(f"wrote {res.path}")
    return 0
