"""The COCO/BBOB suite: ``ntsmc-gym bench optim --suite bbob [options]``.

The 24 noiseless BBOB functions (Hansen et al., COCO platform, ``coco-experiment`` package,
module ``cocoex``) in the chosen dimensions and standard instances, search box [-5, 5]^d.
Every method of :mod:`.bbob_methods` gets the same evaluation budget (``B * d`` for each
budget B in ``--budgets``; each budget is a separate run, because CSS and MCSS schedule their
moves on the budget they are given) and the same seed per problem.

Measured as COCO does: the precision ``f - f_opt`` after each evaluation, the runtime
(evaluations) to reach each of the 51 targets 10^2 .. 10^-8 (10^0.2 apart), and the runtime
ECDF: the fraction of (function, instance, target) triples reached within a number of
evaluations. A run stops once it reaches the final target 1e-8 (no recorded runtime can
change after that). ``f_opt`` comes from ``cocoex.BareProblem.best_value`` and is seen by the
measuring wrapper only, never by the optimizers.

``cocopp`` (COCO's post-processing) is not used: importing it tries to fetch its archive
definitions from the internet, and nothing here may download at run time. The ECDF data,
plots and tables are computed here instead (:mod:`.bbob_report`).

Function groups (Hansen et al., BBOB function definitions): separable f1-f5, low or moderate
conditioning f6-f9, high conditioning and unimodal f10-f14, multimodal with adequate global
structure f15-f19, multimodal with weak global structure f20-f24.
"""

from __future__ import annotations

import argparse
import hashlib
import math
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ntsmc_gym.apps.commands._common import Ranged, UniqueList

from .bbob_methods import METHOD_LABELS, METHODS, BudgetedObjective, run_method
from .report import emit, fmt, summary

__all__ = ["FINAL_TARGET", "GROUPS", "TARGETS", "BBOBRun", "closing_ratios", "ecdf_fraction",
           "ecdf_grid", "final_fraction", "group_of", "main", "run_one", "run_suite",
           "select_runs", "standard_instances"]

#: group name -> BBOB function numbers
GROUPS: dict[str, tuple[int, ...]] = {
    "separable": (1, 2, 3, 4, 5),
    "moderate conditioning": (6, 7, 8, 9),
    "ill-conditioned": (10, 11, 12, 13, 14),
    "multimodal, adequate structure": (15, 16, 17, 18, 19),
    "multimodal, weak structure": (20, 21, 22, 23, 24),
}
#: the 51 precision targets of COCO's runtime ECDFs, 10^2 .. 10^-8
TARGETS = 10.0 ** np.round(np.linspace(2.0, -8.0, 51), 1)
#: the final target: a run that reaches it has solved the problem
FINAL_TARGET = 1e-8
#: targets reported per run in runs.csv
REPORTED_TARGETS = (1e1, 1e-1, 1e-3, 1e-5, 1e-8)
#: box of every BBOB function
BOX = (-5.0, 5.0)


def _cocoex():
    try:
        import cocoex
    except ImportError as exc:  # pragma: no cover - exercised only without the extra
        raise ImportError("the BBOB suite needs the coco-experiment package: "
                          "pip install -e '.[bench]'") from exc
    return cocoex


def group_of(function: int) -> str:
    """BBOB group name of function number ``function`` (1..24)."""
    for name, members in GROUPS.items():
        if function in members:
            return name
    raise ValueError(f"function={function!r}: BBOB functions are 1..24")


def standard_instances(n: int) -> list[int]:
    """The first ``n`` instance numbers of cocoex's default ``bbob`` suite (1, 2, 3, ...)."""
    suite = _cocoex().Suite("bbob", "", "dimensions:2 function_indices:1")
    ids = list(dict.fromkeys(int(p.id_instance) for p in suite))
    if not 1 <= n <= len(ids):
        raise ValueError(f"instances={n!r}: the bbob suite has {len(ids)} standard instances")
    return ids[:n]


def problem_seed(function: int, dim: int, instance: int) -> int:
    """Seed shared by every method and budget on one problem."""
    return 10_000 * dim + 100 * function + instance


@dataclass
class BBOBRun:
    """One run of one method on one problem (``hits``: runtime per target of :data:`TARGETS`,
    0 = not reached)."""

    method: str
    budget_per_dim: int
    function: int
    dim: int
    instance: int
    seed: int
    nfev: int
    best_delta: float
    hits: np.ndarray = field(repr=False)
    seconds: float
    n_outside: int
    stop: str

    @property
    def solved(self) -> bool:
        """Reached the final target."""
        return bool(self.hits[-1] > 0)


