"""UKF state-estimation wrappers: fixed, adaptive (Sage-Husa R), tuned-from-file, oracle.

State ``x = [q, dq]`` (``L = 2n``), process model the nominal model's
``step(q, dq, tau, control_dt)`` applied to the whole sigma-point batch with the torque
actually applied during the control period, measurement ``z = q`` (or ``[q, dq]`` when the
env measures velocities), additive noise.

Default covariances (``covariances="fixed"`` and the start of ``"adaptive"``):

* **Q** (per joint a 2 x 2 block): the nominal model misses an unmodelled joint torque of
  about ``torque_noise_fraction`` (default 10 %) of each torque limit.  Through
  ``M0(q_home)^-1`` it is an acceleration uncertainty
  ``sigma_a = sqrt(diag(M0^-1 diag(sigma_tau^2) M0^-1))``, held constant over one control
  period ``dt`` (discrete white-noise acceleration): the state moves by
  ``[dt^2/2, dt] a``, so per joint ``Q = sigma_a^2 [[dt^4/4, dt^3/2], [dt^3/2, dt^2]]``
  (rank 1 per joint: position and velocity noise are fully correlated; the filter accepts a
  positive semi-definite Q).  Until this release the cross term was dropped (a diagonal Q);
  ``arm_covariances(..., cross_terms=False)`` still builds that.  At 500 Hz the position
  entries are tiny next to R, so the change is not measurable in closed loop (PD + gravity,
  seeds 0-3: velocity RMSE 0.0316 -> 0.0317 rad/s on ``noise``, 0.1102 -> 0.1101 on
  ``full``; docs/estimation.md).  (PUMA 560 at 500 Hz: ``sigma_a`` = 1.2-9.5 rad/s^2.)
  Why 10 % and not 2-3 %: the ``full`` scenario's payload (1 kg), +20 % link masses, 1 %
  friction and 3 x 2 % disturbances add up to 5-10 % of the limits, and they are slowly
  varying biases, not white noise.  With Q too small the adaptive filter blames the model
  error on the sensor: measured on ``full`` (seeds 1, 2, diagonal Q), fraction 0.03 let the
  Sage-Husa R run to 500-20000x the true variance with 0.1 rad position error, 0.05 still
  10-10000x, 0.1 stays within 2.5x with 1.5 mrad error.  The price on the pure ``noise``
  scenario: velocity RMSE 0.035 rad/s instead of 0.014 (finite differences: 0.12).  MCSS
  tuning exists to do better per scenario; the ``"augmented"`` observer (:mod:`.augmented`)
  estimates the bias instead.
* **R** (diagonal): a guess of ``position_std = 1e-3`` rad per joint (encoder + noise), and
  ``velocity_std = 0.03`` rad/s when velocities are measured.
* ``P0``: position variance ``R_q``, velocity variance ``(initial_velocity_std)^2`` with
  ``initial_velocity_std = 1`` rad/s (the estimate starts at ``dq = 0``, reference
  velocities reach ~1 rad/s); measured velocities start from the measurement instead.

``"adaptive"``: the same Q, fixed (Q and R together are poorly identifiable from
one output: docs/algorithms.md), and R estimated online by
:class:`~ntsmc_gym.filters.SageHusaNoiseEstimator` with ``b = 0.99`` (memory ~200 steps =
0.4 s at 500 Hz: tracks the scenario's noise drift, period 4 s), diagonal (independent
channels), classical innovation form, Huber-type weight above the 99.9 % chi-square NIS
quantile (the ``noise`` scenario has rare 10-sigma outliers), ``prior_count = 20`` (the
initial guess counts as 20 samples, so the first innovations do not throw R around).

Recovery: if a filter step raises :class:`~ntsmc_gym.filters.FilterNumericalError`
(e.g. a diverging plant), the filter is re-initialized from the current measurement
(velocity from the last finite estimate), ``info["ukf"]["reinitialized"]`` is ``True`` and
:attr:`UKFObservation.n_reinit` counts it.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from ntsmc_gym.filters import (
    FilterNumericalError,
    MerweScaledSigmaPoints,
    SageHusaNoiseEstimator,
    UnscentedKalmanFilter,
)
from ntsmc_gym.spec import task_spec

from .base import EstimatorObservation
from .tuned import load_tuned_covariances

__all__ = [
    "OracleUKFObservation",
    "UKFObservation",
    "arm_covariances",
    "chi2_quantile",
    "default_covariances",
]


def chi2_quantile(dof: int, p: float = 0.999) -> float:
    """Wilson-Hilferty approximation of the chi-square ``p`` quantile (``p`` in {.99,.999})."""
    z = {0.99: 2.3263, 0.999: 3.0902}[p]
    a = 2.0 / (9.0 * dof)
    return float(dof * (1.0 - a + z * np.sqrt(a)) ** 3)


def arm_covariances(
    model: Any,
    torque_limits: np.ndarray,
    q_home: np.ndarray,
    control_dt: float,
    *,
    measure_velocity: bool = False,
    torque_noise_fraction: float = 0.1,
    position_std: float = 1e-3,
    velocity_std: float = 0.03,
    cross_terms: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """Default ``(Q (2n, 2n), R (n or 2n, n or 2n))`` from the nominal ``model``
    (a :class:`~ntsmc_gym.dynamics.NominalModel`), torque limits (N·m), a representative
    configuration (rad) and the control period (s); see the module doc for the reasoning.

    ``Q`` is the discrete white-noise-acceleration block per joint,
    ``sigma_a^2 [[dt^4/4, dt^3/2], [dt^3/2, dt^2]]`` in the state order ``[q, dq]``
    (``cross_terms=False``: its diagonal only, the behaviour before the fix). ``R`` is
    diagonal."""
    for name, v in (("torque_noise_fraction", torque_noise_fraction),
                    ("position_std", position_std), ("velocity_std", velocity_std),
                    ("control_dt", control_dt)):
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be a positive finite number, got {v!r}")
    n = model.n
    sig_tau = torque_noise_fraction * np.asarray(torque_limits, dtype=float)
    Minv = np.linalg.inv(model.mass_matrix(np.asarray(q_home, dtype=float)))
    var_a = np.diag(Minv @ np.diag(sig_tau**2) @ Minv.T)
    dt = float(control_dt)
    Q = np.diag(np.concatenate([0.25 * dt**4 * var_a, dt**2 * var_a]))
    if cross_terms:
        idx = np.arange(n)
        Q[idx, n + idx] = Q[n + idx, idx] = 0.5 * dt**3 * var_a
    r = [position_std**2] * n + ([velocity_std**2] * n if measure_velocity else [])
    return Q, np.diag(r)


def default_covariances(
    env: gym.Env,
    *,
    torque_noise_fraction: float = 0.1,
    position_std: float = 1e-3,
    velocity_std: float = 0.03,
    measure_velocity: bool | None = None,
    cross_terms: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`arm_covariances` for an ``ArmTracking-v0`` env (at the robot's home pose)."""
    spec = task_spec(env)
    if measure_velocity is None:
        measure_velocity = spec.measures_velocity
    return arm_covariances(spec.nominal_model(), spec.torque_limits, spec.home, spec.control_dt,
                           measure_velocity=measure_velocity,
                           torque_noise_fraction=torque_noise_fraction,
                           position_std=position_std, velocity_std=velocity_std,
                           cross_terms=cross_terms)


