"""Recorded episodes for offline estimator tuning: record once, replay for every candidate.

Recording
    :func:`record_episodes` runs one seeded episode per seed with :func:`ntsmc_gym.rollout.rollout`
    and a fixed, deterministic data-collection controller that never uses the estimate under
    test: the library's computed-torque policy (``make_policy("ctc", ..., omega=8.0)``, ζ = 1)
    on :class:`~ntsmc_gym.wrappers.FiniteDifferenceObservation` with a 20 Hz cut-off, i.e.
    computed torque on the measured position and a low-passed finite-difference velocity.
    Between the env and the finite-difference wrapper a tap keeps the raw observations (what
    an estimator placed on the env would read); the ``info`` dicts (truth, and the applied
    torque ``info["tau"]`` of the task contract) are kept as stacked arrays.

Replay
    :class:`ReplayEnv` is a small ``gym.Env`` that returns the recorded observations and
    ``info`` dicts in order, whatever the action, and publishes the recorded env's
    :class:`~ntsmc_gym.spec.ArmTaskSpec` as ``task_spec`` and nothing else. Any estimator
    wrapper built on it (``UKFObservation(ReplayEnv(record))``) reads the recorded
    measurements and the recorded applied torques, exactly as it would have on the live env.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ntsmc_gym.policies import make_policy
from ntsmc_gym.rollout import EpisodeTrace, make_env, rollout
from ntsmc_gym.spec import ArmTaskSpec, task_spec
from ntsmc_gym.wrappers import FiniteDifferenceObservation

__all__ = ["DATA_CUTOFF_HZ", "DATA_OMEGA", "EpisodeRecord", "ReplayEnv", "record_episodes"]

#: closed-loop natural frequency of the data-collection computed-torque controller, rad/s
DATA_OMEGA = 8.0
#: low-pass cut-off of its finite-difference velocity, Hz
DATA_CUTOFF_HZ = 20.0


@dataclass
class EpisodeRecord:
    """One recorded episode (T control steps, n joints, d raw observation entries).

    Attributes:
        seed: the ``reset`` seed.
        spec: contract of the recorded env (the raw measurements' layout).
        obs: (T+1, d) raw observations (float32, as the env returned them), reset one first.
        info: ``info`` key -> (T+1, ...) stacked values (every numeric key, e.g. ``t``, ``q``,
            ``dq``, ``tau``, ``noise_std``); row ``k`` is the info returned with ``obs[k]``.
        actions: (T, n) the data controller's actions. rewards: (T,).
        dq_fd: (T+1, n) the data controller's low-passed finite-difference velocity, rad/s
            (the naive velocity estimate of the tuning cost).
        terminated: the episode ended early; termination: its reason (``info["termination"]``).
    """

    seed: int
    spec: ArmTaskSpec
    obs: np.ndarray
    info: dict[str, np.ndarray]
    actions: np.ndarray
    rewards: np.ndarray
    dq_fd: np.ndarray
    terminated: bool = False
    termination: str | None = None

    @property
    def n_steps(self) -> int:
        return int(self.actions.shape[0])

    @property
    def q(self) -> np.ndarray:
        """(T+1, n) true joint positions, rad."""
        return self.info["q"]

    @property
    def dq(self) -> np.ndarray:
        """(T+1, n) true joint velocities, rad/s."""
        return self.info["dq"]

    @property
    def z(self) -> np.ndarray:
        """(T+1, n) measured joint positions, rad (float64)."""
        return self.obs[:, self.spec.obs_layout["q"]].astype(float)

    def info_at(self, k: int) -> dict[str, Any]:
        """The ``info`` dict returned with ``obs[k]`` (fresh copies; scalars as Python floats)."""
        out: dict[str, Any] = {}
        for key, arr in self.info.items():
            v = arr[k]
            out[key] = v.item() if np.ndim(v) == 0 else np.array(v)
        if self.terminated and k == self.n_steps and self.termination is not None:
            out["termination"] = self.termination
        return out

    @classmethod
    def from_trace(cls, trace: EpisodeTrace, raw_obs: np.ndarray, spec: ArmTaskSpec
                   ) -> EpisodeRecord:
        """Build from a :func:`~ntsmc_gym.rollout.rollout` trace (run with ``keep_infos``) of
        the finite-difference-observed env, the raw observations under it, and its spec."""
        if len(trace.infos) != trace.n_steps + 1 or len(raw_obs) != trace.n_steps + 1:
            raise ValueError(f"trace of {trace.n_steps} steps needs {trace.n_steps + 1} infos "
                             f"and observations, got {len(trace.infos)} and {len(raw_obs)}")
        info: dict[str, np.ndarray] = {}
        for key in trace.infos[0]:
            try:
                arr = np.array([inf[key] for inf in trace.infos])
            except (KeyError, ValueError):  # missing somewhere, or ragged: not replayed
                continue
            if arr.dtype.kind in "fiub" and arr.shape[0] == trace.n_steps + 1:
                info[key] = arr
        for key in ("q", "dq", "tau"):
            if key not in info:
                raise ValueError(f"the recorded infos lack {key!r}")
        return cls(seed=int(trace.seed), spec=spec, obs=np.array(raw_obs), info=info,
                   actions=np.asarray(trace.actions, dtype=float),
                   rewards=np.asarray(trace.rewards, dtype=float),
                   dq_fd=np.asarray(trace.dq_hat, dtype=float),
                   terminated=bool(trace.terminated), termination=trace.termination)


class _ObservationTap(gym.Wrapper):
    """Keeps every observation the wrapped env returns (``observations``, reset one first)."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.observations: list[np.ndarray] = []

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self.observations = [np.array(obs)]
        return obs, info

    def step(self, action: Any):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.observations.append(np.array(obs))
        return obs, reward, terminated, truncated, info


def record_episodes(seeds: Sequence[int], robot: str = "puma560", scenario: str = "noise",
                    episode_seconds: float = 2.0, **overrides: Any) -> list[EpisodeRecord]:
    """One episode per seed with the data-collection controller (module docstring).

    Args:
        seeds: episode seeds (integers >= 0).
        robot, scenario: of :func:`ntsmc_gym.rollout.make_env`.
        episode_seconds: episode length, s.
        **overrides: further ``ArmTrackingConfig`` fields (e.g. ``measure_velocity=True``).

    Raises:
        ValueError: bad robot, scenario, option or seed (named).
    """

    env = make_env(robot, scenario, "none", episode_seconds=episode_seconds, **overrides)
    out = []
    try:
        tap = _ObservationTap(env)
        observed = FiniteDifferenceObservation(tap, cutoff_hz=DATA_CUTOFF_HZ)
        controller = make_policy("ctc", observed, omega=DATA_OMEGA)
        spec = task_spec(env)
        for seed in seeds:
            trace = rollout(observed, controller, seed, policy="ctc (data collection)",
                            scenario=scenario, keep_infos=True)
            out.append(EpisodeRecord.from_trace(trace, np.array(tap.observations), spec))
    finally:
        env.close()
    return out


class ReplayEnv(gym.Env):
    """Plays back one :class:`EpisodeRecord`; publishes only its ``task_spec``.

    ``reset`` returns ``obs[0]`` and the first info whatever the seed; ``step`` ignores the
    action and returns the next recorded observation, reward and info (``info["tau"]`` is the
    torque the plant received). Truncated (or terminated, as recorded) after the last step;
    stepping further raises ``RuntimeError``.
    """

    metadata = {"render_modes": []}

    def __init__(self, episode: EpisodeRecord) -> None:
        self._episode = episode
        self.task_spec: ArmTaskSpec = episode.spec
        spec = episode.spec
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(spec.obs_dim,),
                                            dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(spec.n_joints,), dtype=np.float32)
        self._k: int | None = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._k = 0
        return self._episode.obs[0].copy(), self._episode.info_at(0)

    def step(self, action: Any):
        ep = self._episode
        if self._k is None or self._k >= ep.n_steps:
            raise RuntimeError("ReplayEnv: the recorded episode is over; reset() first")
        k = self._k = self._k + 1
        last = k == ep.n_steps
        terminated = last and ep.terminated
        return (ep.obs[k].copy(), float(ep.rewards[k - 1]), terminated,
                last and not terminated, ep.info_at(k))
