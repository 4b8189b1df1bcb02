"""Evaluation: metric definitions, evaluation episodes, results files, reports and plots.

* :mod:`.metrics` - the metric functions (one definition, used everywhere);
* :mod:`.episodes` - :class:`EpisodeTask` -> metrics of one rollout; :func:`run_tasks`;
* :mod:`.predictors` - policy names / SB3 checkpoints -> ``predict``;
* :mod:`.summary`, :mod:`.findings`, :mod:`.report` - tables, generated sentences, Markdown;
* :mod:`.files` - CSV and JSON; :mod:`.plots` - PNG plots and GIFs;
* :mod:`.runs` - the ``evaluate`` and ``compare`` jobs (whole output sets, atomically).
"""

from .episodes import EpisodeTask, EvalSettings, episode_metrics, make_env, run_task, run_tasks
from .files import CSV_COLUMNS, write_csv, write_json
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
from .runs import compare_command, evaluate_command

__all__ = [
    "CSV_COLUMNS",
    "SETTLING_DELTA",
    "EpisodeTask",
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
    "run_task",
    "run_tasks",
    "settling_time",
    "validate_policy_name",
    "write_csv",
    "write_json",
]