def _as_matrix(name: str, value: Any, dim: int) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape == (dim,):
        arr = np.diag(arr)
    if arr.shape != (dim, dim):
        raise ValueError(f"{name} must have shape ({dim},) (diagonal) or ({dim}, {dim}), "
                         f"got {arr.shape}")
    return arr


def _positive(name: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float | np.floating) or not (
            np.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be a positive finite number, got {v!r}")
    return float(v)


class UKFObservation(EstimatorObservation):
    """Replace the measured part of the observation by a UKF estimate ``[q_hat, dq_hat]``.

    Args:
        env: an ``ntsmc_gym/ArmTracking-v0`` environment (possibly wrapped).
        covariances: ``"adaptive"`` (R by Sage-Husa, Q fixed), ``"fixed"``, or the path of a
            tuned-covariance JSON (:func:`~ntsmc_gym.wrappers.load_tuned_covariances`).
        Q, R: override the default covariances (diagonal vector or full matrix); with a
            tuned file they override the file's values.
        P0_velocity_std: initial velocity std when velocities are not measured, rad/s.
        alpha, beta, kappa: sigma-point parameters.
        b: Sage-Husa fading factor (adaptive mode).
        noise_estimator: custom estimator object (adaptive mode), replaces the default.
        torque_noise_fraction, position_std, velocity_std: knobs of :func:`default_covariances`.

    Observation: ``[q_hat, dq_hat, q_ref, dq_ref, ddq_ref]``, float32, layout in
    :attr:`obs_layout`.  ``info["ukf"]``: ``P_diag`` ``(2n,)``, ``R``, ``Q`` (copies),
    ``nis`` (normalized innovation squared; NaN at reset, before the first update),
    ``reinitialized`` (bool).  The filter is re-initialized at every reset:
    ``x0 = [z_q, 0]`` (or ``[z_q, z_dq]`` with measured velocities), ``P0`` from
    :attr:`_P0`, Q/R back to their initial values.

    >>> import gymnasium as gym, ntsmc_gym
    >>> env = UKFObservation(gym.make("ntsmc_gym/ArmTracking-v0", scenario="noise"), "adaptive")
    >>> obs, info = env.reset(seed=0)
    >>> obs.shape, info["ukf"]["P_diag"].shape
    ((30,), (12,))
    >>> UKFObservation(env, "magic")
    Traceback (most recent call last):
    ...
    ValueError: covariances must be 'adaptive', 'fixed' or a JSON path, got 'magic'
    >>> env.close()
    """

    def __init__(
        self,
        env: gym.Env,
        covariances: str | os.PathLike = "adaptive",
        Q: Any = None,
        R: Any = None,
        *,
        P0_velocity_std: float = 1.0,
        alpha: float = 0.6,
        beta: float = 2.0,
        kappa: float = 0.0,
        b: float = 0.99,
        noise_estimator: Any = None,
        torque_noise_fraction: float = 0.1,
        position_std: float = 1e-3,
        velocity_std: float = 0.03,
    ) -> None:
        gym.utils.RecordConstructorArgs.__init__(
            self, covariances=covariances, Q=Q, R=R, P0_velocity_std=P0_velocity_std,
            alpha=alpha, beta=beta, kappa=kappa, b=b, noise_estimator=noise_estimator,
            torque_noise_fraction=torque_noise_fraction, position_std=position_std,
            velocity_std=velocity_std)
        super().__init__(env)
        n = self.n
        self.dim_x = 2 * n + self._extra_dim()
        self.dim_z = 2 * n if self.measures_velocity else n
        Qx, R0 = default_covariances(env, torque_noise_fraction=torque_noise_fraction,
                                     position_std=position_std, velocity_std=velocity_std,
                                     measure_velocity=self.measures_velocity)
        self.tuned = None
        if isinstance(covariances, str) and covariances in ("adaptive", "fixed"):
            self.mode = covariances
        elif isinstance(covariances, str | os.PathLike) and (
            str(covariances).endswith(".json") or os.path.isfile(covariances)
        ):
            self.mode = "tuned"
            self.tuned = load_tuned_covariances(covariances)
            if self.tuned.Q_diag.size != 2 * n:
                raise ValueError(f"{covariances}: Q_diag has {self.tuned.Q_diag.size} entries, "
                                 f"this env needs {2 * n}")
            if self.tuned.R_diag.size != self.dim_z:
                raise ValueError(f"{covariances}: R_diag has {self.tuned.R_diag.size} entries, "
                                 f"this env measures {self.dim_z} channels")
            robot = self.task_spec.robot
            if Path(str(self.tuned.robot)).stem != robot:
                gym.logger.warn(f"covariances in {covariances} were tuned on robot "
                                f"{self.tuned.robot!r}, this env uses {robot!r}")
            Qx, R0 = np.diag(self.tuned.Q_diag), np.diag(self.tuned.R_diag)
        else:
            raise ValueError(f"covariances must be 'adaptive', 'fixed' or a JSON path, "
                             f"got {covariances!r}")
        self._Q0 = _as_matrix("Q", Q, self.dim_x) if Q is not None else self._default_Q(Qx)
        self._R0 = _as_matrix("R", R, self.dim_z) if R is not None else R0
        self._p0_vel = _positive("P0_velocity_std", P0_velocity_std)
        estimator = None
        if self.mode == "adaptive":
            estimator = noise_estimator if noise_estimator is not None else (
                SageHusaNoiseEstimator(b=b, adapt="R", method="innovation", diagonal=True,
                                       nis_clip=chi2_quantile(self.dim_z), prior_count=20))
        elif noise_estimator is not None:
            raise ValueError("noise_estimator is only used with covariances='adaptive'")
        self.model = self.task_spec.nominal_model()
        self.points = MerweScaledSigmaPoints(self.dim_x, alpha, beta, kappa)
        # z = the leading dim_z states (q, or [q, dq]): a linear measurement, whose unscented
        # transform is exact, so the filter updates from (x, P) directly (H = [I 0])
        H = np.eye(self.dim_z, self.dim_x)
        self._fx = self._process_model()
        # validates Q/R (ValueError naming them) once, at construction
        self.ukf = UnscentedKalmanFilter(self._fx, None, self.points, self._Q0, self._R0,
                                         np.zeros(self.dim_x), self._P0(),
                                         noise_estimator=estimator, H=H)
        self.n_reinit = 0
        self._last_tail = np.zeros(self.dim_x - n)  # last finite [dq, extra state]

    # ------------------------------------------------------- subclass hooks
    def _extra_dim(self) -> int:
        """State entries after ``[q, dq]`` (0 here)."""
        return 0

    def _default_Q(self, Qx: np.ndarray) -> np.ndarray:
        """The process noise ``(L, L)`` from the ``[q, dq]`` block (default or tuned)."""
        return Qx

    def _process_model(self) -> Any:
        """``fx(X, tau)``: the nominal model over one control period on the whole batch."""
        n, B = self.n, self.points.num_sigmas()
        step = self.model.batch_stepper(B, self.control_dt)  # model.step, checked once
        tb = np.empty((B, n))  # per-point torques (reused buffer)

        def fx(X: np.ndarray, tau: np.ndarray) -> np.ndarray:
            if not X.flags.c_contiguous:  # the stepper reads rows of n contiguous entries
                X = np.ascontiguousarray(X, dtype=float)
            tb[:] = tau
            out = np.empty((B, 2 * n))  # a new array per call: the filter keeps it
            step(X[:, :n], X[:, n:], tb, out[:, :n], out[:, n:])
            return out

        return fx

    def _estimate(self) -> tuple[np.ndarray, ...]:
        """The published estimate ``(q_hat, dq_hat, *extras)`` from the filter state."""
        x, n = self.ukf.x, self.n
        return x[:n], x[n : 2 * n]

    # ----------------------------------------------------------------- filter
    def _P0(self) -> np.ndarray:
        n = self.n
        rq = np.diag(self._R0)[:n]
        rv = np.diag(self._R0)[n:] if self.measures_velocity else np.full(n, self._p0_vel**2)
        return np.diag(np.concatenate([rq, rv]))

    def _x0(self, z: np.ndarray, tail: np.ndarray) -> np.ndarray:
        """Initial mean from a measurement and ``tail`` (``[dq, extra state]`` fallback)."""
        n = self.n
        if self.measures_velocity:
            return np.concatenate([z[:n], z[n:], tail[n:]])
        return np.concatenate([z[:n], tail])

    def _reinit(self, z: np.ndarray, tail: np.ndarray) -> None:
        self.ukf.Q = self._Q0
        self.ukf.R = self._R0
        self.ukf.reset(self._x0(z, tail), self._P0())

    def _info(self, reinit: bool) -> dict[str, Any]:
        u = self.ukf
        return {"P_diag": u.P.diagonal().copy(), "R": u.R.copy(), "Q": u.Q.copy(),
                "nis": float(u.nis), "reinitialized": reinit}

    def _before_update(self, info: dict) -> None:
        """Hook for subclasses (the oracle sets R here)."""

    def _start(self, z: np.ndarray, info: dict) -> tuple[np.ndarray, ...]:
        z = np.nan_to_num(z)
        self._reinit(z, np.zeros(self.dim_x - self.n))
        self._before_update(info)
        info["ukf"] = self._info(False)
        self._last_tail = self.ukf.x[self.n:].copy()
        return self._estimate()

    def _advance(self, z: np.ndarray, tau: np.ndarray, info: dict) -> tuple[np.ndarray, ...]:
        reinit = False
        finite = math.isfinite(np.add.reduce(z) + np.add.reduce(tau))
        try:
            self.ukf.predict(tau if finite else np.zeros(self.n))
            self._before_update(info)
            if finite:
                self.ukf.update(z, check=False)  # a finite float (m,): checked above
        except FilterNumericalError:
            reinit = True
            self.n_reinit += 1
            self._reinit(np.nan_to_num(z), self._last_tail)
            self._before_update(info)
        # the filter's state is finite here (its steps raise otherwise), keep it for recovery
        self._last_tail = self.ukf.x[self.n:]
        info["ukf"] = self._info(reinit)
        return self._estimate()


class OracleUKFObservation(UKFObservation):
    """**Analysis only.** A fixed-Q UKF told the true current measurement-noise level.

    Before every update it sets ``R = diag(info["noise_std"]**2)`` (plus
    ``info["velocity_noise_std"]**2`` when velocities are measured), i.e. it reads the
    environment's hidden truth.  It is the reference an adaptive filter is measured against;
    no controller or policy result may use it.  Variances are floored at ``1e-12``.
    """

    def __init__(self, env: gym.Env, **kwargs: Any) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, **kwargs)
        kwargs.setdefault("covariances", "fixed")
        if kwargs["covariances"] != "fixed":
            raise ValueError("OracleUKFObservation uses covariances='fixed' (R comes from info)")
        super().__init__(env, **kwargs)

    def _before_update(self, info: dict) -> None:
        if "noise_std" not in info:
            raise ValueError("OracleUKFObservation needs info['noise_std'] from the env")
        var = [np.asarray(info["noise_std"], dtype=float) ** 2]
        if self.measures_velocity:
            var.append(np.asarray(info["velocity_noise_std"], dtype=float) ** 2)
        r = np.maximum(np.concatenate(var), 1e-12)
        if r.shape == (self.dim_z,) and math.isfinite(np.add.reduce(r)):
            # finite variances >= 1e-12 on a diagonal: symmetric positive definite by
            # construction, so the setter's per-step checks are skipped (its symmetrized copy
            # of a diagonal matrix is the same matrix)
            self.ukf.set_noise("R", np.diag(r), validate=False)
        else:  # the validating setter, for its clear error
            self.ukf.R = np.diag(r)
