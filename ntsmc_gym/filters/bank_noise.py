"""Recursive noise estimators for the filters of a :class:`~ntsmc_gym.filters.UKFBank`, per
filter (row), with the optional divergence guard (:mod:`.guard`).

* :class:`SageHusaBank`: Sage-Husa estimate of a diagonal ``R`` (``Q`` fixed), the
  ``"adaptive"`` and ``"augmented"`` arm observers;
* :class:`SageHusaQRBank`: Sage and Husa's (1969) estimator of both ``Q`` and ``R`` with the
  noise means, the ``"adaptive-qr"`` observer.

Both use the fading-memory weights ``d_k = (1 - b) / (1 - b**(k + 1 + prior_count))`` and the
Huber-type weight ``c = min(1, nis_clip / NIS)``; ``R`` stays diagonal with its entries floored
at ``max(abs_floor, rel_floor * min diag R(reset))``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .guard import BankGuard, DivergenceGuard, as_guard
from .linalg import floor_eigenvalues
from .noise import SageHusaNoiseEstimator

if TYPE_CHECKING:
    from .bank import UKFBank

__all__ = ["SageHusaBank", "SageHusaQRBank"]

try:  # the stacked kernel behind np.linalg.cholesky (NaN instead of raising, see bank.py)
    from numpy.linalg._umath_linalg import cholesky_lo as _cholesky
except ImportError:  # pragma: no cover
    _cholesky = None

_MEANS = ("none", "q", "r", "qr")


class SageHusaBank:
    """Sage-Husa estimate of a diagonal ``R``, per filter of a :class:`UKFBank`: the
    configuration of the adaptive arm observer (classical innovation form, ``adapt="R"``,
    ``diagonal=True`` of :class:`~ntsmc_gym.filters.SageHusaNoiseEstimator`, the same
    numbers to the last bit without a guard). Per filter, after each update::

        d_k = (1 - b) / (1 - b**(k + 1 + prior_count))
        c   = min(1, nis_clip / NIS)                      (Huber-type weight; 1 without clip)
        R_k = diag(max(R_{k-1} + d_k (c y*y - diag(P_zz) - R_{k-1}), floor))

    ``floor = max(abs_floor, rel_floor * min diag R)`` of the ``R`` at the filter's reset;
    ``safeguard="skip"`` keeps ``R_{k-1}`` when an entry falls below the floor instead.
    Per-filter counters ``k``, ``n_clipped``, ``n_skipped`` (B,) restart at each reset.
    Then the divergence guard, if any, tests the update and recovers the filters that
    diverge (:mod:`ntsmc_gym.filters.guard`; :attr:`guard` holds its per-row state).

    Args:
        b: fading factor in ``[0.9, 1)``. prior_count: pseudo-sample weight of the initial R.
        nis_clip: NIS above which the weight applies (``None``: never).
        safeguard, rel_floor, abs_floor: as for :class:`SageHusaNoiseEstimator`.
        guard: a :class:`~ntsmc_gym.filters.DivergenceGuard` (``True``: the default one;
            ``None``/``False``: none, the estimator alone).
        groups: joint groups of the guard's ``Q`` inflation (``None``: one per channel).
    """

    def __init__(self, b: float = 0.98, *, prior_count: float = 0.0,
                 nis_clip: float | None = None, safeguard: str = "floor",
                 rel_floor: float = 1e-3, abs_floor: float = 1e-14,
                 guard: DivergenceGuard | bool | None = None, groups: int | None = None) -> None:
        # the single estimator's checks, messages and defaults, for the same configuration
        SageHusaNoiseEstimator(b=b, adapt="R", method="innovation", diagonal=True,
                               prior_count=prior_count, nis_clip=nis_clip, safeguard=safeguard,
                               rel_floor=rel_floor, abs_floor=abs_floor)
        self.b, self.prior_count, self.nis_clip = b, prior_count, nis_clip
        self.safeguard, self.rel_floor, self.abs_floor = safeguard, rel_floor, abs_floor
        params = as_guard(guard)
        #: the divergence guard's state (``None``: no guard)
        self.guard = None if params is None else BankGuard(params, b, groups)
        self.k = self.n_clipped = self.n_skipped = np.zeros(0, dtype=np.int64)
        self.floor = np.zeros(0)
        self._table = np.zeros(0)
        self._top = 0  # an upper bound of k (no reduction per step)

    def weight(self, k: np.ndarray) -> np.ndarray:
        """``d_k`` for integer ``k`` (any shape), from a table computed with Python floats
        exactly as the single estimator computes each one."""
        k = np.asarray(k)
        self._extend(int(k.max(initial=0)))
        return self._table[k]

    def _extend(self, top: int) -> None:
        """Make the table of ``d_k`` cover ``k <= top``."""
        if top >= self._table.size:
            size = max(4096, 2 * (top + 1))
            b, p = self.b, self.prior_count
            self._table = np.array([(1.0 - b) / (1.0 - b ** (j + 1 + p)) for j in range(size)])

    def reset(self, bank: UKFBank, rows: np.ndarray) -> None:
        """Restart the statistics of the filters in ``rows`` from their current ``R``."""
        if self.k.shape != (bank.batch,):
            self.k, self.floor = np.zeros(bank.batch, dtype=np.int64), np.zeros(bank.batch)
            self.n_clipped = np.zeros(bank.batch, dtype=np.int64)
            self.n_skipped = np.zeros(bank.batch, dtype=np.int64)
        floor = np.maximum(self.abs_floor, self.rel_floor * bank.R.diagonal(0, 1, 2).min(axis=1))
        self.floor = np.where(rows, floor, self.floor)
        self.k = np.where(rows, 0, self.k)
        self.n_clipped = np.where(rows, 0, self.n_clipped)
        self.n_skipped = np.where(rows, 0, self.n_skipped)
        if self.guard is not None:
            self.guard.reset(bank, rows)

    def _clip_weight(self, bank: UKFBank, rows: np.ndarray) -> np.ndarray | None:
        """The Huber weights ``min(1, nis_clip / NIS)`` (B,), ``None`` if all are 1."""
        if self.nis_clip is None:
            return None
        clip = self.nis_clip
        over = bank.nis > clip  # NaN compares False: no clip
        if not np.count_nonzero(over):
            return None
        self.n_clipped = self.n_clipped + (rows & over)
        # min(1, clip / NIS): clip / NIS above the clip, exactly 1.0 below
        return clip / np.maximum(bank.nis, clip)

    def _adapt_R(self, bank: UKFBank, rows: np.ndarray, d: np.ndarray,
                 c: np.ndarray | None) -> None:
        term = bank.y * bank.y
        if c is not None:
            term *= c[:, None]
        term -= bank.Pzz.diagonal(0, 1, 2)
        r = bank.R.diagonal(0, 1, 2)
        term -= r  # (1 - d) R + d term, as R + d (term - R)
        term *= d[:, None]
        term += r
        apply = rows
        if self.safeguard == "skip":
            keep = term.min(axis=1) >= self.floor  # NaN also skips
            self.n_skipped = self.n_skipped + (rows & ~keep)
            apply = rows & keep
        m = term.shape[1]
        new = np.zeros((term.shape[0], m, m))
        np.maximum(term, self.floor[:, None], out=new.reshape(term.shape[0], -1)[:, :: m + 1])
        bank.set_noise("R", new, apply, validate=False)

    def _adapt(self, bank: UKFBank, rows: np.ndarray, d: np.ndarray,
               c: np.ndarray | None) -> None:
        """The estimator's own update of the filters in ``rows`` (weights ``d``, ``c``)."""
        self._adapt_R(bank, rows, d, c)

    def update(self, bank: UKFBank, rows: np.ndarray) -> None:
        """Adapt the noise of the filters in ``rows`` from the update just performed; then
        the guard, if any."""
        self._extend(self._top)
        d = self._table[self.k]
        self._adapt(bank, rows, d, self._clip_weight(bank, rows))
        self.k = self.k + rows
        self._top += 1
        if self.guard is not None:
            self.guard.update(bank, rows)

    def __repr__(self) -> str:
        return (f"{type(self).__name__}(b={self.b}, prior_count={self.prior_count}, "
                f"nis_clip={self.nis_clip}, safeguard={self.safeguard!r}, "
                f"guard={None if self.guard is None else self.guard.params!r})")


