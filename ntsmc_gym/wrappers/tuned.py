"""Tuned UKF covariances on disk (the MCSS tuner writes them, the UKF wrapper reads them).

File format (JSON object, UTF-8)::

    {
      "Q_diag": [12 floats > 0],      # process-noise variances, state x = [q (rad), dq (rad/s)]
      "R_diag": [6 or 12 floats > 0], # measurement variances: q (rad^2), then dq if measured
      "scenario": "noise",            # scenario the tuning ran on (str)
      "cost": 0.0123,                 # best cost found (float, finite)
      "seeds": [0, 1, 2],             # episode seeds used by the tuning cost (list of int)
      "robot": "puma560",             # robot name or URDF path the tuning ran on (str)
      "filter": "ukf",                # optional: "ukf" (default) or "augmented"
      ...                             # any further keys are kept in ``extra``
    }

``len(Q_diag) == 2 n`` for ``"filter": "ukf"`` (state ``[q, dq]``) and ``3 n`` for
``"augmented"`` (state ``[q, dq, d]``, ``d`` the joint-torque disturbance in N·m, its entries
the random-walk variances per control step, (N·m)²; read by
:class:`~ntsmc_gym.wrappers.AugmentedUKFObservation` through ``make_observer``);
``len(R_diag)`` is ``n`` (positions measured) or ``2 n`` (positions and velocities).
Files are written atomically (temp file in the same directory, then ``os.replace``).
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ntsmc_gym.atomic import atomic_write_text

__all__ = ["FILTER_KINDS", "VARIANCE_RANGE", "TunedCovariances", "load_tuned_covariances",
           "save_tuned_covariances"]

_REQUIRED = ("Q_diag", "R_diag", "scenario", "cost", "seeds", "robot")
#: filter kinds of a tuned file -> state blocks per joint (q, dq [, d])
FILTER_KINDS = {"ukf": 2, "augmented": 3}


@dataclass(frozen=True)
class TunedCovariances:
    """Diagonals of Q ``(2n,)`` (``(3n,)`` for the augmented filter) and R ``(n,)`` or
    ``(2n,)``, the filter kind and the tuning's provenance."""

    Q_diag: np.ndarray
    R_diag: np.ndarray
    scenario: str
    cost: float
    seeds: tuple[int, ...]
    robot: str
    extra: dict[str, Any] = field(default_factory=dict)
    filter: str = "ukf"

    @property
    def n_joints(self) -> int:
        return self.Q_diag.shape[0] // FILTER_KINDS[self.filter]

    def to_dict(self) -> dict[str, Any]:
        return {
            **self.extra,
            "Q_diag": [float(v) for v in self.Q_diag],
            "R_diag": [float(v) for v in self.R_diag],
            "scenario": self.scenario,
            "cost": float(self.cost),
            "seeds": [int(s) for s in self.seeds],
            "robot": self.robot,
            "filter": self.filter,
        }


#: range of every variance of a tuned file, in its own units (rad², (rad/s)², (N·m)²): far
#: outside the tuner's search boxes either way, and inside what the filter's Cholesky
#: factorization and its sigma points resolve in double precision
VARIANCE_RANGE = (1e-20, 1e6)


def _diag(name: str, value: Any, where: str) -> np.ndarray:
    def number(v: Any) -> bool:
        return isinstance(v, int | float) and not isinstance(v, bool)

    if not isinstance(value, list | tuple) or not value or not all(map(number, value)):
        raise ValueError(f"{where}: {name} must be a non-empty list of numbers, got "
                         f"{_cut(value)}")
    lo, hi = VARIANCE_RANGE
    for i, v in enumerate(value):
        if not lo <= v <= hi:  # exact for any int; NaN fails
            raise ValueError(f"{where}: {name} entries must be finite numbers from {lo:g} to "
                             f"{hi:g} (variances), got {name}[{i}] = {_cut(v)}")
    return np.array(value, dtype=float)


def _cut(value: Any, limit: int = 80) -> str:
    r = repr(value)
    return r if len(r) <= limit else r[:limit - 3] + "..."


def _validate(data: Any, where: str) -> TunedCovariances:
    if not isinstance(data, dict):
        raise ValueError(f"{where}: expected a JSON object, got {type(data).__name__}")
    missing = [k for k in _REQUIRED if k not in data]
    if missing:
        raise ValueError(f"{where}: missing key(s) {missing}; required {list(_REQUIRED)}")
    kind = data.get("filter", "ukf")
    if not isinstance(kind, str) or kind not in FILTER_KINDS:
        raise ValueError(f"{where}: filter must be one of {list(FILTER_KINDS)}, got {kind!r}")
    blocks = FILTER_KINDS[kind]
    q = _diag("Q_diag", data["Q_diag"], where)
    r = _diag("R_diag", data["R_diag"], where)
    if q.size % blocks:
        state = "[q, dq]" if blocks == 2 else "[q, dq, d]"
        raise ValueError(f"{where}: Q_diag must have {blocks}n entries for filter {kind!r} "
                         f"(state {state}), got {q.size}")
    n = q.size // blocks
    if r.size not in (n, 2 * n):
        raise ValueError(f"{where}: R_diag must have {n} or {2 * n} entries, got {r.size}")
    cost = data["cost"]
    if isinstance(cost, bool) or not isinstance(cost, int | float) or not math.isfinite(cost):
        raise ValueError(f"{where}: cost must be a finite number, got {cost!r}")
    seeds = data["seeds"]
    if not isinstance(seeds, list) or not all(
        isinstance(s, int) and not isinstance(s, bool) for s in seeds
    ):
        raise ValueError(f"{where}: seeds must be a list of integers, got {seeds!r}")
    for key in ("scenario", "robot"):
        if not isinstance(data[key], str):
            raise ValueError(f"{where}: {key} must be a string, got {data[key]!r}")
    extra = {k: v for k, v in data.items() if k not in _REQUIRED and k != "filter"}
    return TunedCovariances(q, r, data["scenario"], float(cost), tuple(seeds), data["robot"],
                            extra, kind)


def load_tuned_covariances(path: str | os.PathLike) -> TunedCovariances:
    """Read and validate a tuned-covariance JSON file.

    Raises:
        FileNotFoundError: ``path`` does not exist (message names it).
        ValueError: not valid JSON, or keys missing / of the wrong type, length or sign.
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"tuned covariance file not found: {str(p)!r}")
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as exc:
        raise ValueError(f"{p}: not a valid tuned-covariance JSON file ({exc})") from None
    return _validate(data, str(p))


def save_tuned_covariances(
    path: str | os.PathLike,
    Q_diag: Any,
    R_diag: Any,
    *,
    scenario: str,
    cost: float,
    seeds: list[int] | tuple[int, ...],
    robot: str,
    **extra: Any,
) -> TunedCovariances:
    """Validate and write a tuned-covariance file atomically; returns what was written."""
    data = {**extra, "Q_diag": np.asarray(Q_diag, dtype=float).tolist(),
            "R_diag": np.asarray(R_diag, dtype=float).tolist(), "scenario": scenario,
            "cost": float(cost), "seeds": [int(s) for s in seeds], "robot": str(robot)}
    tuned = _validate(data, str(path))
    atomic_write_text(path, json.dumps(tuned.to_dict(), indent=2, allow_nan=False) + "\n")
    return tuned
