"""The learning reward of the RL baselines: :class:`TrackingReward`.

The env's own reward, ``exp(−‖e‖/0.1)``-shaped, saturates near 1 for millirad errors (0.93
at 3 mrad per joint), so a learner gains almost nothing by tracking better than a few mrad.
This wrapper replaces it, per (agent) step, by::

    r = 1 − min(mean((e / error_scale)²), error_clip) − action_rate_weight · mean((a − a_prev)²)
          − action_weight · mean(a²)

with ``e = q − q_ref`` the true joint error (rad) after the step, read from ``info["q"]`` /
``info["q_ref"]``, and ``a`` the action this wrapper is stepped with (``a_prev = 0`` after a
reset). With ``error_scale = 0.01`` rad, 3 mrad costs 0.09 and 1 mrad 0.01: every mrad counts,
and the quadratic term is smooth at zero (a good critic target). The Δa term discourages
bang-bang chatter; the optional ``action_weight`` term (0 by default) is an effort cost on
the action itself, graded even where the clipped error term is flat (an arm far off its
reference). On termination (a joint limit) the reward is ``termination_reward``, which may
not exceed ``r_min / (1 − γ)``, the discounted value of surviving forever at the
worst per-step reward: surviving is never worse than terminating, so the agent is never
tempted to end an episode early. The default is twice that bound, ``2 r_min / (1 − γ)``, so
surviving is strictly better even for an arm far off its reference (where the clipped error
term no longer grades the error).

The reward is a training signal only (the agent never observes the truth it is computed
from), and the evaluation metrics do not depend on it.

>>> TrackingReward.worst_step_reward(error_clip=10.0, action_rate_weight=0.05)
-9.2
>>> TrackingReward.worst_step_reward(error_clip=10.0, action_rate_weight=0.05, action_weight=1.0)
-10.2
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

__all__ = ["TrackingReward", "TrackingRewardConfig", "tracking_reward"]


def _positive(name: str, value: Any, allow_zero: bool = False) -> float:
    ok = not isinstance(value, bool) and isinstance(value, int | float) and \
        math.isfinite(value) and (value >= 0 if allow_zero else value > 0)
    if not ok:
        raise ValueError(f"{name} must be a finite number {'>= 0' if allow_zero else '> 0'}, "
                         f"got {value!r}")
    return float(value)


def _worst_step_reward(error_clip: float, action_rate_weight: float,
                       action_weight: float = 0.0) -> float:
    return round(1.0 - float(error_clip) - 4.0 * float(action_rate_weight)
                 - float(action_weight), 12)


@dataclass(frozen=True)
class TrackingRewardConfig:
    """The checked keywords of :class:`TrackingReward` (see there); ``termination_reward``
    ``None`` becomes its default ``2 r_min / (1 − γ)``. ``ValueError`` names a bad value."""

    error_scale: float = 0.01
    error_clip: float = 10.0
    action_rate_weight: float = 0.05
    gamma: float = 0.98
    termination_reward: float | None = None
    action_weight: float = 0.0

    def __post_init__(self) -> None:
        def put(name: str, value: float) -> None:
            object.__setattr__(self, name, value)

        put("error_scale", _positive("error_scale", self.error_scale))
        put("error_clip", _positive("error_clip", self.error_clip))
        put("action_rate_weight", _positive("action_rate_weight", self.action_rate_weight,
                                            True))
        put("action_weight", _positive("action_weight", self.action_weight, True))
        gamma = self.gamma
        if isinstance(gamma, bool) or not isinstance(gamma, int | float) or \
                not 0 < gamma < 1:
            raise ValueError(f"gamma must be in (0, 1), got {gamma!r}")
        put("gamma", float(gamma))
        bound = _worst_step_reward(self.error_clip, self.action_rate_weight,
                                   self.action_weight) / (1.0 - self.gamma)
        term = 2.0 * bound if self.termination_reward is None else self.termination_reward
        if isinstance(term, bool) or not isinstance(term, int | float) or \
                not math.isfinite(term) or term > bound + 1e-9:
            raise ValueError(f"termination_reward must be finite and <= {bound:.6g} (surviving "
                             f"at the worst reward), got {term!r}")
        put("termination_reward", float(term))


def tracking_reward(config: TrackingRewardConfig, e: np.ndarray, a: np.ndarray,
                    a_prev: np.ndarray, terminated: np.ndarray) -> np.ndarray:
    """The reward (B,) of B agent steps (the module docstring's formula; the termination
    reward where ``terminated``).

    Args:
        config: the reward's keywords.
        e: (B, n) true joint errors ``q − q_ref`` after the step, rad.
        a: (B, n) actions of the step, already clipped to [-1, 1]. a_prev: (B, n) the
            previous ones (0 after a reset).
        terminated: (B,) bool.
    """
    c = config
    with np.errstate(over="ignore", invalid="ignore"):  # terminated rows may be non-finite
        r = (1.0 - np.minimum(np.mean((e / c.error_scale) ** 2, axis=-1), c.error_clip)
             - c.action_rate_weight * np.mean((a - a_prev) ** 2, axis=-1)
             - c.action_weight * np.mean(a ** 2, axis=-1))
    return np.where(terminated, c.termination_reward, r)


class TrackingReward(gym.Wrapper):
    """Replace the env's reward by the tracking reward of the module docstring.

    Args:
        env: an ``ArmTracking-v0`` stack whose ``info`` carries ``q`` and ``q_ref`` (rad).
        error_scale: rad. error_clip: bound of the error term (> 0).
        action_rate_weight: weight of ``mean(Δa²)`` (>= 0).
        action_weight: weight of ``mean(a²)`` (>= 0; 0: no effort term).
        gamma: the learner's discount factor in (0, 1), for the default termination reward.
        termination_reward: reward of a terminating step (``None``: ``2 r_min / (1 − γ)``);
            must not exceed ``r_min / (1 − γ)``.

    The keywords, checked, are :attr:`reward_config` (also copied to attributes of the same
    names); the arithmetic is :func:`tracking_reward` on a batch of one.
    """

    def __init__(self, env: gym.Env, error_scale: float = 0.01, error_clip: float = 10.0,
                 action_rate_weight: float = 0.05, gamma: float = 0.98,
                 termination_reward: float | None = None, action_weight: float = 0.0) -> None:
        super().__init__(env)
        c = TrackingRewardConfig(error_scale, error_clip, action_rate_weight, gamma,
                                 termination_reward, action_weight)
        #: the checked keywords
        self.reward_config = c
        self.error_scale, self.error_clip = c.error_scale, c.error_clip
        self.action_rate_weight, self.action_weight = c.action_rate_weight, c.action_weight
        self.gamma = c.gamma
        self.termination_reward: float = float(c.termination_reward)  # type: ignore[arg-type]
        self._prev: np.ndarray | None = None

    @staticmethod
    def worst_step_reward(error_clip: float, action_rate_weight: float,
                          action_weight: float = 0.0) -> float:
        """The lowest reward of a surviving step (actions in [-1, 1]: Δa² <= 4, a² <= 1)."""
        return _worst_step_reward(error_clip, action_rate_weight, action_weight)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._prev = None
        return obs, info

    def step(self, action: Any):
        a = np.clip(np.asarray(action, dtype=float).reshape(-1), -1.0, 1.0)
        obs, _, terminated, truncated, info = self.env.step(action)
        prev = np.zeros_like(a) if self._prev is None else self._prev
        if terminated:
            reward = self.termination_reward
        else:
            e = (np.asarray(info["q"], dtype=float) - np.asarray(info["q_ref"], dtype=float))
            reward = float(tracking_reward(self.reward_config, e.reshape(1, -1), a[None],
                                           prev[None], np.zeros(1, dtype=bool))[0])
        self._prev = a
        return obs, float(reward), terminated, truncated, info
