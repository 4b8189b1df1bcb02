"""Equal-budget optimizer runs: MCSS, CSS, CMA-ES, differential evolution, random search.

Every method minimises the same :class:`BudgetedObjective`, which counts and caps the cost
evaluations (a population that would overrun the budget is evaluated only up to it, then the
run is stopped), records the best cost after every evaluation, and, when the optimum is known
(BBOB), the first evaluation at which each precision target ``f - f_opt <= target`` was hit.
So "equal budget" is enforced by the objective, not trusted to each method's own counter.

Methods (all see only the box and the cost; the box is the only prior knowledge):

* ``mcss`` / ``css``: :func:`ntsmc_gym.optim.make_optimizer` with ``N`` agents and
  ``max_nfev`` = the budget.
* ``cmaes``: IPOP-CMA-ES with the ``cma`` package's ask/tell interface (Auger & Hansen
  2005): run in the unit cube ``u = (x - lower) / (upper - lower)`` with ``cma``'s bound
  handling on ``[0, 1]`` (so every asked point is inside the box), ``x0`` uniform in
  ``[0.1, 0.9]^d``, ``sigma0 = 0.2`` (a fifth of the range; ``x0`` in [-4, 4], sigma 2 on
  BBOB's [-5, 5]), default population first; whenever ``cma``'s own stopping rules fire the
  run restarts from a new ``x0`` with the population doubled, until the budget is used.
* ``de``: scipy's ``differential_evolution`` (best1bin, mutation (0.5, 1), recombination
  0.7, latin-hypercube start, ``polish=False``, ``tol=0``) with its default ``popsize=15``
  (15 d members); ``de_n``: the same with a swarm-sized population
  (``popsize = max(1, round(N / d))``, i.e. about ``N`` members).
* ``random``: uniform samples in the box.
* ``cma``: this package's own CMA-ES (:class:`ntsmc_gym.optim.cmaes.CMAES`, the one behind
  ``minimize(method="cma")`` and ``tune-ukf --method cma``): lambda = N, active covariance
  update, restarts without population growth, reflection at the bounds. Not in the default
  method list (the committed run predates it); ``--methods ... cma`` adds it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
from scipy.optimize import differential_evolution

from ntsmc_gym.optim import make_optimizer, validate_bounds

__all__ = ["METHODS", "METHOD_LABELS", "BudgetedObjective", "StopRun", "cma_available",
           "run_method"]

#: method key -> label used in tables
METHOD_LABELS = {
    "mcss": "MCSS",
    "css": "CSS",
    "cmaes": "CMA-ES (IPOP)",
    "de": "DE (popsize 15)",
    "de_n": "DE (pop ~N)",
    "random": "random",
    "cma": "CMA-ES (optim, λ=N)",
}
#: the methods of the committed BBOB run (``--methods`` default); ``cma`` is extra
METHODS = ("mcss", "css", "cmaes", "de", "de_n", "random")


class StopRun(Exception):
    """Raised by :class:`BudgetedObjective` to end a run (budget used, or final target hit)."""


class BudgetedObjective:
    """A cost ``f(X (n, d)) -> (n,)`` with a hard evaluation cap and an anytime record.

    Args:
        fun: vectorised cost, ``(n, d) -> (n,)``.
        bounds: the box, d pairs ``(low, high)``.
        budget: the most evaluations any run may use.
        f_opt: the optimal value, if known (BBOB); enables the precision targets.
        targets: precision targets ``f - f_opt`` (descending); needs ``f_opt``.
        stop_target: end the run once ``f - f_opt <= stop_target`` (as COCO's experiments
            do: further evaluations cannot change any recorded runtime).
        keep_trace: keep the best cost after every evaluation (``trace``).

    Attributes:
        nfev: evaluations used. best_f, best_x: best cost and its point.
        hits: per target, the 1-based evaluation at which it was first reached (0: never).
        n_outside: evaluated points outside the box (must stay 0: every method is bounded).
        trace: best cost after each evaluation (``keep_trace``).
    """

    def __init__(self, fun: Callable[[np.ndarray], np.ndarray],
                 bounds: Sequence[Sequence[float]] | np.ndarray, budget: int,
                 f_opt: float | None = None, targets: Sequence[float] | None = None,
                 stop_target: float | None = None, keep_trace: bool = False) -> None:
        if int(budget) != budget or budget < 1:
            raise ValueError(f"budget={budget!r} must be a positive integer")
        if (targets is not None or stop_target is not None) and f_opt is None:
            raise ValueError("targets and stop_target need f_opt")
        self.fun = fun
        self.lower, self.upper = validate_bounds(bounds)
        self.dim = self.lower.size
        self.budget = int(budget)
        self.f_opt = None if f_opt is None else float(f_opt)
        self.targets = np.asarray([] if targets is None else targets, dtype=float)
        self.stop_target = None if stop_target is None else float(stop_target)
        self.hits = np.zeros(self.targets.size, dtype=np.int64)
        self.nfev = 0
        self.best_f = math.inf
        self.best_x = np.full(self.dim, np.nan)
        self.n_outside = 0
        self.trace: list[float] | None = [] if keep_trace else None

    @property
    def remaining(self) -> int:
        return self.budget - self.nfev

    @property
    def best_delta(self) -> float:
        """Best precision ``f - f_opt`` reached (``nan`` without ``f_opt``)."""
        return math.nan if self.f_opt is None else self.best_f - self.f_opt

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Evaluate the rows of ``x`` ((n, d) or (d,)) up to the budget; raises
        :class:`StopRun` when the budget is used up or the stop target was reached."""
        x = np.atleast_2d(np.asarray(x, dtype=float))
        if x.shape[1] != self.dim:
            raise ValueError(f"points must have {self.dim} columns, got shape {x.shape}")
        if self.remaining <= 0:
            raise StopRun("budget used")
        take = x[: self.remaining]
        self.n_outside += int(np.sum(np.any((take < self.lower) | (take > self.upper), axis=1)))
        f = np.asarray(self.fun(take), dtype=float).reshape(-1)
        if f.shape != (take.shape[0],):
            raise ValueError(f"cost returned shape {f.shape} for {take.shape[0]} points")
        f = np.where(np.isfinite(f), f, np.inf)
        running = np.minimum.accumulate(np.concatenate([[self.best_f], f]))[1:]
        k = int(np.argmin(f))
        if f[k] < self.best_f:
            self.best_x = take[k].copy()
        if self.targets.size:
            delta = running - self.f_opt
            todo = np.nonzero(self.hits == 0)[0]
            # running is non-increasing: first index with delta <= target
            first = np.searchsorted(-delta, -self.targets[todo], side="left")
            found = first < delta.size
            self.hits[todo[found]] = self.nfev + first[found] + 1
        if self.trace is not None:
            self.trace.extend(running.tolist())
        self.nfev += take.shape[0]
        self.best_f = float(running[-1])
        if self.stop_target is not None and self.best_f - self.f_opt <= self.stop_target:
            raise StopRun("final target reached")
        if take.shape[0] < x.shape[0] or self.remaining <= 0:
            raise StopRun("budget used")
        return f


