"""``ntsmc-gym bench optim --suite tasks``: the optimizers on this project's real tuning tasks.

Two tasks, each the cost of a real command, minimised by the command's own search loop
(:func:`ntsmc_gym.apps.tuning.search.population_search`, i.e. ``--method mcss|css|cma|de``):

* ``ukf``: ``tune-ukf``'s cost (:class:`ntsmc_gym.apps.tuning.UKFTuningCost`, ``rmse``, groups
  ``arm``: 6-D) on recorded puma560 ``noise`` episodes of the training seeds;
* ``policy``: ``tune-policy``'s cost (:class:`ntsmc_gym.apps.tuning.policy.PolicyTuningCost`:
  RMSE + lambda chattering) of the ``pd`` gains (omega, zeta: 2-D) on the ``full`` scenario.

Every (task, budget, optimizer seed, method) is one run with exactly the same budget and
population (``default_agents(budget)``); its best point is then scored once on held-out
seeds with the same cost. The table gives, per task, budget and method, the median and
inter-quartile range of the tuned cost (training seeds) and of the held-out cost.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ntsmc_gym.apps.commands._common import EPISODE_SECONDS, SEED, WORKERS, Ranged, UniqueList
from ntsmc_gym.apps.outputs import atomic_write_json, atomic_write_text, check_output_path
from ntsmc_gym.apps.tuning import CovarianceParameterization, UKFTuningCost, record_episodes
from ntsmc_gym.apps.tuning.checks import check_seeds, parse_seeds
from ntsmc_gym.apps.tuning.policy import PolicyTuningConfig, PolicyTuningCost, default_params
from ntsmc_gym.apps.tuning.search import default_agents, population_search

from .report import emit

__all__ = ["TASKS", "TaskSetup", "build_task", "run_tasks", "tasks_main", "tasks_table"]

TASKS = ("ukf", "policy")
LABELS = {"mcss": "MCSS", "css": "CSS", "cma": "CMA-ES", "de": "DE"}
DEFAULT_METHODS = ("mcss", "css", "cma", "de")


@dataclass
class TaskSetup:
    """One task: training cost, held-out cost, box and a description."""

    name: str
    cost: Callable[[np.ndarray], float]
    heldout: Callable[[np.ndarray], float]
    bounds: list[tuple[float, float]]
    text: str
    reference: dict | None = None  # {"label", "tuned", "heldout"}: an untuned baseline


def build_task(name: str, train_seeds: Sequence[int], heldout_seeds: Sequence[int],
               seconds: float, observer: str = "fd") -> TaskSetup:
    """Record / set up task ``name`` (``"ukf"`` or ``"policy"``); ``ValueError`` otherwise."""
    if name == "ukf":
        train = record_episodes(list(train_seeds), "puma560", "noise", seconds)
        held = record_episodes(list(heldout_seeds), "puma560", "noise", seconds)
        param = CovarianceParameterization.for_spec(train[0].spec, "arm")
        return TaskSetup(
            "ukf", UKFTuningCost(train, param, "rmse"), UKFTuningCost(held, param, "rmse"),
            [tuple(b) for b in param.bounds()],
            f"tune-ukf cost (rmse, groups arm, {param.dim}-D) on puma560 'noise' episodes of "
            f"{seconds:g} s, training seeds {list(train_seeds)}, held-out seeds "
            f"{list(heldout_seeds)}")
    if name == "policy":
        def config(seeds: Sequence[int]) -> PolicyTuningConfig:
            return PolicyTuningConfig(policy="pd", scenario="full", observer=observer,
                                      seeds=tuple(seeds), episode_seconds=seconds, budget=4)

        train, held = PolicyTuningCost(config(train_seeds)), PolicyTuningCost(config(heldout_seeds))
        defaults = default_params("pd")
        ref = {"label": "pd defaults (untuned)", "tuned": train.evaluate(defaults),
               "heldout": held.evaluate(defaults)}
        return TaskSetup(
            "policy", train, held, train.bounds(),
            f"tune-policy cost (pd gains omega, zeta: 2-D; RMSE + 1e-4 chattering) on "
            f"puma560 'full' with the '{observer}' observer, episodes of {seconds:g} s, "
            f"training seeds {list(train_seeds)}, held-out seeds {list(heldout_seeds)}",
            ref)
    raise ValueError(f"task={name!r} unknown; choose from {list(TASKS)}")


def run_tasks(setups: Sequence[TaskSetup], budgets: Sequence[int], seeds: Sequence[int],
              methods: Sequence[str], workers: int = 1,
              on_run: Callable[[dict], None] | None = None, first_seed: int = 0) -> list[dict]:
    """Every task x budget x seed x method (methods interleaved per seed); one dict per run.

    ``seeds[k]`` optimizer seeds ``first_seed .. first_seed + seeds[k] - 1`` are run at
    ``budgets[k]``.
    """

    runs: list[dict] = []
    for task in setups:
        for budget, n_seeds in zip(budgets, seeds, strict=True):
            n = default_agents(int(budget))
            for seed in range(first_seed, first_seed + n_seeds):
                for m in methods:
                    t0 = time.process_time()
                    res = population_search(task.cost, task.bounds, budget=int(budget),
                                            n_agents=n, method=m, seed=seed,
                                            workers=workers, progress=False)
                    cpu = time.process_time() - t0
                    run = {"task": task.name, "budget": int(budget), "n_agents": n,
                           "seed": seed, "method": m, "tuned": float(res.fun),
                           "heldout": float(task.heldout(res.x)), "nfev": int(res.nfev),
                           "x": [float(v) for v in res.x], "cpu_seconds": cpu}
                    runs.append(run)
                    if on_run is not None:
                        on_run(run)
    return runs


def _q(v: Sequence[float]) -> str:
    a = np.asarray(v, dtype=float)
    q1, med, q3 = np.percentile(a, [25, 50, 75])
    return f"{med:.5g} [{q1:.5g}, {q3:.5g}]"


def tasks_table(runs: Sequence[dict], texts: dict[str, str] | None = None,
                references: dict[str, dict] | None = None) -> str:
    """Markdown: per task a table of budget x method, median [25th, 75th percentile] of the
    tuned (training-seed) and the held-out cost; bold the lowest medians per budget."""
    out: list[str] = []
    for task in [t for t in TASKS if any(r["task"] == t for r in runs)]:
        mine = [r for r in runs if r["task"] == task]
        out.append(f"### Task `{task}`\n")
        if texts and task in texts:
            out.append(texts[task] + ".\n")
        out.append("| budget | N | method | runs | tuned cost, median [IQR] | held-out cost, "
                   "median [IQR] | best held-out | evals/run | CPU s/run |")
        out.append("|---|---|---|---|---|---|---|---|---|")
        for budget in sorted({r["budget"] for r in mine}):
            cell = [r for r in mine if r["budget"] == budget]
            methods = list(dict.fromkeys(r["method"] for r in cell))
            med = {k: {m: float(np.median([r[k] for r in cell if r["method"] == m]))
                       for m in methods} for k in ("tuned", "heldout")}
            for m in methods:
                rs = [r for r in cell if r["method"] == m]
                tuned, held = _q([r["tuned"] for r in rs]), _q([r["heldout"] for r in rs])
                if med["tuned"][m] == min(med["tuned"].values()):
                    tuned = f"**{tuned}**"
                if med["heldout"][m] == min(med["heldout"].values()):
                    held = f"**{held}**"
                nfev = sorted({r["nfev"] for r in rs})
                out.append(f"| {budget} | {rs[0]['n_agents']} | {LABELS.get(m, m)} | "
                           f"{len(rs)} | {tuned} | {held} | "
                           f"{min(r['heldout'] for r in rs):.5g} | "
                           f"{'/'.join(map(str, nfev))} | "
                           f"{np.mean([r['cpu_seconds'] for r in rs]):.1f} |")
        ref = (references or {}).get(task)
        if ref:
            out.append(f"\nReference, {ref['label']}: tuned-seed cost {ref['tuned']:.5g}, "
                       f"held-out {ref['heldout']:.5g}.")
        out.append("")
    return "\n".join(out)


def closing_lines(runs: Sequence[dict]) -> str:
    """Per task and budget: the method with the lowest median held-out cost, and MCSS's
    median relative to it (``ratio: ...`` lines)."""
    lines = []
    for task in TASKS:
        for budget in sorted({r["budget"] for r in runs if r["task"] == task}):
            cell = [r for r in runs if r["task"] == task and r["budget"] == budget]
            med = {m: float(np.median([r["heldout"] for r in cell if r["method"] == m]))
                   for m in dict.fromkeys(r["method"] for r in cell)}
            best = min(med, key=med.get)
            line = f"{task} @ {budget}: lowest median held-out cost {LABELS.get(best, best)}"
            line += f" {med[best]:.5g}"
            if "mcss" in med and best != "mcss":
                line += f"; ratio: MCSS / {LABELS.get(best, best)} = {med['mcss'] / med[best]:.4g}"
            lines.append(line)
    return "\n".join(lines)


def _seed_list(text: str) -> list[int]:
    """``"1000-1001"``, ``"5"`` or ``"1,2"`` -> seeds (``ValueError`` naming a bad one)."""

    return list(check_seeds(parse_seeds(text)))


#: budgets and optimizer seeds per budget of the tasks suite
TASK_BUDGET = Ranged(int, 10, 100_000)
SEED_COUNT = Ranged(int, 1, 100)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="ntsmc-gym bench optim --suite tasks",
        description="MCSS, CSS, CMA-ES and DE on the real tuning tasks (tune-ukf's and "
                    "tune-policy's costs) at equal budgets, with held-out seeds.")
    p.add_argument("--suite", choices=["tasks"], default="tasks", help=argparse.SUPPRESS)
    p.add_argument("--tasks", nargs="+", choices=TASKS, default=list(TASKS), action=UniqueList)
    p.add_argument("--budgets", type=TASK_BUDGET, nargs="+", default=[100, 400, 1600],
                   action=UniqueList, help=f"evaluations, each {TASK_BUDGET.text}, distinct "
                                           "(100 400 1600)")
    p.add_argument("--seeds", type=SEED_COUNT, nargs="+", default=[5, 5, 1],
                   help="optimizer seeds 0..n-1 per budget (default 5 5 1), one value or "
                        f"one per budget, each {SEED_COUNT.text}")
    p.add_argument("--first-seed", type=SEED, default=0,
                   help=f"first optimizer seed, {SEED.text} (0), to split a run over processes")
    p.add_argument("--methods", nargs="+", choices=list(DEFAULT_METHODS),
                   default=list(DEFAULT_METHODS), action=UniqueList)
    p.add_argument("--train-seeds", default="1000-1001",
                   help="UKF training episode seeds, a-b or one seed (1000-1001)")
    p.add_argument("--policy-train-seeds", default="1000", help="policy training seeds (1000)")
    p.add_argument("--heldout-seeds", default="9300-9301", help="held-out seeds (9300-9301)")
    p.add_argument("--ukf-seconds", type=EPISODE_SECONDS, default=0.05,
                   help=f"UKF episode length, {EPISODE_SECONDS.text} (0.05)")
    p.add_argument("--policy-seconds", type=EPISODE_SECONDS, default=0.06,
                   help=f"policy episode length, {EPISODE_SECONDS.text} (0.06)")
    p.add_argument("--policy-observer", default="fd", help="observer of the policy task (fd)")
    p.add_argument("--workers", type=WORKERS, default=1,
                   help=f"processes per population, {WORKERS.text} (1)")
    p.add_argument("--out", default=None, help="also write the table to this Markdown file")
    p.add_argument("--save-runs", default=None, metavar="FILE",
                   help="save every run as JSON (rewritten after each run)")
    p.add_argument("--from-runs", nargs="+", default=None, metavar="FILE",
                   help="do not run: build the table from --save-runs files (merged)")
    p.add_argument("--json", action="store_true", help="print the results as JSON")
    return p


def tasks_main(argv: list[str] | None = None) -> int:
    """Entry point of ``ntsmc-gym bench optim --suite tasks``."""

    parser = build_parser()
    args = parser.parse_args(argv)
    for path in [p for p in (args.out, args.save_runs) if p]:
        try:
            check_output_path(path, kind="file")
        except ValueError as exc:
            parser.error(str(exc))
    if args.from_runs:
        merged: dict[tuple, dict] = {}  # a run repeated in two files counts once
        texts, refs, wall = {}, {}, 0.0
        for path in args.from_runs:
            try:
                data = json.loads(Path(path).read_text(encoding="utf-8"))
                for r in data["runs"]:
                    merged.setdefault((r["task"], r["budget"], r["seed"], r["method"]), r)
                texts.update(data["texts"])
                refs.update(data["references"])
                wall = max(wall, float(data["wall_seconds"]))
            except (OSError, ValueError, KeyError, TypeError, RecursionError) as exc:
                parser.error(f"--from-runs {path}: not a runs file of --save-runs "
                             f"({type(exc).__name__}: {exc})")
        order = {m: k for k, m in enumerate(DEFAULT_METHODS)}
        try:
            runs = sorted(merged.values(), key=lambda r: (TASKS.index(r["task"]), r["budget"],
                                                          order[r["method"]], r["seed"]))
        except (ValueError, KeyError, TypeError) as exc:
            parser.error(f"--from-runs: a run names an unknown task or method ({exc})")
    else:
        if len(args.seeds) == 1:
            args.seeds = args.seeds * len(args.budgets)
        if len(args.seeds) != len(args.budgets) or min(args.seeds) < 1:
            parser.error("--seeds: one value >= 1, or one per --budgets value")
        if min(args.budgets) < 10 or args.workers < 1:
            parser.error("--budgets must be >= 10 and --workers >= 1")
        if not (args.ukf_seconds > 0 and args.policy_seconds > 0):
            parser.error("--ukf-seconds and --policy-seconds must be > 0")
        try:
            train, ptrain = _seed_list(args.train_seeds), _seed_list(args.policy_train_seeds)
            held = _seed_list(args.heldout_seeds)
        except ValueError as exc:
            parser.error(f"--train-seeds, --policy-train-seeds, --heldout-seeds: {exc}")
        t0 = time.perf_counter()
        setups = [build_task(t, train if t == "ukf" else ptrain, held,
                             args.ukf_seconds if t == "ukf" else args.policy_seconds,
                             args.policy_observer) for t in args.tasks]
        texts = {s.name: s.text for s in setups}
        refs = {s.name: s.reference for s in setups if s.reference}
        done: list[dict] = []

        def on_run(run: dict) -> None:
            done.append(run)
            print(f"{run['task']} {run['budget']} seed {run['seed']} {run['method']}: "
                  f"tuned {run['tuned']:.6g} held-out {run['heldout']:.6g} "
                  f"({run['nfev']} evals, {run['cpu_seconds']:.0f} CPU s)",
                  file=sys.stderr, flush=True)
            if args.save_runs:
                atomic_write_json(args.save_runs, {
                    "runs": done, "texts": texts, "references": refs,
                    "wall_seconds": time.perf_counter() - t0, "argv": argv})

        runs = run_tasks(setups, args.budgets, args.seeds, args.methods, args.workers,
                         on_run, args.first_seed)
        wall = time.perf_counter() - t0
    table = tasks_table(runs, texts, refs)
    cpu = sum(r["cpu_seconds"] for r in runs)
    what = ("longest wall time of the merged files" if args.from_runs else "wall time")
    text = (table + f"\nOptimizer runs {len(runs)}, {cpu:.0f} CPU s in the runs; {what} "
            f"{wall:.0f} s.\n")
    if args.out:
        atomic_write_text(args.out, text)
    emit({"benchmark": "optim", "suite": "tasks", "runs": runs, "texts": texts,
          "references": refs, "wall_seconds": wall}, text + "\n" + closing_lines(runs),
         args.json)
    return 0
