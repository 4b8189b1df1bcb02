"""Offline tuning of the UKF's noise covariances with MCSS: :func:`tune_ukf`.

The decision vector holds log10 of the diagonals of Q (process noise, state ``x = [q, dq]``)
and R (measurement noise), shared within joint groups (:mod:`.parameterization`). A fixed set
of seeded episodes is recorded once (:mod:`.recording`); each candidate replays them through a
fixed-Q/R :class:`~ntsmc_gym.wrappers.UKFObservation` and is scored by :mod:`.cost`. The
result is written in the tuned-covariance format of :mod:`ntsmc_gym.wrappers.tuned`, which
``UKFObservation(env, covariances=path)`` and every ``--observer PATH.json`` option read.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ntsmc_gym import PACKAGE_DIR
from ntsmc_gym.apps.jobs import check_workers
from ntsmc_gym.apps.outputs import check_output_path
from ntsmc_gym.optim import OptimizeResult
from ntsmc_gym.rollout import make_env
from ntsmc_gym.wrappers.tuned import save_tuned_covariances

from .checks import check_seconds, check_seed, check_seeds, resolve_config
from .cost import COSTS, DIVERGED_COST, UKFTuningCost
from .parameterization import FILTERS, GROUPINGS, CovarianceParameterization
from .recording import DATA_CUTOFF_HZ, DATA_OMEGA, record_episodes
from .search import check_budget, check_method, population_search

__all__ = ["TUNED_DIR", "TuneResult", "UKFTuningConfig", "check_ukf_setup", "tune_ukf",
           "tuned_path"]

#: directory of the committed tuned-covariance files (``<robot>_<scenario>.json``)
TUNED_DIR = PACKAGE_DIR / "tuned"


def tuned_path(robot: str = "puma560", scenario: str = "noise", filter: str = "ukf") -> Path:
    """Path of the committed tuned covariances for ``robot`` / ``scenario`` / ``filter``
    (``<robot>_<scenario>.json``, ``<robot>_<scenario>_augmented.json``; may not exist)."""
    suffix = "" if filter == "ukf" else f"_{filter}"
    return TUNED_DIR / f"{Path(str(robot)).stem}_{scenario}{suffix}.json"


@dataclass(frozen=True)
class UKFTuningConfig:
    """What :func:`tune_ukf` tunes on (validated at construction; ``ValueError`` names a bad
    field).

    Attributes:
        scenario, robot: of the recorded episodes.
        budget: cost evaluations (each a replay of every episode), >= 4.
        seeds: episode seeds of the tuning set (keep them apart from evaluation seeds).
        cost: ``"rmse"`` (needs the simulator's truth) or ``"nis"`` (truth-free).
        episode_seconds: length of each tuning episode, s.
        groups: sharing of the decision variables (``"arm"``, ``"joint"``, ``"one"``).
        filter: ``"ukf"`` (state ``[q, dq]``) or ``"augmented"`` (``[q, dq, d]``, also tunes
            the disturbance random walk; :mod:`.parameterization`). Both with fixed Q and R.
        method: ``"mcss"`` or ``"css"``. optimizer_seed: its seed.
        n_agents: population size (``None``: :func:`~.search.default_agents`).
        env_overrides: further ``ArmTrackingConfig`` fields (e.g. ``measure_velocity``).
    """

    scenario: str = "noise"
    budget: int = 200
    seeds: tuple[int, ...] = (0, 1, 2)
    cost: str = "rmse"
    robot: str = "puma560"
    episode_seconds: float = 2.0
    groups: str = "arm"
    filter: str = "ukf"
    method: str = "mcss"
    optimizer_seed: int = 0
    n_agents: int | None = None
    env_overrides: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        budget, agents = check_budget(self.budget, self.n_agents)
        object.__setattr__(self, "budget", budget)
        object.__setattr__(self, "n_agents", agents)
        object.__setattr__(self, "seeds", check_seeds(self.seeds))
        object.__setattr__(self, "episode_seconds", check_seconds(self.episode_seconds))
        object.__setattr__(self, "env_overrides", dict(self.env_overrides))
        if self.cost not in COSTS:
            raise ValueError(f"cost={self.cost!r}: expected one of {list(COSTS)}")
        if self.filter not in FILTERS:
            raise ValueError(f"filter={self.filter!r}: expected one of {list(FILTERS)}")
        if self.groups not in GROUPINGS:
            raise ValueError(f"groups={self.groups!r}: expected one of {list(GROUPINGS)}")
        check_method(self.method)
        object.__setattr__(self, "optimizer_seed",
                           check_seed(self.optimizer_seed, "optimizer_seed"))
        for key in ("scenario", "robot"):
            if not isinstance(getattr(self, key), str) or not getattr(self, key):
                raise ValueError(f"{key} must be a non-empty string, got "
                                 f"{getattr(self, key)!r}")


@dataclass
class TuneResult:
    """Outcome of :func:`tune_ukf`.

    Attributes:
        Q_diag: (2n,) tuned process-noise variances ((3n,) for the augmented filter).
        R_diag: (n,) or (2n,) measurement ones.
        cost: best cost found. theta: its decision vector, names: the vector's entry names.
        optimizer: the optimizer's result (``nfev``, ``history``). config: what was tuned.
        path: the file written, if any.
    """

    Q_diag: np.ndarray
    R_diag: np.ndarray
    cost: float
    theta: np.ndarray
    names: list[str]
    optimizer: OptimizeResult
    config: UKFTuningConfig
    path: str | None = None


def check_ukf_setup(config: UKFTuningConfig) -> None:
    """Build the env of ``config`` once (``ValueError`` naming a bad robot, scenario or
    option), without simulating."""

    make_env(config.robot, config.scenario, "none", episode_seconds=config.episode_seconds,
             **config.env_overrides).close()


def tune_ukf(config: UKFTuningConfig | None = None, *, workers: int = 1, progress: bool = True,
             out: str | os.PathLike | None = None, backend: str = "local",
             address: str | None = None, **fields: Any) -> TuneResult:
    """Tune the UKF's Q and R diagonals (module docstring; cost in :mod:`.cost`).

    Args:
        config: what to tune on; or pass its fields as keywords (``budget=60, seeds=(0,)``).
        workers: processes evaluating each population (the result is identical for any).
        progress: a tqdm bar with the best cost so far.
        out: write the tuned covariances to this JSON file, atomically (checked first).
        backend, address: ``"local"`` processes or ``"ray"`` tasks (:func:`.population_search`).

    Raises:
        ValueError: a bad field, robot, scenario or output path, before any simulation.
    """
    config = resolve_config(UKFTuningConfig, config, fields)
    check_workers(workers)
    if out is not None:
        check_output_path(out, kind="file")
    c = config
    check_ukf_setup(c)
    episodes = record_episodes(c.seeds, c.robot, c.scenario, c.episode_seconds,
                               **c.env_overrides)
    param = CovarianceParameterization.for_spec(episodes[0].spec, c.groups, c.filter)
    fun = UKFTuningCost(episodes, param, c.cost)
    res = population_search(fun, param.bounds(), budget=c.budget, n_agents=int(c.n_agents),
                            method=c.method, seed=c.optimizer_seed, workers=workers,
                            progress=progress, desc=f"tune-ukf {c.filter} {c.cost}",
                            backend=backend, address=address)
    q_diag, r_diag = param.to_diagonals(res.x)
    best = float(min(res.fun, DIVERGED_COST))
    result = TuneResult(q_diag, r_diag, best, res.x, param.names, res, c)
    if out is not None:
        save_tuned_covariances(
            out, q_diag, r_diag, scenario=c.scenario, cost=best, seeds=list(c.seeds),
            robot=str(c.robot), cost_kind=c.cost, budget=c.budget, nfev=int(res.nfev),
            episode_seconds=c.episode_seconds, optimizer=c.method,
            optimizer_seed=int(c.optimizer_seed), n_agents=int(c.n_agents), groups=c.groups,
            filter=c.filter,
            decision_vector=dict(zip(param.names, [float(v) for v in res.x], strict=True)),
            data_controller=f"ctc omega={DATA_OMEGA:g} on fd cutoff_hz={DATA_CUTOFF_HZ:g}",
            **({"env_overrides": dict(c.env_overrides)} if c.env_overrides else {}))
        result.path = str(out)
    return result
