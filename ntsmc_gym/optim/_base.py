"""Shared machinery of the population optimizers: bounds, cost sanitising, ask/tell, results.

Numpy only (docs/architecture.md: ``optim`` depends on numpy alone).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

__all__ = ["OptimizeResult", "PopulationOptimizer", "validate_bounds"]


@dataclass
class OptimizeResult:
    """Outcome of a run.

    Attributes:
        x: best decision vector found, shape (d,).
        fun: its cost (``inf`` only if every evaluation was non-finite).
        nfev: number of cost evaluations.
        nit: number of populations evaluated (the initial one included).
        history: best cost so far after each evaluated population, length ``nit``.
        method: ``"css"`` or ``"mcss"``.
        message: why the run stopped.
    """

    x: np.ndarray
    fun: float
    nfev: int
    nit: int
    history: list[float] = field(default_factory=list)
    method: str = ""
    message: str = ""


def validate_bounds(
    bounds: Sequence[Sequence[float]] | np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Check ``bounds`` (d pairs ``(low, high)``) and return ``(low, high)``, each shape (d,).

    Raises:
        ValueError: naming the offending entry when the shape is not (d, 2), a bound is
            non-finite, or ``low >= high``.
    """
    try:
        b = np.asarray(bounds, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"bounds={bounds!r} must be a sequence of (low, high) pairs") from exc
    if b.ndim != 2 or b.shape[1] != 2 or b.shape[0] < 1:
        raise ValueError(
            f"bounds must have shape (d, 2) with d >= 1, got shape {b.shape} from {bounds!r}"
        )
    for k, (lo, hi) in enumerate(b):
        if not (np.isfinite(lo) and np.isfinite(hi)):
            raise ValueError(f"bounds[{k}] = ({lo}, {hi}) is not finite")
        if not lo < hi:
            raise ValueError(f"bounds[{k}] = ({lo}, {hi}): lower bound must be < upper bound")
    return b[:, 0].copy(), b[:, 1].copy()


def sanitize_costs(costs: np.ndarray | Sequence[float], n: int) -> np.ndarray:
    """Return costs as float array (n,), non-finite values (NaN, +-inf) replaced by ``+inf``.

    ``+inf`` is the worst possible cost: every comparison ranks it last, charges give it the
    worst value. ``-inf`` is treated as invalid too (a cost that claims to be infinitely good
    is almost always a bug in the cost function, and would otherwise capture the swarm).
    """
    c = np.asarray(costs, dtype=float).reshape(-1)
    if c.shape != (n,):
        raise ValueError(f"costs must have shape ({n},), got {np.shape(costs)}")
    return np.where(np.isfinite(c), c, np.inf)


class PopulationOptimizer:
    """Ask/tell base class: ``x = opt.ask()`` (n_agents, d) -> evaluate -> ``opt.tell(costs)``.

    Subclasses implement ``_initial_population()`` and ``_propose()`` (positions to evaluate
    next) and ``_accept(x, costs)`` (absorb an evaluated population).

    Args:
        bounds: d pairs ``(low, high)``; every asked point lies inside them.
        n_agents: population size N (>= 4).
        max_iter: number of populations to evaluate (the initial one included).
        seed: seed of the private ``numpy.random.Generator``; same seed -> same run.
        max_nfev: optional evaluation budget; the run stops before a population would exceed
            it, so a run uses ``min(max_iter, max_nfev // n_agents) * n_agents`` evaluations.
    """

    method = ""

    def __init__(
        self,
        bounds: Sequence[Sequence[float]] | np.ndarray,
        n_agents: int = 20,
        max_iter: int = 100,
        seed: int | None = None,
        max_nfev: int | None = None,
    ) -> None:
        self.lower, self.upper = validate_bounds(bounds)
        self.dim = self.lower.size
        if int(n_agents) != n_agents or n_agents < 4:
            raise ValueError(f"n_agents={n_agents!r} must be an integer >= 4")
        if int(max_iter) != max_iter or max_iter < 1:
            raise ValueError(f"max_iter={max_iter!r} must be an integer >= 1")
        if max_nfev is not None and (int(max_nfev) != max_nfev or max_nfev < n_agents):
            raise ValueError(f"max_nfev={max_nfev!r} must be an integer >= n_agents={n_agents}")
        self.n_agents = int(n_agents)
        self.max_iter = int(max_iter)
        self.max_nfev = None if max_nfev is None else int(max_nfev)
        self.rng = np.random.default_rng(seed)
        self.nfev = 0
        self.nit = 0
        self.history: list[float] = []
        self.best_x = np.full(self.dim, np.nan)
        self.best_f = np.inf
        self._pending: np.ndarray | None = None

    # ------------------------------------------------------------------ schedule
    @property
    def total_iter(self) -> int:
        """Number of populations the run will evaluate (initial one included)."""
        n = self.max_iter
        if self.max_nfev is not None:
            n = min(n, self.max_nfev // self.n_agents)
        return n

    @property
    def done(self) -> bool:
        """True once the iteration or evaluation budget is used up."""
        return self.nit >= self.total_iter

    def progress(self) -> float:
        """Fraction t/t_max in [0, 1] of the moves already made (float division)."""
        moves = max(self.total_iter - 1, 1)
        return min(max(self.nit - 1, 0) / moves, 1.0)

    # ------------------------------------------------------------------ ask/tell
    def ask(self) -> np.ndarray:
        """Positions to evaluate next, shape (n_agents, d), inside the bounds.

        Calling ``ask`` again before ``tell`` returns the same positions.
        """
        if self._pending is None:
            x = self._initial_population() if self.nit == 0 else self._propose()
            self._pending = np.clip(x, self.lower, self.upper)
        return self._pending.copy()

    def tell(self, costs: np.ndarray | Sequence[float]) -> None:
        """Report the costs (n_agents,) of the positions returned by the last ``ask``."""
        if self._pending is None:
            raise RuntimeError("tell() called without a pending ask()")
        c = sanitize_costs(costs, self.n_agents)
        x = self._pending
        self._pending = None
        self.nfev += self.n_agents
        self.nit += 1
        k = int(np.argmin(c))
        if c[k] < self.best_f:
            self.best_f = float(c[k])
            self.best_x = x[k].copy()
        elif not np.isfinite(self.best_f) and np.all(np.isnan(self.best_x)):
            self.best_x = x[k].copy()
        self._accept(x, c)
        self.history.append(self.best_f)

    def result(self, message: str = "") -> OptimizeResult:
        """Snapshot of the best point found so far."""
        return OptimizeResult(
            x=self.best_x.copy(),
            fun=float(self.best_f),
            nfev=self.nfev,
            nit=self.nit,
            history=list(self.history),
            method=self.method,
            message=message,
        )

    # ------------------------------------------------------------------ helpers
    def _uniform(self, n: int) -> np.ndarray:
        return self.lower + self.rng.random((n, self.dim)) * (self.upper - self.lower)

    def _initial_population(self) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def _propose(self) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def _accept(self, x: np.ndarray, costs: np.ndarray) -> None:  # pragma: no cover
        raise NotImplementedError
