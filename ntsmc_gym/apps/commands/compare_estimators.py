"""``ntsmc-gym compare-estimators``: a tuned UKF next to the adaptive, oracle, default and
mis-scaled filters on held-out episodes; prints a Markdown table.

``ntsmc-gym compare-estimators --tuned ntsmc_gym/tuned/puma560_noise.json --seeds 100-109
--episode-seconds 4 --also "NIS-tuned=nis.json" --out table.md``. Rows:
:func:`ntsmc_gym.apps.tuning.compare_estimators`.

``--closed-loop``: instead of replaying recorded data, run each estimator in closed loop under
``--policies`` on every one of ``--scenarios`` (the shipped tuned files of each scenario;
:mod:`ntsmc_gym.apps.evaluation.estimator_study`), e.g. ``ntsmc-gym compare-estimators
--closed-loop --scenarios nominal,noise,disturbance,mismatch,full --policies ctc,nn-ntsmc
--seeds 100-104 --workers 2 --out study.json``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ntsmc_gym.apps.errors import UserError, user_errors

from ._common import csv_list, positive_float, positive_int
from .tune_ukf import flatten_seeds, seed_list

NAME = "compare-estimators"
HELP = "compare a tuned UKF with the adaptive, oracle and mis-scaled filters"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``compare-estimators``."""
    parser.add_argument("--tuned", default=None,
                        help="tuned-covariance JSON (default: the committed "
                             "ntsmc_gym/tuned/<robot>_<scenario>.json)")
    parser.add_argument("--seeds", type=seed_list, nargs="+", default=[tuple(range(100, 110))],
                        metavar="SEEDS",
                        help="held-out episode seeds: 100 101, 100,101 or 100-109 (100-109)")
    parser.add_argument("--robot", default="puma560", help="puma560 (default), ur5 or a URDF")
    parser.add_argument("--scenario", default="noise", help="environment scenario (noise)")
    parser.add_argument("--episode-seconds", type=positive_float, default=4.0,
                        help="episode length, s (4)")
    parser.add_argument("--off-factor", type=positive_float, default=100.0,
                        help="factor of the mis-scaled rows (100)")
    parser.add_argument("--also", action="extend", nargs="+", default=[], metavar="NAME=PATH",
                        help="further tuned files as rows (repeatable)")
    parser.add_argument("--out", default=None,
                        help="also write the table to this file (.json: the numbers as JSON)")
    parser.add_argument("--closed-loop", action="store_true",
                        help="run the estimators in closed loop under --policies on "
                             "--scenarios (default gains) instead of replaying data")
    parser.add_argument("--scenarios", type=csv_list, default=None,
                        help="closed loop: comma-separated scenarios (default: --scenario)")
    parser.add_argument("--policies", type=csv_list, default=csv_list("ctc,nn-ntsmc"),
                        help="closed loop: comma-separated policies (ctc,nn-ntsmc)")
    parser.add_argument("--workers", type=positive_int, default=1,
                        help="closed loop: parallel processes (1); results do not depend on it")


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


def run(args: argparse.Namespace) -> int:
    """Validate every option, record and replay, print (and write) the table; 0 on success."""
    from ntsmc_gym.apps.outputs import atomic_write_json, atomic_write_text, check_output_path
    from ntsmc_gym.apps.tuning import tuned_path
    from ntsmc_gym.apps.tuning.estimators import (
        check_comparison,
        compare_estimators,
        comparison_table,
    )

    if args.closed_loop:
        return run_closed_loop(args)
    tuned = args.tuned if args.tuned is not None else str(tuned_path(args.robot, args.scenario))
    others = parse_also(args.also)
    if args.out is not None:
        user_errors(check_output_path, args.out, kind="file")
    seeds = user_errors(check_comparison, tuned, others, flatten_seeds(args.seeds), args.robot,
                        args.scenario, args.episode_seconds, args.off_factor)
    results = compare_estimators(tuned, seeds, args.robot, args.scenario, args.episode_seconds,
                                 args.off_factor, others)
    table = comparison_table(results)
    print(table, end="")
    if args.out is not None:
        if Path(args.out).suffix.lower() == ".json":
            atomic_write_json(args.out, {"tuned": tuned, "seeds": list(seeds),
                                         "robot": args.robot, "scenario": args.scenario,
                                         "episode_seconds": args.episode_seconds,
                                         "off_factor": args.off_factor, "rows": results})
        else:
            atomic_write_text(args.out, table)
        print(f"wrote {args.out}")
    return 0


def run_closed_loop(args: argparse.Namespace) -> int:
    """``--closed-loop``: every estimator row under every policy and scenario; 0 on success."""
    from ntsmc_gym.apps.evaluation import EvalSettings
    from ntsmc_gym.apps.evaluation.estimator_study import (
        estimator_study,
        estimator_study_markdown,
    )
    from ntsmc_gym.apps.evaluation.runs import check_inputs, progress_bar
    from ntsmc_gym.apps.outputs import atomic_write_json, atomic_write_text, check_output_path

    if args.tuned is not None or args.also:
        raise UserError("--closed-loop uses the shipped tuned files of each scenario; "
                        "--tuned and --also apply to the replay comparison only")
    scenarios = args.scenarios or [args.scenario]
    seeds = flatten_seeds(args.seeds)
    if args.out is not None:
        user_errors(check_output_path, args.out, kind="file")
    settings = user_errors(EvalSettings, robot=args.robot, episode_seconds=args.episode_seconds,
                           gains="default")
    user_errors(check_inputs, args.policies, scenarios, min(seeds), settings)
    study = estimator_study(scenarios, args.policies, seeds, args.robot, args.episode_seconds,
                            args.workers, progress=progress_bar("compare-estimators"))
    table = estimator_study_markdown(study)
    print(table, end="")
    if args.out is not None:
        if Path(args.out).suffix.lower() == ".json":
            atomic_write_json(args.out, {"scenarios": scenarios, "policies": args.policies,
                                         "seeds": list(seeds), "robot": args.robot,
                                         "episode_seconds": args.episode_seconds,
                                         "gains": "default", **study})
        else:
            atomic_write_text(args.out, table)
        print(f"wrote {args.out}")
    return 0
