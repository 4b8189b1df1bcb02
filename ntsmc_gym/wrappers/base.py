"""Common machinery of the state-estimation wrappers.

An estimator wrapper sits on ``ntsmc_gym/ArmTracking-v0`` (possibly already wrapped), reads
the measured part of each observation (``obs_layout["q"]`` and ``obs_layout["dq"]`` if
present) and the torque actually applied over the last control period
(``info[APPLIED_TORQUE_KEY]``, published by the env: action wrappers anywhere in the stack keep
the estimate in sync), and returns ``[q_hat, dq_hat, q_ref, dq_ref, ddq_ref]`` (float32,
``5 n``), followed by any further estimated quantities a subclass names in
:attr:`EstimatorObservation.extra_keys` (e.g. ``tau_dist_hat``, ``n`` each), with its own
``obs_layout`` and task spec.  It is a ``gymnasium.Wrapper`` rather than an
``ObservationWrapper`` because the estimate needs the applied torque from ``info``.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ntsmc_gym.spec import APPLIED_TORQUE_KEY, ArmTaskSpec, task_spec

__all__ = ["EstimatorObservation", "OUTPUT_KEYS"]

OUTPUT_KEYS = ("q", "dq", "q_ref", "dq_ref", "ddq_ref")


def _merge_runs(pairs: list[tuple[slice, slice]]) -> list[tuple[slice, slice]]:
    """Join consecutive ``(dst, src)`` slice pairs that continue each other in both arrays
    (the reference is one block in most layouts: one copy instead of three)."""
    out: list[tuple[slice, slice]] = []
    for dst, src in pairs:
        if out and out[-1][0].stop == dst.start and out[-1][1].stop == src.start:
            out[-1] = (slice(out[-1][0].start, dst.stop), slice(out[-1][1].start, src.stop))
        else:
            out.append((dst, src))
    return out


class EstimatorObservation(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Base class: layout bookkeeping, reset/step plumbing. Subclasses implement
    :meth:`_start` (first measurement) and :meth:`_advance` (one control period).

    It reads only the inner env's :class:`~ntsmc_gym.spec.ArmTaskSpec` and publishes its own
    (``task_spec``, with the estimator's layout). Subclasses call
    ``gym.utils.RecordConstructorArgs.__init__(self, **their_kwargs)`` first, so that
    ``env.spec`` can recreate the wrapper (gymnasium's ``check_env`` does).

    ``_start`` / ``_advance`` return the estimate as a tuple ``(q_hat, dq_hat, *extras)``,
    one ``(n,)`` array per key of ``OUTPUT_KEYS[:2] + extra_keys``.
    """

    #: estimated quantities appended after the reference (n entries each), in this order
    extra_keys: tuple[str, ...] = ()

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        inner = task_spec(env)
        self._in_layout = dict(inner.obs_layout)
        self.n = inner.n_joints
        self.measures_velocity = inner.measures_velocity
        self.control_dt = float(inner.control_dt)
        n = self.n
        keys = OUTPUT_KEYS + tuple(self.extra_keys)
        dim = len(keys) * n
        #: layout of the observations this wrapper returns (name -> slice)
        self.obs_layout = {k: slice(i * n, (i + 1) * n) for i, k in enumerate(keys)}
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(dim,), dtype=np.float32)
        self._out_dim = dim
        #: the contract of this wrapper's observations
        self.task_spec: ArmTaskSpec = inner.with_layout(self.obs_layout, dim)
        # (destination, source) slices: estimates first, then the reference from the input
        self._est_slices = [self.obs_layout[k] for k in ("q", "dq", *self.extra_keys)]
        self._ref_slices = _merge_runs([(self.obs_layout[k], self._in_layout[k])
                                        for k in ("q_ref", "dq_ref", "ddq_ref")])

    # --------------------------------------------------------------- helpers
    def _measurement(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs)
        q = obs[self._in_layout["q"]].astype(float)
        if self.measures_velocity:
            return np.concatenate([q, obs[self._in_layout["dq"]]])
        return q

    def _compose(self, obs: np.ndarray, estimate: tuple[np.ndarray, ...]) -> np.ndarray:
        """The output observation (float32): ``estimate`` parts, then the reference."""
        obs = np.asarray(obs)
        out = np.empty(self._out_dim, dtype=np.float32)
        for dst, part in zip(self._est_slices, estimate, strict=True):
            out[dst] = part
        for dst, src in self._ref_slices:
            out[dst] = obs[src]
        # a float32 sum may overflow on finite entries: then nan_to_num changes nothing
        if not math.isfinite(np.add.reduce(out)):
            np.nan_to_num(out, copy=False, nan=0.0, posinf=0.0, neginf=0.0)
        return out

    # ------------------------------------------------------------ subclass API
    def _start(self, z: np.ndarray, info: dict) -> tuple[np.ndarray, ...]:
        raise NotImplementedError

    def _advance(self, z: np.ndarray, tau: np.ndarray, info: dict) -> tuple[np.ndarray, ...]:
        raise NotImplementedError

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        return self._compose(obs, self._start(self._measurement(obs), info)), info

    def step(self, action: Any):
        obs, reward, terminated, truncated, info = self.env.step(action)
        try:
            tau = np.asarray(info[APPLIED_TORQUE_KEY], dtype=float)
        except KeyError:
            raise RuntimeError(f"the env's info lacks {APPLIED_TORQUE_KEY!r} (the applied "
                               "torque the task contract promises)") from None
        estimate = self._advance(self._measurement(obs), tau, info)
        return self._compose(obs, estimate), reward, terminated, truncated, info
