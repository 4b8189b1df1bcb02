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

Divergence guard (``guard``, on by default; :mod:`ntsmc_gym.filters.guard`): with Q fixed,
an unmodelled acceleration ``a`` whose mean square reaches the process noise's,
``<a^2> >= sigma_a^2``, leaves the Sage-Husa R without a fixed point (it grows without bound
and the estimate drifts with it: 0.35-0.7 rad on ``full`` with every disturbance x3). The
guard watches the lag-1 autocovariance of each channel's normalized innovation (it estimates
``<a^2> / sigma_a^2``), and when it is past 1 and R has grown 4x meanwhile, or R leaves
``1000 x`` its initial value, it rolls that channel's R back and scales the joint's Q up
(``info["ukf"]["guard_trips"]``). On the default scenarios it trips on 4 of 20 seeds of
``full`` and ``reaching`` (those where R ran away), never on the others
(docs/estimation.md). ``"adaptive-qr"`` (``adapt="QR"``) estimates Q and R together
(:class:`~ntsmc_gym.filters.SageHusaQRBank`).

Recovery: if a filter step fails numerically (an indefinite covariance, a non-finite
propagation, e.g. a diverging plant), the filter is re-initialized from the current
measurement (velocity from the last finite estimate), ``info["ukf"]["reinitialized"]`` is
``True`` and :attr:`UKFObservation.n_reinit` counts it.

The estimation is :class:`~ntsmc_gym.wrappers.ukf_core.UKFCore` /
:class:`~ntsmc_gym.wrappers.ukf_core.OracleUKFCore` on a
:class:`~ntsmc_gym.filters.UKFBank` (batched); the classes here are its one-episode shells
(batch 1); ``make_vector_observer`` builds the vector ones. ``noise_estimator=`` (a custom
single-filter :class:`~ntsmc_gym.filters.NoiseEstimator`) is the one option only the
one-episode shells take: it is handed :attr:`UKFObservation.ukf`, the filter as one
:class:`~ntsmc_gym.filters.UnscentedKalmanFilter`-like view.
"""

from __future__ import annotations

import os
from typing import Any

import gymnasium as gym
import numpy as np

from ntsmc_gym.filters import DivergenceGuard
from ntsmc_gym.spec import task_spec

from .base import EstimatorObservation
from .covariances import arm_covariances, chi2_quantile, default_covariances
from .ukf_core import OracleUKFCore, UKFCore

__all__ = [
    "OracleUKFObservation",
    "UKFObservation",
    "arm_covariances",
    "chi2_quantile",
    "default_covariances",
]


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
        noise_estimator: custom single-filter estimator (adaptive mode), replaces the default
            Sage-Husa; it adapts :attr:`ukf` (one-episode wrapper only).
        torque_noise_fraction, position_std, velocity_std: knobs of :func:`default_covariances`.
        adapt: ``"R"`` (Sage-Husa R, Q fixed; default) or ``"QR"`` (Sage and Husa's Q and R
            with noise means, the ``"adaptive-qr"`` observer), adaptive mode only.
        noise_means: with ``adapt="QR"``: ``"q"`` (default), ``"none"``, ``"r"`` or ``"qr"``
            (:class:`~ntsmc_gym.filters.SageHusaQRBank`).
        q_form: with ``adapt="QR"``: ``"scaled"`` (default: the default ``Q``'s shape per
            joint, its level estimated within 0.1-100x) or ``"full"`` (the full matrix).
        guard: the divergence guard of the adaptive estimate
            (:class:`~ntsmc_gym.filters.DivergenceGuard`; ``True``: its defaults; ``False``,
            the default of ``adaptive`` and ``augmented``: off, the estimator as it was
            before the guard; the ``adaptive-qr`` observer turns it on).

    Observation: ``[q_hat, dq_hat, q_ref, dq_ref, ddq_ref]``, float32, layout in
    :attr:`obs_layout`.  ``info["ukf"]``: ``P_diag`` ``(2n,)``, ``R``, ``Q`` (copies),
    ``nis`` (normalized innovation squared; NaN at reset, before the first update),
    ``reinitialized`` (bool); with the guard ``guard_tripped`` (bool, this step),
    ``guard_trips`` (int, since the reset), ``guard_q_scale`` ``(n,)``. The filter is
    re-initialized at every reset: ``x0 = [z_q, 0]`` (or ``[z_q, z_dq]`` with measured
    velocities), ``P0`` from :attr:`_P0`, Q/R back to their initial values. :attr:`ukf` is
    the filter (:class:`~ntsmc_gym.wrappers.filter_view.FilterRowView`: ``x``, ``P``, ``Q``,
    ``R``, ``nis``, ``y``, ``S``, ...), :attr:`core` the batched core it runs with batch 1.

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
        adapt: str = "R",
        noise_means: str | None = None,
        q_form: str | None = None,
        guard: DivergenceGuard | bool = False,
    ) -> None:
        gym.utils.RecordConstructorArgs.__init__(
            self, covariances=covariances, Q=Q, R=R, P0_velocity_std=P0_velocity_std,
            alpha=alpha, beta=beta, kappa=kappa, b=b, noise_estimator=noise_estimator,
            torque_noise_fraction=torque_noise_fraction, position_std=position_std,
            velocity_std=velocity_std, adapt=adapt, noise_means=noise_means, q_form=q_form,
            guard=guard)
        self._init_core(env, UKFCore, covariances=covariances, Q=Q, R=R,
                        P0_velocity_std=P0_velocity_std, alpha=alpha, beta=beta, kappa=kappa,
                        b=b, noise_estimator=noise_estimator,
                        torque_noise_fraction=torque_noise_fraction,
                        position_std=position_std, velocity_std=velocity_std, adapt=adapt,
                        noise_means=noise_means, q_form=q_form, guard=guard)

    def _init_core(self, env: gym.Env, core_cls: type[UKFCore], **kwargs: Any) -> None:
        """Build the batch-1 core and expose the filter's attributes on the wrapper."""
        core = core_cls(task_spec(env), 1, **kwargs)
        EstimatorObservation.__init__(self, env, core)
        self.mode, self.tuned = core.mode, core.tuned
        self.dim_x, self.dim_z = core.dim_x, core.dim_z
        self.model, self.points = core.model, core.points
        self._Q0, self._R0 = core.Q0, core.R0
        #: the filter (row 0 of the core's bank, seen as one UKF)
        self.ukf = core.view

    @property
    def n_reinit(self) -> int:
        """Re-initializations after a numerical failure (over the wrapper's life)."""
        return int(self.core.n_reinit[0])

    def _P0(self) -> np.ndarray:
        """Initial covariance of the ``[q, dq]`` block, (2n, 2n)."""
        return UKFCore.P0(self.core)

    def _fx(self, X: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """The process model on the sigma points ``X`` (2L+1, L) under ``tau`` (n,)."""
        return self.core.fx(X, np.reshape(np.asarray(tau, dtype=float), (1, -1)))


class OracleUKFObservation(UKFObservation):
    """**Analysis only.** A fixed-Q UKF told the true current measurement-noise level.

    Before every update it sets ``R = diag(info["noise_std"]**2)`` (plus
    ``info["velocity_noise_std"]**2`` when velocities are measured), i.e. it reads the
    environment's hidden truth.  It is the reference an adaptive filter is measured against;
    no controller or policy result may use it.  Variances are floored at ``1e-12``.
    """

    def __init__(self, env: gym.Env, **kwargs: Any) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, **kwargs)
        self._init_core(env, OracleUKFCore, **kwargs)