RUN_FIELDS = ("method", "budget_per_dim", "function", "dim", "instance", "seed", "nfev",
              "best_delta", "seconds", "n_outside", "stop")


def run_one(method: str, function: int, dim: int, instance: int, budget_per_dim: int,
            n_agents: int = 20) -> BBOBRun:
    """Run ``method`` on BBOB ``f<function>`` instance ``instance`` in ``dim`` dimensions with
    ``budget_per_dim * dim`` evaluations."""
    fn = _cocoex().BareProblem("bbob", int(function), int(dim), int(instance))
    f_opt = float(fn.best_value())  # for measuring only; the optimizers never see it

    def cost(x: np.ndarray) -> np.ndarray:
        return np.asarray(fn(x), dtype=float).reshape(-1)

    obj = BudgetedObjective(cost, [BOX] * dim, budget_per_dim * dim, f_opt=f_opt,
                            targets=TARGETS, stop_target=FINAL_TARGET)
    seed = problem_seed(function, dim, instance)
    t0 = time.perf_counter()
    why = run_method(method, obj, seed, n_agents)
    return BBOBRun(method, int(budget_per_dim), int(function), int(dim), int(instance), seed,
                   obj.nfev, float(obj.best_delta), obj.hits.copy(),
                   time.perf_counter() - t0, obj.n_outside, why)


def run_suite(functions: Sequence[int], dims: Sequence[int], instances: Sequence[int],
              budgets: Sequence[int], methods: Sequence[str], n_agents: int = 20,
              log: Callable[[str], None] | None = None) -> list[BBOBRun]:
    """Every method on every (budget, dim, function, instance), methods interleaved."""
    runs = []
    t0 = time.perf_counter()
    for b in budgets:
        for d in dims:
            for f in functions:
                for i in instances:
                    runs.extend(run_one(m, f, d, i, b, n_agents) for m in methods)
            if log is not None:
                log(f"bbob: budget {b}*d, d={d} done ({time.perf_counter() - t0:.0f} s)")
    return runs


# ---------------------------------------------------------------------------- aggregation
def ecdf_fraction(runs: Sequence[BBOBRun], evals: float) -> float:
    """Fraction of (run, target) pairs reached within ``evals`` evaluations."""
    if not runs:
        return math.nan
    hits = np.stack([r.hits for r in runs])
    return float(np.mean((hits > 0) & (hits <= evals)))


def select_runs(runs: Sequence[BBOBRun], method: str, budget: int, dim: int | None = None,
                group: str | None = None) -> list[BBOBRun]:
    """The runs of ``method`` at ``budget`` (per dimension), optionally of one dimension and
    group (``"all"``: every function)."""
    members = None if group in (None, "all") else GROUPS[group]
    return [r for r in runs if r.method == method and r.budget_per_dim == budget
            and (dim is None or r.dim == dim) and (members is None or r.function in members)]


def final_fraction(runs: Sequence[BBOBRun]) -> float:
    """ECDF value at the end of the runs (each at its own budget)."""
    if not runs:
        return math.nan
    return float(np.mean(np.stack([r.hits for r in runs]) > 0))


def ecdf_grid(budget: int) -> np.ndarray:
    """Evaluations per dimension at which the ECDF is tabulated: 10^(k/5) up to ``budget``."""
    top = math.log10(budget)
    grid = 10.0 ** (np.arange(0, math.floor(top * 5 + 1e-9) + 1) / 5)
    return np.unique(np.append(np.round(grid, 6), float(budget)))


def closing_ratios(runs: Sequence[BBOBRun], methods: Sequence[str], budget: int
                   ) -> dict[str, float]:
    """Per method: ECDF value over all functions and dimensions at the end of the
    ``budget``-per-dimension runs."""
    return {m: final_fraction(select_runs(runs, m, budget)) for m in methods}


# ---------------------------------------------------------------------------- provenance
def _mcss_source() -> str:
    """sha256 of the MCSS source file, and its last git commit when git can tell."""
    from ntsmc_gym.optim import mcss

    path = Path(mcss.__file__)
    digest = hashlib.sha256(path.read_bytes()).hexdigest()[:12]
    text = f"ntsmc_gym/optim/mcss.py sha256 {digest}"
    try:
        kw = {"cwd": path.parent, "capture_output": True, "text": True, "timeout": 10}
        commit = subprocess.run(["git", "log", "-1", "--format=%h", "--", path.name],
                                check=True, **kw).stdout.strip()
        dirty = subprocess.run(["git", "diff", "--quiet", "HEAD", "--", path.name], **kw)
        if commit:
            text += f", last commit {commit}" + (" (modified since)" if dirty.returncode
                                                 else " (unmodified)")
    except (OSError, subprocess.SubprocessError):
        pass
    return text


