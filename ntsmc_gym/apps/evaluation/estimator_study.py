"""The estimators in closed loop: every observer under the same controllers, scenarios and
held-out seeds (the paper's comparison, MCSS-tuned fixed covariances vs the recursive
Sage-Husa UKF, plus the disturbance-augmented UKF and the oracle).

Rows per scenario (:func:`estimator_rows`):

* ``MCSS-tuned fixed``: the UKF with the shipped tuned covariances of that scenario
  (``ntsmc_gym/tuned/<robot>_<scenario>.json``); skipped where no file is shipped;
* ``MCSS-tuned augmented``: the augmented UKF with shipped tuned Q and R
  (``<robot>_<scenario>_augmented.json``), where one is shipped;
* ``Sage-Husa adaptive``: the ``"adaptive"`` observer (R estimated recursively);
* ``augmented (Sage-Husa R)``: the ``"augmented"`` observer, defaults;
* ``oracle``: the UKF told the true measurement covariance each step (analysis only).

Each episode is an ordinary evaluation episode (:mod:`.episodes`), so the estimation errors
(``est_rmse_q``, ``est_bias_dq``, ...) and the tracking metrics have the definitions of
:mod:`.metrics`. Controllers keep their default gains (``gains="default"``): tuned gains
were tuned with one observer and would favour it. ``disturbance_feedforward`` is each
policy's default, ``"auto"``: it cancels ``−d̂`` under the augmented observers only.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from ntsmc_gym.apps.tuning.ukf import tuned_path

from .episodes import DEFAULT_BATCH, EpisodeTask, EvalSettings, run_tasks
from .stats import summarize

__all__ = ["STUDY_METRICS", "estimator_rows", "estimator_study", "estimator_study_markdown"]

#: aggregated metrics (each as mean and sample std over seeds)
STUDY_METRICS = ("rmse", "est_rmse_q", "est_bias_q", "est_rmse_dq", "est_bias_dq",
                 "chattering_norm")


def estimator_rows(robot: str, scenario: str) -> dict[str, str]:
    """Row name -> observer (a ``make_observer`` name or a shipped tuned file) for
    ``scenario`` (module docstring)."""

    rows: dict[str, str] = {}
    fixed = tuned_path(robot, scenario)
    if fixed.is_file():
        rows["MCSS-tuned fixed"] = str(fixed)
    aug = tuned_path(robot, scenario, "augmented")
    if aug.is_file():
        rows["MCSS-tuned augmented"] = str(aug)
    rows["Sage-Husa adaptive"] = "adaptive"
    rows["augmented (Sage-Husa R)"] = "augmented"
    rows["oracle"] = "oracle"
    return rows


def estimator_study(scenarios: Sequence[str], policies: Sequence[str], seeds: Sequence[int],
                    robot: str = "puma560", episode_seconds: float | None = None,
                    workers: int = 1, progress: Callable[[int, int], None] | None = None,
                    batch: int = DEFAULT_BATCH,
                    env_options: tuple[tuple[str, Any], ...] = ()) -> dict[str, Any]:
    """Run every (scenario, estimator row, policy, seed) episode (the seeds of one
    (scenario, estimator, policy) ``batch`` at a time in lockstep); aggregate over seeds.
    ``env_options``: further environment knobs ``((name, value), ...)`` for every episode.

    Returns:
        ``{"rows": [{"scenario", "estimator", "policy", "n", "terminated",
        "<metric>", "<metric>_std" for each of STUDY_METRICS}], "episodes": [metrics...]}``;
        units rad, rad/s (RMSE over joints and steps; bias = the largest per-joint mean error).

    Raises:
        ValueError: an unknown scenario, policy or robot (from the first episode's setup).
    """
    tasks: list[EpisodeTask] = []
    keys: list[tuple[str, str, str]] = []
    for scenario in scenarios:
        for est, observer in estimator_rows(robot, scenario).items():
            settings = EvalSettings(robot=robot, observer=observer,
                                    episode_seconds=episode_seconds, gains="default",
                                    env_options=tuple(env_options))
            for policy in policies:
                for seed in seeds:
                    tasks.append(EpisodeTask(policy, scenario, int(seed), settings))
                    keys.append((scenario, est, policy))
    results = run_tasks(tasks, workers, progress, batch=batch)
    groups: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
    episodes = []
    for key, (metrics, _) in zip(keys, results, strict=True):
        metrics = {**metrics, "estimator": key[1]}
        groups.setdefault(key, []).append(metrics)
        episodes.append(metrics)
    rows = []
    for (scenario, est, policy), ms in groups.items():
        row: dict[str, Any] = {"scenario": scenario, "estimator": est, "policy": policy,
                               "n": len(ms), "terminated": sum(bool(m["terminated"]) for m in ms)}
        for key in STUDY_METRICS:
            mean, std, _ = summarize([m[key] for m in ms])
            row[key], row[key + "_std"] = mean, std
        rows.append(row)
    return {"rows": rows, "episodes": episodes}


def _pm(row: dict[str, Any], key: str, scale: float, digits: int) -> str:
    return f"{scale * row[key]:.{digits}f} ± {scale * row[key + '_std']:.{digits}f}"


def estimator_study_markdown(study: dict[str, Any]) -> str:
    """One Markdown table per scenario (mean ± sample std over seeds), the best tracking
    RMSE per policy in bold."""
    out: list[str] = []
    rows = study["rows"]
    for scenario in dict.fromkeys(r["scenario"] for r in rows):
        sub = [r for r in rows if r["scenario"] == scenario]
        best = {p: min(r["rmse"] for r in sub if r["policy"] == p) for p in
                dict.fromkeys(r["policy"] for r in sub)}
        out += [f"### `{scenario}`", "",
                "| estimator | policy | tracking RMSE (mrad) | q RMSE (mrad) | q bias (mrad) | "
                "q̇ RMSE (rad/s) | q̇ bias (rad/s) | chattering (norm.) | ended early |",
                "|---|---|---|---|---|---|---|---|---|"]
        for r in sorted(sub, key=lambda r: (r["policy"], r["rmse"])):
            track = _pm(r, "rmse", 1e3, 2)
            if r["rmse"] == best[r["policy"]]:
                track = f"**{track}**"
            out.append(
                f"| {r['estimator']} | {r['policy']} | {track} | {_pm(r, 'est_rmse_q', 1e3, 2)} | "
                f"{_pm(r, 'est_bias_q', 1e3, 2)} | {_pm(r, 'est_rmse_dq', 1, 4)} | "
                f"{_pm(r, 'est_bias_dq', 1, 4)} | {_pm(r, 'chattering_norm', 1, 1)} | "
                f"{r['terminated']}/{r['n']} |")
        out.append("")
    return "\n".join(out)
