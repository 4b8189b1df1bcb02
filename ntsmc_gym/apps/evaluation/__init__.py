"""Evaluation: metric definitions, the episode runner, reports and plots.

* :mod:`~ntsmc_gym.apps.evaluation.metrics` - the metric functions (one definition, used everywhere);
* :mod:`~ntsmc_gym.apps.evaluation.runner` - :func:`run_episode`, :class:`EpisodeTask`,
  :func:`run_tasks` (serial or process pool);
* :mod:`~ntsmc_gym.apps.evaluation.predictors` - policy names / SB3 checkpoints -> ``predict``;
* :mod:`~ntsmc_gym.apps.evaluation.report` - CSV/JSON/Markdown, ``evaluate`` and ``compare``;
* :mod:`~ntsmc_gym.apps.evaluation.plots` - PNG plots (matplotlib Agg) and GIFs (PIL).
"""

from .metrics import (
    SETTLING_DELTA,
    chattering,
    control_effort,
    max_abs_error,
    rmse,
    rmse_per_joint,
    settling_time,
)
from .predictors import SB3Predictor, check_checkpoint, make_predictor, validate_policy_name
from .report import CSV_COLUMNS, compare_command, evaluate_command, write_csv, write_json
from .runner import (
    EpisodeTask,
    EpisodeTrace,
    EvalSettings,
    episode_metrics,
    make_env,
    run_episode,
    run_task,
    run_tasks,
)

__all__ = [
    "CSV_COLUMNS",
    "SETTLING_DELTA",
    "EpisodeTask",
    "EpisodeTrace",
    "EvalSettings",
    "SB3Predictor",
    "chattering",
    "check_checkpoint",
    "compare_command",
    "control_effort",
    "episode_metrics",
    "evaluate_command",
    "make_env",
    "make_predictor",
    "max_abs_error",
    "rmse",
    "rmse_per_joint",
    "run_episode",
    "run_task",
    "run_tasks",
    "settling_time",
    "validate_policy_name",
    "write_csv",
    "write_json",
]
