"""Common machinery of the state-estimation wrappers.

An estimator wrapper sits on ``ntsmc_gym/ArmTracking-v0`` (possibly already wrapped), reads
the measured part of each observation (``obs_layout["q"]`` and ``obs_layout["dq"]`` if
present) and the torque actually applied over the last control period
(``info[APPLIED_TORQUE_KEY]``, published by the env: action wrappers anywhere in the stack keep
the estimate in sync), and returns ``[q_hat, dq_hat, q_ref, dq_ref, ddq_ref]`` (float32,
``5 n``) with its own ``obs_layout`` and task spec.  It is a ``gymnasium.Wrapper`` rather
than an ``ObservationWrapper`` because the estimate needs the applied torque from ``info``.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ntsmc_gym.spec import APPLIED_TORQUE_KEY, ArmTaskSpec, task_spec

__all__ = ["EstimatorObservation", "OUTPUT_KEYS"]

OUTPUT_KEYS = ("q", "dq", "q_ref", "dq_ref", "ddq_ref")


class EstimatorObservation(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Base class: layout bookkeeping, reset/step plumbing. Subclasses implement
    :meth:`_start` (first measurement) and :meth:`_advance` (one control period).

    It reads only the inner env's :class:`~ntsmc_gym.spec.ArmTaskSpec` and publishes its own
    (``task_spec``, with the estimator's layout). Subclasses call
    ``gym.utils.RecordConstructorArgs.__init__(self, **their_kwargs)`` first, so that
    ``env.spec`` can recreate the wrapper (gymnasium's ``check_env`` does).
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        inner = task_spec(env)
        self._in_layout = dict(inner.obs_layout)
        self.n = inner.n_joints
        self.measures_velocity = inner.measures_velocity
        self.control_dt = float(inner.control_dt)
        n = self.n
        #: layout of the observations this wrapper returns (name -> slice)
        self.obs_layout = {k: slice(i * n, (i + 1) * n) for i, k in enumerate(OUTPUT_KEYS)}
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(5 * n,), dtype=np.float32)
        #: the contract of this wrapper's observations
        self.task_spec: ArmTaskSpec = inner.with_layout(self.obs_layout, 5 * n)

    # --------------------------------------------------------------- helpers
    def _measurement(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, dtype=float)
        parts = [obs[self._in_layout["q"]]]
        if self.measures_velocity:
            parts.append(obs[self._in_layout["dq"]])
        return np.concatenate(parts)

    def _compose(self, obs: np.ndarray, q_hat: np.ndarray, dq_hat: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs)
        lay = self._in_layout
        out = np.concatenate([q_hat, dq_hat, obs[lay["q_ref"]], obs[lay["dq_ref"]],
                              obs[lay["ddq_ref"]]]).astype(np.float32)
        return np.nan_to_num(out, nan=0.0, posinf=0.0, neginf=0.0)

    # ------------------------------------------------------------ subclass API
    def _start(self, z: np.ndarray, info: dict) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError

    def _advance(self, z: np.ndarray, tau: np.ndarray, info: dict
                 ) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        q_hat, dq_hat = self._start(self._measurement(obs), info)
        return self._compose(obs, q_hat, dq_hat), info

    def step(self, action: Any):
        obs, reward, terminated, truncated, info = self.env.step(action)
        try:
            tau = np.asarray(info[APPLIED_TORQUE_KEY], dtype=float)
        except KeyError:
            raise RuntimeError(f"the env's info lacks {APPLIED_TORQUE_KEY!r} (the applied "
                               "torque the task contract promises)") from None
        q_hat, dq_hat = self._advance(self._measurement(obs), tau, info)
        return self._compose(obs, q_hat, dq_hat), reward, terminated, truncated, info
