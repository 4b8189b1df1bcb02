"""Recursive estimation of the UKF noise statistics (the "adaptive"/"optimal" UKF).

Estimators are small objects passed to
:class:`~ntsmc_gym.filters.ukf.UnscentedKalmanFilter` as ``noise_estimator=``; the
filter calls ``estimator.update(ukf)`` after every measurement update and the
estimator overwrites ``ukf.R`` (and/or ``ukf.Q``), which are then used from the
*next* step on.  ``estimator.reset(ukf)`` runs when the filter is (re)initialized
and remembers the filter's ``Q``/``R`` at that moment as the starting point.

:class:`SageHusaNoiseEstimator` (Sage & Husa 1969, fading-memory form):
with ``d_k = (1 - b) / (1 - b**(k + 1 + prior_count))``

* ``method="innovation"`` (classical): ``R_k = (1-d_k) R_{k-1} + d_k (y y^T - P_zz)``,
  unbiased when ``Q`` is right but not positive semi-definite by construction;
* ``method="residual"`` (default): ``R_k = (1-d_k) R_{k-1} + d_k (e e^T + P_zz+)`` with
  ``e = z - h(x+)`` and ``P_zz+`` the unscented spread of ``h`` over the posterior.
  For a linear filter ``E[e e^T] + H P+ H^T = R`` exactly when the filter uses the true
  R, and that is the estimator's fixed point; the update term is PSD by construction.
* ``Q_k = (1-d_k) Q_{k-1} + d_k (K y y^T K^T + P+ - (P- - Q_{k-1}))``.

``prior_count`` lets the initial ``R``/``Q`` count as that many pseudo-samples
(0 = classical: the first sample replaces the prior).

**Choice for the arm (see docs/algorithms.md):** estimating Q and R together is
poorly identifiable (an innovation can be blamed on either), so the default is
``adapt="R"`` with Q fixed.  ``adapt="Q"``, ``"RQ"`` and ``"alternate"`` (blocks of
``alternate_period`` updates adapting R, then Q) are available for experiments.

The arm observers run the batched forms of :mod:`.bank_noise` (``SageHusaBank``, diagonal
innovation-form ``R``; ``SageHusaQRBank``, ``Q`` and ``R`` with the noise means) with the
divergence guard of :mod:`.guard`: with ``Q`` fixed, an unmodelled acceleration whose mean
square reaches the process noise's leaves the ``R`` estimate without a fixed point.

:class:`InnovationMatchingEstimator` (Mehra 1972; Mohamed & Schwarz 1999): sliding
window of ``N`` innovations, ``C = mean(y y^T)``, ``R = C - mean(P_zz)``, ``Q = K C K^T``.

Outliers: one gross outlier inflates a fading-memory estimate for ``~1/(1-b)`` steps
(with 1 % outliers at 200 sigma the classical estimator keeps R ~100x too large and the
filter runs almost open loop).  ``nis_clip`` (e.g. the 99.9 % chi-square quantile of
``dim z``) scales the outer products by the Huber-type weight ``min(1, nis_clip / NIS)``,
which bounds the influence of one sample yet still lets a too-small R grow.

Positive-definite safeguards for both: ``safeguard="floor"`` (default) clips the
eigenvalues (diagonal entries if ``diagonal=True``) at a floor; ``safeguard="skip"``
keeps the previous matrix when the candidate's smallest eigenvalue is below the floor
and counts it in ``n_skipped``.  Floors default to ``rel_floor`` times the smallest
initial diagonal entry (and never below ``abs_floor``), so Q and R never go singular.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from scipy.linalg import lapack

from .linalg import floor_eigenvalues, symmetrize

if TYPE_CHECKING:
    from .ukf import UnscentedKalmanFilter

__all__ = ["InnovationMatchingEstimator", "SageHusaNoiseEstimator"]

_ADAPT = ("R", "Q", "RQ", "alternate")


@dataclass
class _Safeguarded:
    """Shared positive-definiteness handling (floors, skip/floor policy, diagonal mode)."""

    adapt: str = "R"
    diagonal: bool = False
    safeguard: str = "floor"
    rel_floor: float = 1e-3
    abs_floor: float = 1e-14
    nis_clip: float | None = None
    n_skipped: int = field(default=0, init=False)
    n_clipped: int = field(default=0, init=False)
    _floor: dict = field(default_factory=dict, init=False, repr=False)

    def _check_common(self) -> None:
        if self.adapt not in _ADAPT:
            raise ValueError(f"adapt must be one of {_ADAPT}, got {self.adapt!r}")
        if self.safeguard not in ("floor", "skip"):
            raise ValueError(f"safeguard must be 'floor' or 'skip', got {self.safeguard!r}")
        if not (np.isfinite(self.rel_floor) and 0.0 < self.rel_floor <= 1.0):
            raise ValueError(f"rel_floor must be in (0, 1], got {self.rel_floor!r}")
        if not (np.isfinite(self.abs_floor) and self.abs_floor > 0.0):
            raise ValueError(f"abs_floor must be > 0, got {self.abs_floor!r}")
        if self.nis_clip is not None and not (np.isfinite(self.nis_clip) and self.nis_clip > 0):
            raise ValueError(f"nis_clip must be None or > 0, got {self.nis_clip!r}")

    def _clip_factor(self, ukf: UnscentedKalmanFilter) -> float:
        """Huber-type weight ``min(1, nis_clip / NIS)`` applied to the outer products."""
        if self.nis_clip is None or not ukf.nis > self.nis_clip:
            return 1.0
        self.n_clipped += 1
        return self.nis_clip / ukf.nis

    def _set_floors(self, ukf: UnscentedKalmanFilter) -> None:
        self.n_skipped = 0
        self.n_clipped = 0
        for name in ("Q", "R"):
            mat = getattr(ukf, name)
            self._floor[name] = max(self.abs_floor, self.rel_floor * float(np.min(np.diag(mat))))

    def _adapts(self, name: str, k: int, period: int) -> bool:
        adapt = self.adapt
        if adapt == "alternate":
            block = (k // period) % 2
            return (name == "R") == (block == 0)
        return name in adapt

    def _safe_diagonal(self, name: str, d: np.ndarray, prev: np.ndarray) -> np.ndarray:
        """Diagonal mode: the candidate's diagonal ``d`` (m,) -> the new (m, m) matrix."""
        floor = self._floor[name]
        if self.safeguard == "skip" and not d.min() >= floor:  # NaN also skips
            self.n_skipped += 1
            return prev
        m = d.shape[0]
        out = np.zeros((m, m))  # np.diag(np.maximum(d, floor)), without its Python overhead
        np.maximum(d, floor, out=out.reshape(-1)[:: m + 1])
        return out

    def _safe(self, name: str, cand: np.ndarray, prev: np.ndarray) -> np.ndarray:
        if self.diagonal:
            return self._safe_diagonal(name, np.diag(cand).copy(), prev)
        floor = self._floor[name]
        cand = symmetrize(cand)
        if not np.isfinite(cand.sum()):
            self.n_skipped += 1
            return prev
        # fast path: all eigenvalues >= floor  <=>  cand - floor*I is PD
        if lapack.dpotrf(cand - floor * np.eye(cand.shape[0]), lower=0)[1] == 0:
            return cand
        if self.safeguard == "skip":
            self.n_skipped += 1
            return prev
        return floor_eigenvalues(cand, floor)


