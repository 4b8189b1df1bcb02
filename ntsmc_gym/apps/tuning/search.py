"""The one optimization loop of the tuners: MCSS, CSS, CMA-ES or DE, costs through a JobPool.

Every method (:func:`ntsmc_gym.optim.minimize.run_batches`) fixes a population of
``n_agents`` points before it is evaluated, and its costs come back in order
(:meth:`ntsmc_gym.apps.jobs.JobPool.map`), so the result does not depend on ``workers``;
CMA-ES through its ask/tell form, DE through scipy's map-like ``workers`` hook with deferred
updating.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
from tqdm.auto import tqdm

from ntsmc_gym.apps.jobs import check_workers, make_pool
from ntsmc_gym.optim import OptimizeResult
from ntsmc_gym.optim.minimize import METHOD_NAMES, run_batches

__all__ = ["check_budget", "check_method", "default_agents", "population_search"]


def check_budget(budget: object, n_agents: object = None) -> tuple[int, int]:
    """Validate an evaluation budget (int >= 4) and population size; returns both.

    ``n_agents=None`` picks :func:`default_agents`; the population never exceeds the budget.
    A run evaluates ``(budget // n_agents) * n_agents`` candidates. Raises ``ValueError``
    naming the bad value.
    """
    if isinstance(budget, bool) or not isinstance(budget, int | np.integer) or budget < 4:
        raise ValueError(f"budget={budget!r} must be an integer >= 4 (cost evaluations)")
    if n_agents is None:
        n_agents = default_agents(int(budget))
    if isinstance(n_agents, bool) or not isinstance(n_agents, int | np.integer) or n_agents < 4:
        raise ValueError(f"n_agents={n_agents!r} must be an integer >= 4")
    return int(budget), min(int(n_agents), int(budget))


def default_agents(budget: int) -> int:
    """Default population size for ``budget`` evaluations: ``clip(budget // 10, 6, 20)``,
    or ``max(4, budget // 2)`` if that leaves fewer than two populations (so that the
    optimizer moves at least once)."""
    n = int(np.clip(budget // 10, 6, 20))
    return n if budget >= 2 * n else max(4, budget // 2)


def check_method(method: object) -> str:
    """``method`` if it names an optimizer (``"mcss"``, ``"css"``, ``"cma"`` or ``"de"``),
    else ``ValueError`` listing the valid names."""
    if method not in METHOD_NAMES:
        raise ValueError(f"method={method!r}: expected one of {list(METHOD_NAMES)}")
    return str(method)


def population_search(cost: Callable[[np.ndarray], float],
                      bounds: Sequence[tuple[float, float]], *, budget: int, n_agents: int,
                      method: str = "mcss", seed: int = 0, workers: int = 1,
                      progress: bool = True, desc: str = "tuning", backend: str = "local",
                      address: str | None = None) -> OptimizeResult:
    """Minimize ``cost`` over the box ``bounds`` with at most ``budget`` evaluations.

    Args:
        cost: picklable callable, decision vector (d,) -> float (non-finite = worst).
        bounds: d pairs (low, high); no point outside them is evaluated.
        budget, n_agents: evaluations and population size (:func:`check_budget`); every
            method evaluates ``budget // n_agents`` populations of ``n_agents`` points.
        method: ``"mcss"``, ``"css"``, ``"cma"`` (CMA-ES) or ``"de"`` (differential
            evolution, needs ``n_agents >= 5``). seed: optimizer seed.
        workers: processes evaluating a population (1: in this process).
        progress: a tqdm bar (evaluations) showing the best cost so far.
        desc: the bar's label.
        backend, address: ``"local"`` processes or ``"ray"`` tasks (a local Ray of
            ``workers`` CPUs, or the cluster at ``address``); the same result either way.
    """
    check_workers(workers)
    method = check_method(method)
    budget, n_agents = int(budget), int(n_agents)
    bar = tqdm(total=(budget // n_agents) * n_agents, desc=desc, unit="eval",
               disable=not progress)
    # the workers (or Ray) start once for every population
    with bar, make_pool(workers, backend, address) as pool:

        def evaluate(x: np.ndarray) -> np.ndarray:
            costs = pool.map(cost, list(x),  # Ray reports completions in batches
                             progress=lambda done, total, n0=bar.n: bar.update(n0 + done - bar.n))
            return np.asarray(costs, dtype=float)

        def show(_iteration: int, _x: np.ndarray, best: float) -> None:
            bar.set_postfix(best=f"{best:.4g}")

        res = run_batches(evaluate, bounds, method, n_agents=n_agents, max_iter=10**9,
                          seed=seed, max_nfev=budget, callback=show)
    res.message = "evaluation budget used"
    return res
