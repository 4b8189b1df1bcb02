"""Differential evolution (Storn & Price 1997) through scipy, one population per batch.

R. Storn & K. Price, "Differential Evolution - A Simple and Efficient Heuristic for Global
Optimization over Continuous Spaces", J. Global Optimization 11:341-359 (1997). The algorithm
is scipy's :func:`scipy.optimize.differential_evolution` (``best1bin``, mutation (0.5, 1),
recombination 0.7) with ``updating="deferred"``: every generation is a fixed population of
trial vectors, handed to ``evaluate`` as one batch through scipy's map-like ``workers`` hook,
so the costs can be computed in any order or in parallel without changing the result.

Equal budgets: the population has exactly ``n_agents`` members (an initial Latin hypercube
drawn with the optimizer's seed is passed as ``init``), ``maxiter`` is set so that
``n_agents * (generations)`` evaluations are made, ``maxfun`` caps them too, and
``polish=False`` (no gradient polishing after the run); scipy keeps every trial vector in the
box (it resamples out-of-range components), and the points are clipped to the box once more
against rounding in its scaling.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence

import numpy as np

from ._base import OptimizeResult, sanitize_costs, validate_bounds

__all__ = ["latin_hypercube", "run_de"]


class _Stop(Exception):
    """Ends scipy's loop from inside a batch (callback asked to stop)."""


def latin_hypercube(n: int, lower: np.ndarray, upper: np.ndarray,
                    rng: np.random.Generator) -> np.ndarray:
    """``n`` points in the box, one in each of ``n`` equal slices of every axis."""
    d = lower.size
    strata = np.column_stack([rng.permutation(n) for _ in range(d)])
    u = (strata + rng.random((n, d))) / n
    return lower + u * (upper - lower)


def run_de(
    evaluate: Callable[[np.ndarray], np.ndarray],
    bounds: Sequence[Sequence[float]] | np.ndarray,
    n_agents: int,
    generations: int,
    seed: int | None = None,
    callback: Callable[[int, np.ndarray, float], object] | None = None,
    mutation: float | tuple[float, float] = (0.5, 1.0),
    recombination: float = 0.7,
    strategy: str = "best1bin",
) -> OptimizeResult:
    """Minimise with DE: ``generations`` populations of ``n_agents`` (the initial one included).

    Args:
        evaluate: costs of a batch, ``(n, d) -> (n,)``; non-finite = worst.
        bounds: d pairs (low, high).
        n_agents: population size (>= 5, scipy's minimum).
        generations: populations to evaluate (>= 1).
        seed: seeds the initial population and scipy's generator; same seed, same run.
        callback: ``callback(generation, best_x, best_f)`` after each population; ``True``
            stops the run.
        mutation, recombination, strategy: scipy's DE settings.

    Raises:
        ValueError: ``n_agents < 5`` or ``generations < 1`` (named), or bad bounds.
    """
    from scipy.optimize import differential_evolution

    lower, upper = validate_bounds(bounds)
    if int(n_agents) != n_agents or n_agents < 5:
        raise ValueError(f"n_agents={n_agents!r}: differential evolution needs >= 5")
    if int(generations) != generations or generations < 1:
        raise ValueError(f"generations={generations!r} must be an integer >= 1")
    n, gens = int(n_agents), int(generations)
    rng = np.random.default_rng(seed)
    init = latin_hypercube(n, lower, upper, rng)
    state = {"nfev": 0, "nit": 0, "best_f": np.inf, "best_x": init[0].copy(),
             "history": [], "stopped": False}

    def batch(x: np.ndarray) -> np.ndarray:
        x = np.clip(np.atleast_2d(np.asarray(x, dtype=float)), lower, upper)
        c = sanitize_costs(evaluate(x), x.shape[0])
        state["nfev"] += x.shape[0]
        state["nit"] += 1
        k = int(np.argmin(c))
        if c[k] < state["best_f"]:
            state["best_f"], state["best_x"] = float(c[k]), x[k].copy()
        state["history"].append(state["best_f"])
        if callback is not None and callback(state["nit"], state["best_x"].copy(),
                                             state["best_f"]) is True:
            state["stopped"] = True
            raise _Stop
        return c

    def workers(_func: Callable, points: Iterable) -> list[float]:
        return batch(np.asarray(list(points), dtype=float)).tolist()

    def single(x: np.ndarray) -> float:  # scipy evaluates through ``workers``; fallback only
        return float(batch(x)[0])

    try:
        differential_evolution(
            single, list(zip(lower, upper, strict=True)), strategy=strategy,
            maxiter=gens - 1, popsize=1, init=init, mutation=mutation,
            recombination=recombination, rng=rng, polish=False, tol=0.0, atol=0.0,
            updating="deferred", workers=workers)
        message = "maximum number of iterations or evaluations reached"
    except _Stop:
        message = "stopped by callback"
    return OptimizeResult(x=state["best_x"], fun=float(state["best_f"]), nfev=state["nfev"],
                          nit=state["nit"], history=list(state["history"]), method="de",
                          message=message)