@dataclass
class SageHusaNoiseEstimator(_Safeguarded):
    """Sage-Husa recursive noise statistics with fading factor ``b`` (see module doc).

    Args:
        b: fading factor in ``[0.9, 1)``; the memory is about ``(1 + b) / (1 - b)`` samples.
        adapt: ``"R"`` (default, Q fixed), ``"Q"``, ``"RQ"`` or ``"alternate"``.
        method: ``"residual"`` (PSD update, default) or ``"innovation"`` (classical) for R.
        diagonal: estimate only the diagonal (independent sensor channels).
        prior_count: pseudo-sample weight of the initial Q/R (>= 0).
        alternate_period: block length for ``adapt="alternate"``.
        safeguard, rel_floor, abs_floor: positive-definiteness safeguards (module doc).
        nis_clip: optional Huber-type outlier weight threshold on the NIS (module doc).
    """

    b: float = 0.98
    method: str = "residual"
    prior_count: float = 0.0
    alternate_period: int = 200
    k: int = field(default=0, init=False)

    def __post_init__(self) -> None:
        self._check_common()
        if not (np.isfinite(self.b) and 0.9 <= self.b < 1.0):
            raise ValueError(f"b must be in [0.9, 1), got {self.b!r}")
        if self.method not in ("residual", "innovation"):
            raise ValueError(f"method must be 'residual' or 'innovation', got {self.method!r}")
        if not (np.isfinite(self.prior_count) and self.prior_count >= 0):
            raise ValueError(f"prior_count must be >= 0, got {self.prior_count!r}")
        if int(self.alternate_period) != self.alternate_period or self.alternate_period < 1:
            raise ValueError(f"alternate_period must be a positive int, got "
                             f"{self.alternate_period!r}")

    def reset(self, ukf: UnscentedKalmanFilter) -> None:
        """Start a new estimation run from the filter's current ``Q``/``R``."""
        self.k = 0
        self._set_floors(ukf)

    def weight(self, k: int | None = None) -> float:
        """``d_k = (1 - b) / (1 - b**(k + 1 + prior_count))``."""
        k = self.k if k is None else k
        return (1.0 - self.b) / (1.0 - self.b ** (k + 1 + self.prior_count))

    def update(self, ukf: UnscentedKalmanFilter) -> None:
        """Adapt ``ukf.R`` and/or ``ukf.Q`` from the update just performed."""
        d = self.weight()
        c = self._clip_factor(ukf)
        if self._adapts("R", self.k, self.alternate_period):
            if self.method == "residual":
                zp, pzz_post = ukf.unscented_measurement(ukf.x_post, ukf.P_post)
                e = ukf.z - zp
                if self.diagonal:  # only the diagonal is kept: skip the outer products
                    term = c * (e * e) + pzz_post.diagonal()
                else:
                    term = c * np.outer(e, e) + pzz_post
            elif self.diagonal:
                term = ukf.y * ukf.y
                if c != 1.0:
                    term *= c
                term -= ukf.Pzz.diagonal()
            else:
                term = c * np.outer(ukf.y, ukf.y) - ukf.Pzz
            if self.diagonal:  # (1 - d) R + d term, as R + d (term - R)
                r = ukf.R.diagonal()
                term -= r
                term *= d
                term += r
                new = self._safe_diagonal("R", term, ukf.R)
            else:
                new = self._safe("R", (1.0 - d) * ukf.R + d * term, ukf.R)
            ukf.set_noise("R", new, validate=False)
        if self._adapts("Q", self.k, self.alternate_period):
            Ky = ukf.K @ ukf.y
            if self.diagonal:
                term = (c * (Ky * Ky) + ukf.P_post.diagonal()
                        - (ukf.P_prior.diagonal() - ukf.Q.diagonal()))
                new = self._safe_diagonal("Q", (1.0 - d) * ukf.Q.diagonal() + d * term, ukf.Q)
            else:
                term = c * np.outer(Ky, Ky) + ukf.P_post - (ukf.P_prior - ukf.Q)
                new = self._safe("Q", (1.0 - d) * ukf.Q + d * term, ukf.Q)
            ukf.set_noise("Q", new, validate=False)
        self.k += 1