def _versions() -> str:
    import scipy

    parts = [f"numpy {np.__version__}", f"scipy {scipy.__version__}"]
    for name, mod in (("coco-experiment", "cocoex"), ("cma", "cma")):
        try:
            parts.append(f"{name} {__import__(mod).__version__}")
        except ImportError:
            parts.append(f"{name} not installed")
    return ", ".join(parts)


def _functions_text(functions: Sequence[int]) -> str:
    fs = list(functions)
    if fs == list(range(fs[0], fs[-1] + 1)) and len(fs) > 2:
        return f"f{fs[0]}-f{fs[-1]}"
    return ", ".join(f"f{f}" for f in fs)


# ---------------------------------------------------------------------------- command
#: population, standard instances and evaluations per dimension of the BBOB suite
AGENTS = Ranged(int, 4, 1000)
INSTANCES = Ranged(int, 1, 15)
BUDGET = Ranged(int, 1, 100_000)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="ntsmc-gym bench optim --suite bbob",
        description="MCSS, CSS, CMA-ES, differential evolution and random search on the "
                    "COCO/BBOB suite at equal budgets (runtime ECDFs, group summary).")
    p.add_argument("--suite", choices=["bbob"], default="bbob", help=argparse.SUPPRESS)
    p.add_argument("--functions", type=int, nargs="+", default=list(range(1, 25)),
                   metavar="F", help="BBOB function numbers (default 1..24)")
    p.add_argument("--dims", type=int, nargs="+", default=[2, 5, 10, 20],
                   help="dimensions (default 2 5 10 20)")
    p.add_argument("--instances", type=INSTANCES, default=3,
                   help="use the first N standard instances (default 3: instances 1-3)")
    p.add_argument("--budgets", "--budget-multiplier", dest="budgets", type=BUDGET, nargs="+",
                   default=[100, 1000], metavar="B",
                   help="evaluations per dimension, each a separate run (default 100 1000)")
    p.add_argument("--methods", nargs="+", default=list(METHODS), choices=list(METHOD_LABELS),
                   action=UniqueList,
                   help="default: " + " ".join(METHODS) + "; cma adds the package's own "
                        "CMA-ES (minimize(method='cma'))")
    p.add_argument("--n-agents", type=AGENTS, default=20,
                   help=f"CSS/MCSS population, {AGENTS.text} (20)")
    p.add_argument("--out", default=None,
                   help="write the output set (summary.md, runs.csv, ecdf.csv, results.json, "
                        "ecdf_dNN.png) to this directory, replacing a previous set")
    p.add_argument("--json", action="store_true", help="print the results as JSON")
    p.add_argument("--save-runs", default=None, metavar="FILE",
                   help="also save every run (runtimes to all 51 targets) as JSON")
    p.add_argument("--from-runs", default=None, metavar="FILE",
                   help="do not run: rebuild the summary and outputs from a --save-runs file")
    return p


def save_runs(path: str | Path, runs: Sequence[BBOBRun], config: dict) -> None:
    """Every run, with its runtimes to all targets, as JSON (atomically)."""
    from ntsmc_gym.apps.outputs import atomic_write_json

    atomic_write_json(path, {"config": config, "runs": [
        {**{k: getattr(r, k) for k in RUN_FIELDS}, "hits": r.hits.tolist()} for r in runs]})


def load_runs(path: str | Path) -> tuple[list[BBOBRun], dict]:
    """Inverse of :func:`save_runs`."""
    import json

    data = json.loads(Path(path).read_text(encoding="utf-8"))
    runs = [BBOBRun(**{k: r[k] for k in RUN_FIELDS},
                    hits=np.asarray(r["hits"], dtype=np.int64)) for r in data["runs"]]
    for r in runs:
        r.best_delta = math.inf if r.best_delta is None else float(r.best_delta)
    return runs, data["config"]


