"""An observation a learning agent can use: :class:`TrackingObservation`.

The estimator wrappers give ``[q̂, q̂̇, q_ref, dq_ref, ddq_ref]``: the tracking error is left
for the agent to find as a difference of two separately normalized inputs, and there is no
memory of a constant disturbance or a payload. :class:`TrackingObservation` sits on such an
env (any observation with ``q``, ``dq`` and the reference in its layout) and returns, per
control step (n joints, ``e = q̂ − q_ref``, ``ė = q̂̇ − dq_ref``, float32):

=========  ===========  ==========================================  ======================
slice      name         content                                     unit / scale
=========  ===========  ==========================================  ======================
0:n        ``e``        ``clip(e / e_scale, ±clip)``                 e_scale rad
n:2n       ``de``       ``clip(ė / de_scale, ±clip)``                de_scale rad/s
2n:3n      ``sin_q``    ``sin q̂``                                   -
3n:4n      ``cos_q``    ``cos q̂``                                   -
4n:5n      ``dq``       ``q̂̇ / dq_scale``                            dq_scale rad/s
5n:6n      ``q_ref``    ``q_ref``                                    rad
6n:7n      ``dq_ref``   ``dq_ref / dq_scale``                        dq_scale rad/s
7n:8n      ``ddq_ref``  ``ddq_ref / ddq_scale``                      ddq_scale rad/s²
8n:9n      ``int_e``    ``clip(z / integral_scale, ±clip)``          integral_scale rad·s
9n:10n     ``action``   the last action this wrapper was stepped with  [-1, 1]
=========  ===========  ==========================================  ======================

``z`` is a leaky integral of the error, ``z ← (1 − leak·dt)·z + e·dt`` per control period
``dt`` (time constant ``1/leak`` s), so a constant disturbance shows up as a constant offset
(with ``integral_scale = e_scale / leak`` the steady state of ``int_e`` equals ``e``).
Both ``z`` and the last action start at 0 on ``reset``.

The features are computed by :class:`TrackingFeatures`, which evaluation code drives directly
on the estimator's observations: the wrapper and a deployed agent use the same arithmetic.

The wrapper publishes its own layout (``layout``, the table above) and ``task_spec = None``:
this observation is not the controllers' contract (it holds ``sin q̂``/``cos q̂``, not ``q``),
so :func:`~ntsmc_gym.spec.task_spec` above it raises a clear error instead of returning the
inner spec, which would describe another observation.

>>> from ntsmc_gym.rollout import make_env
>>> env = TrackingObservation(make_env("puma560", "nominal", "adaptive", episode_seconds=0.01))
>>> obs, _ = env.reset(seed=0)
>>> obs.shape, env.layout["int_e"], float(abs(obs[env.layout["action"]]).max())
((60,), slice(48, 54, None), 0.0)
>>> env.close()
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ntsmc_gym.spec import task_spec

__all__ = ["TRACKING_KEYS", "TrackingConfig", "TrackingFeatures", "TrackingObservation"]

#: the blocks of the observation, ``n`` entries each, in this order
TRACKING_KEYS = ("e", "de", "sin_q", "cos_q", "dq", "q_ref", "dq_ref", "ddq_ref", "int_e",
                 "action")
_NEEDED = ("q", "dq", "q_ref", "dq_ref", "ddq_ref")


@dataclass(frozen=True)
class TrackingConfig:
    """Scales of :class:`TrackingObservation` (all > 0 and finite).

    Attributes:
        e_scale: rad; an error of ``e_scale`` reads 1 (10 mrad: mrad errors are resolved).
        de_scale: rad/s, for the velocity error.
        dq_scale: rad/s, for q̂̇ and dq_ref. ddq_scale: rad/s², for ddq_ref.
        integral_leak: 1/s, leak rate of the error integral.
        integral_scale: rad·s, for the error integral.
        clip: bound of the scaled error, velocity error and integral.
    """

    e_scale: float = 0.01
    de_scale: float = 0.1
    dq_scale: float = 1.0
    ddq_scale: float = 10.0
    integral_leak: float = 1.0
    integral_scale: float = 0.01
    clip: float = 10.0

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if isinstance(value, bool) or not isinstance(value, int | float) or \
                    not math.isfinite(value) or value <= 0:
                raise ValueError(f"TrackingConfig.{name} must be a finite number > 0, "
                                 f"got {value!r}")

    def to_json(self) -> dict[str, float]:
        """The fields as plain floats (what checkpoints record)."""
        return {k: float(v) for k, v in asdict(self).items()}


def tracking_layout(n: int) -> dict[str, slice]:
    """Name -> slice of the flat observation for ``n`` joints (:data:`TRACKING_KEYS`)."""
    return {k: slice(i * n, (i + 1) * n) for i, k in enumerate(TRACKING_KEYS)}


class TrackingFeatures:
    """The stateful feature map of :class:`TrackingObservation`, on raw estimator outputs,
    for a batch of episodes (:meth:`advance`; :meth:`reset` / :meth:`step` are one episode,
    the batch of one).

    Args:
        layout: the input observation's layout (needs ``q, dq, q_ref, dq_ref, ddq_ref``).
        n: joints. control_dt: s, the period between two calls of :meth:`step`.
        config: the scales.
    """

    def __init__(self, layout: dict[str, slice], n: int, control_dt: float,
                 config: TrackingConfig | None = None) -> None:
        missing = [k for k in _NEEDED if k not in layout]
        if missing:
            raise ValueError(f"TrackingObservation needs {list(_NEEDED)} in the observation "
                             f"layout, missing {missing} (wrap the env with a state observer)")
        if not (control_dt > 0 and math.isfinite(control_dt)):
            raise ValueError(f"control_dt must be > 0, got {control_dt!r}")
        self.config = config if config is not None else TrackingConfig()
        if not isinstance(self.config, TrackingConfig):
            raise ValueError(f"config must be a TrackingConfig, got {type(config).__name__}")
        if self.config.integral_leak * control_dt >= 1.0:
            raise ValueError(f"integral_leak·control_dt must be < 1, got "
                             f"{self.config.integral_leak} · {control_dt}")
        self.n, self.dt = int(n), float(control_dt)
        self._in = {k: layout[k] for k in _NEEDED}
        self.layout = tracking_layout(self.n)
        self.dim = len(TRACKING_KEYS) * self.n
        self._z = np.zeros((1, self.n))  # (B, n) leaky error integrals, rad·s
        self._action = np.zeros((1, self.n))  # (B, n) last actions

    def _features(self, x: np.ndarray, integrate: np.ndarray) -> np.ndarray:
        """Features (B, dim) float32 of observations ``x`` (B, d); rows of ``integrate``
        advance their integral first."""
        c, lay = self.config, self.layout
        q, dq = x[:, self._in["q"]], x[:, self._in["dq"]]
        q_ref, dq_ref, ddq_ref = (x[:, self._in[k]] for k in ("q_ref", "dq_ref", "ddq_ref"))
        e = q - q_ref
        if integrate.any():
            z = (1.0 - c.integral_leak * self.dt) * self._z + e * self.dt
            self._z = np.where(integrate[:, None], z, self._z)
        out = np.empty((x.shape[0], self.dim), dtype=float)
        out[:, lay["e"]] = np.clip(e / c.e_scale, -c.clip, c.clip)
        out[:, lay["de"]] = np.clip((dq - dq_ref) / c.de_scale, -c.clip, c.clip)
        out[:, lay["sin_q"]], out[:, lay["cos_q"]] = np.sin(q), np.cos(q)
        out[:, lay["dq"]] = dq / c.dq_scale
        out[:, lay["q_ref"]] = q_ref
        out[:, lay["dq_ref"]] = dq_ref / c.dq_scale
        out[:, lay["ddq_ref"]] = ddq_ref / c.ddq_scale
        out[:, lay["int_e"]] = np.clip(self._z / c.integral_scale, -c.clip, c.clip)
        out[:, lay["action"]] = self._action
        out = out.astype(np.float32)
        if not np.all(np.isfinite(out)):
            np.nan_to_num(out, copy=False, nan=0.0, posinf=c.clip, neginf=-c.clip)
        return out

    def advance(self, obs: np.ndarray, actions: np.ndarray | None, start: np.ndarray,
                idle: np.ndarray | None = None) -> np.ndarray:
        """Features (B, dim) of a batch: rows of ``start`` (B,) bool begin an episode
        (integral and action zeroed, ``actions`` ignored there), rows of ``idle`` (B,) bool
        (default none) are left untouched (integral and last action kept; their output row
        reads ``obs`` with that state), the others had ``actions`` (B, n) sent during the
        last control period. The batch size may change only at a step where every row
        starts."""
        x = np.asarray(obs, dtype=float)
        x = x.reshape(1, -1) if x.ndim == 1 else x
        start = np.asarray(start, dtype=bool).reshape(-1)
        B = x.shape[0]
        if start.shape != (B,):
            raise ValueError(f"start must have shape ({B},), got {start.shape}")
        if idle is not None:
            idle = np.asarray(idle, dtype=bool).reshape(-1)
            if idle.shape != (B,):
                raise ValueError(f"idle must have shape ({B},), got {idle.shape}")
            if (idle & start).any():
                raise ValueError(f"rows {np.flatnonzero(idle & start).tolist()} are both "
                                 "starting and idle")
        if self._z.shape[0] != B:
            if not start.all():
                raise ValueError(f"the batch changed from {self._z.shape[0]} to {B} rows "
                                 "mid-episode")
            self._z, self._action = np.zeros((B, self.n)), np.zeros((B, self.n))
        moving = ~start if idle is None else ~(start | idle)
        if moving.any():
            a = np.asarray(actions, dtype=float)
            if a.shape != (B, self.n):
                raise ValueError(f"action must have shape ({self.n},) per row, got {a.shape}")
            action = np.where(moving[:, None], np.clip(a, -1.0, 1.0), 0.0)
        else:
            action = np.zeros((B, self.n))
        self._action = action if idle is None else np.where(idle[:, None], self._action,
                                                             action)
        self._z = np.where(start[:, None], 0.0, self._z)
        return self._features(x, moving)

    def reset(self, obs: np.ndarray) -> np.ndarray:
        """Features of the first observation of an episode (integral and action zeroed)."""
        return self.advance(np.asarray(obs).reshape(1, -1), None, np.array([True]))[0]

    def step(self, obs: np.ndarray, action: np.ndarray) -> np.ndarray:
        """Features after one control period in which ``action`` (n,) was sent."""
        a = np.asarray(action, dtype=float).reshape(-1)
        if a.shape != (self.n,):
            raise ValueError(f"action must have shape ({self.n},), got {a.shape}")
        return self.advance(np.asarray(obs).reshape(1, -1), a[None], np.array([False]))[0]


class TrackingObservation(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Tracking-error observation for learning agents (see the module docstring).

    Args:
        env: an env whose task spec has ``q, dq, q_ref, dq_ref, ddq_ref`` (an estimator
            wrapper's output, or the env with ``measure_velocity=True``).
        e_scale, de_scale, dq_scale, ddq_scale, integral_leak, integral_scale, clip: the
            fields of :class:`TrackingConfig`.
    """

    def __init__(self, env: gym.Env, e_scale: float = 0.01, de_scale: float = 0.1,
                 dq_scale: float = 1.0, ddq_scale: float = 10.0, integral_leak: float = 1.0,
                 integral_scale: float = 0.01, clip: float = 10.0) -> None:
        gym.utils.RecordConstructorArgs.__init__(
            self, e_scale=e_scale, de_scale=de_scale, dq_scale=dq_scale, ddq_scale=ddq_scale,
            integral_leak=integral_leak, integral_scale=integral_scale, clip=clip)
        super().__init__(env)
        inner = task_spec(env)
        self.config = TrackingConfig(e_scale, de_scale, dq_scale, ddq_scale, integral_leak,
                                     integral_scale, clip)
        self.features = TrackingFeatures(dict(inner.obs_layout), inner.n_joints,
                                         inner.control_dt, self.config)
        #: name -> slice of this wrapper's observation
        self.layout = dict(self.features.layout)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(self.features.dim,),
                                            dtype=np.float32)
        #: ``None``: this observation is not the controllers' contract (no ``q`` entry), so
        #: ``task_spec(env)`` above this wrapper is a clear error, not the inner spec
        self.task_spec: Any = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        return self.features.reset(obs), info

    def step(self, action: Any):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return self.features.step(obs, action), reward, terminated, truncated, info
