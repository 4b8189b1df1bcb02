"""Modified Charged System Search (MCSS): self-adapting, rank-charged, greedy CSS.

The project's modification of Kaveh & Talatahari (2010); rules and reasons in the class
docstring. Numpy only.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ._base import PopulationOptimizer

__all__ = ["ModifiedChargedSystemSearch"]

_EPS = 1e-12


class ModifiedChargedSystemSearch(PopulationOptimizer):
    """Modified CSS. All motion happens in the unit cube ``u = (x - lower) / (upper - lower)``.

    Rules (each replaces a CSS rule that misbehaves, reason in brackets):

    1. **Rank charges** ``q_i = 1 - rank_i / (N - 1)`` (best 1, worst 0). [CSS charges are
       linear in the cost: one diverged evaluation with a huge cost gives every other CP
       charge ~1 and the swarm loses all fitness information.]
    2. **Attraction** as in CSS, on ranks: i pulls j if ``rank_i < rank_j``, or if
       ``rank_j / (rank_i - rank_j) > rand`` for a worse i (same rule, scale free).
    3. **Force law with a shrinking radius.** Weights ``w_ij = p_ij q_i k(r_ij)`` with the CSS
       kernel ``k(r) = r / a^3`` inside, ``1 / r^2`` outside the radius; ``r_ij`` is the
       distance in the unit cube divided by ``sqrt(d)`` and ``a(t) = a0 (a_min / a0)^(t/t_max)``
       shrinks geometrically from ``a0 = 0.2`` to ``a_min = 1e-3``. The acceleration is the
       *normalised* force ``A_j = sum_i w_ij (u_i - u_j) / sum_i w_ij`` (the displacement to
       the charge-weighted attractor), so a step is measured in units of the distance to
       better CPs and never explodes [the raw CSS force mixes an absolute radius with a
       dimensionless separation and routinely throws CPs far out of bounds]. Early on the
       kernel favours far-away good CPs (global), late it favours near neighbours (local).
    4. **Fitness-scaled force steps.** ``c_j = 0.5 + rank_j / (N - 1)``: poor CPs move boldly
       toward their attractor (c = 1.5), the best barely moves along the force (c = 0.5)
       [uses the fitness ordering in the update, not only in the charges].
    5. **Move** ``u_j' = u_j + k_a c_j U1 * A_j + k_v U2 V_j + sigma (u_r1 - u_r2)`` with
       ``U1 ~ U(0, 2)^d`` drawn per component (over- or undershoot the attractor, component
       by component; one scalar per CP instead collapses the swarm onto a line and was far
       worse in the benchmark), ``U2 ~ U(0, 1)`` and two distinct random CPs ``r1 != r2``.
       The last term is the "thermal" agitation: a difference of two CPs has twice the
       swarm's covariance, so the exploration follows the scale and orientation the swarm
       has found by itself (the device differential evolution uses); it also lets the best
       CP, which has no attractor, keep searching. An isotropic Gaussian scaled by the
       per-axis spread was tried first and converged more slowly on every function.
    6. **Success-rule adaptation** (Rechenberg's 1/5 rule on the fraction ``p_s`` of CPs
       that improved in the last iteration): ``sigma <- sigma * exp((p_s - 0.2) / 0.8)``,
       kept in ``[0.1, 2]``, start 0.3 (the difference vector already carries the scale, so
       sigma is a relative factor; with a floor of 1e-3 the agitation died out in narrow
       valleys and 5-D Rosenbrock stalled at ~1e-2); ``k_v = p_s`` (momentum is trusted
       only while moves succeed); ``k_a`` follows CSS' ``0.5 (1 + t/t_max)``.
    7. **Greedy acceptance.** A CP moves to its trial position only if the trial is not
       worse; ``V_j`` is the accepted displacement, or 0 after a rejected move. [In CSS
       every CP moves unconditionally and good positions are kept only in the memory.]
    8. **Bounds:** a component that leaves ``[0, 1]`` is put half way between its old value
       and the violated bound (keeps the direction of the move and never lands on the bound
       repeatedly).
    9. **Re-seeding:** when the best cost has not improved for ``stall`` iterations
       (default ``max(20, 2 d)``) or the swarm spread collapses below 1e-9, the worst N/4 CPs
       are replaced by uniform random points (evaluated and accepted unconditionally) and
       sigma is reset to its initial value; the charged memory (best ``N/4`` ever) keeps the
       good points.
    10. **Restart of stuck CPs:** a CP whose trials have failed more than ``age_limit = 20``
        times in a row proposes, instead of its force step, a random charged-memory member
        plus the agitation term ``sigma (u_r1 - u_r2)`` (greedy acceptance as usual, so no
        progress is lost). [With per-component random steps, a poor CP in a narrow curved
        valley (Rosenbrock) can fail for hundreds of iterations and is wasted; this rule
        took 5-D Rosenbrock from ~4e-6 to ~1e-15 at 20 000 evaluations. A forced
        (unconditional) restart, and a limit of 5 or 10, were tried and were worse.]

    All parameters are fixed across problems (no per-function tuning).
    """

    method = "mcss"
    ps_target = 0.2
    sigma_floor = 0.1
    age_limit = 20

    def __init__(
        self,
        bounds: Sequence[Sequence[float]] | np.ndarray,
        n_agents: int = 20,
        max_iter: int = 100,
        seed: int | None = None,
        max_nfev: int | None = None,
        radius_start: float = 0.2,
        radius_end: float = 1e-3,
        sigma0: float = 0.3,
        stall: int | None = None,
    ) -> None:
        super().__init__(bounds, n_agents, max_iter, seed, max_nfev)
        if not 0 < radius_end <= radius_start:
            raise ValueError(f"need 0 < radius_end={radius_end!r} <= radius_start={radius_start!r}")
        if not sigma0 > 0:
            raise ValueError(f"sigma0={sigma0!r} must be > 0")
        self.radius_start = float(radius_start)
        self.radius_end = float(radius_end)
        self.sigma0 = float(sigma0)
        self.sigma = float(sigma0)
        self.stall = max(20, 2 * self.dim) if stall is None else int(stall)
        self.span = self.upper - self.lower
        self.memory_size = max(1, self.n_agents // 4)
        n, d = self.n_agents, self.dim
        self.u = np.empty((n, d))
        self.f = np.full(n, np.inf)
        self.v = np.zeros((n, d))
        self.k_v = 0.5
        self.mem_x = np.empty((0, d))
        self.mem_f = np.empty(0)
        self._trial_u = np.empty((n, d))
        self._forced = np.ones(n, dtype=bool)
        self._age = np.zeros(n, dtype=int)
        self._since_improve = 0
        self._last_best = np.inf
        self.n_reseeds = 0

    # --------------------------------------------------------------- coordinates
    def _to_x(self, u: np.ndarray) -> np.ndarray:
        return self.lower + u * self.span

    def _initial_population(self) -> np.ndarray:
        self._trial_u = self.rng.random((self.n_agents, self.dim))
        self._forced = np.ones(self.n_agents, dtype=bool)
        return self._to_x(self._trial_u)

    def _ranks(self) -> np.ndarray:
        order = np.argsort(self.f, kind="stable")
        ranks = np.empty(self.n_agents, dtype=float)
        ranks[order] = np.arange(self.n_agents)
        return ranks

    def _propose(self) -> np.ndarray:
        rng = self.rng
        n, d = self.n_agents, self.dim
        u = self.u
        forced = np.zeros(n, dtype=bool)
        if self._since_improve >= self.stall or np.ptp(u, axis=0).max() < 1e-9:
            worst = np.argsort(self.f, kind="stable")[n - self.memory_size :]
            forced[worst] = True
            self._since_improve = 0
            self.sigma = self.sigma0
            self.n_reseeds += 1
        t = self.progress()
        ranks = self._ranks()
        q = 1.0 - ranks / (n - 1)
        c = 0.5 + ranks / (n - 1)
        diff = u[None, :, :] - u[:, None, :]  # diff[j, i] = u_i - u_j
        r = np.linalg.norm(diff, axis=2) / np.sqrt(d)
        rj = ranks[:, None]
        ri = ranks[None, :]
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = rj / (ri - rj)
        p = (ri < rj) | ((ri > rj) & (ratio > rng.random((n, n))))
        np.fill_diagonal(p, False)
        a = self.radius_start * (self.radius_end / self.radius_start) ** t
        kernel = np.where(r < a, r / a**3, 1.0 / np.maximum(r, _EPS) ** 2)
        w = np.where(p, q[None, :] * kernel, 0.0)
        wsum = w.sum(axis=1, keepdims=True)
        has = wsum[:, 0] > 0
        acc = np.zeros((n, d))
        acc[has] = np.einsum("ji,jid->jd", w[has], diff[has]) / wsum[has]
        k_a = 0.5 * (1.0 + t)
        u1 = rng.uniform(0.0, 2.0, (n, d))
        u2 = rng.random((n, 1))
        r1 = rng.integers(0, n, n)
        r2 = (r1 + rng.integers(1, n, n)) % n  # r2 != r1
        trial = (
            u + k_a * c[:, None] * u1 * acc + self.k_v * u2 * self.v + self.sigma * (u[r1] - u[r2])
        )
        # bound rule: half way between the old position and the violated bound
        trial = np.where(trial < 0.0, 0.5 * u, trial)
        trial = np.where(trial > 1.0, 0.5 * (u + 1.0), trial)
        if forced.any():
            trial[forced] = rng.random((int(forced.sum()), d))
        stuck = (self._age > self.age_limit) & ~forced
        if self.age_limit > 0 and stuck.any():
            k = int(stuck.sum())
            mem_u = (self.mem_x - self.lower) / self.span
            base = mem_u[rng.integers(0, mem_u.shape[0], k)]
            trial[stuck] = base + self.sigma * (u[r1[stuck]] - u[r2[stuck]])
        self._trial_u = np.clip(trial, 0.0, 1.0)
        self._forced = forced
        return self._to_x(self._trial_u)

    def _accept(self, x: np.ndarray, costs: np.ndarray) -> None:
        trial = self._trial_u
        if self.nit == 1:
            self.u = trial.copy()
            self.f = costs.copy()
            self.v = np.zeros_like(trial)
        else:
            better = (costs <= self.f) | self._forced
            ps = float(np.mean((costs < self.f) & ~self._forced))
            self._age = np.where(better, 0, self._age + 1)
            self.v = np.where(better[:, None], trial - self.u, 0.0)
            self.v[self._forced] = 0.0
            self.u = np.where(better[:, None], trial, self.u)
            self.f = np.where(better, costs, self.f)
            self.sigma = float(
                np.clip(
                    self.sigma * np.exp((ps - self.ps_target) / (1 - self.ps_target)),
                    self.sigma_floor,
                    2.0,
                )
            )
            self.k_v = ps
        if self.best_f < self._last_best:
            self._last_best = self.best_f
            self._since_improve = 0
        else:
            self._since_improve += 1
        all_x = np.vstack([self.mem_x, x])
        all_f = np.concatenate([self.mem_f, costs])
        order = np.argsort(all_f, kind="stable")[: self.memory_size]
        self.mem_x, self.mem_f = all_x[order], all_f[order]
