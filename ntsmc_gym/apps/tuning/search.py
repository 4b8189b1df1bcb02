"""The one optimization loop of the tuners: MCSS/CSS ask/tell, costs through ``run_jobs``.

Each population is fixed by the optimizer before it is evaluated and its costs come back in
order (:meth:`ntsmc_gym.apps.jobs.JobPool.map`), so the result does not depend on ``workers``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from ntsmc_gym.apps.jobs import JobPool, check_workers
from ntsmc_gym.optim import METHODS, OptimizeResult, make_optimizer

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
    """``method`` if it names an optimizer (``"mcss"`` or ``"css"``), else ``ValueError``."""
    if method not in METHODS:
        raise ValueError(f"method={method!r}: expected one of {sorted(METHODS)}")
    return str(method)


def population_search(cost: Callable[[np.ndarray], float],
                      bounds: Sequence[tuple[float, float]], *, budget: int, n_agents: int,
                      method: str = "mcss", seed: int = 0, workers: int = 1,
                      progress: bool = True, desc: str = "tuning") -> OptimizeResult:
    """Minimize ``cost`` over the box ``bounds`` with ``budget`` evaluations.

    Args:
        cost: picklable callable, decision vector (d,) -> float (non-finite = worst).
        bounds: d pairs (low, high).
        budget, n_agents: evaluations and population size (:func:`check_budget`).
        method: ``"mcss"`` or ``"css"``. seed: optimizer seed.
        workers: processes evaluating a population (1: in this process).
        progress: a tqdm bar (evaluations) showing the best cost so far.
        desc: the bar's label.
    """
    check_workers(workers)
    opt = make_optimizer(bounds, check_method(method), n_agents=n_agents, max_iter=10**9,
                         max_nfev=int(budget), seed=seed)
    from tqdm.auto import tqdm

    bar = tqdm(total=opt.total_iter * opt.n_agents, desc=desc, unit="eval",
               disable=not progress)
    with bar, JobPool(workers) as pool:  # the workers start once for every population
        while not opt.done:
            x = opt.ask()
            costs = pool.map(cost, list(x), progress=lambda done, total: bar.update(1))
            opt.tell(np.asarray(costs, dtype=float))
            bar.set_postfix(best=f"{opt.best_f:.4g}")
    return opt.result("evaluation budget used")