def cma_available() -> bool:
    """True if the ``cma`` package imports (the ``bench`` extra)."""
    try:
        import cma  # noqa: F401
    except ImportError:
        return False
    return True


def _run_swarm(method: str, obj: BudgetedObjective, seed: int, n_agents: int) -> None:
    bounds = np.column_stack([obj.lower, obj.upper])
    opt = make_optimizer(bounds, method, n_agents=n_agents, max_iter=10**9,
                         max_nfev=obj.budget, seed=seed)
    while not opt.done:
        opt.tell(obj(opt.ask()))


def _run_cmaes(obj: BudgetedObjective, seed: int) -> None:
    import cma

    rng = np.random.default_rng(seed)
    span = obj.upper - obj.lower
    d = obj.dim
    popsize: int | None = None
    while True:  # IPOP restarts; ends by StopRun from the objective
        opts = {"bounds": [[0.0] * d, [1.0] * d], "seed": int(rng.integers(1, 2**31 - 1)),
                "verbose": -9, "verb_log": 0, "verb_disp": 0,
                "maxfevals": max(obj.remaining, 1)}
        if popsize is not None:
            opts["popsize"] = popsize
        es = cma.CMAEvolutionStrategy(0.1 + 0.8 * rng.random(d), 0.2, opts)
        while True:
            u = np.clip(np.asarray(es.ask(), dtype=float), 0.0, 1.0)
            es.tell(list(u), obj(obj.lower + u * span).tolist())
            if es.stop():
                break
        popsize = 2 * int(es.popsize)


def _run_de(obj: BudgetedObjective, seed: int, popsize: int) -> None:
    members = popsize * obj.dim
    differential_evolution(
        lambda xt: obj(xt.T), list(zip(obj.lower, obj.upper, strict=True)),
        popsize=popsize, maxiter=obj.budget // members + 2, polish=False, tol=0.0, atol=0.0,
        rng=seed, vectorized=True, updating="deferred")


def _run_random(obj: BudgetedObjective, seed: int) -> None:
    rng = np.random.default_rng(seed)
    span = obj.upper - obj.lower
    while True:
        obj(obj.lower + rng.random((min(1000, max(obj.remaining, 1)), obj.dim)) * span)


def run_method(method: str, obj: BudgetedObjective, seed: int, n_agents: int = 20) -> str:
    """Run ``method`` on ``obj`` until its budget is used (or its stop target hit).

    Returns why the run ended. Results are read from ``obj`` (``best_f``, ``nfev``, ...).
    A method that stops by itself before the budget is used (it should not) ends the run
    with whatever it used.
    """
    if method not in METHOD_LABELS:
        raise ValueError(f"method={method!r} unknown; choose from {list(METHOD_LABELS)}")
    try:
        if method in ("mcss", "css", "cma"):
            _run_swarm(method, obj, seed, n_agents)
        elif method == "cmaes":
            _run_cmaes(obj, seed)
        elif method == "de":
            _run_de(obj, seed, 15)
        elif method == "de_n":
            _run_de(obj, seed, max(1, round(n_agents / obj.dim)))
        else:
            _run_random(obj, seed)
    except StopRun as stop:
        return str(stop)
    return "method stopped by itself"