class SageHusaQRBank(SageHusaBank):
    """Sage and Husa's adaptive filter (A. P. Sage, G. W. Husa, "Adaptive filtering with
    unknown prior statistics", Joint Automatic Control Conference, 1969), per filter of a
    :class:`UKFBank`: ``Q`` and ``R`` with the means of both noises, fading-memory weights,
    the UKF reading of ``Phi P Phi^T`` as the propagated spread ``P^- - Q``. After each
    update, with ``eps = z - x^-[:m] - r_hat`` the innovation (``bank.y``) and ``K`` the gain::

        r_hat_k = r_hat + d c eps                 (means "r", "qr": E[z - h(x^-)])
        q_hat_k = q_hat + d c K eps               (means "q", "qr": E[x^+ - f(x^+_{k-1})])
        R_k     = diag(max(R + d (c eps*eps - diag P_zz - R), floor_R))
        C       = (1 - d) Q + d (c K eps eps^T K^T + P^+ - (P^- - Q))
                = Q + d K (c eps eps^T - S) K^T       (c = 1)

    ``q_form="full"`` (Sage and Husa's form): ``Q_k = C`` symmetrized, eigenvalues floored at
    ``max(abs_floor, rel_floor * min diag Q(reset))``. ``q_form="scaled"`` (the arm's):
    ``Q_k = sum_g s_g Q0_g``, the reset ``Q`` of each joint group ``g`` (states ``i % groups``)
    scaled by ``s_g = tr C_g / tr Q0_g`` within ``[q_min_ratio, q_max_ratio]``: the noise
    keeps entering through the acceleration (the designer's shape), only its level is
    estimated, and it can neither vanish (at 0.1 the process std is ~3 % of the torque limit,
    where the fixed-``Q`` filter's ``R`` was seen to run away) nor exceed 10x.

    ``q_hat`` is added to every propagated mean (``bank.q_mean``), ``r_hat`` to every predicted
    measurement (``bank.r_mean``); both start at 0 and are left alone for the first
    ``mean_delay`` updates (default ``1 / (1 - b)``: the initial velocity error is not a
    process-noise mean). ``Q`` and ``R`` from one output are poorly identifiable: in the
    innovation form both updates are driven by the same residual ``eps eps^T - S``
    (docs/estimation.md); ``R`` carries most of ``S`` and is found, ``Q`` drifts within its
    bounds. For the arm the default is ``means="q"``: an unmodelled torque is a process-noise
    mean (integral action on the innovation, like the augmented filter's ``d``); ``"r"``
    would call it a sensor offset and leave the state biased by the lag.

    Args:
        b, prior_count, nis_clip, rel_floor, abs_floor, guard, groups: as
            :class:`SageHusaBank` (``safeguard`` is ``"floor"``).
        means: the noise means estimated: ``"none"``, ``"q"`` (default), ``"r"``, ``"qr"``.
        q_form: ``"full"`` (default) or ``"scaled"``. mean_delay: updates before the means
            adapt (``None``: ``round(1 / (1 - b))``). q_min_ratio, q_max_ratio: bounds of
            ``s_g`` (``"scaled"``).
    """

    def __init__(self, b: float = 0.98, *, prior_count: float = 0.0,
                 nis_clip: float | None = None, means: str = "q", q_form: str = "full",
                 mean_delay: int | None = None, q_min_ratio: float = 0.1,
                 q_max_ratio: float = 100.0, rel_floor: float = 1e-3,
                 abs_floor: float = 1e-14,
                 guard: DivergenceGuard | bool | None = None, groups: int | None = None) -> None:
        if means not in _MEANS:
            raise ValueError(f"means must be one of {_MEANS}, got {means!r}")
        if q_form not in ("full", "scaled"):
            raise ValueError(f"q_form must be 'full' or 'scaled', got {q_form!r}")
        super().__init__(b, prior_count=prior_count, nis_clip=nis_clip, rel_floor=rel_floor,
                         abs_floor=abs_floor, guard=guard, groups=groups)
        self.means, self.q_form, self.groups = means, q_form, groups
        if mean_delay is None:
            mean_delay = int(round(1.0 / (1.0 - b)))
        if isinstance(mean_delay, bool) or not isinstance(mean_delay, int) or mean_delay < 0:
            raise ValueError(f"mean_delay must be None or an int >= 0, got {mean_delay!r}")
        self.mean_delay = mean_delay
        if not (isinstance(q_min_ratio, int | float) and 0.0 < q_min_ratio <= 1.0):
            raise ValueError(f"q_min_ratio must be in (0, 1], got {q_min_ratio!r}")
        if not (isinstance(q_max_ratio, int | float) and 1.0 <= q_max_ratio < np.inf):
            raise ValueError(f"q_max_ratio must be finite and >= 1, got {q_max_ratio!r}")
        self.q_min_ratio, self.q_max_ratio = float(q_min_ratio), float(q_max_ratio)
        self.q_floor = np.zeros(0)
        self.Q0 = np.zeros((0, 0, 0))

    def reset(self, bank: UKFBank, rows: np.ndarray) -> None:
        """Restart the statistics of the filters in ``rows`` from their current ``Q``/``R``;
        their noise means start at 0."""
        super().reset(bank, rows)
        if self.q_floor.shape != (bank.batch,):
            self.q_floor = np.zeros(bank.batch)
        qf = np.maximum(self.abs_floor, self.rel_floor * bank.Q.diagonal(0, 1, 2).min(axis=1))
        self.q_floor = np.where(rows, qf, self.q_floor)
        if self.Q0.shape != bank.Q.shape:
            self.Q0 = np.zeros(bank.Q.shape)
            G = bank.dim_z if self.groups is None else self.groups
            self._group = np.arange(bank.dim_x) % G
            self._onehot = (self._group[:, None] == np.arange(G)[None, :]).astype(float)
        self.Q0 = np.where(rows[:, None, None], bank.Q, self.Q0)
        col = rows[:, None]
        if "q" in self.means:
            old = bank.q_mean if bank.q_mean is not None else np.zeros((bank.batch, bank.dim_x))
            bank.q_mean = np.where(col, 0.0, old)
        if "r" in self.means:
            old = bank.r_mean if bank.r_mean is not None else np.zeros((bank.batch, bank.dim_z))
            bank.r_mean = np.where(col, 0.0, old)

    def _adapt(self, bank: UKFBank, rows: np.ndarray, d: np.ndarray,
               c: np.ndarray | None) -> None:
        eps, K = bank.y, bank.K
        w = d if c is None else d * c  # (B,)
        w = np.where(self.k >= self.mean_delay, w, 0.0)  # the means wait out the start
        Ke = np.matmul(K, eps[:, :, None])[:, :, 0]  # (B, L)
        col = rows[:, None]
        # Q first: it reads the R used by this update (through S = P_zz + R)
        outer = Ke[:, :, None] * Ke[:, None, :]
        if c is not None:
            outer *= c[:, None, None]
        term = outer + bank.P - (bank.P_prior - bank.Q)
        dd = d[:, None, None]
        cand = (1.0 - dd) * bank.Q + dd * term
        if self.q_form == "scaled":
            bank.set_noise("Q", self._scaled(cand), rows, validate=False)
        else:
            cand = 0.5 * (cand + cand.transpose(0, 2, 1))
            bank.set_noise("Q", self._floored(cand, rows), rows, validate=False)
        self._adapt_R(bank, rows, d, c)
        if "q" in self.means:
            bank.q_mean = np.where(col, bank.q_mean + w[:, None] * Ke, bank.q_mean)
        if "r" in self.means:
            bank.r_mean = np.where(col, bank.r_mean + w[:, None] * eps, bank.r_mean)

    def _scaled(self, cand: np.ndarray) -> np.ndarray:
        """``Q = sum_g s_g Q0_g``: the reset ``Q`` of each joint group ``g`` scaled by the
        ratio of traces ``s_g = tr C_g / tr Q0_g`` (within ``[q_min_ratio, q_max_ratio]``)
        of the candidate ``C``: the shape of the designer's ``Q`` (noise entering through the
        acceleration) is kept, its level estimated."""
        num = cand.diagonal(0, 1, 2) @ self._onehot  # (B, G)
        den = self.Q0.diagonal(0, 1, 2) @ self._onehot
        s = np.clip(num / np.where(den > 0.0, den, 1.0), self.q_min_ratio, self.q_max_ratio)
        t = np.sqrt(s[:, self._group])  # (B, L); Q0 is block diagonal by group
        return self.Q0 * t[:, :, None] * t[:, None, :]

    def _floored(self, cand: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """``cand`` (B, L, L) with every eigenvalue of the rows in ``rows`` at least their
        ``q_floor`` (a Cholesky test of ``cand - floor I`` first; eigenvalues only where it
        fails)."""
        L = cand.shape[1]
        shifted = cand - self.q_floor[:, None, None] * np.eye(L)
        if _cholesky is not None:
            with np.errstate(all="ignore"):
                ok = np.isfinite(_cholesky(shifted)[:, -1, -1])
        else:  # pragma: no cover
            ok = np.array([np.all(np.linalg.eigvalsh(a) > 0) for a in shifted])
        bad = rows & ~ok
        if np.count_nonzero(bad):
            cand = cand.copy()
            for i in np.flatnonzero(bad):
                cand[i] = floor_eigenvalues(cand[i], self.q_floor[i]) if np.all(
                    np.isfinite(cand[i])) else self.q_floor[i] * np.eye(L)
        return cand

    def __repr__(self) -> str:
        return super().__repr__()[:-1] + f", means={self.means!r})"
