"""The vector shell of the state observers: one batched core for ``B`` episodes in lockstep.

:class:`VectorEstimatorObservation` wraps a Gymnasium vector env of
``ntsmc_gym/ArmTracking-v0`` episodes (``num_envs = B``) and runs one observer core
(:mod:`.cores`, :mod:`.ukf_core`) on all rows per step: its Python cost is paid once per
batch step, and the UKF cores propagate all ``B (2L+1)`` sigma points in one model call.
Build it with :func:`~ntsmc_gym.wrappers.make_vector_observer`.

The vector env's contract (``ArmTrackingVectorEnv``): ``reset(seed, options)`` ->
``(obs (B, d), info)``, ``step(actions (B, n))`` -> ``(obs, rewards, terminated, truncated,
info)``; ``info[key]`` stacked over the rows with ``info["_" + key]`` the rows that have it,
among them ``"tau"`` (B, n), the torque applied over the last control period, and two (B,)
bool entries in every info:

* ``"episode_start"``: rows whose observation is the first of a new episode (a reset of
  those rows, or an autoreset inside ``step``): the observer (re)starts them from the
  measurement, as the one-episode wrapper does at ``reset``;
* ``"stepped"``: rows physically advanced by this ``step`` (never in ``reset``): the
  observer advances those that do not start with ``info["tau"]``.

Other rows are idle (a finished episode not yet reset): their estimator state is untouched
and they show their last estimate. ``info["ukf"]`` (UKF observers) is a dict of (B, ...)
arrays, ``info["_ukf"]`` the rows started or advanced by the call.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.vector import VectorEnv, VectorWrapper
from gymnasium.vector.utils import batch_space

from ntsmc_gym.spec import APPLIED_TORQUE_KEY, ArmTaskSpec, task_spec

from .base import EstimatorLayout
from .cores import ObserverCore

__all__ = ["CoreFactory", "VectorEstimatorObservation"]

#: ``factory(spec, batch)`` -> an observer core for ``batch`` rows of the task ``spec``
CoreFactory = Callable[[ArmTaskSpec, int], ObserverCore]


class VectorEstimatorObservation(VectorWrapper):
    """Replace each row's measured part of the observation by the core's estimate.

    Args:
        env: a Gymnasium vector env following the contract in the module doc.
        core_factory: ``factory(spec, batch)`` building the observer core for
            ``batch = env.num_envs`` rows of the inner task ``spec``.
        name: the observer's name (shown in ``repr``).

    Attributes: ``core``, ``task_spec`` (the inner spec with the estimator's layout),
    ``obs_layout``, ``single_observation_space`` ``(dim,)`` and ``observation_space``
    ``(B, dim)`` float32.
    """

    def __init__(self, env: VectorEnv, core_factory: CoreFactory, name: str = "") -> None:
        super().__init__(env)
        inner = task_spec(env)  # raises ValueError for anything but an arm vector env
        self.name = str(name)
        self.core = core_factory(inner, int(env.num_envs))
        if self.core.batch != env.num_envs:
            raise ValueError(f"core_factory built a core of batch {self.core.batch} for "
                             f"{env.num_envs} envs")
        self.layout = EstimatorLayout(inner, self.core.extra_keys)
        #: the contract of this wrapper's observations (one row)
        self.task_spec: ArmTaskSpec = self.layout.task_spec
        #: layout of one row of the observations this wrapper returns (name -> slice)
        self.obs_layout = self.layout.obs_layout
        self.single_observation_space = spaces.Box(-np.inf, np.inf, shape=(self.layout.dim,),
                                                   dtype=np.float32)
        self.observation_space = batch_space(self.single_observation_space, env.num_envs)

    # --------------------------------------------------------------- helpers
    def _flag(self, info: dict, key: str) -> np.ndarray:
        value = info.get(key)
        if value is None:
            raise RuntimeError(f"the vector env's info lacks {key!r} (the (B,) bool rows the "
                               "observer contract needs)")
        flag = np.asarray(value)
        if flag.shape != (self.num_envs,) or flag.dtype != np.bool_:
            raise RuntimeError(f"info[{key!r}] must be a ({self.num_envs},) bool array, got "
                               f"{flag.dtype} {flag.shape}")
        return flag

    def _torque(self, info: dict, rows: np.ndarray) -> np.ndarray:
        tau = info.get(APPLIED_TORQUE_KEY)
        has = info.get("_" + APPLIED_TORQUE_KEY)
        if tau is None or (has is not None and np.count_nonzero(np.asarray(has)[rows])
                           < np.count_nonzero(rows)):
            raise RuntimeError(f"the vector env's info lacks {APPLIED_TORQUE_KEY!r} for the "
                               "stepped rows (the applied torque the task contract promises)")
        return np.asarray(tau, dtype=float)

    def _observe(self, obs: np.ndarray, info: dict, start: np.ndarray,
                 advance: np.ndarray) -> np.ndarray:
        """Run the core on the rows to start / advance; returns the observations (B, dim)."""
        z = self.layout.measurement(obs)
        core = self.core
        if np.count_nonzero(advance):
            core.advance(advance, z, self._torque(info, advance), info)
        if np.count_nonzero(start):
            core.start(start, z, info)
        rec = core.record()
        if rec is not None:
            info["ukf"] = rec
            info["_ukf"] = start | advance
        return self.layout.compose(obs, core.estimate())

    # ------------------------------------------------------------------ API
    def reset(self, *, seed: int | list[int | None] | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset (the rows in ``options["reset_mask"]`` of) the env; the rows flagged in
        ``info["episode_start"]`` restart their estimators."""
        obs, info = self.env.reset(seed=seed, options=options)
        start = self._flag(info, "episode_start")
        return self._observe(obs, info, start, np.zeros_like(start)), info

    def step(self, actions: Any) -> tuple[np.ndarray, Any, Any, Any, dict[str, Any]]:
        """Step the env; rows ``stepped & ~episode_start`` advance, ``episode_start`` rows
        restart, the others keep their estimate."""
        obs, rewards, terminated, truncated, info = self.env.step(actions)
        start = self._flag(info, "episode_start")
        advance = self._flag(info, "stepped") & ~start
        return self._observe(obs, info, start, advance), rewards, terminated, truncated, info

    def __repr__(self) -> str:
        return f"<{type(self).__name__}[{self.name}], {self.env}>"

