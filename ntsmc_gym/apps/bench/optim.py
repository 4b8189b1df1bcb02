"""Benchmark: MCSS vs CSS vs differential evolution vs random search at an equal budget.

``ntsmc-gym bench optim [--suite classic|bbob|ukf|tasks] [options]``; ``--suite`` picks the
problems:

* ``classic`` (default, this module): five textbook functions with the optimum at the box
  centre, ``[--budget 10000] [--seeds 10] [--dims 10 30] [--out table.md] [--json]``;
* ``bbob``: the COCO/BBOB suite with CMA-ES among the methods (:mod:`.bbob`, needs the
  ``bench`` extra);
* ``ukf``: the real tuning task, the 6-D UKF noise-covariance cost of
  :mod:`ntsmc_gym.apps.tuning` on recorded episodes (:mod:`.optim_ukf`);
* ``tasks``: MCSS, CSS, CMA-ES and DE through the tuners' own search loop on the UKF and the
  controller-gain tuning costs, with held-out seeds (:mod:`.optim_tasks`).

Classic suite:

For each test function (sphere, Rosenbrock, Rastrigin, Ackley, Griewank) and dimension, every
method gets the same number of cost evaluations and the same seeds; the table reports the
median and the inter-quartile range (25th-75th percentile) of the final best cost, and the
ratio of the MCSS median to the CSS and DE medians measured in the same run (< 1: MCSS
better). Costs are evaluated vectorised (one call per population) only to keep the run short;
this changes no method's behaviour.

Differential evolution is scipy's ``differential_evolution`` (``best1bin``, mutation (0.5, 1),
recombination 0.7, ``polish=False``, ``tol=0``), run twice: with scipy's default population
(``popsize=15``, i.e. 15 d members) and with a population matched to the swarms (``popsize =
max(1, round(N / d))``); ``maxiter`` is set so that ``popsize * d * (maxiter + 1)`` does not
exceed the budget (DE therefore gets at most the budget, never more).

The closing lines give the figure (MCSS), each baseline and their ratio as geometric means
over the cells (functions x dimensions) of the median final costs, over the cells where both
medians are positive (a zero median cannot enter a geometric mean; the count is printed).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np
from scipy.optimize import differential_evolution

from ntsmc_gym.apps.commands._common import Ranged, UniqueList
from ntsmc_gym.apps.outputs import atomic_write_text, check_output_path
from ntsmc_gym.optim import minimize
from ntsmc_gym.optim.functions import TEST_FUNCTIONS

from . import bbob_cli
from .optim_tasks import tasks_main
from .optim_ukf import ukf_main
from .report import emit, fmt, summary

METHOD_LABELS = {
    "mcss": "MCSS",
    "css": "CSS",
    "de": "DE (popsize 15)",
    "de_n": "DE (pop ~N)",
    "random": "random",
}


def _run_swarm(method: str, f: Callable, bounds: list, budget: int, seed: int, n: int) -> float:
    res = minimize(
        f,
        bounds,
        method=method,
        n_agents=n,
        max_iter=10**9,
        max_nfev=budget,
        seed=seed,
        vectorized=True,
    )
    return res.fun


def _run_de(f: Callable, bounds: list, budget: int, seed: int, popsize: int) -> float:
    d = len(bounds)
    maxiter = budget // (popsize * d) - 1
    if maxiter < 1:
        raise ValueError(f"budget={budget} too small for DE with popsize={popsize} in {d}-D")
    res = differential_evolution(
        lambda xt: f(xt.T),
        bounds,
        popsize=popsize,
        maxiter=maxiter,
        polish=False,
        tol=0.0,
        atol=0.0,
        rng=seed,
        vectorized=True,
        updating="deferred",
    )
    if res.nfev > budget:  # pragma: no cover - guards the equal-budget claim
        raise RuntimeError(f"DE used {res.nfev} > {budget} evaluations")
    return float(res.fun)


def _run_random(f: Callable, bounds: list, budget: int, seed: int) -> float:
    b = np.asarray(bounds)
    rng = np.random.default_rng(seed)
    best = np.inf
    for start in range(0, budget, 1000):
        k = min(1000, budget - start)
        x = b[:, 0] + rng.random((k, len(b))) * (b[:, 1] - b[:, 0])
        best = min(best, float(np.min(f(x))))
    return best


def run_one(method: str, name: str, d: int, budget: int, seed: int, n_agents: int) -> float:
    """Final best cost of ``method`` on test function ``name`` in ``d`` dimensions."""
    f, half = TEST_FUNCTIONS[name]
    bounds = [(-half, half)] * d
    if method in ("mcss", "css"):
        return _run_swarm(method, f, bounds, budget, seed, n_agents)
    if method == "de":
        return _run_de(f, bounds, budget, seed, 15)
    if method == "de_n":
        return _run_de(f, bounds, budget, seed, max(1, round(n_agents / d)))
    if method == "random":
        return _run_random(f, bounds, budget, seed)
    raise ValueError(f"method={method!r} unknown; choose from {sorted(METHOD_LABELS)}")


def _fmt(v: float) -> str:
    return f"{v:.3g}"


def run_benchmark(
    functions: list[str],
    dims: list[int],
    budget: int,
    seeds: list[int],
    n_agents: int = 20,
    methods: list[str] | None = None,
) -> tuple[str, dict]:
    """Run everything; return (Markdown table, raw results ``{(name, d): {method: costs}}``)."""
    methods = list(METHOD_LABELS) if methods is None else methods
    raw: dict = {}
    times = {m: 0.0 for m in methods}
    for d in dims:
        for name in functions:
            cell = {}
            for m in methods:
                t0 = time.perf_counter()
                cell[m] = np.array([run_one(m, name, d, budget, s, n_agents) for s in seeds])
                times[m] += time.perf_counter() - t0
            raw[(name, d)] = cell
    header = "| function | d | " + " | ".join(f"{METHOD_LABELS[m]} median [IQR]" for m in methods)
    ratio_cols = [m for m in ("css", "de", "de_n") if m in methods and "mcss" in methods]
    header += "".join(f" | MCSS/{METHOD_LABELS[m]}" for m in ratio_cols) + " |"
    lines = [header, "|" + "---|" * (2 + len(methods) + len(ratio_cols))]
    wins = {m: 0 for m in ratio_cols}
    for (name, d), cell in raw.items():
        row = f"| {name} | {d} |"
        med = {m: float(np.median(v)) for m, v in cell.items()}
        for m in methods:
            q1, q3 = np.percentile(cell[m], [25, 75])
            row += f" {_fmt(med[m])} [{_fmt(q1)}, {_fmt(q3)}] |"
        for m in ratio_cols:
            ratio = med["mcss"] / med[m] if med[m] > 0 else (0.0 if med["mcss"] == 0 else np.inf)
            wins[m] += med["mcss"] < med[m]
            row += f" {ratio:.2g} |"
        lines.append(row)
    n_cells = len(raw)
    summary = [
        "",
        f"Budget {budget} evaluations per run, {len(seeds)} seeds ({seeds[0]}..{seeds[-1]}), "
        f"N = {n_agents} agents for CSS/MCSS. Ratios < 1: MCSS median lower.",
    ]
    for m in ratio_cols:
        summary.append(f"MCSS median better than {METHOD_LABELS[m]} on {wins[m]}/{n_cells}.")
    summary.append(
        "Wall time per method (s): "
        + ", ".join(f"{METHOD_LABELS[m]} {times[m]:.1f}" for m in methods)
    )
    return "\n".join(lines + summary) + "\n", raw


def geometric_ratios(raw: dict, methods: list[str]) -> dict[str, dict[str, float]]:
    """Per baseline: geometric means over cells of the MCSS and baseline medians, their ratio,
    the cells used (both medians > 0) and the cells where the MCSS median is lower."""
    out = {}
    for m in (m for m in ("css", "de", "de_n", "random") if m in methods and "mcss" in methods):
        pairs = [(float(np.median(c["mcss"])), float(np.median(c[m]))) for c in raw.values()]
        used = [(a, b) for a, b in pairs if a > 0 and b > 0]
        if used:
            ga = float(np.exp(np.mean(np.log([a for a, _ in used]))))
            gb = float(np.exp(np.mean(np.log([b for _, b in used]))))
        else:
            ga = gb = float("nan")
        out[m] = {"mcss": ga, "baseline": gb, "ratio": ga / gb if used else float("nan"),
                  "cells_used": len(used), "cells": len(pairs),
                  "mcss_better": sum(a < b for a, b in pairs)}
    return out


def closing(ratios: dict[str, dict[str, float]]) -> str:
    """The figure / baseline / ratio lines (first baseline), and one ratio line per other."""
    if not ratios:
        return "ratio: none (--methods needs mcss and at least one other method)"
    (first, r), *rest = ratios.items()
    lines = [summary("MCSS median final cost, geometric mean over cells", r["mcss"],
                     f"{METHOD_LABELS[first]}, same budgets and seeds", r["baseline"], "",
                     f"MCSS / {METHOD_LABELS[first]}", r["ratio"],
                     f"({r['cells_used']}/{r['cells']} cells; MCSS median lower on "
                     f"{r['mcss_better']}/{r['cells']})")]
    for m, r in rest:
        lines.append(f"ratio:    MCSS / {METHOD_LABELS[m]} = {fmt(r['ratio'])}  "
                     f"({r['cells_used']}/{r['cells']} cells; MCSS median lower on "
                     f"{r['mcss_better']}/{r['cells']})")
    return "\n".join(lines)


SUITES = ("classic", "bbob", "ukf", "tasks")

#: the numbers of the classic suite: evaluations per run, seeds, dimensions, population
BUDGET = Ranged(int, 1, 1_000_000)
SEED_COUNT = Ranged(int, 1, 100)
DIM = Ranged(int, 1, 1000)
AGENTS = Ranged(int, 1, 1000)


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``ntsmc-gym bench optim``: dispatches on ``--suite``."""
    pre = argparse.ArgumentParser(prog="ntsmc-gym bench optim", add_help=False)
    pre.add_argument("--suite", choices=SUITES, default="classic")
    known, _ = pre.parse_known_args(argv)
    if known.suite == "bbob":
        return bbob_cli.main(argv)
    if known.suite == "ukf":
        return ukf_main(argv)
    if known.suite == "tasks":
        return tasks_main(argv)
    return classic_main(argv)


