"""Disturbance-augmented UKF: the joint state plus the unmodelled joint torque it must explain.

State ``x = [q, dq, d]`` (``L = 3n``; rad, rad/s, N·m), ``d`` the lumped joint-torque
disturbance the nominal model misses (external torques, payload, mass and friction errors, all
seen at the joints). Process model over one control period ``dt``, on the whole sigma-point
batch (per-point torques ``tau + d_i``)::

    M0(q) q̈ = tau + d - h0(q, q̇)       (nominal_model().step, the plant's integrator)
    d_next   = d + w_d,                  w_d ~ N(0, diag(sigma_d^2)),  a random walk

measurement ``z = q`` (or ``[q, dq]``), additive noise. ``tau`` is the torque actually applied
(``info["tau"]``). Defaults (a prototype's tuning on ``full``, docs/estimation.md):

* ``sigma_d = disturbance_std * tau_max`` per control step, ``disturbance_std = 1e-3``: the
  bias may move by 0.1 % of the limit in 2 ms (a 2 % step is followed within ~0.1 s).
* ``Q`` on ``[q, dq]``: ``state_noise_scale = 0.1`` times the adaptive UKF's default (the
  white-acceleration block of :func:`~ntsmc_gym.wrappers.arm_covariances`): the slowly varying
  part of the model error now lives in ``d``, the rest is small.
* ``P0``: as the UKF's for ``[q, dq]``; ``d`` starts at 0 with std
  ``initial_disturbance_std * tau_max`` (default 0.05: the ``full`` scenario's lumped error is
  5-10 % of the limits).
* ``R``: Sage-Husa as in the ``"adaptive"`` observer (``covariances="fixed"`` keeps it).

At every reset ``d`` starts from 0; a re-initialization after a numerical failure keeps the
last finite estimate of ``d`` (and of ``dq``), so it need not relearn a bias it knew.

Observation ``[q_hat, dq_hat, q_ref, dq_ref, ddq_ref, tau_dist_hat]`` (``6n``, float32), key
``tau_dist_hat`` in N·m; ``info["ukf"]`` adds ``P_d`` (the variances of ``d``, (N·m)²).
Controllers may cancel the estimate (``disturbance_feedforward``, :mod:`ntsmc_gym.policies`).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from ntsmc_gym.spec import task_spec

from .ukf_observation import UKFObservation, _positive

__all__ = ["AugmentedUKFObservation"]


class AugmentedUKFObservation(UKFObservation):
    """UKF on ``[q, dq, d]`` with the joint-torque disturbance ``d`` a random walk.

    Args:
        env: an ``ntsmc_gym/ArmTracking-v0`` environment (possibly wrapped).
        covariances: ``"adaptive"`` (R by Sage-Husa, default) or ``"fixed"``.
        Q: override the whole process noise, ``(3n,)`` diagonal or ``(3n, 3n)``.
        R: override the initial measurement noise, ``(m,)`` or ``(m, m)``.
        disturbance_std: random-walk std of ``d`` per control step, fraction of τ_max (> 0).
        state_noise_scale: factor on the default ``[q, dq]`` process noise (> 0).
        initial_disturbance_std: initial std of ``d``, fraction of τ_max (> 0).
        **kwargs: the other options of :class:`~ntsmc_gym.wrappers.UKFObservation`
            (``P0_velocity_std``, ``alpha``, ``beta``, ``kappa``, ``b``, ``noise_estimator``,
            ``torque_noise_fraction``, ``position_std``, ``velocity_std``).

    >>> import gymnasium as gym, ntsmc_gym
    >>> env = AugmentedUKFObservation(gym.make("ntsmc_gym/ArmTracking-v0"))
    >>> obs, info = env.reset(seed=0)
    >>> obs.shape, env.obs_layout["tau_dist_hat"], info["ukf"]["P_d"].shape
    ((36,), slice(30, 36, None), (6,))
    >>> AugmentedUKFObservation(env, disturbance_std=0.0)
    Traceback (most recent call last):
    ...
    ValueError: disturbance_std must be a positive finite number, got 0.0
    >>> env.close()
    """

    extra_keys = ("tau_dist_hat",)

    def __init__(
        self,
        env: gym.Env,
        covariances: str = "adaptive",
        Q: Any = None,
        R: Any = None,
        *,
        disturbance_std: float = 1e-3,
        state_noise_scale: float = 0.1,
        initial_disturbance_std: float = 0.05,
        **kwargs: Any,
    ) -> None:
        gym.utils.RecordConstructorArgs.__init__(
            self, covariances=covariances, Q=Q, R=R, disturbance_std=disturbance_std,
            state_noise_scale=state_noise_scale,
            initial_disturbance_std=initial_disturbance_std, **kwargs)
        if not (isinstance(covariances, str) and covariances in ("adaptive", "fixed")):
            raise ValueError(f"covariances must be 'adaptive' or 'fixed' for the augmented "
                             f"filter (pass Q for a tuned (3n, 3n) process noise), got "
                             f"{covariances!r}")
        self.disturbance_std = _positive("disturbance_std", disturbance_std)
        self.state_noise_scale = _positive("state_noise_scale", state_noise_scale)
        self.initial_disturbance_std = _positive("initial_disturbance_std",
                                                 initial_disturbance_std)
        tau_max = np.asarray(task_spec(env).torque_limits, dtype=float)
        #: random-walk std of d per control step (N·m), (n,)
        self.sigma_d = self.disturbance_std * tau_max
        self._sigma_d0 = self.initial_disturbance_std * tau_max
        super().__init__(env, covariances, Q, R, **kwargs)

    # ------------------------------------------------------- UKFObservation hooks
    def _extra_dim(self) -> int:
        return self.n

    def _default_Q(self, Qx: np.ndarray) -> np.ndarray:
        n2 = 2 * self.n
        Q = np.zeros((n2 + self.n, n2 + self.n))
        Q[:n2, :n2] = self.state_noise_scale * Qx
        Q[n2:, n2:] = np.diag(self.sigma_d**2)
        return Q

    def _P0(self) -> np.ndarray:
        n2 = 2 * self.n
        P0 = np.zeros((n2 + self.n, n2 + self.n))
        P0[:n2, :n2] = super()._P0()
        P0[n2:, n2:] = np.diag(self._sigma_d0**2)
        return P0

    def _process_model(self) -> Any:
        n, B = self.n, self.points.num_sigmas()
        n2 = 2 * n
        step = self.model.batch_stepper(B, self.control_dt)  # model.step, checked once
        tb = np.empty((B, n))  # per-point torques tau + d_i (reused)

        def fx(X: np.ndarray, tau: np.ndarray) -> np.ndarray:
            if not X.flags.c_contiguous:  # the stepper reads rows of n contiguous entries
                X = np.ascontiguousarray(X, dtype=float)
            d = X[:, n2:]
            np.add(d, tau, out=tb)
            out = np.empty((B, n2 + n))  # a new array per call: the filter keeps it
            step(X[:, :n], X[:, n:n2], tb, out[:, :n], out[:, n:n2])
            out[:, n2:] = d
            return out

        return fx

    def _estimate(self) -> tuple[np.ndarray, ...]:
        x, n = self.ukf.x, self.n
        return x[:n], x[n : 2 * n], x[2 * n :]

    def _info(self, reinit: bool) -> dict[str, Any]:
        info = super()._info(reinit)
        info["P_d"] = info["P_diag"][2 * self.n :].copy()
        return info
