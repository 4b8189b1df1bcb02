"""``minimize``: run CSS or MCSS on a cost function, serially or on a process pool."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

from ._base import OptimizeResult, PopulationOptimizer
from .css import ChargedSystemSearch
from .mcss import ModifiedChargedSystemSearch

__all__ = ["METHODS", "make_optimizer", "minimize"]

METHODS: dict[str, type[PopulationOptimizer]] = {
    "css": ChargedSystemSearch,
    "mcss": ModifiedChargedSystemSearch,
}


def make_optimizer(
    bounds: Sequence[Sequence[float]] | np.ndarray,
    method: str = "mcss",
    n_agents: int = 20,
    max_iter: int = 100,
    seed: int | None = None,
    max_nfev: int | None = None,
    **options: Any,
) -> PopulationOptimizer:
    """Build the ask/tell optimizer named ``method`` ("mcss" or "css")."""
    key = str(method).lower()
    if key not in METHODS:
        raise ValueError(f"method={method!r} unknown; choose one of {sorted(METHODS)}")
    return METHODS[key](
        bounds, n_agents=n_agents, max_iter=max_iter, seed=seed, max_nfev=max_nfev, **options
    )


def _as_float(value: Any) -> float:
    try:
        return float(np.asarray(value, dtype=float).reshape(()))
    except (TypeError, ValueError):
        return float("nan")


def minimize(
    fun: Callable[[np.ndarray], float],
    bounds: Sequence[Sequence[float]] | np.ndarray,
    method: str = "mcss",
    n_agents: int = 20,
    max_iter: int = 100,
    seed: int | None = None,
    workers: int = 1,
    callback: Callable[[int, np.ndarray, float], Any] | None = None,
    max_nfev: int | None = None,
    vectorized: bool = False,
    **options: Any,
) -> OptimizeResult:
    """Minimise ``fun`` over the box ``bounds`` with (modified) Charged System Search.

    Args:
        fun: cost ``fun(x) -> float`` for x of shape (d,); with ``vectorized=True``,
            ``fun(X) -> (n,)`` for X of shape (n, d). Non-finite costs (and values that cannot
            be converted to float) count as the worst possible cost.
        bounds: d pairs ``(low, high)``.
        method: ``"mcss"`` (default) or ``"css"``.
        n_agents: population size N.
        max_iter: populations to evaluate, the initial one included.
        seed: random seed; the same seed gives the same result, for any ``workers``.
        workers: ``> 1`` evaluates each population on a ``ProcessPoolExecutor`` with that many
            processes (``fun`` must be picklable); results are identical to serial runs
            because the points are fixed before evaluation and the costs come back in order.
        callback: ``callback(iteration, best_x, best_f)`` after each population; a return
            value of ``True`` stops the run.
        max_nfev: optional evaluation budget (see :class:`PopulationOptimizer`).
        vectorized: ``fun`` takes the whole population at once.
        **options: passed to the optimizer class (e.g. ``cmcr`` for CSS).

    Returns:
        :class:`OptimizeResult` with ``x``, ``fun``, ``nfev``, ``nit``, ``history``.
    """
    if int(workers) != workers or workers < 1:
        raise ValueError(f"workers={workers!r} must be an integer >= 1")
    if vectorized and workers > 1:
        raise ValueError("vectorized=True cannot be combined with workers > 1")
    opt = make_optimizer(bounds, method, n_agents, max_iter, seed, max_nfev, **options)
    pool = ProcessPoolExecutor(max_workers=int(workers)) if workers > 1 else None
    message = "maximum number of iterations or evaluations reached"
    try:
        while not opt.done:
            x = opt.ask()
            if vectorized:
                costs = np.asarray(fun(x), dtype=float).reshape(-1)
            elif pool is not None:
                chunk = max(1, len(x) // (4 * int(workers)))
                costs = np.array([_as_float(c) for c in pool.map(fun, x, chunksize=chunk)])
            else:
                costs = np.array([_as_float(fun(xi)) for xi in x])
            opt.tell(costs)
            if callback is not None and callback(opt.nit, opt.best_x.copy(), opt.best_f) is True:
                message = "stopped by callback"
                break
    finally:
        if pool is not None:
            pool.shutdown()
    return opt.result(message)
