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
* normalized chattering ``mean_j Σ_k |Δτ_{k,j}| / (τ_max,j · K · dt)``: the same per joint,
  as a fraction of that joint's torque limit, averaged over joints (1/s), so joints of very
  different sizes weigh alike.
* high-frequency torque share: the fraction of the (mean-removed) torque's power above
  :data:`HF_CUTOFF_HZ` = 20 Hz, all joints pooled after normalizing each by τ_max. The
  references move below 0.4 Hz and the disturbances below about 3 Hz, so power above 20 Hz is
  switching, not tracking.
* windows: RMSE over the transient ``t < 1 s`` (:data:`TRANSIENT_SECONDS`) and the steady
  part ``t >= 1 s``.
* estimation RMSE of q (rad) and dq (rad/s): ``sqrt(mean (x_hat − x)²)`` over time and joints;
  estimation bias: ``max_j |mean_t (x_hat − x)_j|``, the largest per-joint mean error.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "HF_CUTOFF_HZ",
    "SETTLING_DELTA",
    "TRANSIENT_SECONDS",
    "chattering",
    "chattering_normalized",
    "estimation_bias",
    "hf_power_share",
    "window_rmse",
    "control_effort",
    "max_abs_error",
    "rmse",
    "rmse_per_joint",
    "settling_time",
]

#: Default settling band, rad.
SETTLING_DELTA = 0.01
#: Length of the transient window, s.
TRANSIENT_SECONDS = 1.0
#: Frequency above which torque power counts as high-frequency (switching), Hz.
HF_CUTOFF_HZ = 20.0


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


def _limits(name: str, tau_max: np.ndarray, n: int) -> np.ndarray:
    lim = np.asarray(tau_max, dtype=float).reshape(-1)
    if lim.shape != (n,) or not np.all(np.isfinite(lim)) or np.any(lim <= 0):
        raise ValueError(f"{name} must be {n} positive torque limits (N·m), got {tau_max!r}")
    return lim


def chattering_normalized(tau: np.ndarray, dt: float, tau_max: np.ndarray) -> float:
    """``mean_j Σ_k |Δτ_{k,j}| / (τ_max,j · K · dt)`` (1/s) for torques (K, n)."""
    a = _as_2d("tau", tau)
    dt = _check_dt(dt)
    lim = _limits("tau_max", tau_max, a.shape[1])
    if a.shape[0] < 2:
        return 0.0
    per_joint = np.sum(np.abs(np.diff(a, axis=0)), axis=0) / (lim * a.shape[0] * dt)
    return float(np.mean(per_joint))


def hf_power_share(tau: np.ndarray, dt: float, tau_max: np.ndarray,
                   cutoff_hz: float = HF_CUTOFF_HZ) -> float:
    """Fraction of the mean-removed, τ_max-normalized torque power above ``cutoff_hz``
    (periodogram, all joints pooled); 0 for a constant torque or fewer than 4 samples."""
    a = _as_2d("tau", tau)
    dt = _check_dt(dt)
    lim = _limits("tau_max", tau_max, a.shape[1])
    if not (np.isfinite(cutoff_hz) and cutoff_hz > 0):
        raise ValueError(f"cutoff_hz must be positive, got {cutoff_hz!r}")
    if a.shape[0] < 4:
        return 0.0
    x = a / lim
    x = x - x.mean(axis=0)
    power = np.abs(np.fft.rfft(x, axis=0)) ** 2
    freq = np.fft.rfftfreq(a.shape[0], dt)
    total = float(power[1:].sum())
    if total <= 0.0:
        return 0.0
    return float(power[freq > cutoff_hz].sum() / total)


def window_rmse(e: np.ndarray, dt: float, start_s: float, stop_s: float | None = None) -> float:
    """RMSE of the samples with ``start_s <= k·dt < stop_s`` (rad); NaN if there are none."""
    a = _as_2d("e", e)
    t = np.arange(a.shape[0]) * _check_dt(dt)
    sel = (t >= start_s - 1e-12) & ((t < stop_s - 1e-12) if stop_s is not None else True)
    if not np.any(sel):
        return float("nan")
    w = a[sel]
    return float(np.sqrt(np.mean(w * w)))


def estimation_bias(x_hat: np.ndarray, x: np.ndarray) -> float:
    """``max_j |mean_t (x_hat − x)_j|`` for (T, n) arrays; ``inf`` if the estimate is not
    finite."""
    d = np.asarray(x_hat, dtype=float) - np.asarray(x, dtype=float)
    if not np.all(np.isfinite(d)):
        return float("inf")
    return float(np.max(np.abs(np.mean(_as_2d("x_hat - x", d), axis=0))))
