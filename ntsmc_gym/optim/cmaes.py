"""CMA-ES, the covariance matrix adaptation evolution strategy, in the ask/tell form.

Written from the description in N. Hansen, "The CMA Evolution Strategy: A Tutorial"
(arXiv:1604.00772, 2016; the (mu/mu_w, lambda)-CMA-ES with rank-one and rank-mu updates,
the active (negative-weight) covariance update and cumulative step-size adaptation), with
the defaults of its Table 1, and the restart idea of
A. Auger & N. Hansen, "A restart CMA evolution strategy with increasing population size"
(CEC 2005) without the population increase (every ``ask`` of this package returns
``n_agents`` points, so lambda is fixed). Numpy only.

Bounds: the strategy searches an unbounded genotype ``u`` in unit-cube coordinates; a point is
evaluated at its reflection into the box, ``x = lower + span * tri(u)`` with the triangle wave
``tri(u) = 1 - |(u mod 2) - 1|`` (identity on [0, 1], mirrored beyond), so no evaluated point
lies outside the box while the update uses the unmodified Gaussian samples.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ._base import PopulationOptimizer

__all__ = ["CMAES", "reflect_unit"]


def reflect_unit(u: np.ndarray) -> np.ndarray:
    """Fold any real coordinates into [0, 1] by mirroring at 0 and 1 (period 2)."""
    return 1.0 - np.abs(np.mod(u, 2.0) - 1.0)


class CMAES(PopulationOptimizer):
    """(mu/mu_w, lambda)-CMA-ES with lambda = ``n_agents`` (Hansen 2016).

    Args:
        bounds, n_agents, max_iter, seed, max_nfev: as :class:`PopulationOptimizer`;
            ``n_agents`` is lambda, the offspring per generation.
        sigma0: initial step size in unit-cube coordinates (0.2: a fifth of each range).
        x0: initial mean in the box (d,); ``None`` draws it uniformly from the middle 80 %
            of the box with the optimizer's seed.
        restart: start afresh (new random mean, ``sigma0``, identity covariance) when the
            step size has collapsed (``sigma * max sqrt(C_kk) < tol_x``), the covariance is
            ill-conditioned (> 1e14) or the generation's costs are all equal.
        tol_x: step-size collapse threshold in unit-cube coordinates (1e-11).
        active: active covariance update (the tutorial's default weights: the worse half of
            the samples enter the rank-mu update with negative weights; Jastrebski & Arnold
            2006); ``False``: positive weights only.

    Raises:
        ValueError: a bad ``sigma0``, ``x0`` or ``tol_x`` (named), or anything
            :class:`PopulationOptimizer` rejects.
    """

    method = "cma"

    def __init__(
        self,
        bounds: Sequence[Sequence[float]] | np.ndarray,
        n_agents: int = 20,
        max_iter: int = 100,
        seed: int | None = None,
        max_nfev: int | None = None,
        sigma0: float = 0.2,
        x0: Sequence[float] | np.ndarray | None = None,
        restart: bool = True,
        tol_x: float = 1e-11,
        active: bool = True,
    ) -> None:
        super().__init__(bounds, n_agents, max_iter, seed, max_nfev)
        if not (np.isfinite(sigma0) and sigma0 > 0):
            raise ValueError(f"sigma0={sigma0!r} must be a finite number > 0")
        if not (np.isfinite(tol_x) and tol_x > 0):
            raise ValueError(f"tol_x={tol_x!r} must be a finite number > 0")
        self.span = self.upper - self.lower
        if x0 is not None:
            x0 = np.asarray(x0, dtype=float).reshape(-1)
            if x0.shape != (self.dim,) or np.any(x0 < self.lower) or np.any(x0 > self.upper):
                raise ValueError(f"x0={x0!r} must have shape ({self.dim},) and lie in the box")
            self._x0 = (x0 - self.lower) / self.span
        else:
            self._x0 = None
        self.sigma0 = float(sigma0)
        self.restart = bool(restart)
        self.tol_x = float(tol_x)
        self.active = bool(active)
        self.restarts = 0
        self._set_constants()
        self._reset(first=True)

    # ------------------------------------------------------------------ parameters
    def _set_constants(self) -> None:
        n, lam = self.dim, self.n_agents
        self.mu = lam // 2
        w = np.log((lam + 1) / 2.0) - np.log(np.arange(1, lam + 1))  # w'_i, i = 1..lambda
        pos, neg = w[: self.mu], w[self.mu:]
        self.weights = pos / pos.sum()  # recombination (mean update) weights
        self.mu_eff = 1.0 / np.sum(self.weights**2)
        me = self.mu_eff
        self.c_sigma = (me + 2.0) / (n + me + 5.0)
        self.d_sigma = 1.0 + 2.0 * max(0.0, np.sqrt((me - 1.0) / (n + 1.0)) - 1.0) + self.c_sigma
        self.c_c = (4.0 + me / n) / (n + 4.0 + 2.0 * me / n)
        self.c_1 = 2.0 / ((n + 1.3) ** 2 + me)
        self.c_mu = min(1.0 - self.c_1, 2.0 * (me - 2.0 + 1.0 / me) / ((n + 2.0) ** 2 + me))
        self.chi_n = np.sqrt(n) * (1.0 - 1.0 / (4.0 * n) + 1.0 / (21.0 * n**2))
        # active CMA (tutorial eq. 53): negative weights for the worse half of the samples
        neg = neg[neg < 0]
        if self.active and neg.size:
            mu_eff_neg = neg.sum() ** 2 / np.sum(neg**2)
            scale = min(1.0 + self.c_1 / self.c_mu, 1.0 + 2.0 * mu_eff_neg / (me + 2.0),
                        (1.0 - self.c_1 - self.c_mu) / (n * self.c_mu))
            neg = scale * neg / np.abs(neg).sum()
        else:
            neg = np.zeros(0)
        self.c_weights = np.concatenate([self.weights, neg])  # rank-mu update weights

    def _reset(self, first: bool = False) -> None:
        n = self.dim
        if first and self._x0 is not None:
            self.mean = self._x0.copy()
        else:
            self.mean = 0.1 + 0.8 * self.rng.random(n)
        self.sigma = self.sigma0
        self.C = np.eye(n)
        self.B = np.eye(n)
        self.D = np.ones(n)
        self.p_sigma = np.zeros(n)
        self.p_c = np.zeros(n)
        self.generation = 0
        self._y: np.ndarray | None = None

    # ------------------------------------------------------------------ ask/tell hooks
    def _sample(self) -> np.ndarray:
        z = self.rng.standard_normal((self.n_agents, self.dim))
        self._y = (z * self.D) @ self.B.T  # rows ~ N(0, C)
        u = self.mean + self.sigma * self._y
        return self.lower + self.span * reflect_unit(u)

    def _initial_population(self) -> np.ndarray:
        return self._sample()

    def _propose(self) -> np.ndarray:
        return self._sample()

    def _accept(self, x: np.ndarray, costs: np.ndarray) -> None:
        y = self._y
        assert y is not None
        order = np.argsort(costs, kind="stable")
        y_sorted = y[order]
        y_w = self.weights @ y_sorted[: self.mu]
        self.mean = self.mean + self.sigma * y_w
        self.generation += 1
        n = self.dim
        inv_sqrt_c_y = self.B @ ((self.B.T @ y_w) / self.D)
        cs = self.c_sigma
        self.p_sigma = (1 - cs) * self.p_sigma + np.sqrt(cs * (2 - cs) * self.mu_eff) * inv_sqrt_c_y
        norm_ps = float(np.linalg.norm(self.p_sigma))
        h_sigma = norm_ps / np.sqrt(1 - (1 - cs) ** (2 * self.generation)) < (
            1.4 + 2.0 / (n + 1)) * self.chi_n
        cc = self.c_c
        self.p_c = (1 - cc) * self.p_c + h_sigma * np.sqrt(cc * (2 - cc) * self.mu_eff) * y_w
        y_used = y_sorted[: self.c_weights.size]
        w_c = self.c_weights.copy()
        if w_c.size > self.mu:  # negative weights rescaled by n / |C^-1/2 y|^2 (eq. 46)
            white = ((y_used[self.mu:] @ self.B) / self.D)
            w_c[self.mu:] *= n / np.maximum(np.sum(white**2, axis=1), 1e-300)
        rank_mu = (y_used.T * w_c) @ y_used
        delta = (1 - h_sigma) * cc * (2 - cc)
        decay = 1 - self.c_1 - self.c_mu * float(self.c_weights.sum()) + self.c_1 * delta
        self.C = (decay * self.C
                  + self.c_1 * np.outer(self.p_c, self.p_c) + self.c_mu * rank_mu)
        self.sigma *= float(np.exp(min(1.0, (cs / self.d_sigma) * (norm_ps / self.chi_n - 1))))
        self.C = (self.C + self.C.T) / 2.0
        eigval, self.B = np.linalg.eigh(self.C)
        self.D = np.sqrt(np.maximum(eigval, 1e-300))
        if self.restart and self._should_restart(costs):
            self.restarts += 1
            self._reset()

    def _should_restart(self, costs: np.ndarray) -> bool:
        finite = costs[np.isfinite(costs)]
        flat = finite.size == costs.size and float(np.ptp(finite)) == 0.0
        collapsed = self.sigma * float(self.D.max()) < self.tol_x
        ill = float(self.D.max() / self.D.min()) ** 2 > 1e14
        return flat or collapsed or ill or not np.isfinite(self.sigma)
