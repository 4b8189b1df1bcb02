"""Unscented Kalman filter with batched process/measurement functions (numpy, scipy LAPACK).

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

Cost per step (the arm's filter runs at the control rate; ``ntsmc-gym bench ukf``): one
process-model call on the whole batch; three Cholesky factorizations (posterior ``P``,
redrawn prior ``P``, ``S``; two with a linear ``H``), LAPACK ``dpotrf`` called directly; one
``dpotrs`` for ``S^-1 [P_xz^T, y]``, giving the gain ``K^T``, the mean correction
``P_xz S^-1 y`` and the NIS together. The deviations of the points from their mean,
``[0, +c_k, -c_k]``, are kept from the draw (the factor's rows copied and negated: exact), so
``P_xz`` needs no subtraction; ``predict``'s points are formed as ``x ± c_k`` directly (no
deviations kept) and the finiteness of ``fx``'s output is read off the weighted mean (no
weight is zero: one non-finite point makes it non-finite). About 25 small numpy/LAPACK calls
per step with ``H``, 40 without. (LAPACK's
``dtrtrs`` is avoided: with OpenBLAS's threads on a busy 2-core machine one 6 x 13
triangular solve took 20-400 µs; ``dpotrs`` takes 3.)
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np
from scipy.linalg import lapack

from .linalg import FilterNumericalError, as_covariance, as_vector, chol_upper_jitter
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
        Q: process-noise covariance ``(L, L)``, symmetric positive (semi-)definite.
        R: measurement-noise covariance ``(m, m)``, symmetric positive definite.
        x0: initial mean ``(L,)``.
        P0: initial covariance ``(L, L)``, symmetric positive definite.
        noise_estimator: optional object adapting ``Q``/``R`` after each update
            (e.g. :class:`~ntsmc_gym.filters.noise.SageHusaNoiseEstimator`).
        H: optional ``(m, L)`` matrix of a *linear* measurement ``z = H x`` (``hx`` may then be
            ``None``). The unscented transform of a linear map is exact, so the update uses
            ``z_hat = H x``, ``P_zz = H P H^T``, ``P_xz = P H^T`` directly and ``predict``
            skips the redraw (the same filter to round-off, one Cholesky factorization and one
            pass of ``hx`` over the points fewer; ``H = [I 0]`` is a plain slice of ``P``).
            ``sigmas_f`` then holds the propagated points and ``sigmas_h`` is not filled.

    Attributes after a cycle: ``x``, ``P`` (current), ``x_prior``, ``P_prior`` (after
    predict), ``x_post``, ``P_post`` (after update), ``y`` (innovation ``(m,)``),
    ``S`` (innovation covariance), ``Pzz`` (``S - R``), ``z_pred``, ``K`` (``(L, m)``),
    ``nis`` (normalized innovation squared), ``z`` (last measurement), ``sigmas_f``, ``sigmas_h``.
    The filter never modifies an array in place (every step makes new ones), so these are
    shared, not copied: treat them as read-only.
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
        *,
        H: np.ndarray | None = None,
    ) -> None:
        if not callable(fx):
            raise ValueError(f"fx must be callable, got {fx!r}")
        if not callable(hx) and not (hx is None and H is not None):
            raise ValueError(f"hx must be callable (or None with a linear H), got {hx!r}")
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
        self._H, self._lead = self._check_H(H)
        if hx is None:
            Ht = self._H.T

            def hx(X: np.ndarray) -> np.ndarray:
                return X @ Ht

        self.fx = fx
        self.hx = hx
        self.points = points
        self.Wm, self.Wc = points.weights()
        # half weights: P = H + H^T with H = dX^T (Wc/2 dX) is symmetric, bit for bit equal
        # to (P' + P'^T) / 2 (scaling by 1/2 is exact)
        self._half_wc = 0.5 * self.Wc[:, None]
        self._wm_nonzero = bool(np.all(self.Wm != 0.0))
        self._fast_points = hasattr(points, "_points_and_deviations") and hasattr(points,
                                                                                "_points")
        self._Q = as_covariance("Q", Q, self.dim_x, semidefinite=True)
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
        self._dev: np.ndarray | None = None  # sigmas_f - x when fresh (None: compute)
        self.n_repairs = 0
        self.n_steps = 0
        if self.noise_estimator is not None:
            self.noise_estimator.reset(self)

    @property
    def Q(self) -> np.ndarray:
        """Process-noise covariance ``(L, L)``; assignment is validated (symmetric PSD)."""
        return self._Q

    @Q.setter
    def Q(self, value: np.ndarray) -> None:
        self._Q = as_covariance("Q", value, self.dim_x, semidefinite=True)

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
    def _check_H(self, H: Any) -> tuple[np.ndarray | None, bool]:
        """Validated ``H`` and whether it is ``[I_m 0]`` (measures the leading states)."""
        if H is None:
            return None, False
        H = np.array(H, dtype=float)
        if H.shape != (self.dim_z, self.dim_x) or not np.all(np.isfinite(H)):
            raise ValueError(f"H must be a finite ({self.dim_z}, {self.dim_x}) matrix, got "
                             f"shape {H.shape}")
        m = self.dim_z
        lead = bool(np.array_equal(H[:, :m], np.eye(m)) and not np.any(H[:, m:]))
        return H, lead

    def _draw(self, x: np.ndarray, P: np.ndarray, step: str, deviations: bool = True
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """Sigma points of ``(x, P)``: ``(X, P_used, D)``, any jitter folded into ``P_used``,
        ``D = X - x`` (``None`` if not ``deviations`` or for a points object without
        ``_points_and_deviations``)."""
        pts = self.points
        if not self._fast_points:
            X, D = pts.sigma_points(x, P), None
        elif deviations:
            X, D = pts._points_and_deviations(x, P, step)
        else:
            X, D = pts._points(x, P, step), None
        jit = pts.last_jitter
        if jit > 0.0:
            P = P + (jit / pts.scale) * np.eye(self.dim_x)
            self.n_repairs += 1
        return X, P, D

    def _apply_hx(self, X: np.ndarray, step: str) -> np.ndarray:
        Z = np.asarray(self.hx(X), dtype=float)
        if Z.shape != (X.shape[0], self.dim_z):
            raise ValueError(
                f"hx(X) must return shape ({X.shape[0]}, {self.dim_z}), got {Z.shape}"
            )
        if not math.isfinite(np.add.reduce(Z, axis=None)):
            raise FilterNumericalError(step, "hx(X)", "returned non-finite values")
        return Z

    def unscented_measurement(
        self, x: np.ndarray, P: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Unscented transform of ``(x, P)`` through ``hx``: ``(z_mean (m,), P_zz (m, m))``.

        No noise added; used by residual-based noise estimators on the posterior.
        """
        if self._H is not None:  # exact for a linear measurement
            m = self.dim_z
            if self._lead:
                return x[:m].copy(), P[:m, :m].copy()
            PHt = P @ self._H.T
            G = self._H @ PHt
            return self._H @ x, 0.5 * (G + G.T)
        X, _, _ = self._draw(x, P, "unscented_measurement")
        Z = self._apply_hx(X, "unscented_measurement")
        zm = self.Wm @ Z
        dZ = Z - zm
        H = dZ.T @ (self._half_wc * dZ)
        return zm, H + H.T

    # ------------------------------------------------------------ the filter
    def predict(self, u: Any = None) -> None:
        """Propagate ``(x, P)`` through ``fx(X, u)`` and add ``Q``; redraw sigma points
        (not with a linear ``H``: its update needs none).

        Raises:
            ValueError: ``fx`` returned the wrong shape.
            FilterNumericalError: non-finite propagation or an unrecoverable covariance.
        """
        n_rep = self.n_repairs
        try:
            pts = self.points
            if self._fast_points:  # _draw(x, P, "predict", False) without its dispatch
                X = pts._points(self.x, self.P, "predict")
                if pts.last_jitter > 0.0:
                    self.n_repairs += 1
            else:
                X = self._draw(self.x, self.P, "predict", False)[0]
            Xf = self.fx(X, u)
            if Xf.__class__ is not np.ndarray or Xf.dtype != np.float64:
                Xf = np.asarray(Xf, dtype=float)
            if Xf.shape != X.shape:
                raise ValueError(f"fx(X, u) must return shape {X.shape}, got {Xf.shape}")
            x = self.Wm @ Xf
            # with no zero weight a non-finite point makes the mean non-finite
            if not math.isfinite(np.add.reduce(x if self._wm_nonzero else Xf, axis=None)):
                raise FilterNumericalError("predict", "fx(X, u)", "returned non-finite values")
            dX = Xf - x
            H = dX.T @ (self._half_wc * dX)
            P = H + H.T + self._Q
            if self._H is None:
                sig, P, D = self._draw(x, P, "predict")
            else:  # a linear update needs no points
                sig, D = Xf, None
        except Exception:
            self.n_repairs = n_rep
            raise
        self.x, self.P = x, P
        self.sigmas_f = sig
        self._dev = D
        self._sigmas_fresh = self._H is None
        self.x_prior, self.P_prior = x, P  # never written into (see the class doc)

    def update(self, z: np.ndarray, *, check: bool = True) -> None:
        """Measurement update with ``z`` ``(m,)``; then lets the noise estimator adapt.

        If no ``predict`` happened since the last update, sigma points are drawn from the
        current ``(x, P)``. ``check=False`` skips the validation of ``z`` for callers that
        pass a finite float ``(m,)`` array (the arm observers check it once per step).

        Raises:
            ValueError: ``z`` has the wrong shape or is non-finite; ``hx`` wrong shape.
            FilterNumericalError: the innovation covariance is not positive definite.
        """
        if check:
            z = np.asarray(z, dtype=float)
            if z.shape != (self.dim_z,):
                raise ValueError(f"z must have shape ({self.dim_z},), got {z.shape}")
            if not math.isfinite(np.add.reduce(z)):
                raise ValueError(f"z contains non-finite values: {z}")
        n_rep = self.n_repairs
        L, m = self.dim_x, self.dim_z
        try:
            X = Z = None
            if self._H is not None:  # linear measurement: exact moments from (x, P)
                P0 = self.P
                if self._lead:
                    zp, Pzz, Pxz = self.x[:m], P0[:m, :m], P0[:, :m]
                else:
                    Pxz = P0 @ self._H.T
                    zp, G = self._H @ self.x, self._H @ Pxz
                    Pzz = 0.5 * (G + G.T)
            else:
                if self._sigmas_fresh:
                    X, P0, D = self.sigmas_f, self.P, self._dev
                else:
                    X, P0, D = self._draw(self.x, self.P, "update")
                if D is None:
                    D = X - self.x
                Z = self._apply_hx(X, "update")
                zp = self.Wm @ Z
                dZ = Z - zp
                hdZ = self._half_wc * dZ
                H = dZ.T @ hdZ
                Pzz = H + H.T
                Pxz = D.T @ (hdZ + hdZ)  # sum Wc_i (X_i - x)(Z_i - z_hat)^T
            S = Pzz + self._R
            U, info = lapack.dpotrf(S, lower=0)
            if info != 0:  # jitter, or a clear error
                U, _ = chol_upper_jitter(S, step="update", quantity="S")
            y = z - zp
            # one dpotrs for S^-1 [P_xz^T, y]: the gain K^T, the correction and the NIS
            sol = lapack.dpotrs(U, np.concatenate((Pxz, y[None])).T, lower=0, overwrite_b=1)[0]
            KT, sy = sol[:, :L], sol[:, L]
            nis = float(y @ sy)
            # inputs finite (prior, z, R): a NaN/inf in the solve shows in the NIS
            if not math.isfinite(nis):
                raise FilterNumericalError("update", "posterior", "is non-finite")
            x = self.x + Pxz @ sy
            H = Pxz @ KT  # K S K^T = P_xz K^T (one product fewer)
            P = P0 - 0.5 * (H + H.T)
        except Exception:
            self.n_repairs = n_rep
            raise
        if X is not None:
            self.sigmas_f, self.sigmas_h = X, Z
        self.z = z
        self.z_pred, self.Pzz, self.S, self.y, self.nis = zp, Pzz, S, y, nis
        self.K = KT.T
        # the filter never writes into its arrays: the posterior needs no copies
        self.x, self.P = self.x_post, self.P_post = x, P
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
