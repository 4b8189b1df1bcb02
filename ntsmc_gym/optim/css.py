"""Charged System Search (Kaveh & Talatahari 2010, Acta Mechanica 213:267-289).

A faithful implementation of the original method, used as the baseline for the modified CSS.
Equations in docs/algorithms.md ("Charged System Search"); paper equation numbers in comments.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ._base import PopulationOptimizer

__all__ = ["ChargedSystemSearch", "harmony_bound_repair"]

_EPS = 1e-12


def harmony_bound_repair(
    x: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    memory: np.ndarray,
    rng: np.random.Generator,
    cmcr: float = 0.95,
    par: float = 0.1,
    bandwidth: float = 0.01,
) -> np.ndarray:
    """Harmony-search handling of bound violations (Kaveh & Talatahari 2010, Sec. 3).

    Each out-of-bounds component ``x[j, k]`` is replaced, with probability ``cmcr``, by the
    k-th component of a randomly chosen charged-memory member, which is then pitch-adjusted
    with probability ``par`` (``+ bandwidth * range_k * U(-1, 1)``, kept inside the bounds);
    otherwise (probability ``1 - cmcr``) by a uniform random value in ``[lower_k, upper_k]``.

    Args:
        x: positions (N, d); not modified.
        lower, upper: bounds (d,).
        memory: charged-memory positions (m, d), all inside the bounds.
        rng: random generator.

    Returns:
        Repaired copy of ``x`` (N, d), inside the bounds.
    """
    x = x.copy()
    bad = (x < lower) | (x > upper) | ~np.isfinite(x)
    rows, cols = np.nonzero(bad)
    if rows.size == 0:
        return x
    span = upper - lower
    n = rows.size
    from_memory = rng.random(n) < cmcr
    pitch = rng.random(n) < par
    members = rng.integers(0, memory.shape[0], size=n)
    vals = memory[members, cols]
    vals = np.where(pitch, vals + bandwidth * span[cols] * rng.uniform(-1.0, 1.0, n), vals)
    rand_vals = lower[cols] + rng.random(n) * span[cols]
    vals = np.where(from_memory, vals, rand_vals)
    x[rows, cols] = np.clip(vals, lower[cols], upper[cols])
    return x


class ChargedSystemSearch(PopulationOptimizer):
    """Original Charged System Search, minimising a cost.

    Per iteration (t = 0 .. t_max-1, ``t / t_max`` as float):

    1. Charges ``q_i = (f_i - f_worst) / (f_best - f_worst)`` (eq. 2; best 1, worst 0).
    2. Separation ``r_ij = |X_i - X_j| / (|(X_i + X_j)/2 - X_best| + eps)`` (eq. 3).
    3. Attraction ``p_ij = 1`` (i pulls j) if ``f_i < f_j``, or if
       ``(f_j - f_best) / (f_i - f_j) > rand`` (worse CPs pull sometimes). The paper prints
       the quotient with i and j the other way round, which for minimisation is negative
       whenever i is worse than j and so never fires; the form in docs/algorithms.md is used.
    4. Force ``F_j = q_j sum_i [q_i r_ij / a^3 if r_ij < a else q_i / r_ij^2] p_ij (X_i - X_j)``
       with ``a = 0.1 * max_k(upper_k - lower_k)`` (eqs. 4, 6).
    5. Move ``X_j' = rand_1 k_a F_j / m_j + rand_2 k_v V_j + X_j`` with ``dt = 1``, mass
       ``m_j = q_j`` as in the paper (so ``F_j / m_j`` is the sum above without the leading
       ``q_j``; the worst CP, charge 0, is still attracted), one ``rand`` per CP and term,
       ``k_a = 0.5 (1 + t/t_max)``, ``k_v = 0.5 (1 - t/t_max)``, ``V_j' = X_j' - X_j``
       (eqs. 7-9).
    6. Out-of-bounds components: harmony-search rule (:func:`harmony_bound_repair`,
       CMCR = 0.95, PAR = 0.1, bandwidth 1 % of the range).
    7. Charged memory: the best ``max(1, N // 4)`` positions ever evaluated.

    Every CP moves every iteration (no greedy acceptance, as in the paper); the result is the
    best point ever evaluated.
    """

    method = "css"

    def __init__(
        self,
        bounds: Sequence[Sequence[float]] | np.ndarray,
        n_agents: int = 20,
        max_iter: int = 100,
        seed: int | None = None,
        max_nfev: int | None = None,
        cmcr: float = 0.95,
        par: float = 0.1,
        radius_fraction: float = 0.1,
    ) -> None:
        super().__init__(bounds, n_agents, max_iter, seed, max_nfev)
        for name, val in (("cmcr", cmcr), ("par", par)):
            if not 0.0 <= val <= 1.0:
                raise ValueError(f"{name}={val!r} must lie in [0, 1]")
        if not radius_fraction > 0:
            raise ValueError(f"radius_fraction={radius_fraction!r} must be > 0")
        self.cmcr = float(cmcr)
        self.par = float(par)
        self.a = float(radius_fraction * np.max(self.upper - self.lower))
        self.memory_size = max(1, self.n_agents // 4)
        self.x = np.empty((0, self.dim))
        self.f = np.empty(0)
        self.v = np.zeros((self.n_agents, self.dim))
        self.mem_x = np.empty((0, self.dim))
        self.mem_f = np.empty(0)
        self._v_pending = np.zeros((self.n_agents, self.dim))

    def _initial_population(self) -> np.ndarray:
        return self._uniform(self.n_agents)

    def _charges(self, f: np.ndarray) -> np.ndarray:
        finite = np.isfinite(f)
        if not finite.any():
            return np.ones_like(f)
        fb, fw = f[finite].min(), f[finite].max()
        if fw - fb <= _EPS * max(1.0, abs(fb)):
            return np.where(finite, 1.0, 0.0)
        q = (np.where(finite, f, fw) - fw) / (fb - fw - _EPS)
        return np.clip(q, 0.0, 1.0)

    def _propose(self) -> np.ndarray:
        x, f, n = self.x, self.f, self.n_agents
        rng = self.rng
        t = self.progress()
        k_a = 0.5 * (1.0 + t)
        k_v = 0.5 * (1.0 - t)
        q = self._charges(f)
        ib = int(np.argmin(f))
        x_best, f_best = x[ib], f[ib]
        # diff[j, i] = X_i - X_j
        diff = x[None, :, :] - x[:, None, :]
        dist = np.linalg.norm(diff, axis=2)
        mid = 0.5 * (x[None, :, :] + x[:, None, :])
        r = dist / (np.linalg.norm(mid - x_best, axis=2) + _EPS)
        # attraction p[j, i]: does i pull j?
        fj = f[:, None]
        fi = f[None, :]
        better = fi < fj
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = (fj - f_best) / (fi - fj)
        lucky = (fi > fj) & (np.nan_to_num(ratio, nan=0.0, posinf=1.0) > rng.random((n, n)))
        p = (better | lucky).astype(float)
        np.fill_diagonal(p, 0.0)
        a = self.a
        with np.errstate(divide="ignore"):
            kernel = np.where(r < a, r / a**3, 1.0 / np.maximum(r, _EPS) ** 2)
        w = q[None, :] * kernel * p  # (j, i)
        acc = np.einsum("ji,jid->jd", w, diff)  # F_j / m_j
        r1 = rng.random((n, 1))
        r2 = rng.random((n, 1))
        x_new = x + r1 * k_a * acc + r2 * k_v * self.v
        x_new = harmony_bound_repair(
            x_new, self.lower, self.upper, self.mem_x, rng, self.cmcr, self.par
        )
        self._v_pending = x_new - x
        return x_new

    def _accept(self, x: np.ndarray, costs: np.ndarray) -> None:
        if self.nit == 1:
            self.v = np.zeros_like(x)
        else:
            self.v = self._v_pending
        self.x, self.f = x.copy(), costs.copy()
        all_x = np.vstack([self.mem_x, x])
        all_f = np.concatenate([self.mem_f, costs])
        order = np.argsort(all_f, kind="stable")[: self.memory_size]
        self.mem_x, self.mem_f = all_x[order], all_f[order]