def classic_main(argv: list[str] | None = None) -> int:
    """``--suite classic``: prints the Markdown table and the ratios."""
    parser = argparse.ArgumentParser(
        prog="ntsmc-gym bench optim", description=__doc__.split("\n")[0]
    )
    parser.add_argument("--suite", choices=SUITES, default="classic",
                        help="classic (this table), bbob (COCO/BBOB suite, CMA-ES; "
                             "--suite bbob --help), ukf (the 6-D UKF tuning cost; "
                             "--suite ukf --help) or tasks (tune-ukf and tune-policy costs "
                             "with held-out seeds; --suite tasks --help)")
    parser.add_argument("--budget", type=BUDGET, default=10000,
                        help=f"evaluations per run, {BUDGET.text} (10000)")
    parser.add_argument("--seeds", type=SEED_COUNT, default=10,
                        help=f"number of seeds (0..n-1), {SEED_COUNT.text} (10)")
    parser.add_argument("--dims", type=DIM, nargs="+", default=[10, 30], action=UniqueList,
                        help=f"dimensions, each {DIM.text}, distinct (10 30)")
    parser.add_argument(
        "--functions", nargs="+", default=list(TEST_FUNCTIONS), choices=list(TEST_FUNCTIONS),
        action=UniqueList,
    )
    parser.add_argument(
        "--methods", nargs="+", default=list(METHOD_LABELS), choices=list(METHOD_LABELS),
        action=UniqueList,
    )
    parser.add_argument("--n-agents", type=AGENTS, default=20,
                        help=f"population size, {AGENTS.text} (20)")
    parser.add_argument("--out", default=None, help="also write the table to this file")
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    args = parser.parse_args(argv)
    if args.n_agents < 1 or args.budget < args.n_agents:
        parser.error(f"--n-agents must be >= 1 and --budget ({args.budget}) >= --n-agents "
                     f"({args.n_agents})")
    if args.seeds < 1:
        parser.error(f"--seeds {args.seeds} must be >= 1")
    if any(d < 1 for d in args.dims):
        parser.error("--dims must be >= 1")
    pops = {"de": lambda d: 15, "de_n": lambda d: max(1, round(args.n_agents / d))}
    need = max((2 * pops[m](d) * d for m in args.methods if m in pops for d in args.dims),
               default=0)
    if args.budget < need:
        parser.error(f"--budget {args.budget} is too small for DE at --dims {args.dims} "
                     f"(>= {need}); raise it or leave DE out of --methods")
    if args.out:
        try:
            check_output_path(args.out, kind="file")
        except ValueError as exc:
            parser.error(str(exc))
    table, raw = run_benchmark(
        args.functions,
        args.dims,
        args.budget,
        list(range(args.seeds)),
        args.n_agents,
        args.methods,
    )
    ratios = geometric_ratios(raw, args.methods)
    if args.out:
        atomic_write_text(args.out, table)
    result = {
        "benchmark": "optim", "budget": args.budget, "seeds": args.seeds, "dims": args.dims,
        "n_agents": args.n_agents, "methods": args.methods,
        "final_costs": {f"{name}/{d}": {m: v.tolist() for m, v in cell.items()}
                        for (name, d), cell in raw.items()},
        "geometric_ratios": ratios,
    }
    emit(result, table + "\n" + closing(ratios), args.json)
    return 0
