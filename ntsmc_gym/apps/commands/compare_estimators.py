"""``ntsmc-gym compare-estimators``: a tuned UKF next to the adaptive, oracle, default and
mis-scaled filters on held-out episodes; prints a Markdown table.

``ntsmc-gym compare-estimators --tuned ntsmc_gym/tuned/puma560_noise.json
--episode-seeds 100-109
--episode-seconds 4 --also "NIS-tuned=nis.json" --out table.md``. Rows:
:func:`ntsmc_gym.apps.tuning.compare_estimators`.

``--closed-loop``: instead of replaying recorded data, run each estimator in closed loop under
``--policies`` on every one of ``--scenarios`` (the shipped tuned files of each scenario;
:mod:`ntsmc_gym.apps.evaluation.estimator_study`), e.g. ``ntsmc-gym compare-estimators
--closed-loop --scenarios nominal,noise,disturbance,mismatch,full --policies ctc,nn-ntsmc
--episode-seeds 100-104 --workers 2 --out study.json``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ntsmc_gym.apps.errors import UserError, user_errors
from ntsmc_gym.apps.evaluation import EvalSettings
from ntsmc_gym.apps.evaluation.estimator_study import estimator_study, estimator_study_markdown
from ntsmc_gym.apps.evaluation.runs import check_inputs, progress_bar
from ntsmc_gym.apps.limits import DEFAULT_BATCH
from ntsmc_gym.apps.outputs import atomic_write_json, atomic_write_text, check_output_path
from ntsmc_gym.apps.provenance import provenance, provenance_text
from ntsmc_gym.apps.tuning import tuned_path
from ntsmc_gym.apps.tuning.estimators import check_comparison, compare_estimators, comparison_table

from . import COMMANDS
from ._common import (
    BATCH,
    EPISODE_SECONDS,
    MAX_SEEDS,
    SEED,
    WORKERS,
    Ranged,
    add_env_option_argument,
    add_progress_argument,
    csv_list,
    env_options,
    robot_help,
)
from .tune_ukf import SeedGroups, distinct_seeds, seed_list

NAME = "compare-estimators"
HELP = COMMANDS[NAME][1]
#: factor of the mis-scaled rows (a tuned variance times 1e6 is still a sane variance)
OFF_FACTOR = Ranged(float, 1.0, 1e6, lo_open=True)
DEFAULT_OFF_FACTOR = 100.0
DEFAULT_POLICIES = "ctc,nn-ntsmc"
DEFAULT_SCENARIO = "noise"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``compare-estimators``."""
    parser.add_argument("--tuned", default=None,
                        help="tuned-covariance JSON (default: the committed "
                             "ntsmc_gym/tuned/<robot>_<scenario>.json)")
    parser.add_argument("--episode-seeds", type=seed_list, nargs="+",
                        default=[tuple(range(100, 110))],
                        metavar="SEEDS", action=SeedGroups,
                        help="held-out episode seeds: 100 101, 100,101 or 100-109 (100-109); "
                             f"each from {SEED.text}, at most {MAX_SEEDS}, distinct")
    parser.add_argument("--robot", default="puma560", help=robot_help())
    parser.add_argument("--scenario", default=None,
                        help=f"environment scenario ({DEFAULT_SCENARIO})")
    parser.add_argument("--episode-seconds", type=EPISODE_SECONDS, default=4.0,
                        help=f"episode length, {EPISODE_SECONDS.text} (4)")
    parser.add_argument("--off-factor", type=OFF_FACTOR, default=None,
                        help=f"replay only: factor of the mis-scaled rows, {OFF_FACTOR.text} "
                             f"({DEFAULT_OFF_FACTOR:g})")
    parser.add_argument("--also", action="extend", nargs="+", default=[], metavar="NAME=PATH",
                        help="further tuned files as rows (repeatable)")
    parser.add_argument("--out", default=None,
                        help="also write the table to this file (.json: the numbers as JSON)")
    parser.add_argument("--closed-loop", action="store_true",
                        help="run the estimators in closed loop under --policies on "
                             "--scenarios (default gains) instead of replaying data")
    parser.add_argument("--scenarios", type=csv_list, default=None,
                        help="closed loop: comma-separated scenarios, each once (default: "
                             "--scenario)")
    parser.add_argument("--policies", type=csv_list, default=None,
                        help=f"closed loop: comma-separated policies, each once "
                             f"({DEFAULT_POLICIES})")
    parser.add_argument("--workers", type=WORKERS, default=None,
                        help=f"closed loop: parallel processes, {WORKERS.text} (1); results do "
                             "not depend on it")
    parser.add_argument("--batch", type=BATCH, default=None,
                        help=f"closed loop: episodes in lockstep per process, {BATCH.text} "
                             f"({DEFAULT_BATCH}); results do not depend on it")
    add_env_option_argument(parser)
    add_progress_argument(parser)


