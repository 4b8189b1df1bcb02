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
* ``R``: Sage-Husa as in the ``"adaptive"`` observer, with its divergence guard (``guard``;
  ``covariances="fixed"`` keeps ``R``). A torque that moves faster than the random walk of
  ``d`` follows is the same unmodelled acceleration for this filter; the guard's ``Q``
  inflation scales all three states ``[q_j, dq_j, d_j]`` of the joint.

At every reset ``d`` starts from 0; a re-initialization after a numerical failure keeps the
last finite estimate of ``d`` (and of ``dq``), so it need not relearn a bias it knew.

Observation ``[q_hat, dq_hat, q_ref, dq_ref, ddq_ref, tau_dist_hat]`` (``6n``, float32), key
``tau_dist_hat`` in N·m; ``info["ukf"]`` adds ``P_d`` (the variances of ``d``, (N·m)²).
Controllers may cancel the estimate (``disturbance_feedforward``, :mod:`ntsmc_gym.policies`).

The estimation is :class:`~ntsmc_gym.wrappers.ukf_core.AugmentedUKFCore` (batched); the class
here is its one-episode shell (``make_vector_observer(venv, "augmented")`` the vector one).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from .ukf_core import AugmentedUKFCore
from .ukf_observation import UKFObservation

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
            ``torque_noise_fraction``, ``position_std``, ``velocity_std``, ``guard``).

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
        self._init_core(env, AugmentedUKFCore, covariances=covariances, Q=Q, R=R,
                        disturbance_std=disturbance_std, state_noise_scale=state_noise_scale,
                        initial_disturbance_std=initial_disturbance_std, **kwargs)
        core = self.core
        self.disturbance_std = core.disturbance_std
        self.state_noise_scale = core.state_noise_scale
        self.initial_disturbance_std = core.initial_disturbance_std
        #: random-walk std of d per control step (N·m), (n,)
        self.sigma_d = core.sigma_d

    def _P0(self) -> np.ndarray:
        """Initial covariance of ``[q, dq, d]``, (3n, 3n)."""
        return self.core.P0()
