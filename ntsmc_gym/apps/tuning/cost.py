"""The UKF tuning cost: replay recorded episodes through a candidate filter and score it.

Every candidate (Q, R) replays exactly the same recorded measurements and applied torques
(:mod:`.recording`) through the :class:`~ntsmc_gym.wrappers.UKFObservation` (or
:class:`~ntsmc_gym.wrappers.AugmentedUKFObservation`) the controllers use, so the cost is a
deterministic function of the decision vector. The data-collection controller does not use
the estimate, so the scored trajectories do not depend on the candidate; a filter that is
good on this data is then used in closed loop.

``cost="rmse"`` (truth from ``info``): per episode,
``J = 0.5 (RMSE(q_hat - q) / RMSE(z - q) + RMSE(dq_hat - dq) / RMSE(v_fd - dq))``: the fraction
of the error of the naive estimators that remains (the raw measurement ``z`` for q, the data
controller's low-passed finite difference ``v_fd`` for dq), RMSE over all joints and steps,
then the mean over episodes. Both terms are dimensionless and weigh a relative improvement of
position and velocity equally.

``cost="nis"`` (truth-free): ``|mean NIS - dim z|`` over all steps of all episodes; a consistent
filter has E[NIS] = dim z.

A filter that produces a non-finite estimate, raises, or has to be re-initialized gets the
large finite cost :data:`DIVERGED_COST` (the optimizer can still rank it).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from ntsmc_gym.spec import task_spec
from ntsmc_gym.wrappers import AugmentedUKFObservation, UKFObservation

from .parameterization import CovarianceParameterization
from .recording import EpisodeRecord, ReplayEnv

__all__ = ["COSTS", "DIVERGED_COST", "FixedAugmentedUKF", "FixedUKF", "UKFTuningCost",
           "episode_metrics", "replay_estimator"]

#: cost of a diverged or non-finite run (large, finite, so the optimizer can rank it)
DIVERGED_COST = 1e6
#: the tuning cost kinds
COSTS = ("rmse", "nis")

#: builds an estimator wrapper on an env (``ReplayEnv`` here); if it returns a
#: :class:`~ntsmc_gym.wrappers.UKFObservation`, its filter's NIS and re-initializations are read
EstimatorFactory = Callable[[gym.Env], gym.Env]


@dataclass(frozen=True)
class FixedUKF:
    """Picklable estimator factory: ``UKFObservation`` with fixed diagonal Q (2n,) and R."""

    Q_diag: tuple[float, ...]
    R_diag: tuple[float, ...]

    def __call__(self, env: gym.Env) -> gym.Env:
        return UKFObservation(env, covariances="fixed", Q=np.asarray(self.Q_diag),
                              R=np.asarray(self.R_diag))


@dataclass(frozen=True)
class FixedAugmentedUKF:
    """Picklable estimator factory: ``AugmentedUKFObservation`` with fixed diagonal Q (3n,),
    state ``[q, dq, d]``, and fixed R."""

    Q_diag: tuple[float, ...]
    R_diag: tuple[float, ...]

    def __call__(self, env: gym.Env) -> gym.Env:
        return AugmentedUKFObservation(env, covariances="fixed", Q=np.asarray(self.Q_diag),
                                       R=np.asarray(self.R_diag))


def replay_estimator(episode: EpisodeRecord, make_estimator: EstimatorFactory
                     ) -> dict[str, Any]:
    """Run the estimator ``make_estimator(ReplayEnv(episode))`` over a recorded episode.

    Returns ``q_hat``, ``dq_hat`` ((T+1, n)), ``nis`` ((T,) for a UKF, else empty) and
    ``diverged`` (the filter raised, produced non-finite values or was re-initialized).
    """

    n, t = episode.spec.n_joints, episode.n_steps + 1
    try:
        est = make_estimator(ReplayEnv(episode))
        ukf = est if isinstance(est, UKFObservation) else None
        lay = task_spec(est).obs_layout
        obs, _ = est.reset(seed=episode.seed)
        qs, dqs, nis = [obs[lay["q"]]], [obs[lay["dq"]]], []
        for action in episode.actions:
            obs, *_ = est.step(action)
            qs.append(obs[lay["q"]])
            dqs.append(obs[lay["dq"]])
            if ukf is not None:
                nis.append(float(ukf.ukf.nis))
                if not np.all(np.isfinite(ukf.ukf.x)):
                    raise FloatingPointError("non-finite state estimate")
        q_hat, dq_hat = np.array(qs, dtype=float), np.array(dqs, dtype=float)
        reinit = ukf is not None and ukf.n_reinit > 0
        diverged = reinit or not (np.all(np.isfinite(q_hat)) and np.all(np.isfinite(dq_hat)))
    except (FloatingPointError, np.linalg.LinAlgError, OverflowError):
        q_hat, dq_hat = np.full((t, n), np.nan), np.full((t, n), np.nan)
        nis, diverged = [], True
    return {"q_hat": q_hat, "dq_hat": dq_hat, "nis": np.array(nis), "diverged": diverged}


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def episode_metrics(episode: EpisodeRecord, run: dict[str, Any]) -> dict[str, float]:
    """RMSE of q (rad) and dq (rad/s), the naive estimators' RMSE, the rmse cost, mean NIS."""
    naive_q = _rms(episode.z - episode.q)
    naive_dq = _rms(episode.dq_fd - episode.dq)
    base = {"naive_rmse_q": naive_q, "naive_rmse_dq": naive_dq}
    if run["diverged"]:
        return {"rmse_q": math.inf, "rmse_dq": math.inf, **base, "cost_rmse": DIVERGED_COST,
                "mean_nis": math.inf, "diverged": 1.0}
    rq = _rms(run["q_hat"] - episode.q)
    rdq = _rms(run["dq_hat"] - episode.dq)
    cost = 0.5 * (rq / naive_q + rdq / naive_dq)
    nis = run["nis"]
    nis = nis[np.isfinite(nis)] if nis.size else nis
    return {"rmse_q": rq, "rmse_dq": rdq, **base,
            "cost_rmse": float(min(cost, DIVERGED_COST)) if np.isfinite(cost) else DIVERGED_COST,
            "mean_nis": float(np.mean(nis)) if nis.size else math.nan, "diverged": 0.0}


