"""Common machinery of the state-estimation wrappers.

An estimator wrapper sits on ``ntsmc_gym/ArmTracking-v0`` (possibly already wrapped), reads
the measured part of each observation (``obs_layout["q"]`` and ``obs_layout["dq"]`` if
present) and the torque actually applied (``env.unwrapped.action_to_torque(action)``), and
returns ``[q_hat, dq_hat, q_ref, dq_ref, ddq_ref]`` (float32, ``5 n``) with its own
``obs_layout``.  It is a ``gymnasium.Wrapper`` rather than an ``ObservationWrapper`` because
the estimate needs the action.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

__all__ = ["EstimatorObservation", "OUTPUT_KEYS"]

OUTPUT_KEYS = ("q", "dq", "q_ref", "dq_ref", "ddq_ref")


def _slice_len(s: slice) -> int:
    return len(range(*s.indices(1 << 30)))


class EstimatorObservation(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Base class: layout bookkeeping, reset/step plumbing. Subclasses implement
    :meth:`_start` (first measurement) and :meth:`_advance` (one control period).

    Subclasses call ``gym.utils.RecordConstructorArgs.__init__(self, **their_kwargs)`` first,
    so that ``env.spec`` can recreate the wrapper (gymnasium's ``check_env`` does).
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        try:
            layout = env.get_wrapper_attr("obs_layout")
        except AttributeError:
            raise ValueError("env has no obs_layout: expected ntsmc_gym/ArmTracking-v0") from None
        for key in ("q", "q_ref", "dq_ref", "ddq_ref"):
            if key not in layout:
                raise ValueError(f"env obs_layout lacks {key!r}: got keys {sorted(layout)}")
        base = env.unwrapped
        for attr in ("action_to_torque", "nominal_model", "control_dt"):
            if not hasattr(base, attr):
                raise ValueError(f"env.unwrapped lacks {attr!r}: expected ArmTrackingEnv")
        self._in_layout = dict(layout)
        self.n = _slice_len(layout["q"])
        self.measures_velocity = "dq" in layout
        self.control_dt = float(base.control_dt)
        self._to_torque = base.action_to_torque
        n = self.n
        #: layout of the observations this wrapper returns (name -> slice)
        self.obs_layout = {k: slice(i * n, (i + 1) * n) for i, k in enumerate(OUTPUT_KEYS)}
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(5 * n,), dtype=np.float32)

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
        tau = np.asarray(self._to_torque(np.asarray(action, dtype=float)), dtype=float)
        obs, reward, terminated, truncated, info = self.env.step(action)
        q_hat, dq_hat = self._advance(self._measurement(obs), tau, info)
        return self._compose(obs, q_hat, dq_hat), reward, terminated, truncated, info
