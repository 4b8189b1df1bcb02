"""One env factory and one episode loop, used by every command, tuner, trainer and bench.

* :func:`make_env` builds ``ntsmc_gym/ArmTracking-v0`` for a robot and scenario and wraps it
  with a state observer (:func:`ntsmc_gym.wrappers.make_observer`).
* :func:`make_vector_env` builds B of them as one vector env with a batched observer.
* :func:`rollout` runs seeded episodes of any object with SB3's ``predict``
  (``stable_baselines3.common.type_aliases.PolicyPredictor``), on a single env or B at a
  time on a vector env, and returns one :class:`EpisodeTrace` per seed.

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
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np

from ntsmc_gym.spec import APPLIED_TORQUE_KEY, task_spec

if TYPE_CHECKING:  # pragma: no cover - typing only (SB3 imports torch)
    from stable_baselines3.common.type_aliases import PolicyPredictor

__all__ = ["EpisodeTrace", "make_env", "make_vector_env", "rollout"]


def make_env(robot: str = "puma560", scenario: str = "nominal",
             observer: str | os.PathLike = "none", *, render_mode: str | None = None,
             monitor: bool = False, **overrides: Any) -> gym.Env:
    """``make_observer(gym.make("ntsmc_gym/ArmTracking-v0", robot=..., scenario=..., **overrides),
    observer)``; ``overrides`` are fields of :class:`~ntsmc_gym.envs.ArmTrackingConfig`.

    ``monitor=True`` puts SB3's ``Monitor`` directly on the env, under the observer, so that
    ``stable_baselines3.common.evaluation.evaluate_policy`` reports the env's own episode
    rewards and lengths (without it SB3 warns that they may have been changed by wrappers).

    Raises:
        ValueError: unknown robot, scenario, observer or option, or a bad value (named).
    """
    import ntsmc_gym
    from ntsmc_gym.wrappers import make_observer

    if not isinstance(monitor, bool):
        raise ValueError(f"monitor must be True or False, got {monitor!r}")
    env = gym.make(ntsmc_gym.ENV_ID, robot=robot, scenario=scenario, render_mode=render_mode,
                   **overrides)
    try:
        if monitor:
            from stable_baselines3.common.monitor import Monitor

            env = Monitor(env)
        return make_observer(env, observer)
    except BaseException:
        env.close()
        raise


def make_vector_env(robot: str = "puma560", scenario: str = "nominal",
                    observer: str | os.PathLike = "none", *, num_envs: int = 1,
                    autoreset_mode: str = "Disabled", **overrides: Any) -> Any:
    """B rows of :func:`make_env`: ``gymnasium.make_vec(..., num_envs,
    vectorization_mode="vector_entry_point")`` (an
    :class:`~ntsmc_gym.envs.vector.ArmTrackingVectorEnv`) wrapped by the batched observer
    ``observer`` (:func:`ntsmc_gym.wrappers.make_vector_observer`). ``autoreset_mode``
    ``"Disabled"`` (default here: :func:`rollout` restarts rows itself) or ``"NextStep"``.

    Raises:
        ValueError: as :func:`make_env`, or a bad ``num_envs``.
    """
    import ntsmc_gym
    from ntsmc_gym.wrappers import make_vector_observer

    venv = gym.make_vec(ntsmc_gym.ENV_ID, num_envs=num_envs,
                        vectorization_mode="vector_entry_point", robot=robot,
                        scenario=scenario, autoreset_mode=autoreset_mode, **overrides)
    try:
        return make_vector_observer(venv, observer)
    except BaseException:
        venv.close()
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


class _OneRow:
    """A single env seen as a batch of one (the rollout loop's view): the vector info
    entries it reads (``episode_start``, ``stepped``, ``t``, ``q``, ``dq``, ``q_ref``,
    ``dq_ref``, the applied torque, ``termination``), the raw info kept in ``"raw"``."""

    num_envs = 1

    def __init__(self, env: gym.Env) -> None:
        self.env = env

    @staticmethod
    def _info(info: dict, start: bool) -> dict[str, Any]:
        out: dict[str, Any] = {key: np.asarray(info[key], dtype=float)[None]
                               for key in _RECORDED}
        out["episode_start"] = np.array([start])
        out["stepped"] = np.array([not start])
        if "termination" in info:
            out["termination"] = np.array([info["termination"]], dtype=object)
        out["raw"] = [info]
        return out

    def reset(self, *, seed: list[int | None], options: dict) -> tuple[np.ndarray, dict]:
        obs, info = self.env.reset(seed=seed[0])
        return np.asarray(obs)[None], self._info(info, True)

    def step(self, action: np.ndarray):
        obs, reward, term, trunc, info = self.env.step(action[0])
        return (np.asarray(obs)[None], np.array([float(reward)]), np.array([bool(term)]),
                np.array([bool(trunc)]), self._info(info, False))

    def render(self) -> Any:
        return self.env.render()


#: info entries recorded per step (besides the applied torque)
_RECORDED = ("t", "q", "dq", "q_ref", "dq_ref", APPLIED_TORQUE_KEY)


class _Buffers:
    """Per-row episode records of a batch, preallocated for ``T`` steps and written with one
    array operation per field and step (no per-row Python in the steady state)."""

    def __init__(self, B: int, T: int, d: int, n: int) -> None:
        self.T = T
        self.obs = np.zeros((B, T + 1, d))
        self.state = {k: np.zeros((B, T + 1, n)) for k in ("q", "dq", "q_ref", "dq_ref")}
        self.t = np.zeros((B, T + 1))
        self.actions = np.zeros((B, T, n))
        self.tau = np.zeros((B, T, n))
        self.rewards = np.zeros((B, T))
        self.s = np.zeros((B, T, n))
        self.us = np.zeros((B, T))
        self.k = np.zeros(B, dtype=np.int64)  # steps recorded per row
        self.has_s = np.ones(B, dtype=bool)

    def grow(self) -> None:
        """Double the step capacity (an env whose episodes outlast its ``max_steps``)."""
        T = self.T

        def more(a: np.ndarray, extra: int) -> np.ndarray:
            pad = np.zeros((a.shape[0], extra, *a.shape[2:]))
            return np.concatenate([a, pad], axis=1)

        self.obs, self.t = more(self.obs, T), more(self.t, T)
        self.state = {k: more(v, T) for k, v in self.state.items()}
        for name in ("actions", "tau", "rewards", "s", "us"):
            setattr(self, name, more(getattr(self, name), T))
        self.T = 2 * T

    def start(self, rows: np.ndarray, obs: np.ndarray, info: dict) -> None:
        self.k[rows] = 0
        self.has_s[rows] = True
        self._states(rows, np.zeros(rows.size, dtype=np.int64), obs, info)

    def _states(self, rows: np.ndarray, k: np.ndarray, obs: np.ndarray, info: dict) -> None:
        self.obs[rows, k] = obs[rows]
        self.t[rows, k] = info["t"][rows]
        for key, buf in self.state.items():
            buf[rows, k] = info[key][rows]


def _as_seed(seed: Any) -> int:
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    return int(seed)


def rollout(env: Any, predictor: PolicyPredictor, seed: int | Sequence[int], *,
            policy: str = "policy", scenario: str = "", frame_every: int = 0,
            keep_infos: bool = False, on_step: Callable[[int], None] | None = None
            ) -> EpisodeTrace | list[EpisodeTrace]:
    """Run seeded episodes of ``predictor`` on ``env``: one :class:`EpisodeTrace` per seed.

    ``env`` is a single env (``seed`` an int: one trace; a list: one trace per seed, run one
    after the other) or a Gymnasium vector env of B rows (``ArmTrackingVectorEnv`` via
    :func:`make_vector_env`, ``seed`` a list: the episodes run B at a time in lockstep, a row
    that finishes starts the next seed of the list; traces in seed order). Every episode
    equals its seed run alone. The predictor sees the whole batch ``(B, d)`` and
    ``episode_start`` marks the rows that (re)started, so per-row memory is reset there.
    ``step_us`` is the time of one ``predict`` divided by the rows it served.

    Args:
        env: an ``ArmTracking-v0`` env or vector env, possibly wrapped (it publishes a task
            spec). A vector env with ``autoreset_mode="Disabled"`` runs no wasted steps.
        predictor: anything with ``predict(obs, state, episode_start, deterministic)``.
        seed: an integer >= 0 or a sequence of them (bit-for-bit reproducible).
        policy, scenario: labels stored in the traces.
        frame_every: > 0 also keeps ``env.render()`` every that many steps (single
            ``rgb_array`` env only).
        keep_infos: keep every ``info`` dict (truth, for analysis; single env only).
        on_step: called with the number of episode-steps run so far after every step.

    Raises:
        ValueError: a negative or non-integer seed, an env without a task spec, frames or
            infos asked of a vector env.
    """
    from gymnasium.vector import VectorEnv

    single = not isinstance(seed, Sequence | np.ndarray)
    seeds = [_as_seed(seed)] if single else [_as_seed(s) for s in seed]
    if isinstance(frame_every, bool) or not isinstance(frame_every, int) or frame_every < 0:
        raise ValueError(f"frame_every must be an integer >= 0, got {frame_every!r}")
    spec = task_spec(env)
    if isinstance(env, VectorEnv):
        if single:
            raise ValueError("a vector env runs a list of seeds: pass seed=[...]")
        if frame_every or keep_infos:
            raise ValueError("frame_every and keep_infos need a single env (gym.make)")
        traces = _run_batch(env, predictor, seeds, spec, policy, scenario, 0, False, on_step)
    else:
        traces = []
        for s in seeds:
            traces += _run_batch(_OneRow(env), predictor, [s], spec, policy, scenario,
                                 frame_every, keep_infos, on_step)
    return traces[0] if single else traces


def _run_batch(venv: Any, predictor: Any, seeds: list[int], spec: Any, policy: str,
               scenario: str, frame_every: int, keep_infos: bool,
               on_step: Callable[[int], None] | None) -> list[EpisodeTrace]:
    """The one episode loop (B rows, a work list of seeds)."""
    B, n, layout = int(venv.num_envs), int(spec.n_joints), spec.obs_layout
    buf = _Buffers(B, max(int(spec.max_steps), 1), int(spec.obs_dim), n)
    pending = list(enumerate(seeds))[::-1]  # (position, seed), popped from the end
    row_job: list[tuple[int, int] | None] = [None] * B
    traces: list[EpisodeTrace | None] = [None] * len(seeds)
    infos: list[dict] = []
    frames: list[np.ndarray] = []
    done_steps = 0

    def assign(free: np.ndarray) -> np.ndarray:
        rows = [int(i) for i in free[: len(pending)]]
        for i in rows:
            row_job[i] = pending.pop()
        return np.array(rows, dtype=np.int64)

    def restart(rows: np.ndarray, obs: np.ndarray) -> tuple[np.ndarray, dict]:
        mask = np.zeros(B, dtype=bool)
        mask[rows] = True
        seed_list = [row_job[i][1] if mask[i] else None for i in range(B)]
        new_obs, info = venv.reset(seed=seed_list, options={"reset_mask": mask})
        obs = np.array(new_obs, dtype=float)
        buf.start(rows, obs, info)
        if keep_infos:
            infos.extend(info["raw"])
        if frame_every > 0:
            frames.append(venv.render())
        return obs, mask

    obs, start = restart(assign(np.arange(B)), np.zeros((B, int(spec.obs_dim))))
    running = start.copy()
    while running.any():
        t0 = time.perf_counter_ns()
        action, _ = predictor.predict(obs if B > 1 else obs[0], state=None,
                                      episode_start=start, deterministic=True)
        elapsed_us = (time.perf_counter_ns() - t0) * 1e-3
        action = np.asarray(action, dtype=np.float32).reshape(B, n)
        s = getattr(predictor, "sliding_variable", None)
        new_obs, reward, term, trunc, info = venv.step(action)
        obs = np.array(new_obs, dtype=float)
        rows = np.flatnonzero(info["stepped"] & running)
        k = buf.k[rows]
        while int(k.max(initial=0)) >= buf.T:
            buf.grow()
        buf.actions[rows, k] = action[rows]
        buf.tau[rows, k] = info[APPLIED_TORQUE_KEY][rows]
        buf.rewards[rows, k] = reward[rows]
        buf.us[rows, k] = elapsed_us / max(int(running.sum()), 1)
        if s is not None:
            s = np.asarray(s, dtype=float).reshape(-1, n)
            if s.shape[0] == B:
                buf.s[rows, k] = s[rows]
            else:
                buf.has_s[rows] = False
        else:
            buf.has_s[rows] = False
        buf.k[rows] = k + 1
        buf._states(rows, k + 1, obs, info)
        done_steps += rows.size
        if keep_infos:
            infos.extend(info["raw"])
        if on_step is not None:
            on_step(done_steps)
        if frame_every > 0 and int(buf.k[0]) % frame_every == 0:
            frames.append(venv.render())
        ended = rows[(term | trunc)[rows]]
        for i in ended:
            pos, seed = row_job[i]
            reason = None
            if term[i]:
                reason = (info["termination"][i] if "termination" in info
                          and info["termination"][i] is not None else "terminated")
            traces[pos] = _trace(buf, int(i), spec, layout, policy, scenario, seed,
                                 bool(term[i]), reason, infos, frames)
            row_job[i] = None
            running[i] = False
        start = np.zeros(B, dtype=bool)
        if ended.size and pending:
            rows_new = assign(ended)
            obs, start = restart(rows_new, obs)
            running |= start
    return [t for t in traces if t is not None]


def _trace(buf: _Buffers, i: int, spec: Any, layout: Any, policy: str, scenario: str,
           seed: int, terminated: bool, reason: str | None, infos: list[dict],
           frames: list[np.ndarray]) -> EpisodeTrace:
    T = int(buf.k[i])
    obs = buf.obs[i, : T + 1].copy()
    st = {key: v[i, : T + 1].copy() for key, v in buf.state.items()}
    return EpisodeTrace(
        policy=policy, scenario=scenario, seed=int(seed), dt=float(spec.control_dt),
        t=buf.t[i, : T + 1].copy(), obs=obs, actions=buf.actions[i, :T].copy(),
        q=st["q"], dq=st["dq"], q_ref=st["q_ref"], dq_ref=st["dq_ref"],
        q_hat=obs[:, layout["q"]] if "q" in layout else None,
        dq_hat=obs[:, layout["dq"]] if "dq" in layout else None,
        tau=buf.tau[i, :T].copy(), rewards=buf.rewards[i, :T].copy(),
        s=buf.s[i, :T].copy() if buf.has_s[i] and T > 0 else None,
        step_us=buf.us[i, :T].copy(), planned_steps=max(int(spec.max_steps), T),
        terminated=terminated, termination=reason, infos=list(infos), frames=list(frames),
        torque_limits=np.array(spec.torque_limits),
    )
