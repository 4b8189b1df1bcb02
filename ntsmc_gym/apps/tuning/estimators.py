"""A tuned UKF next to its reference estimators on held-out episodes: :func:`compare_estimators`.

Every estimator replays the same recorded episodes (:mod:`.recording`) and is scored with the
tuning's metrics (:mod:`.cost`), so the rows differ only by the estimator.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from ntsmc_gym.rollout import make_env
from ntsmc_gym.wrappers import (
    AugmentedUKFObservation,
    OracleUKFObservation,
    UKFObservation,
    load_tuned_covariances,
    make_observer,
)

from .checks import check_seconds, check_seeds
from .cost import EstimatorFactory, FixedUKF, UKFTuningCost, episode_metrics
from .parameterization import CovarianceParameterization
from .recording import record_episodes

__all__ = ["METRIC_KEYS", "NAIVE_ROW", "check_comparison", "compare_estimators",
           "comparison_table"]

#: per-row metrics of :func:`compare_estimators` (each also with a ``_std`` twin)
METRIC_KEYS = ("rmse_q", "rmse_dq", "cost_rmse", "mean_nis", "diverged")
#: the row of the naive estimators the rmse cost is relative to
NAIVE_ROW = "raw q / low-passed FD dq"
#: largest factor of the mis-scaled rows (a variance off by more is no longer a tuning error)
MAX_OFF_FACTOR = 1e6


def _summary(metrics: list[dict[str, float]]) -> dict[str, float]:
    out: dict[str, float] = {}
    for key in METRIC_KEYS:
        vals = np.array([m[key] for m in metrics], dtype=float)
        out[key] = float(np.mean(vals))
        out[key + "_std"] = float(np.std(vals))
    return out


@dataclass(frozen=True)
class _FileUKF:
    """Estimator factory: the UKF (or augmented UKF) of a tuned file (``make_observer``)."""

    path: str

    def __call__(self, env: gym.Env) -> gym.Env:
        return make_observer(env, self.path)


def _estimators(path: str, off: float, others: Mapping[str, str | os.PathLike]
                ) -> dict[str, EstimatorFactory]:
    tc = load_tuned_covariances(path)
    if tc.filter != "ukf":
        raise ValueError(f"{path}: the compared file must tune the plain UKF (filter 'ukf'), "
                         f"got filter {tc.filter!r}; pass augmented files as further rows")
    q, r = tc.Q_diag, tc.R_diag

    def fixed(qd: np.ndarray, rd: np.ndarray) -> FixedUKF:
        return FixedUKF(tuple(map(float, qd)), tuple(map(float, rd)))

    rows: dict[str, EstimatorFactory] = {
        "MCSS-tuned": _FileUKF(path),
        "adaptive (Sage-Husa R)": lambda e: UKFObservation(e, covariances="adaptive"),
        "oracle (true R, default Q)": lambda e: OracleUKFObservation(e),
        "oracle R + tuned Q": lambda e: OracleUKFObservation(e, Q=q),
        "fixed default": lambda e: UKFObservation(e, covariances="fixed"),
        "augmented (Sage-Husa R)": lambda e: AugmentedUKFObservation(e),
        f"tuned Q,R x{off:g}": fixed(q * off, r * off),
        f"tuned Q,R /{off:g}": fixed(q / off, r / off),
        f"tuned Q x{off:g}": fixed(q * off, r),
        f"tuned R x{off:g}": fixed(q, r * off),
    }
    for name, other in others.items():
        rows[str(name)] = _FileUKF(os.fspath(other))
    return rows


def check_comparison(tuned: str | os.PathLike, others: Mapping[str, str | os.PathLike],
                     seeds: Sequence[int], robot: str, scenario: str, episode_seconds: float,
                     off_factor: float, **overrides: Any) -> tuple[int, ...]:
    """Validate :func:`compare_estimators`' inputs without recording anything; the seeds.

    Builds the env once (robot, scenario, options) and a UKF from every tuned file on it,
    so a file of the wrong size fails here.

    Raises:
        ValueError / FileNotFoundError: naming the bad file, seed, duration, factor or option.
    """

    seeds = check_seeds(seeds)
    check_seconds(episode_seconds)
    if isinstance(off_factor, bool) or not isinstance(off_factor, int | float) or not (
            math.isfinite(off_factor) and 1 < off_factor <= MAX_OFF_FACTOR):
        raise ValueError(f"off_factor={off_factor!r} must be a number > 1 and <= "
                         f"{MAX_OFF_FACTOR:g} (the mis-scaled rows multiply and divide the "
                         "tuned variances by it)")
    paths = [os.fspath(tuned), *(os.fspath(p) for p in others.values())]
    for p in paths:
        load_tuned_covariances(p)
    env = make_env(robot, scenario, "none", episode_seconds=episode_seconds, **overrides)
    try:
        for p in paths:
            make_observer(env, p)
    finally:
        env.close()
    return seeds


def compare_estimators(tuned: str | os.PathLike, seeds: Sequence[int] = tuple(range(100, 110)),
                       robot: str = "puma560", scenario: str = "noise",
                       episode_seconds: float = 4.0, off_factor: float = 100.0,
                       others: Mapping[str, str | os.PathLike] | None = None,
                       **overrides: Any) -> dict[str, dict[str, float]]:
    """Estimation accuracy of a tuned UKF and its reference filters, same data for all.

    Episodes (``seeds``: use seeds not in the tuning set) are recorded once and replayed
    through every estimator:

    * ``MCSS-tuned``: ``UKFObservation(env, covariances=tuned)``;
    * ``adaptive (Sage-Husa R)``: ``UKFObservation(env, "adaptive")`` (default Q);
    * ``oracle (true R, default Q)``: :class:`~ntsmc_gym.wrappers.OracleUKFObservation`
      (true R from ``info`` each step): analysis only;
    * ``oracle R + tuned Q``: the oracle's true R with the tuned Q (isolates R);
    * ``fixed default``: ``UKFObservation(env, "fixed")``;
    * ``augmented (Sage-Husa R)``: :class:`~ntsmc_gym.wrappers.AugmentedUKFObservation`
      with its defaults (state ``[q, dq, d]``);
    * ``tuned Q,R x{off}`` / ``/{off}``: tuned Q and R both multiplied / divided by
      ``off_factor`` (same Q/R ratio: mostly a change of the initial transient, since P0
      follows R); ``tuned Q x{off}``, ``tuned R x{off}``: one of them off (the gain is off);
    * ``others``: further tuned files, ``{row name: path}``;
    * :data:`NAIVE_ROW`: the measured q and the data controller's low-passed finite
      difference (the references of the rmse cost, whose cost is 1 by definition).

    Returns:
        ``{row: {"rmse_q", "rmse_dq", "cost_rmse", "mean_nis", "diverged"} and their
        ``_std``}``: mean and std over episodes (RMSE in rad and rad/s over joints and steps).

    Raises:
        ValueError / FileNotFoundError: bad inputs (:func:`check_comparison`), before any work.
    """
    others = dict(others or {})
    seeds = check_comparison(tuned, others, seeds, robot, scenario, episode_seconds,
                             off_factor, **overrides)
    episodes = record_episodes(seeds, robot, scenario, float(episode_seconds), **overrides)
    spec = episodes[0].spec
    fun = UKFTuningCost(episodes, CovarianceParameterization.for_spec(spec, "joint"), "rmse")
    rows = _estimators(os.fspath(tuned), float(off_factor), others)
    results = {name: _summary(fun.runs(fac)) for name, fac in rows.items()}
    naive = [episode_metrics(ep, {"q_hat": ep.z, "dq_hat": ep.dq_fd, "nis": np.array([]),
                                  "diverged": False}) for ep in episodes]
    results[NAIVE_ROW] = _summary(naive)
    return results


def comparison_table(results: Mapping[str, Mapping[str, float]], reference: str = "oracle"
                     ) -> str:
    """Markdown table of :func:`compare_estimators` output, with cost ratios to the first row
    whose name starts with ``reference``."""
    ref_name = next((k for k in results if k.startswith(reference)), None)
    ref = results[ref_name] if ref_name else None
    lines = [
        "| estimator | RMSE q (mrad) | RMSE dq (rad/s) | cost (rmse) | mean NIS | "
        f"cost / {reference} |",
        "|---|---|---|---|---|---|",
    ]
    for name, r in results.items():
        ratio = r["cost_rmse"] / ref["cost_rmse"] if ref else math.nan
        nis = "n/a" if not np.isfinite(r["mean_nis"]) else f"{r['mean_nis']:.2f}"
        lines.append(
            f"| {name} | {1e3 * r['rmse_q']:.3f} ± {1e3 * r['rmse_q_std']:.3f} | "
            f"{r['rmse_dq']:.4f} ± {r['rmse_dq_std']:.4f} | {r['cost_rmse']:.4f} | {nis} | "
            f"{ratio:.3f} |"
        )
    return "\n".join(lines) + "\n"
