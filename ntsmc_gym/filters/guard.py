"""Divergence guard of the recursive noise estimators of a :class:`~ntsmc_gym.filters.UKFBank`.

Why an innovation-form Sage-Husa ``R`` estimate diverges under an unmodelled torque (derived
in docs/estimation.md, "Why the adaptive filter diverged"): per joint the filter is close to
a steady-state alpha-beta tracker with the tracking index ``lambda = sigma_a dt^2 / sqrt(R)``
(``sigma_a`` the acceleration std of its ``Q``) and gains ``alpha ~ sqrt(2 lambda)``,
``beta ~ lambda`` (``lambda << 1``). An acceleration ``a`` the model misses lags the estimate
by ``e = a dt^2 / beta = (a / sigma_a) sqrt(R)``: the innovation ``y = v + e`` is white sensor
noise ``v`` plus a slowly varying model part ``e``, with ``S ~ R``. Hence the lag-1
autocovariance of the normalized innovation ``u = y / sqrt(S)``

    c = E[u_k u_(k-1)] ~ E[e^2] / R = <a^2> / sigma_a^2            (independent of R)

(the white part drops out of the lag-1 product). Sage-Husa sets ``R <- E[y^2] - P_zz
~ R_true + c R``: the fixed point ``R* = R_true / (1 - c)`` if ``c < 1``, none if ``c >= 1``;
``R`` then grows geometrically (by ``d_k (c - 1)`` per step), the gain falls, the estimate
follows the wrong model and drifts by ``~ sqrt(c R)``. The windowed NIS cannot see it: the
estimator makes ``S`` match the innovations, so the NIS stays near ``dim z`` while ``R`` runs
away. (A fading mean of ``u`` sees a steady ``a`` too, ``mean^2 = c``, but averages away a
model error that changes sign within its memory; the lag-1 product does not.)

:class:`BankGuard` keeps, per filter (row) and measured channel, the fading average ``c_hat``
of ``u_k u_(k-1)`` (``u`` clipped at the ``clip_quantile`` of ``|N(0, 1)|``: an outlier moves
it by a bounded step; for white innovations ``c_hat`` has mean 0 and std
``sqrt((1 - b) / (1 + b))``, 0.07 at ``b = 0.99``) and trips when

* ``c_hat >= boundary`` (the divergence condition, 1) **and** ``R_cc`` has grown by the
  factor ``growth`` since ``c_hat`` last was below the boundary (the run-away has started; a
  transient such as the initial velocity error or a torque step visits the boundary without
  ``R`` growing), or
* ``R_cc`` leaves its plausible range, ``R_cc > max_r_ratio * R_cc(reset)``.

Recovery of a tripped channel ``c`` of joint group ``g`` (the model error is attributed to the
process, not the sensor): ``R_cc`` goes back to its value when the excursion began (bounded by
the range); ``Q`` of every state of group ``g`` is scaled by ``rho = max(1, q_gain c_hat,
R_cc / R_max)`` (``Q <- D Q D``, ``D = diag(sqrt(rho))`` on those states, so ``Q`` stays
positive semi-definite; the cumulative factor is capped at ``max_q_inflation``): the process
std grows by ``sqrt(rho)``, ``c`` falls to ``1 / q_gain`` and the Sage-Husa fixed point
becomes ``R_true / (1 - 1 / q_gain)``; ``c_hat`` restarts from 0.

Per row: :attr:`BankGuard.tripped` (this update), :attr:`BankGuard.n_trips` (since the reset),
:attr:`BankGuard.q_scale` (the cumulative ``Q`` factor per group). Without a trip the filter's
``R`` and ``Q`` are left exactly as the estimator set them (bit for bit).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from scipy.stats import chi2

if TYPE_CHECKING:
    from .bank import UKFBank

__all__ = ["BankGuard", "DivergenceGuard", "as_guard"]


@dataclass(frozen=True)
class DivergenceGuard:
    """Parameters of the divergence guard (the module doc derives them).

    Attributes:
        enabled: ``False`` turns the guard off (the estimator's behaviour before the guard).
        boundary: ``c_hat`` (the lag-1 autocovariance of the normalized innovation,
            dimensionless) at and above which the estimator has no fixed point: 1, the
            divergence condition ``<a^2> >= sigma_a^2``. Lower is more eager.
        growth: factor (on the variance ``R_cc``) by which ``R`` must have grown while
            ``c_hat >= boundary`` before the guard trips; 4 = the std doubled. It keeps the
            guard off short visits of the boundary.
        q_gain: ``kappa``, the factor on ``c_hat`` of the ``Q`` inflation at a trip: after it
            ``c = 1 / kappa`` and the Sage-Husa fixed point is ``R_true / (1 - 1 / kappa)``
            (4: within 4/3 of the true variance).
        max_q_inflation: cap of the cumulative ``Q`` factor per joint group; 100 = a process
            std 10x the nominal one (for the arm's default 10 % of the torque limit: the
            whole torque limit).
        max_r_ratio: plausible range of ``R``: at most this times its value at the reset
            (1000: a channel about 32x noisier than the designer's sensor guess).
        clip_quantile: the normalized innovation is clipped at this quantile of ``|N(0, 1)|``
            (0.999: 3.29) before it enters ``c_hat``.
        memory: fading factor of ``c_hat`` in ``(0, 1)`` (``None``: the estimator's ``b``, so
            the test looks as far back as the ``R`` it protects; 0.99 = about 200 steps).
    """

    enabled: bool = True
    boundary: float = 1.0
    growth: float = 4.0
    q_gain: float = 4.0
    max_q_inflation: float = 100.0
    max_r_ratio: float = 1000.0
    clip_quantile: float = 0.999
    memory: float | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, bool):
            raise ValueError(f"enabled must be True or False, got {self.enabled!r}")
        for name, low in (("boundary", 0.0), ("growth", 1.0), ("q_gain", 1.0),
                          ("max_q_inflation", 1.0), ("max_r_ratio", 1.0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not (
                    math.isfinite(v) and v >= low and (low > 0.0 or v > 0.0)):
                raise ValueError(f"{name} must be a finite number "
                                 f"{'> 0' if low == 0.0 else f'>= {low:g}'}, got {v!r}")
        q = self.clip_quantile
        if isinstance(q, bool) or not isinstance(q, int | float) or not 0.5 < q < 1.0:
            raise ValueError(f"clip_quantile must be in (0.5, 1), got {q!r}")
        b = self.memory
        if b is not None and (isinstance(b, bool) or not isinstance(b, int | float)
                              or not 0.0 < b < 1.0):
            raise ValueError(f"memory must be None or in (0, 1), got {b!r}")


def as_guard(guard: DivergenceGuard | bool | None) -> DivergenceGuard | None:
    """``True``: the default guard; ``False``/``None`` or a disabled guard: ``None``."""
    if guard is True:
        return DivergenceGuard()
    if guard is False or guard is None:
        return None
    if not isinstance(guard, DivergenceGuard):
        raise ValueError(f"guard must be True, False or a DivergenceGuard, got {guard!r}")
    return guard if guard.enabled else None


class BankGuard:
    """The guard's per-filter state for the filters of a bank (module doc). The bank's
    ``R`` must be diagonal (the estimators of :mod:`.bank_noise`).

    Args:
        params: the :class:`DivergenceGuard` parameters (enabled).
        b: the estimator's fading factor (``c_hat``'s, unless ``params.memory``).
        groups: number of joint groups ``G``: state ``i`` and channel ``c`` belong to groups
            ``i % G`` and ``c % G`` (``None``: ``dim z``; the arm observers pass ``n``).
    """

    def __init__(self, params: DivergenceGuard, b: float, groups: int | None = None) -> None:
        if groups is not None and (isinstance(groups, bool) or not isinstance(groups, int)
                                   or groups < 1):
            raise ValueError(f"groups must be None or a positive int, got {groups!r}")
        self.params = params
        self.gain = 1.0 - (b if params.memory is None else params.memory)
        self.keep = 1.0 - self.gain
        #: the clip of the normalized innovation: the square root of a chi-square(1) quantile
        self.clip2 = float(chi2.ppf(params.clip_quantile, 1))
        self.clip = float(np.sqrt(self.clip2))
        self.groups = groups
        self.tripped = np.zeros(0, dtype=bool)
        self.n_trips = np.zeros(0, dtype=np.int64)
        self.lag1 = self.u_prev = self.r_start = self.r_max = np.zeros((0, 0))
        self.q_scale = np.zeros((0, 0))

    def reset(self, bank: UKFBank, rows: np.ndarray) -> None:
        """Restart the statistics of the filters in ``rows`` from their current ``R``."""
        B, m = bank.batch, bank.dim_z
        G = m if self.groups is None else self.groups
        if self.lag1.shape != (B, m) or self.q_scale.shape != (B, G):
            self.lag1, self.u_prev = np.zeros((B, m)), np.zeros((B, m))
            self.r_start, self.r_max = np.ones((B, m)), np.ones((B, m))
            self.q_scale = np.ones((B, G))
            self.tripped, self.n_trips = np.zeros(B, dtype=bool), np.zeros(B, dtype=np.int64)
            self._state_group = np.arange(bank.dim_x) % G
            self._chan_group = np.arange(m) % G
            self._no_trip = np.zeros(B, dtype=bool)
            self._no_trip.flags.writeable = False
        r = bank.R.diagonal(0, 1, 2)
        col = rows[:, None]
        self.lag1 = np.where(col, 0.0, self.lag1)
        self.u_prev = np.where(col, 0.0, self.u_prev)  # the first product is 0
        self.r_start = np.where(col, r, self.r_start)
        self.r_max = np.where(col, self.params.max_r_ratio * r, self.r_max)
        self.q_scale = np.where(col, 1.0, self.q_scale)
        self.tripped = np.where(rows, False, self.tripped)
        self.n_trips = np.where(rows, 0, self.n_trips)

    def update(self, bank: UKFBank, rows: np.ndarray) -> None:
        """Test the filters in ``rows`` after their estimator's update; recover those that
        tripped (module doc). (About a dozen small numpy calls per step, written out: the
        guard runs at the control rate.)"""
        p = self.params
        full = np.count_nonzero(rows) == rows.size
        if full:
            u = bank.y / np.sqrt(bank.S.diagonal(0, 1, 2))
            nis_max = bank.nis.max()
        else:  # rows never updated have S = 0 (masked below)
            with np.errstate(invalid="ignore", divide="ignore"):
                u = bank.y / np.sqrt(bank.S.diagonal(0, 1, 2))
            nis_max = np.max(bank.nis, where=rows, initial=0.0)
        # |u_c| <= sqrt(NIS) (Cauchy-Schwarz): nothing to clip unless the NIS exceeds clip^2
        if nis_max > self.clip2:
            np.clip(u, -self.clip, self.clip, out=u)
        lag1 = self.keep * self.lag1  # the fading average (1 - g) c + g u u_prev
        lag1 += self.gain * (u * self.u_prev)
        r = bank.R.diagonal(0, 1, 2)  # a view: the bank never writes into its arrays
        over = lag1 >= p.boundary
        high = r > self.r_max
        if not full:
            col = rows[:, None]
            lag1 = np.where(col, lag1, self.lag1)
            u = np.where(col, u, self.u_prev)
            over &= col
            high &= col
        self.u_prev = u
        if not np.count_nonzero(over):  # the usual step: each R starts its own excursion
            self.r_start = r if full else np.where(col, r, self.r_start)
            trip = high
        else:
            self.r_start = np.where(~over if full else col & ~over, r, self.r_start)
            trip = over & (r >= p.growth * self.r_start)
            trip |= high
        if not np.count_nonzero(trip):
            self.lag1, self.tripped = lag1, self._no_trip
            return
        # R back to where the excursion began, within its range
        new_r = np.where(trip, np.minimum(np.minimum(r, self.r_start), self.r_max), r)
        m = new_r.shape[1]
        R = bank.R.copy()  # diagonal: its diagonal replaced
        R.reshape(len(new_r), -1)[:, :: m + 1] = new_r
        bank.set_noise("R", R, validate=False)
        # Q of the tripped channels' groups scaled by q_gain c_hat (at least 1, at least the
        # excess of R over its range), the cumulative factor capped
        rho = np.where(trip, np.maximum(np.maximum(1.0, p.q_gain * lag1), r / self.r_max), 1.0)
        need = np.ones(self.q_scale.shape)
        np.maximum.at(need, (slice(None), self._chan_group), rho)
        scale = np.minimum(self.q_scale * need, p.max_q_inflation)
        factor = scale / self.q_scale
        if np.any(factor > 1.0):
            s = np.sqrt(factor[:, self._state_group])  # (B, L); exactly 1 elsewhere
            bank.set_noise("Q", bank.Q * s[:, :, None] * s[:, None, :], validate=False)
        self.q_scale = scale
        self.lag1 = np.where(trip, 0.0, lag1)
        self.r_start = np.where(trip, new_r, self.r_start)
        self.tripped = trip.any(axis=1)
        self.n_trips = self.n_trips + self.tripped

    def __repr__(self) -> str:
        return f"BankGuard({self.params!r}, groups={self.groups})"
