"""One env factory and one episode loop, used by every command, tuner, trainer and bench.

* :func:`make_env` builds ``ntsmc_gym/ArmTracking-v0`` for a robot and scenario and wraps it
  with a state observer (:func:`ntsmc_gym.wrappers.make_observer`).
* :func:`rollout` runs one seeded episode of any object with SB3's ``predict``
  (``stable_baselines3.common.type_aliases.PolicyPredictor``) and returns an
  :class:`EpisodeTrace`.

Per control step ``k`` (time ``t_k = k·dt``) the trace holds the observation the predictor
saw, the truth ``info["q"]``, ``info["dq"]`` (for metrics only: the predictor never sees it),
the reference, the estimate (the observation's ``q``/``dq`` where its layout has them), the
torque applied during step ``k`` (N·m), the sliding variable after ``predict`` (where the
predictor has one) and the wall time of ``predict`` alone (µs). States are sampled at
``t_0 .. t_T`` (T+1 rows), actions and torques per step (T rows).

>>> env = make_env("puma560", "nominal", "adaptive", episode_seconds=0.02)
>>> from ntsmc_gym.policies import make_policy
>>> trace = rollout(env, make_policy("pd", env), seed=0)
>>> trace.n_steps, trace.q.shape, trace.terminated
(10, (11, 6), False)
>>> env.close()
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np

from ntsmc_gym.spec import APPLIED_TORQUE_KEY, task_spec

if TYPE_CHECKING:  # pragma: no cover - typing only (SB3 imports torch)
    from stable_baselines3.common.type_aliases import PolicyPredictor

__all__ = ["EpisodeTrace", "make_env", "rollout"]


def make_env(robot: str = "puma560", scenario: str = "nominal",
             observer: str | os.PathLike = "none", *, render_mode: str | None = None,
             **overrides: Any) -> gym.Env:
    """``make_observer(gym.make("ntsmc_gym/ArmTracking-v0", robot=..., scenario=..., **overrides),
    observer)``; ``overrides`` are fields of :class:`~ntsmc_gym.envs.ArmTrackingConfig`.

    Raises:
        ValueError: unknown robot, scenario, observer or option, or a bad value (named).
    """
    import ntsmc_gym
    from ntsmc_gym.wrappers import make_observer

    env = gym.make(ntsmc_gym.ENV_ID, robot=robot, scenario=scenario, render_mode=render_mode,
                   **overrides)
    try:
        return make_observer(env, observer)
    except BaseException:
        env.close()
        raise


@dataclass
class EpisodeTrace:
    """One episode's record (T steps run, n joints, d observation entries).

    Units rad, rad/s, N·m, s, µs. ``q_hat``/``dq_hat`` are ``None`` when the observation has
    no such entry; ``s`` is ``None`` for predictors without a sliding variable.
    """

    policy: str
    scenario: str
    seed: int
    dt: float
    t: np.ndarray            # (T+1,)
    obs: np.ndarray          # (T+1, d) what the predictor saw
    actions: np.ndarray      # (T, n) what it returned
    q: np.ndarray            # (T+1, n) true
    dq: np.ndarray           # (T+1, n) true
    q_ref: np.ndarray        # (T+1, n)
    dq_ref: np.ndarray       # (T+1, n)
    q_hat: np.ndarray | None   # (T+1, n) estimate (observation)
    dq_hat: np.ndarray | None  # (T+1, n)
    tau: np.ndarray          # (T, n) applied torque
    rewards: np.ndarray      # (T,)
    s: np.ndarray | None     # (T, n) sliding variable after predict
    step_us: np.ndarray      # (T,) predict time
    planned_steps: int
    terminated: bool = False
    termination: str | None = None
    infos: list[dict] = field(default_factory=list, repr=False)
    frames: list[np.ndarray] = field(default_factory=list, repr=False)
    torque_limits: np.ndarray | None = None  # (n,) N·m, from the task contract

    @property
    def n_steps(self) -> int:
        return int(self.tau.shape[0])


def rollout(env: gym.Env, predictor: PolicyPredictor, seed: int, *, policy: str = "policy",
            scenario: str = "", frame_every: int = 0, keep_infos: bool = False,
            on_step: Callable[[int], None] | None = None) -> EpisodeTrace:
    """Run one episode of ``predictor`` on ``env`` from ``env.reset(seed=seed)``.

    Args:
        env: an ``ArmTracking-v0`` env, possibly wrapped (it must publish a task spec).
        predictor: anything with ``predict(obs, state, episode_start, deterministic)``.
        seed: the episode seed (bit-for-bit reproducible), an integer >= 0.
        policy, scenario: labels stored in the trace.
        frame_every: > 0 also keeps ``env.render()`` every that many steps (rgb_array env).
        keep_infos: keep every ``info`` dict (truth, for analysis; memory ~ T dicts).
        on_step: called with the step index after every step (progress, cancellation).

    Raises:
        ValueError: a negative or non-integer seed, or an env without a task spec.
    """
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    if isinstance(frame_every, bool) or not isinstance(frame_every, int) or frame_every < 0:
        raise ValueError(f"frame_every must be an integer >= 0, got {frame_every!r}")
    spec = task_spec(env)
    layout = spec.obs_layout
    obs, info = env.reset(seed=int(seed))
    rows: dict[str, list] = {k: [] for k in ("t", "obs", "q", "dq", "q_ref", "dq_ref")}
    actions, taus, rewards, ss, us = [], [], [], [], []
    infos: list[dict] = []
    frames: list[np.ndarray] = []

    def record(o: np.ndarray, inf: dict) -> None:
        rows["t"].append(float(inf["t"]))
        rows["obs"].append(np.array(o, dtype=float))
        for key in ("q", "dq", "q_ref", "dq_ref"):
            rows[key].append(np.asarray(inf[key], dtype=float))
        if keep_infos:
            infos.append(inf)

    record(obs, info)
    if frame_every > 0:
        frames.append(env.render())
    terminated, reason = False, None
    k = 0
    start = np.array([True])
    while True:
        t0 = time.perf_counter_ns()
        action, _ = predictor.predict(obs, state=None, episode_start=start, deterministic=True)
        us.append((time.perf_counter_ns() - t0) * 1e-3)
        start = np.array([False])
        s = getattr(predictor, "sliding_variable", None)
        if s is not None:
            ss.append(np.asarray(s, dtype=float).reshape(-1))
        action = np.asarray(action, dtype=np.float32).reshape(-1)
        obs, reward, term, trunc, info = env.step(action)
        actions.append(action.astype(float))
        taus.append(np.asarray(info[APPLIED_TORQUE_KEY], dtype=float))
        rewards.append(float(reward))
        record(obs, info)
        k += 1
        if on_step is not None:
            on_step(k)
        if frame_every > 0 and k % frame_every == 0:
            frames.append(env.render())
        if term:
            terminated, reason = True, info.get("termination", "terminated")
            break
        if trunc:
            break
    stack = {key: np.asarray(v) for key, v in rows.items()}
    obs_arr = stack["obs"]
    return EpisodeTrace(
        policy=policy, scenario=scenario, seed=int(seed), dt=float(spec.control_dt),
        t=stack["t"], obs=obs_arr, actions=np.asarray(actions), q=stack["q"], dq=stack["dq"],
        q_ref=stack["q_ref"], dq_ref=stack["dq_ref"],
        q_hat=obs_arr[:, layout["q"]] if "q" in layout else None,
        dq_hat=obs_arr[:, layout["dq"]] if "dq" in layout else None,
        tau=np.asarray(taus), rewards=np.asarray(rewards),
        s=np.asarray(ss) if ss and len(ss) == len(taus) else None,
        step_us=np.asarray(us), planned_steps=max(int(spec.max_steps), len(taus)),
        terminated=terminated, termination=reason, infos=infos, frames=frames,
        torque_limits=np.array(spec.torque_limits),
    )