@dataclass
class InnovationMatchingEstimator(_Safeguarded):
    """Innovation-based covariance matching over a sliding window (see module doc).

    Args:
        window: number of innovations averaged (>= 2).
        min_samples: no adaptation until this many innovations are in the window.
        adapt: ``"R"`` (default), ``"Q"`` or ``"RQ"``.
        diagonal, safeguard, rel_floor, abs_floor, nis_clip: as for
            :class:`SageHusaNoiseEstimator`.
    """

    window: int = 100
    min_samples: int = 20
    _buf_c: deque = field(default_factory=deque, init=False, repr=False)
    _buf_p: deque = field(default_factory=deque, init=False, repr=False)

    def __post_init__(self) -> None:
        self._check_common()
        if self.adapt == "alternate":
            raise ValueError("adapt='alternate' is only supported by SageHusaNoiseEstimator")
        if int(self.window) != self.window or self.window < 2:
            raise ValueError(f"window must be an int >= 2, got {self.window!r}")
        if int(self.min_samples) != self.min_samples or not 1 <= self.min_samples <= self.window:
            raise ValueError(f"min_samples must be an int in [1, window], got "
                             f"{self.min_samples!r}")

    def reset(self, ukf: UnscentedKalmanFilter) -> None:
        """Empty the window and set floors from the filter's current ``Q``/``R``."""
        self._buf_c = deque(maxlen=int(self.window))
        self._buf_p = deque(maxlen=int(self.window))
        self._set_floors(ukf)

    def update(self, ukf: UnscentedKalmanFilter) -> None:
        """Push the latest innovation; adapt once ``min_samples`` are available."""
        self._buf_c.append(self._clip_factor(ukf) * np.outer(ukf.y, ukf.y))
        self._buf_p.append(ukf.Pzz.copy())
        if len(self._buf_c) < self.min_samples:
            return
        C = np.mean(np.asarray(self._buf_c), axis=0)
        if "R" in self.adapt:
            cand = C - np.mean(np.asarray(self._buf_p), axis=0)
            ukf.set_noise("R", self._safe("R", cand, ukf.R), validate=False)
        if "Q" in self.adapt:
            cand = ukf.K @ C @ ukf.K.T
            ukf.set_noise("Q", self._safe("Q", cand, ukf.Q), validate=False)
