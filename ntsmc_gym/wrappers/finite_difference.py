"""Finite-difference velocity estimate with a first-order low-pass (the simplest baseline).

The estimation is :class:`~ntsmc_gym.wrappers.cores.FiniteDifferenceCore` (batched); this
module is its one-episode shell (``make_vector_observer(venv, "fd")`` is the vector one).
"""

from __future__ import annotations

import gymnasium as gym

from ntsmc_gym.spec import task_spec

from .base import EstimatorObservation
from .cores import FiniteDifferenceCore

__all__ = ["FiniteDifferenceObservation"]


class FiniteDifferenceObservation(EstimatorObservation):
    """``q_hat = z_q`` (raw measurement), ``dq_hat`` = low-passed finite difference.

    ``v_k = (z_k - z_{k-1}) / dt``, ``dq_hat_k = dq_hat_{k-1} + beta (v_k - dq_hat_{k-1})``
    with ``beta = 1 - exp(-2 pi cutoff_hz dt)`` (exact discretization of a first-order
    low-pass); ``dq_hat_0 = 0``.  When the env measures velocities, the measured velocity
    is low-passed instead of differencing.  Default ``cutoff_hz = 10``: the references
    move at <= 0.4 Hz, and at 500 Hz with 1-3 mrad noise the raw difference has a noise
    of ~0.5-1.5 rad/s that the filter cuts by ~4x.

    Args:
        env: an ``ntsmc_gym/ArmTracking-v0`` environment (possibly wrapped).
        cutoff_hz: low-pass corner frequency, Hz, ``0 < cutoff_hz``.

    >>> import gymnasium as gym, ntsmc_gym
    >>> env = FiniteDifferenceObservation(gym.make("ntsmc_gym/ArmTracking-v0"), cutoff_hz=10.0)
    >>> obs, _ = env.reset(seed=0)
    >>> obs.shape, float(abs(obs[6:12]).max())   # [q, dq, q_ref, dq_ref, ddq_ref]; dq starts at 0
    ((30,), 0.0)
    >>> FiniteDifferenceObservation(env, cutoff_hz=-1)
    Traceback (most recent call last):
    ...
    ValueError: cutoff_hz must be a positive finite number, got -1
    >>> env.close()
    """

    def __init__(self, env: gym.Env, cutoff_hz: float = 10.0) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, cutoff_hz=cutoff_hz)
        core = FiniteDifferenceCore(task_spec(env), 1, cutoff_hz=cutoff_hz)
        super().__init__(env, core)
        self.cutoff_hz = core.cutoff_hz
        #: low-pass gain per control step, ``1 - exp(-2 pi cutoff_hz dt)``
        self.beta = core.beta
