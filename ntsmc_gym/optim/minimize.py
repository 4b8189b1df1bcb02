"""``minimize``: run MCSS, CSS, CMA-ES or DE on a cost function, serially or on a process pool.

Every method evaluates whole populations of ``n_agents`` points (:func:`run_batches`), so the
same budget means the same number of batches for each, and a batch can be evaluated in
parallel without changing the result.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

from ._base import OptimizeResult, PopulationOptimizer
from .cmaes import CMAES
from .css import ChargedSystemSearch
from .de import run_de
from .mcss import ModifiedChargedSystemSearch

__all__ = ["METHODS", "METHOD_NAMES", "check_method_name", "make_optimizer", "minimize",
           "run_batches"]

#: the ask/tell optimizers (``make_optimizer``)
METHODS: dict[str, type[PopulationOptimizer]] = {
    "css": ChargedSystemSearch,
    "mcss": ModifiedChargedSystemSearch,
    "cma": CMAES,
}
#: every method of ``minimize`` / ``run_batches``: the ask/tell ones and scipy's DE
METHOD_NAMES: tuple[str, ...] = ("mcss", "css", "cma", "de")


def check_method_name(method: object) -> str:
    """``method`` lower-cased if it is one of :data:`METHOD_NAMES`, else ``ValueError``."""
    key = str(method).lower() if isinstance(method, str) else None
    if key not in METHOD_NAMES:
        raise ValueError(f"method={method!r} unknown; choose one of {list(METHOD_NAMES)}")
    return key


def make_optimizer(
    bounds: Sequence[Sequence[float]] | np.ndarray,
    method: str = "mcss",
    n_agents: int = 20,
    max_iter: int = 100,
    seed: int | None = None,
    max_nfev: int | None = None,
    **options: Any,
) -> PopulationOptimizer:
    """Build the ask/tell optimizer named ``method`` ("mcss", "css" or "cma").

    ``"de"`` has no ask/tell form (scipy drives its own loop): use :func:`run_batches`.
    """
    key = check_method_name(method)
    if key not in METHODS:
        raise ValueError(f"method={method!r} has no ask/tell optimizer (use run_batches or "
                         f"minimize); ask/tell methods: {sorted(METHODS)}")
    return METHODS[key](
        bounds, n_agents=n_agents, max_iter=max_iter, seed=seed, max_nfev=max_nfev, **options
    )


def run_batches(
    evaluate: Callable[[np.ndarray], np.ndarray],
    bounds: Sequence[Sequence[float]] | np.ndarray,
    method: str = "mcss",
    n_agents: int = 20,
    max_iter: int = 100,
    seed: int | None = None,
    max_nfev: int | None = None,
    callback: Callable[[int, np.ndarray, float], Any] | None = None,
    **options: Any,
) -> OptimizeResult:
    """Minimise with populations evaluated as batches by ``evaluate((n, d)) -> (n,)``.

    Every method evaluates ``min(max_iter, max_nfev // n_agents)`` populations of exactly
    ``n_agents`` points inside the box, so it never uses more than ``max_nfev`` evaluations,
    and the same seed gives the same run whatever ``evaluate`` does in parallel. ``callback``
    and ``options`` as in :func:`minimize`.
    """
    key = check_method_name(method)
    if key == "de":
        if max_nfev is not None and (int(max_nfev) != max_nfev or max_nfev < n_agents):
            raise ValueError(f"max_nfev={max_nfev!r} must be an integer >= n_agents={n_agents}")
        if int(max_iter) != max_iter or max_iter < 1:
            raise ValueError(f"max_iter={max_iter!r} must be an integer >= 1")
        gens = int(max_iter) if max_nfev is None else min(int(max_iter), max_nfev // n_agents)
        return run_de(evaluate, bounds, n_agents, gens, seed, callback, **options)
    opt = make_optimizer(bounds, key, n_agents, max_iter, seed, max_nfev, **options)
    message = "maximum number of iterations or evaluations reached"
    while not opt.done:
        opt.tell(evaluate(opt.ask()))
        if callback is not None and callback(opt.nit, opt.best_x.copy(), opt.best_f) is True:
            message = "stopped by callback"
            break
    return opt.result(message)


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
    """Minimise ``fun`` over the box ``bounds`` with a population method.

    Args:
        fun: cost ``fun(x) -> float`` for x of shape (d,); with ``vectorized=True``,
            ``fun(X) -> (n,)`` for X of shape (n, d). Non-finite costs (and values that cannot
            be converted to float) count as the worst possible cost.
        bounds: d pairs ``(low, high)``; no point outside them is ever evaluated.
        method: ``"mcss"`` (default, modified CSS), ``"css"`` (Kaveh & Talatahari 2010),
            ``"cma"`` (CMA-ES, Hansen 2016, :class:`~.cmaes.CMAES`, lambda = ``n_agents``) or
            ``"de"`` (differential evolution, Storn & Price 1997, scipy's, population
            ``n_agents`` >= 5, :func:`~.de.run_de`).
        n_agents: population size N (points per batch, for every method).
        max_iter: populations to evaluate, the initial one included.
        seed: random seed; the same seed gives the same result, for any ``workers``.
        workers: ``> 1`` evaluates each population on a ``ProcessPoolExecutor`` with that many
            processes (``fun`` must be picklable); results are identical to serial runs
            because the points are fixed before evaluation and the costs come back in order.
        callback: ``callback(iteration, best_x, best_f)`` after each population; a return
            value of ``True`` stops the run.
        max_nfev: optional evaluation budget: at most ``max_nfev`` evaluations, in
            ``min(max_iter, max_nfev // n_agents)`` populations.
        vectorized: ``fun`` takes the whole population at once.
        **options: passed to the method (e.g. ``cmcr`` for CSS, ``sigma0`` for CMA-ES,
            ``mutation`` for DE).

    Returns:
        :class:`OptimizeResult` with ``x``, ``fun``, ``nfev``, ``nit``, ``history``.
    """
    if int(workers) != workers or workers < 1:
        raise ValueError(f"workers={workers!r} must be an integer >= 1")
    if vectorized and workers > 1:
        raise ValueError("vectorized=True cannot be combined with workers > 1")
    check_method_name(method)
    pool = ProcessPoolExecutor(max_workers=int(workers)) if workers > 1 else None

    def evaluate(x: np.ndarray) -> np.ndarray:
        if vectorized:
            return np.asarray(fun(x), dtype=float).reshape(-1)
        if pool is not None:
            chunk = max(1, len(x) // (4 * int(workers)))
            return np.array([_as_float(c) for c in pool.map(fun, x, chunksize=chunk)])
        return np.array([_as_float(fun(xi)) for xi in x])

    try:
        return run_batches(evaluate, bounds, method, n_agents, max_iter, seed, max_nfev,
                           callback, **options)
    finally:
        if pool is not None:
            pool.shutdown()
