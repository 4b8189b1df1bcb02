"""``ntsmc-gym bench optim --suite ukf``: the optimizers on the real 6-D UKF tuning cost.

MCSS, CSS, CMA-ES and DE (swarm-sized population) at equal budgets on
:class:`ntsmc_gym.apps.tuning.UKFTuningCost` evaluated on recorded ``noise`` episodes; the
table gives each run's best cost and the evaluations it needed to come within a fraction of
the best cost any run found.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable

import numpy as np

from ntsmc_gym.apps.commands._common import BUDGET, EPISODE_SECONDS, SEED, Ranged, UniqueList
from ntsmc_gym.apps.outputs import atomic_write_text, check_output_path
from ntsmc_gym.apps.tuning import CovarianceParameterization, UKFTuningCost, record_episodes

from .bbob_methods import METHOD_LABELS as LABELS
from .bbob_methods import BudgetedObjective, cma_available, run_method
from .report import emit, fmt, summary

UKF_METHODS = ("mcss", "css", "cmaes", "de_n")


def run_ukf_task(budget: int, optimizer_seeds: list[int], episode_seeds: list[int],
                 episode_seconds: float, methods: list[str], n_agents: int = 20,
                 cost_kind: str = "rmse", log: Callable[[str], None] | None = None) -> dict:
    """Every method on the UKF tuning cost (recorded once), ``budget`` evaluations per run.

    Returns ``{"dim", "names", "runs": {method: [{"seed", "best", "nfev", "trace",
    "seconds"}, ...]}}``; the evaluations of a population are made one by one, in order.
    """


    episodes = record_episodes(episode_seeds, "puma560", "noise", episode_seconds)
    param = CovarianceParameterization.for_spec(episodes[0].spec, "arm")
    cost = UKFTuningCost(episodes, param, cost_kind)

    def batch(x: np.ndarray) -> np.ndarray:
        return np.array([cost(xi) for xi in x], dtype=float)

    runs: dict[str, list[dict]] = {m: [] for m in methods}
    for seed in optimizer_seeds:
        for m in methods:
            obj = BudgetedObjective(batch, param.bounds(), budget, keep_trace=True)
            t0 = time.perf_counter()
            run_method(m, obj, seed, n_agents)
            runs[m].append({"seed": seed, "best": obj.best_f, "nfev": obj.nfev,
                            "x": obj.best_x.tolist(), "trace": obj.trace,
                            "seconds": time.perf_counter() - t0})
            if log is not None:
                log(f"ukf: {m} seed {seed}: {obj.best_f:.6g} ({obj.nfev} evaluations, "
                    f"{time.perf_counter() - t0:.0f} s)")
    return {"dim": param.dim, "names": param.names, "runs": runs}


def _evals_to(trace: list[float], level: float) -> int | None:
    hit = np.nonzero(np.asarray(trace) <= level)[0]
    return int(hit[0]) + 1 if hit.size else None


def ukf_table(res: dict, budget: int, within: float = 1e-3) -> str:
    """Markdown table: per method the best cost of each seed, median, worst, the median at
    half the budget, and the evaluations to come within ``within`` (relative) of the best
    cost any run found."""

    runs = res["runs"]
    best_any = min(r["best"] for rs in runs.values() for r in rs)
    level = best_any * (1.0 + within)
    pct = f"{100 * within:g} %"
    seeds = [r["seed"] for r in next(iter(runs.values()))]
    half = budget // 2
    lines = ["| method | " + " | ".join(f"seed {s}" for s in seeds)
             + f" | median | worst | median at {half} evals"
             + f" | evals to within {pct} of best (median) | runs within {pct} |",
             "|---|" + "---|" * (len(seeds) + 5)]
    for m, rs in runs.items():
        best = [r["best"] for r in rs]
        mid = [r["trace"][half - 1] for r in rs if len(r["trace"]) >= half]
        to = [_evals_to(r["trace"], level) for r in rs]
        hit = [t for t in to if t is not None]
        med_to = f"{np.median(hit):.0f}" if len(hit) == len(to) else (
            f">{budget}" if not hit else f"{np.median(hit):.0f} ({len(hit)} runs)")
        lines.append(f"| {LABELS[m]} | "
                     + " | ".join(f"{b:.5f}" for b in best)
                     + f" | {np.median(best):.5f} | {max(best):.5f} | "
                     + (f"{np.median(mid):.5f}" if mid else "n/a")
                     + f" | {med_to} | {len(hit)}/{len(to)} |")
    lines.append("")
    lines.append(f"Best cost found by any run: {best_any:.5f}; {pct} level {level:.5f}.")
    return "\n".join(lines) + "\n"


#: optimizer seeds and population of the UKF suite
SEED_COUNT = Ranged(int, 1, 100)
AGENTS = Ranged(int, 4, 1000)


def ukf_main(argv: list[str] | None = None) -> int:
    """``--suite ukf``: the optimizers on the real 6-D UKF tuning cost."""

    parser = argparse.ArgumentParser(
        prog="ntsmc-gym bench optim --suite ukf",
        description="MCSS, CSS, CMA-ES and DE on the 6-D UKF tuning cost (ntsmc-gym "
                    "tune-ukf's cost on recorded puma560 'noise' episodes) at equal budgets.")
    parser.add_argument("--suite", choices=["ukf"], default="ukf", help=argparse.SUPPRESS)
    parser.add_argument("--budget", type=BUDGET, default=400,
                        help=f"evaluations per run, {BUDGET.text} (400)")
    parser.add_argument("--seeds", type=SEED_COUNT, default=3,
                        help=f"optimizer seeds 0..n-1, {SEED_COUNT.text} (3)")
    parser.add_argument("--episode-seeds", type=SEED, nargs="+", default=[0], action=UniqueList,
                        help=f"seeds of the recorded tuning episodes, each {SEED.text}, "
                             "distinct (default 0)")
    parser.add_argument("--episode-seconds", type=EPISODE_SECONDS, default=0.6,
                        help=f"length of each episode, {EPISODE_SECONDS.text} (default 0.6)")
    parser.add_argument("--methods", nargs="+", default=list(UKF_METHODS),
                        choices=list(LABELS), action=UniqueList)
    parser.add_argument("--n-agents", type=AGENTS, default=20,
                        help=f"population size, {AGENTS.text} (20)")
    parser.add_argument("--cost", choices=["rmse", "nis"], default="rmse")
    parser.add_argument("--out", default=None, help="also write the table to this file")
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    args = parser.parse_args(argv)
    if args.seeds < 1 or args.n_agents < 4 or args.budget < args.n_agents:
        parser.error("need --seeds >= 1, --n-agents >= 4 and --budget >= --n-agents")
    if not args.episode_seconds > 0 or any(s < 0 for s in args.episode_seeds):
        parser.error("need --episode-seconds > 0 and --episode-seeds >= 0")
    if "cmaes" in args.methods and not cma_available():
        parser.error("CMA-ES needs the cma package: pip install -e '.[bench]'")
    if args.out:
        try:
            check_output_path(args.out, kind="file")
        except ValueError as exc:
            parser.error(str(exc))
    t0 = time.perf_counter()
    res = run_ukf_task(args.budget, list(range(args.seeds)), args.episode_seeds,
                       args.episode_seconds, args.methods, args.n_agents, args.cost,
                       log=lambda s: print(s, file=sys.stderr, flush=True))
    wall = time.perf_counter() - t0
    table = (f"UKF tuning cost ({args.cost}, groups 'arm', {res['dim']}-D), episodes "
             f"{args.episode_seeds} of {args.episode_seconds:g} s, budget {args.budget} "
             f"evaluations, N = {args.n_agents}, optimizer seeds 0..{args.seeds - 1}; "
             f"wall time {wall:.0f} s.\n\n" + ukf_table(res, args.budget))
    if args.out:
        atomic_write_text(args.out, table)
    med = {m: float(np.median([r["best"] for r in rs])) for m, rs in res["runs"].items()}
    text = table
    others = [m for m in med if m != "mcss"]
    if "mcss" in med and others:
        first = "cmaes" if "cmaes" in others else others[0]
        text += "\n" + summary("MCSS median best UKF cost", med["mcss"],
                               f"{LABELS[first]}, same budget and seeds", med[first], "",
                               f"MCSS / {LABELS[first]}", med["mcss"] / med[first],
                               "(< 1: MCSS lower)")
        for m in others:
            if m != first:
                text += f"\nratio:    MCSS / {LABELS[m]} = {fmt(med['mcss'] / med[m])}"
    result = {"benchmark": "optim", "suite": "ukf", "budget": args.budget,
              "seeds": args.seeds, "episode_seeds": args.episode_seeds,
              "episode_seconds": args.episode_seconds, "cost": args.cost,
              "n_agents": args.n_agents, "wall_seconds": wall, "median_best": med, **res}
    emit(result, text, args.json)
    return 0
