"""One set of metric definitions (docs/algorithms.md, "Metrics"), used by every command.

Arrays: ``e`` tracking error ``q - q_ref`` of shape (T, n) in rad, sampled every ``dt`` s;
``tau`` applied joint torques of shape (K, n) in N·m, one row per control period ``dt``.

* RMSE per joint ``sqrt(mean_t e_j²)`` and overall ``sqrt(mean_{t,j} e²)`` (rad).
* max |e| over time and joints (rad).
* settling time: the first sample time ``t_k`` from which ``max_j |e_j| <= delta`` holds for
  every later sample (s, ``t_0 = 0``); if the last sample is outside the band the error has
  not settled within the episode and the value is the episode duration ``(T-1)·dt``
  (:func:`settling_time` with ``cap=True``; ``inf`` with ``cap=False``).
  ``delta`` defaults to :data:`SETTLING_DELTA` = 0.01 rad.
* effort ``Σ_k τ_kᵀ τ_k · dt`` (N²·m²·s).
* chattering ``Σ_k Σ_j |τ_{k+1,j} − τ_{k,j}| / (K · dt)``: total variation of the torque per
  second of episode, summed over joints (N·m/s).
* estimation RMSE of q (rad) and dq (rad/s): ``sqrt(mean (x_hat − x)²)`` over time and joints.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "SETTLING_DELTA",
    "chattering",
    "control_effort",
    "max_abs_error",
    "rmse",
    "rmse_per_joint",
    "settling_time",
]

#: Default settling band, rad.
SETTLING_DELTA = 0.01


def _as_2d(name: str, x: np.ndarray) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2 or a.shape[0] == 0:
        raise ValueError(f"{name} must have shape (T, n) with T >= 1, got {np.shape(x)}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} contains non-finite values")
    return a


def _check_dt(dt: float) -> float:
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive time step (s), got {dt!r}")
    return float(dt)


def rmse_per_joint(e: np.ndarray) -> np.ndarray:
    """(T, n) -> (n,): ``sqrt(mean_t e²)`` per joint."""
    a = _as_2d("e", e)
    return np.sqrt(np.mean(a * a, axis=0))


def rmse(e: np.ndarray) -> float:
    """(T, n) -> scalar: ``sqrt(mean over time and joints of e²)``."""
    a = _as_2d("e", e)
    return float(np.sqrt(np.mean(a * a)))


def max_abs_error(e: np.ndarray) -> float:
    """(T, n) -> scalar: ``max |e|`` over time and joints."""
    return float(np.max(np.abs(_as_2d("e", e))))


def settling_time(e: np.ndarray, dt: float, delta: float = SETTLING_DELTA,
                  cap: bool = True) -> float:
    """First ``t_k = k·dt`` after which ``max_j |e_j| <= delta`` for all samples. If the final
    sample is outside the band: the duration ``(T-1)·dt`` (``cap``) or ``inf``."""
    a = _as_2d("e", e)
    dt = _check_dt(dt)
    if not (np.isfinite(delta) and delta > 0):
        raise ValueError(f"delta must be positive (rad), got {delta!r}")
    outside = np.flatnonzero(np.max(np.abs(a), axis=1) > delta)
    if outside.size == 0:
        return 0.0
    last = int(outside[-1])
    if last == a.shape[0] - 1:
        return (a.shape[0] - 1) * dt if cap else float("inf")
    return (last + 1) * dt


def control_effort(tau: np.ndarray, dt: float) -> float:
    """``Σ_k τ_kᵀ τ_k · dt`` for torques (K, n), N²·m²·s."""
    a = _as_2d("tau", tau)
    return float(np.sum(a * a) * _check_dt(dt))


def chattering(tau: np.ndarray, dt: float) -> float:
    """Total variation of the torque per second, summed over joints: ``Σ|Δτ| / (K·dt)``."""
    a = _as_2d("tau", tau)
    dt = _check_dt(dt)
    if a.shape[0] < 2:
        return 0.0
    return float(np.sum(np.abs(np.diff(a, axis=0))) / (a.shape[0] * dt))
