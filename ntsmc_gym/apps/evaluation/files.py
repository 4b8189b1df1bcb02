"""Results files: the tidy CSV (one row per policy, scenario and seed) and strict JSON.

Both are written atomically (:mod:`ntsmc_gym.apps.outputs`).
"""

from __future__ import annotations

import csv
import io
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from ntsmc_gym.apps.outputs import atomic_write_json, atomic_write_text

__all__ = ["CSV_COLUMNS", "write_csv", "write_json"]

#: Columns of ``results.csv`` (one row per policy, scenario and seed).
CSV_COLUMNS = ("policy", "scenario", "seed", "rmse", "rmse_transient", "rmse_steady",
               "max_abs_error", "settling_time", "effort", "chattering", "chattering_norm",
               "hf_power_share", "est_rmse_q", "est_rmse_dq", "est_bias_q", "est_bias_dq",
               "step_time_us", "terminated", "steps", "gains")


def _fmt_csv(v: Any) -> Any:
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("nan" if math.isnan(v) else str(v))
    return v


def write_csv(rows: Iterable[Mapping[str, Any]], path: str | os.PathLike,
              columns: Sequence[str] = CSV_COLUMNS) -> Path:
    """Tidy CSV, one row per episode, exactly ``columns`` (full float precision)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for r in rows:
        w.writerow([_fmt_csv(r[c]) for c in columns])
    return atomic_write_text(path, buf.getvalue())



def write_json(data: Any, path: str | os.PathLike) -> Path:
    """Strict JSON (non-finite floats written as ``null``), atomically."""
    return atomic_write_json(path, data)
