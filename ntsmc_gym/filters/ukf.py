"""Unscented Kalman filter with batched process/measurement functions (numpy only).

Semantics follow filterpy 2.0.0's ``UnscentedKalmanFilter`` with additive noise,
so both agree to round-off on the same problem:

* ``predict``: draw sigma points from the posterior ``(x, P)``, propagate the whole
  batch ``X -> fx(X, u)``, ``x = Wm @ Xf``, ``P = sum Wc_i dX_i dX_i^T + Q``; then
  **redraw** the sigma points from the prior ``(x, P)`` (filterpy 1.4.5 did not).
* ``update``: ``Z = hx(X_prior)``, ``z_hat = Wm @ Z``, ``P_zz = sum Wc dZ dZ^T``,
  ``S = P_zz + R``, ``P_xz = sum Wc dX dZ^T``, ``K = P_xz S^-1`` (Cholesky solves, no
  inverse), ``y = z - z_hat``, ``x += K y``, ``P -= K S K^T``; ``NIS = y^T S^-1 y``.

Numerical safeguards (beyond filterpy): covariances are symmetrized after every
step; Cholesky factorizations add diagonal jitter growing x10 when needed.  If the
covariance ``P`` itself needed jitter to draw sigma points, the same jitter is added
to ``P`` (the filter's state stays consistent with its sigma points) and
:attr:`UnscentedKalmanFilter.n_repairs` counts it.  Non-finite process/measurement
outputs, or a covariance that stays indefinite, raise
:class:`~ntsmc_gym.filters.linalg.FilterNumericalError` (a ``FloatingPointError``)
naming the step, and the filter state is left as it was before the call.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

from .linalg import (
    FilterNumericalError,
    as_covariance,
    as_vector,
    cholesky_jitter,
    symmetrize,
)
from .sigma_points import MerweScaledSigmaPoints

__all__ = ["NoiseEstimator", "UnscentedKalmanFilter"]

#: ``fx(X, u) -> X_next``, both ``(2L+1, L)``; ``u`` is whatever ``predict`` was given.
ProcessFn = Callable[[np.ndarray, Any], np.ndarray]
#: ``hx(X) -> Z``, ``(2L+1, L) -> (2L+1, m)``.
MeasurementFn = Callable[[np.ndarray], np.ndarray]


class NoiseEstimator(Protocol):
    """Adapts ``ukf.Q`` / ``ukf.R`` after every measurement update (see ``noise.py``)."""

    def reset(self, ukf: UnscentedKalmanFilter) -> None: ...

    def update(self, ukf: UnscentedKalmanFilter) -> None: ...


class UnscentedKalmanFilter:
    """Additive-noise UKF over a state of dimension ``L`` and measurement of dimension ``m``.

    Args:
        fx: batched process model ``fx(X, u)``; ``X`` is the sigma-point batch ``(2L+1, L)``,
            returns the propagated batch of the same shape.
        hx: batched measurement model ``hx(X)`` returning ``(2L+1, m)``.
        points: sigma-point generator with ``n == L`` (:class:`MerweScaledSigmaPoints`).
        Q: process-noise covariance ``(L, L)``, symmetric positive definite.
        R: measurement-noise covariance ``(m, m)``, symmetric positive definite.
        x0: initial mean ``(L,)``.
        P0: initial covariance ``(L, L)``, symmetric positive definite.
        noise_estimator: optional object adapting ``Q``/``R`` after each update
            (e.g. :class:`~ntsmc_gym.filters.noise.SageHusaNoiseEstimator`).

    Attributes after a cycle: ``x``, ``P`` (current), ``x_prior``, ``P_prior`` (after
    predict), ``x_post``, ``P_post`` (after update), ``y`` (innovation ``(m,)``),
    ``S`` (innovation covariance), ``Pzz`` (``S - R``), ``z_pred``, ``K`` (``(L, m)``),
    ``nis`` (normalized innovation squared), ``z`` (last measurement), ``sigmas_f``, ``sigmas_h``.
    """

    def __init__(
        self,
        fx: ProcessFn,
        hx: MeasurementFn,
        points: MerweScaledSigmaPoints,
        Q: np.ndarray,
        R: np.ndarray,
        x0: np.ndarray,
        P0: np.ndarray,
        noise_estimator: NoiseEstimator | None = None,
    ) -> None:
        if not callable(fx):
            raise ValueError(f"fx must be callable, got {fx!r}")
        if not callable(hx):
            raise ValueError(f"hx must be callable, got {hx!r}")
        x0 = as_vector("x0", x0)
        self.dim_x = x0.shape[0]
        if getattr(points, "n", None) != self.dim_x:
            raise ValueError(
                f"points.n ({getattr(points, 'n', None)}) must equal len(x0) ({self.dim_x})"
            )
        R_arr = np.asarray(R, dtype=float)
        if R_arr.ndim != 2 or R_arr.shape[0] != R_arr.shape[1] or R_arr.shape[0] < 1:
            raise ValueError(f"R must be a square (m, m) matrix, got shape {R_arr.shape}")
        self.dim_z = R_arr.shape[0]
        self.fx = fx
        self.hx = hx
        self.points = points
        self.Wm, self.Wc = points.weights()
        self._Q = as_covariance("Q", Q, self.dim_x)
        self._R = as_covariance("R", R_arr, self.dim_z)
        self.noise_estimator = noise_estimator
        self.reset(x0, P0)

    # ------------------------------------------------------------------ state
    def reset(self, x0: np.ndarray, P0: np.ndarray) -> None:
        """Re-initialize mean and covariance (keeps ``Q``/``R``; resets the noise estimator)."""
        self.x = as_vector("x0", x0, self.dim_x)
        self.P = as_covariance("P0", P0, self.dim_x)
        self.x_prior = self.x.copy()
        self.P_prior = self.P.copy()
        self.x_post = self.x.copy()
        self.P_post = self.P.copy()
        self.y = np.zeros(self.dim_z)
        self.S = np.zeros((self.dim_z, self.dim_z))
        self.Pzz = np.zeros((self.dim_z, self.dim_z))
        self.z_pred = np.zeros(self.dim_z)
        self.z = np.full(self.dim_z, np.nan)
        self.K = np.zeros((self.dim_x, self.dim_z))
        self.nis = float("nan")
        self.sigmas_f = np.zeros((self.points.num_sigmas(), self.dim_x))
        self.sigmas_h = np.zeros((self.points.num_sigmas(), self.dim_z))
        self._sigmas_fresh = False  # sigmas_f drawn from the current (x, P)?
        self.n_repairs = 0
        self.n_steps = 0
        if self.noise_estimator is not None:
            self.noise_estimator.reset(self)

    @property
    def Q(self) -> np.ndarray:
        """Process-noise covariance ``(L, L)``; assignment is validated (symmetric PD)."""
        return self._Q

    @Q.setter
    def Q(self, value: np.ndarray) -> None:
        self._Q = as_covariance("Q", value, self.dim_x)

    def set_noise(self, name: str, value: np.ndarray, *, validate: bool = True) -> None:
        """Set ``"Q"`` or ``"R"``; ``validate=False`` is for estimators that guarantee PD."""
        if name not in ("Q", "R"):
            raise ValueError(f"name must be 'Q' or 'R', got {name!r}")
        if validate:
            setattr(self, name, value)
        else:
            setattr(self, "_" + name, value)

    @property
    def R(self) -> np.ndarray:
        """Measurement-noise covariance ``(m, m)``; assignment is validated (symmetric PD)."""
        return self._R

    @R.setter
    def R(self, value: np.ndarray) -> None:
        self._R = as_covariance("R", value, self.dim_z)

    # --------------------------------------------------------------- helpers
    def _draw(self, x: np.ndarray, P: np.ndarray, step: str) -> tuple[np.ndarray, np.ndarray]:
        """Sigma points of ``(x, P)``; returns ``(X, P_used)`` with any jitter folded in."""
        pts = self.points
        X = pts._points(x, P, step) if hasattr(pts, "_points") else pts.sigma_points(x, P)
        jit = self.points.last_jitter
        if jit > 0.0:
            P = P + (jit / self.points.scale) * np.eye(self.dim_x)
            self.n_repairs += 1
        return X, P

    def _apply_hx(self, X: np.ndarray, step: str) -> np.ndarray:
        Z = np.asarray(self.hx(X), dtype=float)
        if Z.shape != (X.shape[0], self.dim_z):
            raise ValueError(
                f"hx(X) must return shape ({X.shape[0]}, {self.dim_z}), got {Z.shape}"
            )
        if not np.isfinite(Z.sum()):
            raise FilterNumericalError(step, "hx(X)", "returned non-finite values")
        return Z

    def unscented_measurement(
        self, x: np.ndarray, P: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Unscented transform of ``(x, P)`` through ``hx``: ``(z_mean (m,), P_zz (m, m))``.

        No noise added; used by residual-based noise estimators on the posterior.
        """
        X, _ = self._draw(x, P, "unscented_measurement")
        Z = self._apply_hx(X, "unscented_measurement")
        zm = self.Wm @ Z
        dZ = Z - zm
        return zm, symmetrize(dZ.T @ (self.Wc[:, None] * dZ))

    # ------------------------------------------------------------ the filter
    def predict(self, u: Any = None) -> None:
        """Propagate ``(x, P)`` through ``fx(X, u)`` and add ``Q``; redraw sigma points.

        Raises:
            ValueError: ``fx`` returned the wrong shape.
            FilterNumericalError: non-finite propagation or an unrecoverable covariance.
        """
        n_rep = self.n_repairs
        try:
            X, P_post = self._draw(self.x, self.P, "predict")
            Xf = np.asarray(self.fx(X, u), dtype=float)
            if Xf.shape != X.shape:
                raise ValueError(f"fx(X, u) must return shape {X.shape}, got {Xf.shape}")
            if not np.isfinite(Xf.sum()):
                raise FilterNumericalError("predict", "fx(X, u)", "returned non-finite values")
            x = self.Wm @ Xf
            dX = Xf - x
            P = symmetrize(dX.T @ (self.Wc[:, None] * dX) + self._Q)
            sig, P = self._draw(x, P, "predict")
        except Exception:
            self.n_repairs = n_rep
            raise
        del P_post  # any jitter repair of the posterior is counted in n_repairs
        self.x, self.P = x, P
        self.sigmas_f = sig
        self._sigmas_fresh = True
        self.x_prior = x.copy()
        self.P_prior = P.copy()

    def update(self, z: np.ndarray) -> None:
        """Measurement update with ``z`` ``(m,)``; then lets the noise estimator adapt.

        If no ``predict`` happened since the last update, sigma points are drawn from the
        current ``(x, P)``.

        Raises:
            ValueError: ``z`` has the wrong shape or is non-finite; ``hx`` wrong shape.
            FilterNumericalError: the innovation covariance is not positive definite.
        """
        z = np.asarray(z, dtype=float)
        if z.shape != (self.dim_z,):
            raise ValueError(f"z must have shape ({self.dim_z},), got {z.shape}")
        if not np.isfinite(z.sum()):
            raise ValueError(f"z contains non-finite values: {z}")
        n_rep = self.n_repairs
        try:
            if self._sigmas_fresh:
                X, P0 = self.sigmas_f, self.P
            else:
                X, P0 = self._draw(self.x, self.P, "update")
            Z = self._apply_hx(X, "update")
            zp = self.Wm @ Z
            dZ = Z - zp
            WdZ = self.Wc[:, None] * dZ
            Pzz = symmetrize(dZ.T @ WdZ)
            S = Pzz + self._R
            low, _ = cholesky_jitter(S, step="update", quantity="S")
            Pxz = (X - self.x).T @ WdZ
            y = z - zp
            # one forward solve for [Pxz^T, y]: K^T = L^-T L^-1 Pxz^T, NIS = |L^-1 y|^2
            W = np.linalg.solve(low, np.concatenate([Pxz.T, y[:, None]], axis=1))
            K = np.linalg.solve(low.T, W[:, :-1]).T
            nis = float(W[:, -1] @ W[:, -1])
            x = self.x + K @ y
            P = symmetrize(P0 - Pxz @ K.T)  # K S K^T = P_xz K^T (one product fewer)
            if not np.isfinite(x.sum() + P.sum()):
                raise FilterNumericalError("update", "posterior", "is non-finite")
        except Exception:
            self.n_repairs = n_rep
            raise
        self.sigmas_f, self.sigmas_h = X, Z
        self.z = z
        self.z_pred, self.Pzz, self.S, self.K, self.y, self.nis = zp, Pzz, S, K, y, nis
        self.x, self.P = x, P
        self.x_post, self.P_post = x.copy(), P.copy()
        self._sigmas_fresh = False
        self.n_steps += 1
        if self.noise_estimator is not None:
            self.noise_estimator.update(self)

    def step(self, z: np.ndarray, u: Any = None) -> np.ndarray:
        """``predict(u)`` then ``update(z)``; returns a copy of the posterior mean."""
        self.predict(u)
        self.update(z)
        return self.x.copy()

    def __repr__(self) -> str:
        return (
            f"UnscentedKalmanFilter(dim_x={self.dim_x}, dim_z={self.dim_z}, points={self.points!r},"
            f" noise_estimator={self.noise_estimator!r})"
        )