def parse_also(items: list[str]) -> dict[str, str]:
    """``["name=path", ...]`` -> ``{name: path}``; :class:`UserError` on a bad item."""
    out: dict[str, str] = {}
    for item in items:
        name, sep, path = item.partition("=")
        if not sep or not name.strip() or not path.strip():
            raise UserError(f"--also expects NAME=PATH, got {item!r}")
        if name.strip() in out:
            raise UserError(f"--also: row name {name.strip()!r} given twice")
        out[name.strip()] = path.strip()
    return out


def _software_line(prov: dict) -> str:
    """The Markdown file's closing line: what produced it (:mod:`ntsmc_gym.apps.provenance`)."""

    return f"\nSoftware: {provenance_text(prov)}.\n"


def run(args: argparse.Namespace) -> int:
    """Validate every option, record and replay, print (and write) the table; 0 on success."""

    if args.closed_loop:
        return run_closed_loop(args)
    for flag, value in (("--scenarios", args.scenarios), ("--policies", args.policies),
                        ("--workers", args.workers), ("--batch", args.batch)):
        if value is not None:
            raise UserError(f"{flag} applies to --closed-loop only (the replay comparison "
                            "runs one --scenario, without policies or workers)")
    off = DEFAULT_OFF_FACTOR if args.off_factor is None else args.off_factor
    args.scenario = args.scenario or DEFAULT_SCENARIO
    tuned = args.tuned if args.tuned is not None else str(tuned_path(args.robot, args.scenario))
    others = parse_also(args.also)
    if args.out is not None:
        user_errors(check_output_path, args.out, kind="file")
    seeds = user_errors(check_comparison, tuned, others,
                        distinct_seeds(args.episode_seeds, "--episode-seeds"),
                        args.robot, args.scenario, args.episode_seconds, off)
    env = env_options(args.env, [args.scenario])
    prov = provenance()
    results = compare_estimators(tuned, seeds, args.robot, args.scenario, args.episode_seconds,
                                 off, others, **dict(env))
    table = comparison_table(results)
    print(table, end="")
    if args.out is not None:
        if Path(args.out).suffix.lower() == ".json":
            atomic_write_json(args.out, {"provenance": prov,
                                         "tuned": tuned, "seeds": list(seeds),
                                         "robot": args.robot, "scenario": args.scenario,
                                         "episode_seconds": args.episode_seconds,
                                         "env_options": dict(env),
                                         "off_factor": off, "rows": results})
        else:
            atomic_write_text(args.out, table + _software_line(prov))
        print(f"wrote {args.out}")
    return 0


def run_closed_loop(args: argparse.Namespace) -> int:
    """``--closed-loop``: every estimator row under every policy and scenario; 0 on success."""

    if args.tuned is not None or args.also:
        raise UserError("--closed-loop uses the shipped tuned files of each scenario; "
                        "--tuned and --also apply to the replay comparison only")
    if args.off_factor is not None:
        raise UserError("--off-factor applies to the replay comparison only (the closed loop "
                        "has no mis-scaled rows)")
    if args.scenarios is not None and args.scenario is not None:
        raise UserError(f"--scenario {args.scenario} and --scenarios: give one (--scenarios "
                        "lists the closed loop's scenarios)")
    scenarios = args.scenarios or [args.scenario or DEFAULT_SCENARIO]
    policies = args.policies or csv_list(DEFAULT_POLICIES)
    workers = 1 if args.workers is None else args.workers
    seeds = distinct_seeds(args.episode_seeds, "--episode-seeds")
    if args.out is not None:
        user_errors(check_output_path, args.out, kind="file")
    env = env_options(args.env, scenarios)
    settings = user_errors(EvalSettings, robot=args.robot, episode_seconds=args.episode_seconds,
                           gains="default", env_options=env)
    user_errors(check_inputs, policies, scenarios, min(seeds), settings)
    prov = provenance()
    study = estimator_study(scenarios, policies, seeds, args.robot, args.episode_seconds,
                            workers, progress=None if args.no_progress
                            else progress_bar("compare-estimators"),
                            batch=DEFAULT_BATCH if args.batch is None else args.batch,
                            env_options=env)
    table = estimator_study_markdown(study)
    print(table, end="")
    if args.out is not None:
        if Path(args.out).suffix.lower() == ".json":
            atomic_write_json(args.out, {"provenance": prov,
                                         "scenarios": scenarios, "policies": policies,
                                         "seeds": list(seeds), "robot": args.robot,
                                         "episode_seconds": args.episode_seconds,
                                         "env_options": dict(env),
                                         "gains": "default", **study})
        else:
            atomic_write_text(args.out, table + _software_line(prov))
        print(f"wrote {args.out}")
    return 0
