"""Van der Merwe scaled sigma points (Van der Merwe 2004, thesis, ch. 3; Julier 2002).

For state dimension ``n``: ``lambda = alpha**2 (n + kappa) - n``,
``W0m = lambda / (n + lambda)``, ``W0c = W0m + 1 - alpha**2 + beta``,
``Wi = 1 / (2 (n + lambda))`` for ``i = 1..2n``; points ``x``, ``x + c_k``, ``x - c_k``
with ``c_k`` the k-th column of the lower Cholesky factor of ``(n + lambda) P``
(identical to filterpy's rows of the upper factor).

Default ``alpha = 0.6``: with ``kappa = 0`` the weights depend on ``alpha`` only,
``W0m = 1 - 1/alpha**2`` and ``W0c = 4 - 1/alpha**2 - alpha**2`` for ``beta = 2``.
``alpha >= 0.518`` keeps ``W0c >= 0`` (so the predicted covariance is a
positive combination plus one moderate negative mean weight); ``alpha = 0.6`` gives
``W0m = -1.78``, ``W0c = 0.86`` and points ``alpha*sqrt(n) = 2.1`` standard deviations
out for ``n = 12``.  The classical ``alpha = 1e-3`` makes ``W0m`` about ``-1e6`` and is
numerically fragile (docs/algorithms.md, "Scaled sigma points").
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import lapack

from .linalg import chol_upper_jitter

__all__ = ["MerweScaledSigmaPoints"]


class MerweScaledSigmaPoints:
    """Scaled sigma points for an ``n``-dimensional state.

    Args:
        n: state dimension (>= 1).
        alpha: spread, ``0 < alpha <= 1`` recommended (default 0.6, see module doc).
        beta: prior-knowledge term, 2 is optimal for Gaussians.
        kappa: secondary scaling, usually 0 (or ``3 - n``).
    """

    def __init__(self, n: int, alpha: float = 0.6, beta: float = 2.0, kappa: float = 0.0) -> None:
        if int(n) != n or n < 1:
            raise ValueError(f"n must be a positive integer, got {n!r}")
        if not (np.isfinite(alpha) and alpha > 0.0):
            raise ValueError(f"alpha must be a positive finite number, got {alpha!r}")
        if not np.isfinite(beta):
            raise ValueError(f"beta must be finite, got {beta!r}")
        if not np.isfinite(kappa) or n + kappa <= 0.0:
            raise ValueError(f"kappa must be finite with n + kappa > 0, got kappa={kappa!r}")
        self.n = int(n)
        self.alpha = float(alpha)
        self.beta = float(beta)
        self.kappa = float(kappa)
        self.lambda_ = self.alpha**2 * (self.n + self.kappa) - self.n
        self.scale = self.n + self.lambda_  # (n + lambda), > 0 by the checks above
        c = 0.5 / self.scale
        self.Wm = np.full(2 * self.n + 1, c)
        self.Wc = np.full(2 * self.n + 1, c)
        self.Wm[0] = self.lambda_ / self.scale
        self.Wc[0] = self.Wm[0] + 1.0 - self.alpha**2 + self.beta
        #: jitter added to ``(n + lambda) P`` by the last :meth:`sigma_points` call (0 if none)
        self.last_jitter = 0.0

    def num_sigmas(self) -> int:
        """Number of sigma points, ``2n + 1``."""
        return 2 * self.n + 1

    def weights(self) -> tuple[np.ndarray, np.ndarray]:
        """``(Wm, Wc)``: mean and covariance weights, each ``(2n+1,)`` (copies)."""
        return self.Wm.copy(), self.Wc.copy()

    def sigma_points(self, x: np.ndarray, P: np.ndarray, *, step: str = "sigma_points"
                     ) -> np.ndarray:
        """Sigma points ``(2n+1, n)`` for mean ``x`` ``(n,)`` and covariance ``P`` ``(n, n)``.

        Uses :func:`~ntsmc_gym.filters.linalg.cholesky_jitter`; the jitter added to
        ``(n + lambda) P`` (if any) is stored in :attr:`last_jitter`.

        Raises:
            ValueError: wrong shapes.
            FilterNumericalError: ``P`` non-finite or not positive definite even with jitter.
        """
        x = np.asarray(x, dtype=float)
        P = np.asarray(P, dtype=float)
        if x.shape != (self.n,):
            raise ValueError(f"x must have shape ({self.n},), got {x.shape}")
        if P.shape != (self.n, self.n):
            raise ValueError(f"P must have shape ({self.n}, {self.n}), got {P.shape}")
        return self._points(x, P, step)

    def _factor(self, P: np.ndarray, step: str) -> np.ndarray:
        """Rows of the upper Cholesky factor of ``(n + lambda) P`` (the ``c_k``); sets
        :attr:`last_jitter`. LAPACK ``dpotrf`` directly, the jitter loop only if it fails."""
        a = self.scale * P
        rows, info = lapack.dpotrf(a, lower=0)
        if info == 0:
            self.last_jitter = 0.0
            return rows
        rows, self.last_jitter = chol_upper_jitter(a, step=step, quantity="P", check_finite=False)
        return rows

    def _points(self, x: np.ndarray, P: np.ndarray, step: str) -> np.ndarray:
        """:meth:`sigma_points` without input validation (callers guarantee shapes):
        ``[x, x + c_k, x - c_k]``, the same numbers as ``x + D`` of
        :meth:`_points_and_deviations`."""
        rows = self._factor(P, step)
        n = self.n
        X = np.empty((2 * n + 1, n))
        X[0] = x
        np.add(x, rows, out=X[1 : n + 1])
        np.subtract(x, rows, out=X[n + 1 :])
        return X

    def _points_and_deviations(self, x: np.ndarray, P: np.ndarray, step: str
                               ) -> tuple[np.ndarray, np.ndarray]:
        """Sigma points ``X`` ``(2n+1, n)`` and their deviations ``D = X - x`` (exactly
        ``[0, +c_k, -c_k]``, the factor's rows and their negatives: nothing is rounded)."""
        rows = self._factor(P, step)
        n = self.n
        D = np.empty((2 * n + 1, n))
        D[0] = 0.0
        D[1 : n + 1] = rows
        np.negative(rows, out=D[n + 1 :])
        return x + D, D

    def __repr__(self) -> str:
        return (
            f"MerweScaledSigmaPoints(n={self.n}, alpha={self.alpha}, beta={self.beta}, "
            f"kappa={self.kappa})"
        )
