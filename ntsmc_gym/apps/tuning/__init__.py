"""Offline tuning: the UKF's noise covariances and controllers' gains, with MCSS (or CSS).

* :mod:`.parameterization` - the UKF decision vector (log10 Q/R diagonals per joint group);
* :mod:`.recording` - record episodes once (:func:`record_episodes`), replay them
  (:class:`ReplayEnv`);
* :mod:`.cost` - the UKF tuning cost (:class:`UKFTuningCost`);
* :mod:`.search` - the one ask/tell loop (costs through ``run_jobs``, tqdm progress);
* :mod:`.ukf` - :func:`tune_ukf`; :mod:`.estimators` - :func:`compare_estimators`;
* :mod:`.policy` - :func:`tune_policy`; :mod:`.gains` - the gains file (:func:`load_gains`).

The commands are ``ntsmc-gym tune-ukf``, ``compare-estimators`` and ``tune-policy``
(:mod:`ntsmc_gym.apps.commands`).
"""

from ntsmc_gym.apps.gains import GAINS_FORMAT, load_gains, read_gains, save_gains, validate_gains

from .cost import COSTS, DIVERGED_COST, FixedUKF, UKFTuningCost, episode_metrics, replay_estimator
from .estimators import NAIVE_ROW, compare_estimators, comparison_table
from .parameterization import DEFAULT_LOG10_BOUNDS, GROUPINGS, CovarianceParameterization
from .policy import (
    FAILED_EPISODE_COST,
    SEARCH_SPACES,
    GainRange,
    PolicyTuneResult,
    PolicyTuningConfig,
    PolicyTuningCost,
    default_params,
    tune_policy,
)
from .recording import DATA_CUTOFF_HZ, DATA_OMEGA, EpisodeRecord, ReplayEnv, record_episodes
from .search import population_search
from .ukf import TUNED_DIR, TuneResult, UKFTuningConfig, tune_ukf, tuned_path

__all__ = [
    "COSTS",
    "DATA_CUTOFF_HZ",
    "DATA_OMEGA",
    "DEFAULT_LOG10_BOUNDS",
    "DIVERGED_COST",
    "FAILED_EPISODE_COST",
    "GAINS_FORMAT",
    "GROUPINGS",
    "NAIVE_ROW",
    "SEARCH_SPACES",
    "TUNED_DIR",
    "CovarianceParameterization",
    "EpisodeRecord",
    "FixedUKF",
    "GainRange",
    "PolicyTuneResult",
    "PolicyTuningConfig",
    "PolicyTuningCost",
    "ReplayEnv",
    "TuneResult",
    "UKFTuningConfig",
    "UKFTuningCost",
    "compare_estimators",
    "comparison_table",
    "default_params",
    "episode_metrics",
    "load_gains",
    "population_search",
    "read_gains",
    "record_episodes",
    "replay_estimator",
    "save_gains",
    "tune_policy",
    "tune_ukf",
    "tuned_path",
    "validate_gains",
]

