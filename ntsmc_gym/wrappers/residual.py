"""Action wrappers for learning agents: residual RL (:class:`ResidualAction`) and an action
repeat (:class:`ActionRepeat`).

Residual RL (Johannink et al., "Residual Reinforcement Learning for Robot Control", ICRA
2019; Silver et al., "Residual Policy Learning", 2018) lets the agent learn a correction to a
working controller instead of the whole control law: with a zero residual the closed loop is
the base controller's, so learning starts from its performance, not from a falling arm.

Per control step, with the base controller's action ``a_base = base.predict(obs)`` (obs: the
observation of the env below the wrapper, i.e. the state estimate) and the agent's action
``a ∈ [-1, 1]ⁿ``::

    τ / τ_max = clip(a_base + α·a, -1, 1)          (τ = τ_base + α·a·τ_max)

so ``α`` bounds the residual torque to ``α·τ_max`` per joint. The base is any object with
SB3's ``predict(obs, state, episode_start, deterministic)``; this core module does not build
it (the apps use :func:`ntsmc_gym.policies.make_policy`). Estimators below the wrapper stay in
sync because they read the applied torque from ``info["tau"]``.

>>> from ntsmc_gym.rollout import make_env
>>> from ntsmc_gym.policies import make_policy
>>> inner = make_env("puma560", "nominal", "adaptive", episode_seconds=0.01)
>>> env = ResidualAction(inner, make_policy("pd", inner), alpha=0.1)
>>> _ = env.reset(seed=0)
>>> float(env.step(np.zeros(6, dtype=np.float32))[4]["tau"][1]) != 0.0  # the base acts
True
>>> env.close()
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

__all__ = ["ActionRepeat", "ResidualAction", "residual_command"]


def residual_command(base_action: np.ndarray, residual: np.ndarray, alpha: float,
                     dtype: Any = np.float32) -> np.ndarray:
    """``clip(base_action + alpha·residual, -1, 1)`` as ``dtype`` (the env's action units).

    With ``residual = 0`` the result is ``base_action`` bit for bit (as ``dtype``).
    """
    base = np.asarray(base_action, dtype=dtype).reshape(-1)
    r = np.asarray(residual, dtype=dtype).reshape(-1)
    if r.shape != base.shape:
        raise ValueError(f"residual must have shape {base.shape}, got {r.shape}")
    return np.clip(base + dtype(alpha) * np.clip(r, -1, 1), -1, 1).astype(dtype)


class ResidualAction(gym.Wrapper):
    """Agent action = a residual on top of ``base`` (see the module docstring).

    Args:
        env: the env the base controller runs on (its observation is the base's input).
        base: a controller with SB3's ``predict``, built for ``env`` (e.g. ``make_policy``).
        alpha: residual authority as a fraction of τ_max, in (0, 1].
    """

    def __init__(self, env: gym.Env, base: Any, alpha: float = 0.1) -> None:
        super().__init__(env)
        if not callable(getattr(base, "predict", None)):
            raise ValueError(f"base must have a predict(obs, ...) method, got "
                             f"{type(base).__name__}")
        if isinstance(alpha, bool) or not isinstance(alpha, int | float) or \
                not math.isfinite(alpha) or not 0 < alpha <= 1:
            raise ValueError(f"alpha must be in (0, 1], got {alpha!r}")
        box = env.action_space
        if not isinstance(box, spaces.Box) or len(box.shape) != 1:
            raise ValueError(f"ResidualAction needs a 1-D Box action space, got {box}")
        self.base, self.alpha = base, float(alpha)
        self.action_space = spaces.Box(-1.0, 1.0, shape=box.shape, dtype=np.float32)
        self._dtype = np.dtype(box.dtype).type
        self._obs: np.ndarray | None = None
        self._start = True
        #: the base controller's action of the last step (env action units)
        self.last_base_action: np.ndarray | None = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._obs, self._start = obs, True
        return obs, info

    def step(self, action: Any):
        if self._obs is None:
            raise RuntimeError("ResidualAction.step before reset")
        base, _ = self.base.predict(self._obs, state=None,
                                    episode_start=np.array([self._start]), deterministic=True)
        self._start = False
        self.last_base_action = np.asarray(base, dtype=self._dtype).reshape(-1)
        cmd = residual_command(self.last_base_action, action, self.alpha, self._dtype)
        obs, reward, terminated, truncated, info = self.env.step(cmd)
        self._obs = obs
        return obs, reward, terminated, truncated, info


class ActionRepeat(gym.Wrapper):
    """Each action is applied for ``repeat`` control steps (the agent decides at
    ``1 / (repeat · control_dt)`` Hz; 4 on the 500 Hz task: 125 Hz).

    The reward is the sum over the steps run; the episode ends early if an inner step ends
    it; the last observation and ``info`` are returned, with ``info["repeat_steps"]`` the
    number of inner steps run. ``metadata["render_fps"]`` is the inner one divided by
    ``repeat`` (a video recorded at the agent's rate plays in real time).
    """

    def __init__(self, env: gym.Env, repeat: int = 4) -> None:
        super().__init__(env)
        if isinstance(repeat, bool) or not isinstance(repeat, int | np.integer) or repeat < 1:
            raise ValueError(f"repeat must be an integer >= 1, got {repeat!r}")
        self.repeat = int(repeat)
        fps = env.metadata.get("render_fps")
        if fps:
            self.metadata = {**env.metadata, "render_fps": float(fps) / self.repeat}

    def step(self, action: Any):
        total, steps = 0.0, 0
        while True:
            obs, reward, terminated, truncated, info = self.env.step(action)
            total += float(reward)
            steps += 1
            if terminated or truncated or steps == self.repeat:
                break
        info = dict(info)
        info["repeat_steps"] = steps
        return obs, total, terminated, truncated, info
