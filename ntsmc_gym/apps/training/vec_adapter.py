"""The agent's training stack on the vector env, as one SB3 ``VecEnv``: :class:`AgentVecEnv`.

Today's per-env stack (:meth:`~.agent.AgentSpec.wrap_env`, then SB3's ``Monitor``, one per
sub-env of a ``DummyVecEnv`` / ``SubprocVecEnv``)::

    make_env -> [ResidualAction(base, alpha)] -> TrackingObservation -> ActionRepeat(k)
             -> TrackingReward -> Monitor

is run here on ``N`` rows of :func:`ntsmc_gym.rollout.make_vector_env` (one process, one
PyBullet client per row, ``autoreset_mode="Disabled"``), batched, with the wrappers' own
arithmetic: :class:`~ntsmc_gym.wrappers.TrackingFeatures` (features),
:func:`~ntsmc_gym.wrappers.residual_command` (residual), and
:func:`~ntsmc_gym.wrappers.reward.tracking_reward` (reward). Per row it is that stack:

* at every control step the base controller (residual agents) acts on the estimator's
  observation, its memory of a row reset at the row's episode start; the features advance
  with the agent's action;
* the agent's action is held for ``k`` control steps; a row whose episode ends inside the
  repeat stops there and idles (not simulated) while the other rows finish theirs;
* per agent step the tracking reward (or the termination reward) of ``TrackingReward``;
* SB3's conventions: a finished row is reset at once (seed ``None``: its own stream goes
  on) and returns its new first observation, with ``infos[i]["terminal_observation"]``
  (the final features), ``infos[i]["TimeLimit.truncated"]`` and ``infos[i]["episode"] =
  {"r", "l", "t"}`` as ``Monitor`` writes them; rewards float32 as ``DummyVecEnv`` returns.

Row ``i``'s first episode is seeded ``seed + i`` (``VecEnv.seed`` changes that for the next
:meth:`reset`, as SB3 does), so row ``i`` equals ``make_env_fn(..., seed + i, agent=spec)``
in a ``DummyVecEnv`` stepped with the same actions (``tests/test_vec_adapter.py``).
``infos`` carry only the keys above and ``repeat_steps`` (the env's per-step truth is not
copied into them).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnv
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvStepReturn

from ntsmc_gym.apps.agents.agent import AgentSpec
from ntsmc_gym.rollout import make_vector_env
from ntsmc_gym.spec import task_spec
from ntsmc_gym.wrappers import (
    ActionRepeat,
    ResidualAction,
    TrackingConfig,
    TrackingFeatures,
    TrackingObservation,
    TrackingReward,
    residual_command,
)
from ntsmc_gym.wrappers.reward import TrackingRewardConfig, tracking_reward

__all__ = ["AgentVecEnv"]


class AgentVecEnv(VecEnv):
    """``N`` rows of the agent's training stack, batched (see the module docstring).

    Args:
        spec: the agent (:class:`~.agent.AgentSpec`): tracking features, action repeat,
            residual base and authority, reward keywords.
        robot, scenario, observer: as :func:`ntsmc_gym.rollout.make_env`.
        num_envs: ``N`` rows (>= 1).
        seed: row ``i``'s first episode is seeded ``seed + i`` (>= 0).
        **overrides: :class:`~ntsmc_gym.envs.ArmTrackingConfig` fields, as ``make_env``.

    Raises:
        ValueError: a bad spec, ``num_envs``, ``seed`` or environment option (named).
    """

    def __init__(self, spec: Any, robot: str = "puma560", scenario: str = "nominal",
                 observer: str = "adaptive", *, num_envs: int = 1, seed: int = 0,
                 **overrides: Any) -> None:
        if not isinstance(spec, AgentSpec):
            raise ValueError(f"spec must be an AgentSpec, got {type(spec).__name__}")
        if isinstance(num_envs, bool) or not isinstance(num_envs, int | np.integer) or \
                num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
            raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
        self.spec = spec
        self.repeat = int(spec.action_repeat)
        self.alpha = float(spec.alpha)
        self.venv = make_vector_env(robot, scenario, observer, num_envs=int(num_envs),
                                    autoreset_mode="Disabled", **overrides)
        try:
            ts = task_spec(self.venv)
            self.features = TrackingFeatures(dict(ts.obs_layout), ts.n_joints, ts.control_dt,
                                             TrackingConfig(**spec.tracking))
            self.reward_config = TrackingRewardConfig(**spec.reward)
            self.base = spec.make_base(self.venv)
        except BaseException:
            self.venv.close()
            raise
        N, n = int(num_envs), int(ts.n_joints)
        self.n_joints = n
        inner_box = self.venv.single_action_space
        self._cmd_dtype = np.dtype(inner_box.dtype).type
        action_space = (inner_box if self.base is None else
                        spaces.Box(-1.0, 1.0, shape=inner_box.shape, dtype=np.float32))
        observation_space = spaces.Box(-np.inf, np.inf, shape=(self.features.dim,),
                                       dtype=np.float32)
        super().__init__(N, observation_space, action_space)
        self._seeds = [int(seed) + i for i in range(N)]
        self._t_start = time.time()
        self._actions: np.ndarray | None = None
        self._ready = False  # reset() was called
        self._closed = False
        self._obs = np.zeros((N, int(ts.obs_dim)), dtype=np.float32)  # estimator's output
        self._feat = np.zeros((N, self.features.dim), dtype=np.float32)  # last features
        self._base_start = np.ones(N, dtype=bool)  # base memory restarts at the next call
        self._prev = np.zeros((N, n))  # last agent action (clipped), for the Δa term
        self._return = np.zeros(N)  # episode return so far
        self._length = np.zeros(N, dtype=np.int64)  # agent steps so far
        self._no_start = np.zeros(N, dtype=bool)

    # ------------------------------------------------------------------ VecEnv API
    def reset(self) -> np.ndarray:
        """Start a new episode on every row (seeds: those of :meth:`seed`, or row ``i``'s
        ``seed + i`` before the first reset; else each row's stream goes on)."""
        self._check_open()
        if any(self._options):
            raise ValueError(f"AgentVecEnv takes no reset options, got {self._options[0]!r}")
        obs, _ = self.venv.reset(seed=list(self._seeds))
        self._reset_seeds()
        self._reset_options()
        N = self.num_envs
        self._obs = obs
        self._feat = self.features.advance(obs, None, np.ones(N, dtype=bool))
        self._base_start = np.ones(N, dtype=bool)
        self._prev[:] = 0.0
        self._return[:] = 0.0
        self._length[:] = 0
        self._ready = True
        return self._feat.copy()

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        """One agent step of every row: ``action_repeat`` control steps (fewer for a row
        whose episode ends), then the reward and SB3's reset of the finished rows."""
        self._check_open()
        if not self._ready:
            raise RuntimeError("AgentVecEnv.step before reset")
        if self._actions is None:
            raise RuntimeError("AgentVecEnv.step_wait without step_async")
        N, n = self.num_envs, self.n_joints
        a = np.asarray(self._actions)
        self._actions = None
        if a.shape != (N, n):
            raise ValueError(f"actions must have shape ({N}, {n}), got {a.shape}")
        a_clip = np.clip(np.asarray(a, dtype=float), -1.0, 1.0)  # TrackingReward's a
        live = np.ones(N, dtype=bool)
        terminated = np.zeros(N, dtype=bool)
        truncated = np.zeros(N, dtype=bool)
        steps = np.zeros(N, dtype=np.int64)
        feat = self._feat
        q = q_ref = np.zeros((N, n))
        for _ in range(self.repeat):
            cmd = a if self.base is None else self._residual(a, live)
            obs, _, term, trunc, info = self.venv.step(cmd)
            stepped = np.asarray(info["stepped"])
            if stepped.all():
                feat = self.features.advance(obs, a, self._no_start)
                q, q_ref = info["q"], info["q_ref"]
            else:
                f = self.features.advance(obs, a, self._no_start, ~stepped)
                feat = np.where(stepped[:, None], f, feat)
                q = np.where(stepped[:, None], info["q"], q)
                q_ref = np.where(stepped[:, None], info["q_ref"], q_ref)
            self._obs = obs
            steps += stepped
            ended = stepped & (term | trunc)
            terminated |= ended & term
            truncated |= ended & trunc & ~term
            live &= ~ended
            if not live.any():
                break
        rewards = self._reward(q - q_ref, a_clip, terminated)
        done = terminated | truncated
        infos: list[dict[str, Any]] = [
            {"TimeLimit.truncated": bool(truncated[i]), "repeat_steps": int(steps[i])}
            for i in range(N)]
        if done.any():
            wall = time.time() - self._t_start
            for i in np.flatnonzero(done):
                infos[i]["terminal_observation"] = feat[i].copy()
                infos[i]["episode"] = {"r": round(float(self._return[i]), 6),
                                       "l": int(self._length[i]), "t": round(wall, 6)}
            feat = self._restart(done, feat)
        self._feat = feat
        return feat.copy(), rewards.astype(np.float32), done, infos

    def close(self) -> None:
        """Close the vector env (every row's PyBullet client); idempotent."""
        if not self._closed:
            self._closed = True
            self.venv.close()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """What ``get_wrapper_attr`` gives on one row of today's stack, for the attributes
        that stack publishes (``render_mode``, ``task_spec`` (``None``: the features are not
        the controllers' contract), ``layout``, ``repeat``, ``alpha``, ``base``,
        ``termination_reward``); ``AttributeError`` otherwise."""
        rows = self._get_indices(indices)
        known = self._row_attributes()
        if attr_name not in known:
            raise AttributeError(f"AgentVecEnv rows have no attribute {attr_name!r}; "
                                 f"available: {sorted(known)}")
        return [known[attr_name] for _ in rows]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        raise AttributeError(f"AgentVecEnv cannot set {attr_name!r}: its rows share one "
                             "batched stack")

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
                   **method_kwargs: Any) -> list[Any]:
        raise AttributeError(f"AgentVecEnv rows have no method {method_name!r} to call (one "
                             "batched stack, no per-row envs)")

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        """Whether today's per-row stack holds ``wrapper_class`` (``Monitor`` included: the
        episode records are written as it writes them)."""
        from stable_baselines3.common.monitor import Monitor


        stack: list[type] = [Monitor, TrackingReward, ActionRepeat, TrackingObservation]
        if self.base is not None:
            stack.append(ResidualAction)
        hit = any(issubclass(c, wrapper_class) for c in stack)
        return [hit for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None for _ in range(self.num_envs)]

    # ------------------------------------------------------------------ internals
    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError("AgentVecEnv is closed; make a new one")

    def _row_attributes(self) -> dict[str, Any]:
        known: dict[str, Any] = {"render_mode": None, "task_spec": None,
                                 "layout": dict(self.features.layout), "repeat": self.repeat,
                                 "termination_reward": self.reward_config.termination_reward}
        if self.base is not None:
            known.update(alpha=self.alpha, base=self.base)
        return known

    def _residual(self, a: np.ndarray, live: np.ndarray) -> np.ndarray:
        """The env command (N, n) of this control step: base action + α·a. Rows no longer
        live (ended inside the repeat) idle: the base sees a live row's observation there
        (their memory restarts with their next episode), so a terminal estimate never
        reaches it."""

        obs = self._obs
        if not live.all():
            obs = obs.copy()
            obs[~live] = obs[int(np.flatnonzero(live)[0])]
        base, _ = self.base.predict(obs, state=None, episode_start=self._base_start,
                                    deterministic=True)
        self._base_start = np.zeros(self.num_envs, dtype=bool)
        dtype = self._cmd_dtype
        cmd = residual_command(np.asarray(base, dtype=dtype), a, self.alpha, dtype)
        return cmd.reshape(self.num_envs, self.n_joints)

    def _reward(self, e: np.ndarray, a_clip: np.ndarray, terminated: np.ndarray) -> np.ndarray:
        """``TrackingReward`` of this agent step per row (float64), with Monitor's sums."""

        r = tracking_reward(self.reward_config, e, a_clip, self._prev, terminated)
        self._prev = a_clip
        self._return += r
        self._length += 1
        return r

    def _restart(self, done: np.ndarray, feat: np.ndarray) -> np.ndarray:
        """Reset the rows of ``done`` (seed ``None``); their first features in ``feat``."""
        obs, _ = self.venv.reset(seed=[None] * self.num_envs, options={"reset_mask": done})
        f = self.features.advance(obs, None, done, ~done)
        self._obs = np.where(done[:, None], obs, self._obs)
        self._base_start = self._base_start | done
        self._prev[done] = 0.0
        self._return[done] = 0.0
        self._length[done] = 0
        return np.where(done[:, None], f, feat)
