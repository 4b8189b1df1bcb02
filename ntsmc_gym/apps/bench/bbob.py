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
plots and tables are computed here instead (:mod:`.bbob_report`); the command is :mod:`.bbob_cli`.

Function groups (Hansen et al., BBOB function definitions): separable f1-f5, low or moderate
conditioning f6-f9, high conditioning and unimodal f10-f14, multimodal with adequate global
structure f15-f19, multimodal with weak global structure f20-f24.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from .bbob_methods import BudgetedObjective, run_method

__all__ = ["FINAL_TARGET", "GROUPS", "TARGETS", "BBOBRun", "closing_ratios", "ecdf_fraction",
           "ecdf_grid", "final_fraction", "group_of", "run_one", "run_suite",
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
