"""Evaluation episodes: a policy name, a scenario and a seed in, the metrics of one
:func:`ntsmc_gym.rollout.rollout` out.

Episodes that end early (joint limit or non-finite state): tracking metrics hold the last
tracking error until the planned end of the episode (a crashed arm is not rewarded with a
short average), so the settling time is the planned duration unless the held error is inside
the band; effort and chattering cover the steps run.

:func:`run_tasks` runs a list of :class:`EpisodeTask` serially or in processes
(:func:`ntsmc_gym.apps.jobs.run_jobs`); every task builds its own env and a fresh policy, so
the metrics do not depend on the number of workers (only ``step_time_us``, a timing, does).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from ntsmc_gym.apps.jobs import run_jobs
from ntsmc_gym.rollout import EpisodeTrace, rollout
from ntsmc_gym.rollout import make_env as rollout_make_env

from . import metrics as M
from .predictors import make_predictor, resolve_gains
from .stats import summarize  # noqa: F401 - re-exported for plots and summary

__all__ = [
    "EpisodeTask",
    "EpisodeTrace",
    "EvalSettings",
    "episode_metrics",
    "make_env",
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
        gains: controller gains, ``"tuned"`` (shipped tuned files where they exist, else the
            defaults), ``"default"`` or a directory of gains files
            (:func:`~ntsmc_gym.apps.evaluation.predictors.resolve_gains`).
    """

    robot: str = "puma560"
    observer: str = "adaptive"
    episode_seconds: float | None = None
    delta: float = M.SETTLING_DELTA
    env_options: tuple[tuple[str, Any], ...] = ()
    gains: str = "tuned"

    def env_kwargs(self, scenario: str) -> dict[str, Any]:
        kw: dict[str, Any] = dict(robot=self.robot, scenario=scenario, **dict(self.env_options))
        if self.episode_seconds is not None:
            kw["episode_seconds"] = float(self.episode_seconds)
        return kw


def make_env(scenario: str, settings: EvalSettings, render_mode: str | None = None) -> gym.Env:
    """The evaluation env of ``scenario``: :func:`ntsmc_gym.rollout.make_env` with
    ``settings``' robot, observer and options."""
    kw = settings.env_kwargs(scenario)
    return rollout_make_env(kw.pop("robot"), kw.pop("scenario"), settings.observer,
                            render_mode=render_mode, **kw)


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
        "chattering_norm": (M.chattering_normalized(tr.tau, tr.dt, tr.torque_limits)
                            if tr.torque_limits is not None else float("nan")),
        "hf_power_share": (M.hf_power_share(tr.tau, tr.dt, tr.torque_limits)
                           if tr.torque_limits is not None else float("nan")),
        "rmse_transient": M.window_rmse(e_full, tr.dt, 0.0, M.TRANSIENT_SECONDS),
        "rmse_steady": M.window_rmse(e_full, tr.dt, M.TRANSIENT_SECONDS),
        "est_rmse_q": (_finite_rmse(tr.q_hat - tr.q) if tr.q_hat is not None
                       else float("nan")),
        "est_rmse_dq": (_finite_rmse(tr.dq_hat - tr.dq) if tr.dq_hat is not None
                        else float("nan")),
        "est_bias_q": (M.estimation_bias(tr.q_hat, tr.q) if tr.q_hat is not None
                       else float("nan")),
        "est_bias_dq": (M.estimation_bias(tr.dq_hat, tr.dq) if tr.dq_hat is not None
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
        params, source = resolve_gains(task.policy, task.settings.robot, task.scenario,
                                       task.settings.gains)
        predictor = make_predictor(task.policy, env, params)
        label = task.label or task.policy
        tr = rollout(env, predictor, task.seed, policy=label, scenario=task.scenario)
    finally:
        env.close()
    metrics = episode_metrics(tr, task.settings.delta)
    metrics["gains"] = source
    return metrics, (tr if task.keep_trace else None)


def run_tasks(tasks: Sequence[EpisodeTask], workers: int | None = 1,
              progress: Callable[[int, int], None] | None = None, *, backend: str = "local",
              address: str | None = None
              ) -> list[tuple[dict[str, Any], EpisodeTrace | None]]:
    """Run ``tasks`` (results in task order, independent of ``workers`` and of ``backend``,
    ``"local"`` processes or ``"ray"`` tasks at ``address``; see
    :func:`ntsmc_gym.apps.jobs.run_jobs`)."""
    return run_jobs(run_task, tasks, workers, progress, backend=backend, address=address)