def _command_text(args: argparse.Namespace) -> str:
    return ("ntsmc-gym bench optim --suite bbob --functions "
            + " ".join(map(str, args.functions)) + " --dims " + " ".join(map(str, args.dims))
            + f" --instances {args.instances} --budgets " + " ".join(map(str, args.budgets))
            + " --methods " + " ".join(args.methods) + f" --n-agents {args.n_agents}"
            + (" --out OUT" if args.out else ""))


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``ntsmc-gym bench optim --suite bbob``."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if any(not 1 <= f <= 24 for f in args.functions):
        parser.error("--functions must lie in 1..24")
    args.functions = sorted(set(args.functions))
    args.dims = sorted(set(args.dims))
    args.budgets = sorted(set(args.budgets))
    if any(d not in (2, 3, 5, 10, 20, 40) for d in args.dims):
        parser.error("--dims must be BBOB dimensions: 2 3 5 10 20 40")
    if args.n_agents < 4:
        parser.error("--n-agents must be >= 4")
    if any(b < 1 for b in args.budgets) or min(args.budgets) * min(args.dims) < args.n_agents:
        parser.error(f"every budget * d must be >= --n-agents {args.n_agents}")
    try:
        instances = standard_instances(args.instances)
    except ImportError as exc:
        parser.error(str(exc))
    except ValueError as exc:
        parser.error(str(exc))
    if "cmaes" in args.methods:
        try:
            import cma  # noqa: F401
        except ImportError:
            parser.error("CMA-ES needs the cma package: pip install -e '.[bench]'")
    from ntsmc_gym.apps.outputs import OutputSet, check_output_path

    try:  # check the targets before any work
        if args.out:
            OutputSet(args.out, command="bench optim --suite bbob")
        if args.save_runs:
            check_output_path(args.save_runs, kind="file")
    except ValueError as exc:
        parser.error(str(exc))
    if args.from_runs:
        try:
            runs, config = load_runs(args.from_runs)
            args.methods, args.budgets = config["methods"], config["budgets"]
            args.dims = config["dims"]
        except (OSError, ValueError, KeyError, TypeError, RecursionError) as exc:
            parser.error(f"--from-runs {args.from_runs}: {exc}")
    else:
        t0 = time.perf_counter()
        runs = run_suite(args.functions, args.dims, instances, args.budgets, args.methods,
                         args.n_agents, log=lambda s: print(s, file=sys.stderr, flush=True))
        config = {
            "functions": args.functions, "functions_text": _functions_text(args.functions),
            "dims": args.dims, "instances": instances, "budgets": args.budgets,
            "methods": args.methods, "n_agents": args.n_agents,
            "wall_seconds": time.perf_counter() - t0,
            "seed_rule": "10000 d + 100 f + instance, the same for every method and budget",
            "command": _command_text(args), "versions": _versions(), "mcss": _mcss_source(),
        }
    if args.save_runs:
        save_runs(args.save_runs, runs, config)
    top = args.budgets[-1]
    final = closing_ratios(runs, args.methods, top)
    outside = sum(r.n_outside for r in runs)
    over = sum(r.nfev > r.budget_per_dim * r.dim for r in runs)
    result = {"benchmark": "optim", "suite": "bbob", **config,
              "final_fraction_all": final, "points_outside_box": outside,
              "runs_over_budget": over,
              "groups": {str(b): {m: {str(d): {g: final_fraction(select_runs(runs, m, b, d, g))
                                               for g in ["all", *GROUPS]}
                                      for d in args.dims} for m in args.methods}
                         for b in args.budgets}}
    from .bbob_report import summary_markdown, write_outputs

    text = summary_markdown(runs, config)
    if args.out:
        names = write_outputs(args.out, runs, config, result)
        text += f"\nwrote {len(names)} files to {args.out}: {', '.join(names)}\n"
    text += f"\nevaluated points outside the box: {outside}; runs over budget: {over}\n"
    text += "\n" + closing_text(final, top)
    emit(result, text, args.json)
    return 0


def closing_text(final: dict[str, float], budget: int) -> str:
    """figure (MCSS), baseline (CMA-ES, or the first other method) and ratio lines."""
    others = [m for m in final if m != "mcss"]
    if "mcss" not in final or not others:
        return "ratio: none (--methods needs mcss and at least one other method)"
    first = "cmaes" if "cmaes" in others else others[0]
    what = f"fraction of (f, d, instance, target) reached at {budget} d evaluations"
    r = final["mcss"] / final[first] if final[first] > 0 else math.inf
    lines = [summary(f"MCSS {what}", final["mcss"], f"{METHOD_LABELS[first]}, same budgets",
                     final[first], "", f"MCSS / {METHOD_LABELS[first]}", r,
                     "(> 1: MCSS reaches more targets)")]
    for m in others:
        if m != first:
            rm = final["mcss"] / final[m] if final[m] > 0 else math.inf
            lines.append(f"ratio:    MCSS / {METHOD_LABELS[m]} = {fmt(rm)}")
    return "\n".join(lines)
