"""Evaluation episodes: a policy name, a scenario and a seed in, the metrics of one
:func:`ntsmc_gym.rollout.rollout` out.

Episodes that end early (joint limit or non-finite state): tracking metrics hold the last
tracking error until the planned end of the episode (a crashed arm is not rewarded with a
short average), so the settling time is the planned duration unless the held error is inside
the band; effort and chattering cover the steps run.

:func:`run_tasks` runs a list of :class:`EpisodeTask` serially or in processes
(:func:`ntsmc_gym.apps.jobs.run_jobs`). Consecutive tasks of the same policy, scenario and
settings are grouped into :class:`BatchTask` s of at most ``batch`` episodes, each run in one
vector env (:func:`ntsmc_gym.rollout.make_vector_env`, B rows in lockstep, a batched observer
and one predictor whose per-row memory is reset at every episode start): every episode equals
the same seed run alone, so the metrics depend neither on the number of workers nor on the
batch size (only ``step_time_us``, a timing, does). A batch never mixes policies.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ntsmc_gym.apps.jobs import run_jobs
from ntsmc_gym.apps.limits import DEFAULT_BATCH, MAX_BATCH_SECONDS
from ntsmc_gym.envs.scenarios import ArmTrackingConfig
from ntsmc_gym.policies import make_policy
from ntsmc_gym.rollout import EpisodeTrace, make_vector_env, rollout

from . import metrics as M
from .predictors import make_predictor
from .resolved import ResolvedPolicy, resolve_policy
from .settings import EvalSettings, make_env
from .stats import summarize  # noqa: F401 - re-exported for plots and summary

if TYPE_CHECKING:
    from stable_baselines3.common.type_aliases import PolicyPredictor

__all__ = [
    "DEFAULT_BATCH",
    "MAX_BATCH_SECONDS",
    "BatchTask",
    "EpisodeTask",
    "EpisodeTrace",
    "EvalSettings",
    "episode_metrics",
    "make_env",
    "run_batch",
    "run_task",
    "run_tasks",
]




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
    """One unit of work: a policy, a scenario, a seed.

    ``policy`` is a :class:`~.resolved.ResolvedPolicy` (``compare`` and ``evaluate`` resolve
    every cell once, :func:`~.resolved.resolve_run`); a name or checkpoint path is resolved
    here, at construction, in the calling process."""

    policy: ResolvedPolicy
    scenario: str
    seed: int
    settings: EvalSettings
    keep_trace: bool = False
    label: str | None = None

    def __post_init__(self) -> None:
        if isinstance(self.policy, str):
            object.__setattr__(self, "policy",
                               resolve_policy(self.policy, self.scenario, self.settings))
        elif not isinstance(self.policy, ResolvedPolicy):
            raise ValueError(f"policy must be a name or a ResolvedPolicy, got {self.policy!r}")
        elif self.policy.scenario != self.scenario:
            raise ValueError(f"policy {self.policy.name!r} was resolved for scenario "
                             f"{self.policy.scenario!r}, not {self.scenario!r}")


def predictor_for(policy: ResolvedPolicy, env: Any) -> PolicyPredictor:
    """Build what ``policy`` describes on ``env`` (no lookup: the gains are in it)."""
    if policy.kind == "controller":
        return make_policy(policy.name, env, **policy.gains())
    return make_predictor(policy.name, env)


def run_task(task: EpisodeTask) -> tuple[dict[str, Any], EpisodeTrace | None]:
    """Build env + fresh predictor, run the episode, return ``(metrics, trace or None)``."""
    env = make_env(task.scenario, task.settings)
    try:
        predictor = predictor_for(task.policy, env)
        label = task.label or task.policy.label
        tr = rollout(env, predictor, task.seed, policy=label, scenario=task.scenario)
    finally:
        env.close()
    metrics = episode_metrics(tr, task.settings.delta)
    metrics["gains"] = task.policy.gains_source
    return metrics, (tr if task.keep_trace else None)


@dataclass(frozen=True)
class BatchTask:
    """Episodes of one policy on one scenario, run B at a time in one vector env.

    ``keep`` (one flag per seed) says which traces to return."""

    policy: ResolvedPolicy
    scenario: str
    seeds: tuple[int, ...]
    settings: EvalSettings
    keep: tuple[bool, ...]
    label: str | None = None


def run_batch(task: BatchTask) -> list[tuple[dict[str, Any], EpisodeTrace | None]]:
    """Build one vector env of ``len(task.seeds)`` rows (the single env for one seed) and one
    predictor, run every seed (:func:`ntsmc_gym.rollout.rollout`), return ``(metrics, trace
    or None)`` per seed."""
    kw = task.settings.env_kwargs(task.scenario)
    robot, scenario = kw.pop("robot"), kw.pop("scenario")
    if len(task.seeds) == 1:
        venv = make_env(task.scenario, task.settings)
    else:
        venv = make_vector_env(robot, scenario, task.settings.observer,
                               num_envs=len(task.seeds), **kw)
    try:
        predictor = predictor_for(task.policy, venv)
        traces = rollout(venv, predictor, list(task.seeds),
                         policy=task.label or task.policy.label, scenario=task.scenario)
    finally:
        venv.close()
    out = []
    for tr, keep in zip(traces, task.keep, strict=True):
        metrics = episode_metrics(tr, task.settings.delta)
        metrics["gains"] = task.policy.gains_source
        out.append((metrics, tr if keep else None))
    return out


def _batches(tasks: Sequence[EpisodeTask], batch: int, workers: int) -> list[BatchTask]:
    """Runs of consecutive tasks with the same policy, scenario, settings and label, cut into
    near-equal batches of at most ``batch`` seeds (smaller when that keeps ``workers`` busy)."""
    runs: list[list[EpisodeTask]] = []
    for t in tasks:
        key = (t.policy, t.scenario, t.settings, t.label)
        if runs and (runs[-1][0].policy, runs[-1][0].scenario, runs[-1][0].settings,
                     runs[-1][0].label) == key:
            runs[-1].append(t)
        else:
            runs.append([t])
    size = batch
    if workers > 1 and len(runs) < workers:  # few runs: split them so every worker has work
        size = max(1, min(batch, -(-max(len(r) for r in runs) * len(runs) // workers)))
    out = []
    for run in runs:
        parts = -(-len(run) // size)
        step = -(-len(run) // parts)
        for i in range(0, len(run), step):
            chunk = run[i: i + step]
            first = chunk[0]
            out.append(BatchTask(first.policy, first.scenario, tuple(t.seed for t in chunk),
                                 first.settings, tuple(t.keep_trace for t in chunk),
                                 first.label))
    return out


def run_tasks(tasks: Sequence[EpisodeTask], workers: int | None = 1,
              progress: Callable[[int, int], None] | None = None, *, backend: str = "local",
              address: str | None = None, batch: int = DEFAULT_BATCH
              ) -> list[tuple[dict[str, Any], EpisodeTrace | None]]:
    """Run ``tasks`` in batches of at most ``batch`` episodes (see the module doc); results
    in task order, independent of ``workers``, ``batch`` and ``backend`` (``"local"``
    processes or ``"ray"`` tasks at ``address``; :func:`ntsmc_gym.apps.jobs.run_jobs`).
    ``progress(done, total)`` counts episodes."""
    if isinstance(batch, bool) or not isinstance(batch, int) or batch < 1:
        raise ValueError(f"batch must be a positive integer, got {batch!r}")
    if not tasks:
        return []
    default = ArmTrackingConfig.__dataclass_fields__["episode_seconds"].default
    seconds = max(float(t.settings.episode_seconds or default) for t in tasks)
    batch = max(1, min(batch, int(MAX_BATCH_SECONDS // seconds)))
    batches = _batches(tasks, batch, int(workers or 1))
    sizes = [len(b.seeds) for b in batches]
    done_at = np.cumsum(sizes)

    def count(done: int, total: int) -> None:
        if progress is not None:
            progress(int(done_at[done - 1]) if done else 0, int(done_at[-1]))

    results = run_jobs(run_batch, batches, workers, count if progress else None,
                       backend=backend, address=address)
    return [r for part in results for r in part]
