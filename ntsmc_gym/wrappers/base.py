"""Common machinery of the state-estimation wrappers: the layout codec and the one-episode shell.

An estimator wrapper sits on ``ntsmc_gym/ArmTracking-v0`` (possibly already wrapped), reads
the measured part of each observation (``obs_layout["q"]`` and ``obs_layout["dq"]`` if
present) and the torque actually applied over the last control period
(``info[APPLIED_TORQUE_KEY]``, published by the env: action wrappers anywhere in the stack keep
the estimate in sync), and returns ``[q_hat, dq_hat, q_ref, dq_ref, ddq_ref]`` (float32,
``5 n``), followed by any further estimated quantities the observer names in its
``extra_keys`` (e.g. ``tau_dist_hat``, ``n`` each), with its own ``obs_layout`` and task spec.

The estimation itself lives in a batched core (:mod:`.cores`, :mod:`.ukf_core`) working on
``B`` rows; :class:`EstimatorObservation` runs it with ``B = 1`` for one ``gymnasium.Env``
(a ``gymnasium.Wrapper`` rather than an ``ObservationWrapper`` because the estimate needs
the applied torque from ``info``), :class:`~ntsmc_gym.wrappers.VectorEstimatorObservation`
with ``B = num_envs`` for a vector env. Both go through :class:`EstimatorLayout`.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ntsmc_gym.spec import APPLIED_TORQUE_KEY, ArmTaskSpec, task_spec

from .cores import ObserverCore

__all__ = ["OUTPUT_KEYS", "EstimatorLayout", "EstimatorObservation"]

OUTPUT_KEYS = ("q", "dq", "q_ref", "dq_ref", "ddq_ref")
_ONE = np.ones(1, dtype=bool)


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


class EstimatorLayout:
    """Maps the inner observations (B, d_in) to measurements and composes the estimator's
    observations (B, dim) float32, for ``inner`` (the inner task spec) and the estimator's
    ``extra_keys``.

    Attributes: ``obs_layout`` (name -> slice of the output), ``dim``, ``task_spec`` (the
    inner one with the output layout), ``n``, ``measures_velocity``.
    """

    def __init__(self, inner: ArmTaskSpec, extra_keys: tuple[str, ...] = ()) -> None:
        self.in_layout = dict(inner.obs_layout)
        self.n = n = inner.n_joints
        self.measures_velocity = inner.measures_velocity
        keys = OUTPUT_KEYS + tuple(extra_keys)
        self.dim = len(keys) * n
        self.obs_layout = {k: slice(i * n, (i + 1) * n) for i, k in enumerate(keys)}
        self.task_spec: ArmTaskSpec = inner.with_layout(self.obs_layout, self.dim)
        # (destination, source) slices: estimates first, then the reference from the input
        self._est_slices = [self.obs_layout[k] for k in ("q", "dq", *extra_keys)]
        self._ref_slices = _merge_runs([(self.obs_layout[k], self.in_layout[k])
                                        for k in ("q_ref", "dq_ref", "ddq_ref")])

    def measurement(self, obs: np.ndarray) -> np.ndarray:
        """``z`` (B, m) float64: ``q`` (and ``dq`` when measured) of each row of ``obs``."""
        obs = np.asarray(obs)
        q = obs[:, self.in_layout["q"]]
        if not self.measures_velocity:
            return q.astype(float)
        n = self.n
        z = np.empty((obs.shape[0], 2 * n))
        z[:, :n] = q
        z[:, n:] = obs[:, self.in_layout["dq"]]
        return z

    def compose(self, obs: np.ndarray, estimate: tuple[np.ndarray, ...]) -> np.ndarray:
        """The output observations (B, dim) float32: ``estimate`` parts, then the reference;
        non-finite entries become 0."""
        obs = np.asarray(obs)
        out = np.empty((obs.shape[0], self.dim), dtype=np.float32)
        for dst, part in zip(self._est_slices, estimate, strict=True):
            out[:, dst] = part
        for dst, src in self._ref_slices:
            out[:, dst] = obs[:, src]
        # the float32 square sum may overflow on finite entries: then nan_to_num changes nothing
        flat = out.reshape(-1)
        if not math.isfinite(np.dot(flat, flat)):
            np.nan_to_num(out, copy=False, nan=0.0, posinf=0.0, neginf=0.0)
        return out


def single_record(rec: dict[str, np.ndarray]) -> dict[str, Any]:
    """Row 0 of a core's record: arrays without the batch axis, (B,) entries as Python
    scalars (``nis`` a float, ``reinitialized`` a bool)."""
    return {k: (v[0].item() if v.ndim == 1 else v[0]) for k, v in rec.items()}


class EstimatorObservation(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Base class of the one-episode estimator wrappers: runs ``core`` (built for
    ``task_spec(env)`` with batch 1) on each reset and step.

    It reads only the inner env's :class:`~ntsmc_gym.spec.ArmTaskSpec` and publishes its own
    (``task_spec``, with the estimator's layout). Subclasses build their core, call
    ``gym.utils.RecordConstructorArgs.__init__(self, **their_kwargs)`` first (so that
    ``env.spec`` can recreate the wrapper, as gymnasium's ``check_env`` does), then
    ``super().__init__(env, core)``. A core with a record puts it in ``info["ukf"]``.
    """

    def __init__(self, env: gym.Env, core: ObserverCore) -> None:
        super().__init__(env)
        if core.batch != 1:
            raise ValueError(f"a one-episode wrapper needs a core of batch 1, got {core.batch}")
        inner = task_spec(env)
        self.core = core
        self.n = inner.n_joints
        self.measures_velocity = inner.measures_velocity
        self.control_dt = float(inner.control_dt)
        self.layout = EstimatorLayout(inner, core.extra_keys)
        #: estimated quantities appended after the reference (n entries each), in this order
        self.extra_keys = core.extra_keys
        #: layout of the observations this wrapper returns (name -> slice)
        self.obs_layout = self.layout.obs_layout
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(self.layout.dim,),
                                            dtype=np.float32)
        #: the contract of this wrapper's observations
        self.task_spec: ArmTaskSpec = self.layout.task_spec

    # --------------------------------------------------------------- helpers
    def _row_info(self, info: dict) -> dict[str, np.ndarray]:
        """The per-row info entries the core reads, stacked to (1, ...)."""
        return {k: np.asarray(info[k])[None] for k in self.core.info_keys if k in info}

    def _publish(self, info: dict) -> None:
        rec = self.core.record()
        if rec is not None:
            info["ukf"] = single_record(rec)

    def _estimate(self) -> tuple[np.ndarray, ...]:
        """The current estimate ``(q_hat, dq_hat, *extras)``, (n,) each."""
        return tuple(part[0] for part in self.core.estimate())

    def _start(self, z: np.ndarray, info: dict) -> tuple[np.ndarray, ...]:
        """Start from the measurement ``z`` (m,); returns the estimate."""
        self.core.start(_ONE, np.asarray(z, dtype=float)[None], self._row_info(info))
        self._publish(info)
        return self._estimate()

    def _advance(self, z: np.ndarray, tau: np.ndarray, info: dict) -> tuple[np.ndarray, ...]:
        """One control period under ``tau`` (n,), then ``z`` (m,); returns the estimate."""
        self.core.advance(_ONE, np.asarray(z, dtype=float)[None],
                          np.asarray(tau, dtype=float).reshape(1, -1), self._row_info(info))
        self._publish(info)
        return self._estimate()

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        rows = np.asarray(obs)[None]
        self.core.start(_ONE, self.layout.measurement(rows), self._row_info(info))
        self._publish(info)
        return self.layout.compose(rows, self.core.estimate())[0], info

    def step(self, action: Any):
        obs, reward, terminated, truncated, info = self.env.step(action)
        try:
            tau = np.asarray(info[APPLIED_TORQUE_KEY], dtype=float)
        except KeyError:
            raise RuntimeError(f"the env's info lacks {APPLIED_TORQUE_KEY!r} (the applied "
                               "torque the task contract promises)") from None
        rows = np.asarray(obs)[None]
        self.core.advance(_ONE, self.layout.measurement(rows), tau.reshape(1, -1),
                          self._row_info(info))
        self._publish(info)
        return self.layout.compose(rows, self.core.estimate())[0], reward, terminated, \
            truncated, info