class UKFTuningCost:
    """Picklable cost ``theta (dim,) -> float`` (one evaluation = a replay of every episode).

    Args:
        episodes: recorded episodes (:func:`~.recording.record_episodes`), all of one env.
        parameterization: decision vector <-> (Q_diag, R_diag).
        cost: ``"rmse"`` or ``"nis"`` (module docstring).
    """

    def __init__(self, episodes: Sequence[EpisodeRecord],
                 parameterization: CovarianceParameterization, cost: str = "rmse") -> None:
        if cost not in COSTS:
            raise ValueError(f"cost={cost!r}: expected one of {list(COSTS)}")
        if not episodes:
            raise ValueError("episodes must not be empty")
        self.episodes = list(episodes)
        self.param = parameterization
        self.cost = cost

    @property
    def dim_z(self) -> int:
        return self.param.n * (2 if self.param.measures_velocity else 1)

    def runs(self, make_estimator: EstimatorFactory) -> list[dict[str, float]]:
        """Per-episode :func:`episode_metrics` of an estimator factory."""
        return [episode_metrics(ep, replay_estimator(ep, make_estimator))
                for ep in self.episodes]

    def score(self, metrics: list[dict[str, float]]) -> float:
        """Aggregate per-episode metrics into the scalar cost."""
        if any(m["diverged"] for m in metrics):
            return DIVERGED_COST
        if self.cost == "rmse":
            val = float(np.mean([m["cost_rmse"] for m in metrics]))
        else:
            val = abs(float(np.mean([m["mean_nis"] for m in metrics])) - self.dim_z)
        return val if np.isfinite(val) else DIVERGED_COST

    def factory(self, theta: np.ndarray) -> FixedUKF | FixedAugmentedUKF:
        """Estimator factory of decision vector ``theta`` (fixed-Q/R UKF, or the augmented
        UKF if the parameterization's filter is ``"augmented"``)."""
        q_diag, r_diag = self.param.to_diagonals(theta)
        kind = FixedAugmentedUKF if self.param.filter == "augmented" else FixedUKF
        return kind(tuple(map(float, q_diag)), tuple(map(float, r_diag)))

    def __call__(self, theta: np.ndarray) -> float:
        return self.score(self.runs(self.factory(theta)))
