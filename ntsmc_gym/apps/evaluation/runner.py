"""The episode runner: any predictor, over seeds and scenarios, serial or in processes.

One episode (:func:`run_episode`) records, per control step ``k`` (time ``t_k = k·dt``):
the truth ``info["q"]``, ``info["dq"]``; the estimate (the observation's ``q``/``dq`` where
the layout has them); the reference; the torque applied during step ``k`` (N·m); the
sliding variable after ``predict`` (``policy.sliding_variable``, where there is one); and
the wall time of ``predict`` alone (µs). States are sampled at ``t_0 .. t_T`` (T+1 rows),
torques per step (T rows).

Episodes that end early (joint limit or non-finite state): tracking metrics hold the last
tracking error until the planned end of the episode (a crashed arm is not rewarded with a
short average), so the settling time is the planned duration unless the held error is inside
the band; effort and chattering cover the steps run.

:func:`run_tasks` runs a list of :class:`EpisodeTask` serially or with a
``ProcessPoolExecutor`` (``spawn``); every task builds its own env and a fresh policy, so the
metrics do not depend on the number of workers (only ``step_time_us``, a timing, does).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from multiprocessing import get_context
from typing import Any

import gymnasium as gym
import numpy as np

from . import metrics as M
from .predictors import make_predictor

__all__ = [
    "EpisodeTask",
    "EpisodeTrace",
    "EvalSettings",
    "episode_metrics",
    "make_env",
    "run_episode",
    "run_task",
    "run_tasks",
]


@dataclass(frozen=True)
class EvalSettings:
    """Everything but policy, scenario and seed.

    Attributes:
        robot: ``"puma560"``, ``"ur5"`` or a URDF path.
        observer: ``make_observer`` name (``"adaptive"`` default) or a tuned ``.json``.
        episode_seconds: episode length, s (``None``: the scenario's default).
        delta: settling band, rad.
        env_options: further environment keywords as ``((name, value), ...)``.
    """

    robot: str = "puma560"
    observer: str = "adaptive"
    episode_seconds: float | None = None
    delta: float = M.SETTLING_DELTA
    env_options: tuple[tuple[str, Any], ...] = ()

    def env_kwargs(self, scenario: str) -> dict[str, Any]:
        kw: dict[str, Any] = dict(robot=self.robot, scenario=scenario, **dict(self.env_options))
        if self.episode_seconds is not None:
            kw["episode_seconds"] = float(self.episode_seconds)
        return kw


def make_env(scenario: str, settings: EvalSettings, render_mode: str | None = None) -> gym.Env:
    """``make_observer(gym.make(ENV_ID, ...), settings.observer)``."""
    import ntsmc_gym  # noqa: F401 - registers the env id
    from ntsmc_gym import ENV_ID
    from ntsmc_gym.envs.scenarios import SCENARIOS
    from ntsmc_gym.wrappers import make_observer

    if scenario not in SCENARIOS:
        raise ValueError(f"unknown scenario {scenario!r}: expected one of {list(SCENARIOS)}")
    env = gym.make(ENV_ID, render_mode=render_mode, **settings.env_kwargs(scenario))
    return make_observer(env, settings.observer)


@dataclass
class EpisodeTrace:
    """One episode's record (shapes: T steps run, n joints). Units rad, rad/s, N·m, s, µs."""

    policy: str
    scenario: str
    seed: int
    dt: float
    t: np.ndarray            # (T+1,)
    q: np.ndarray            # (T+1, n) true
    dq: np.ndarray           # (T+1, n) true
    q_ref: np.ndarray        # (T+1, n)
    dq_ref: np.ndarray       # (T+1, n)
    q_hat: np.ndarray | None   # (T+1, n) estimate (observation), None if absent
    dq_hat: np.ndarray | None  # (T+1, n)
    tau: np.ndarray          # (T, n) applied
    s: np.ndarray | None     # (T, n) sliding variable
    step_us: np.ndarray      # (T,) predict time
    planned_steps: int
    terminated: bool = False
    termination: str | None = None
    frames: list[np.ndarray] = field(default_factory=list, repr=False)

    @property
    def n_steps(self) -> int:
        return int(self.tau.shape[0])


def run_episode(predictor: Any, env: gym.Env, seed: int, *, policy: str = "policy",
                scenario: str = "", frame_every: int = 0) -> EpisodeTrace:
    """Run one episode of ``predictor`` on ``env`` from ``reset(seed=seed)``.

    ``frame_every > 0`` also keeps ``env.render()`` every that many steps (rgb_array env).
    """
    layout = env.get_wrapper_attr("obs_layout")
    base = env.unwrapped
    dt = float(base.control_dt)
    planned = int(getattr(base, "max_steps", 0))
    obs, info = env.reset(seed=int(seed))
    ts, qs, dqs, qr, dqr, qh, dqh = [], [], [], [], [], [], []
    taus, ss, us = [], [], []
    frames: list[np.ndarray] = []

    def record(o: np.ndarray, inf: dict) -> None:
        ts.append(float(inf["t"]))
        qs.append(np.asarray(inf["q"], dtype=float))
        dqs.append(np.asarray(inf["dq"], dtype=float))
        qr.append(np.asarray(inf["q_ref"], dtype=float))
        dqr.append(np.asarray(inf["dq_ref"], dtype=float))
        o = np.asarray(o, dtype=float)
        if "q" in layout:
            qh.append(o[layout["q"]])
        if "dq" in layout:
            dqh.append(o[layout["dq"]])

    record(obs, info)
    if frame_every > 0:
        frames.append(env.render())
    terminated, reason = False, None
    k = 0
    while True:
        t0 = time.perf_counter_ns()
        action, _ = predictor.predict(obs, state=None, episode_start=np.array([k == 0]),
                                      deterministic=True)
        us.append((time.perf_counter_ns() - t0) * 1e-3)
        s = getattr(predictor, "sliding_variable", None)
        if s is not None:
            ss.append(np.asarray(s, dtype=float).reshape(-1))
        obs, _, term, trunc, info = env.step(np.asarray(action, dtype=np.float32).reshape(-1))
        taus.append(np.asarray(info["tau"], dtype=float))
        record(obs, info)
        k += 1
        if frame_every > 0 and k % frame_every == 0:
            frames.append(env.render())
        if term:
            terminated, reason = True, info.get("termination", "terminated")
            break
        if trunc:
            break
    stack = np.asarray
    return EpisodeTrace(
        policy=policy, scenario=scenario, seed=int(seed), dt=dt, t=stack(ts), q=stack(qs),
        dq=stack(dqs), q_ref=stack(qr), dq_ref=stack(dqr),
        q_hat=stack(qh) if len(qh) == len(qs) else None,
        dq_hat=stack(dqh) if len(dqh) == len(qs) else None,
        tau=stack(taus), s=stack(ss) if len(ss) == len(taus) and ss else None,
        step_us=stack(us), planned_steps=max(planned, len(taus)), terminated=terminated,
        termination=reason, frames=frames,
    )


def _finite_rmse(a: np.ndarray) -> float:
    if not np.all(np.isfinite(a)):
        return float("inf")
    return float(np.sqrt(np.mean(a * a)))


def episode_metrics(tr: EpisodeTrace, delta: float = M.SETTLING_DELTA) -> dict[str, Any]:
    """The metrics of one episode (definitions in :mod:`ntsmc_gym.apps.evaluation.metrics`)."""
    e = tr.q - tr.q_ref
    if tr.terminated and tr.planned_steps + 1 > e.shape[0]:
        pad = np.repeat(e[-1:], tr.planned_steps + 1 - e.shape[0], axis=0)
        e_full = np.concatenate([e, pad])
    else:
        e_full = e
    if not np.all(np.isfinite(e_full)):
        e_full = np.nan_to_num(e_full, nan=np.pi, posinf=np.pi, neginf=-np.pi)
    out: dict[str, Any] = {
        "policy": tr.policy,
        "scenario": tr.scenario,
        "seed": tr.seed,
        "rmse": M.rmse(e_full),
        "max_abs_error": M.max_abs_error(e_full),
        "settling_time": M.settling_time(e_full, tr.dt, delta),
        "settled": bool(np.isfinite(M.settling_time(e_full, tr.dt, delta, cap=False))),
        "effort": M.control_effort(tr.tau, tr.dt),
        "chattering": M.chattering(tr.tau, tr.dt),
        "est_rmse_q": (_finite_rmse(tr.q_hat - tr.q) if tr.q_hat is not None
                       else float("nan")),
        "est_rmse_dq": (_finite_rmse(tr.dq_hat - tr.dq) if tr.dq_hat is not None
                        else float("nan")),
        "step_time_us": float(np.mean(tr.step_us)),
        "rmse_joint": M.rmse_per_joint(e_full).tolist(),
        "steps": tr.n_steps,
        "planned_steps": tr.planned_steps,
        "terminated": bool(tr.terminated),
        "termination": tr.termination,
    }
    return out


@dataclass(frozen=True)
class EpisodeTask:
    """One unit of work: a policy name or checkpoint path, a scenario, a seed."""

    policy: str
    scenario: str
    seed: int
    settings: EvalSettings
    keep_trace: bool = False
    label: str | None = None


def run_task(task: EpisodeTask) -> tuple[dict[str, Any], EpisodeTrace | None]:
    """Build env + fresh predictor, run the episode, return ``(metrics, trace or None)``."""
    env = make_env(task.scenario, task.settings)
    try:
        predictor = make_predictor(task.policy, env)
        label = task.label or task.policy
        tr = run_episode(predictor, env, task.seed, policy=label, scenario=task.scenario)
    finally:
        env.close()
    return episode_metrics(tr, task.settings.delta), (tr if task.keep_trace else None)


def _init_worker() -> None:
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover
        pass


def run_tasks(tasks: Sequence[EpisodeTask], workers: int = 1,
              progress: Callable[[int, int], None] | None = None
              ) -> list[tuple[dict[str, Any], EpisodeTrace | None]]:
    """Run ``tasks`` (results in task order). ``workers > 1``: a spawn process pool."""
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be a positive integer, got {workers!r}")
    tasks = list(tasks)
    _init_worker()
    results: list[tuple[dict[str, Any], EpisodeTrace | None]] = []
    if workers == 1 or len(tasks) <= 1:
        for i, task in enumerate(tasks):
            results.append(run_task(task))
            if progress is not None:
                progress(i + 1, len(tasks))
        return results
    with ProcessPoolExecutor(max_workers=min(workers, len(tasks)), mp_context=get_context("spawn"),
                             initializer=_init_worker) as pool:
        for i, res in enumerate(pool.map(run_task, tasks, chunksize=1)):
            results.append(res)
            if progress is not None:
                progress(i + 1, len(tasks))
    return results


def summarize(values: Sequence[float]) -> tuple[float, float, int]:
    """``(mean, std, n_finite)`` over finite values (population std); NaNs if none."""
    a = np.asarray([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    if a.size == 0:
        return float("nan"), float("nan"), 0
    return float(a.mean()), float(a.std()), int(a.size)
