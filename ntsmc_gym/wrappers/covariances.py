"""Default covariances of the arm UKFs (the reasoning is in :mod:`.ukf_observation`'s doc)
and the small validators the observers share."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from ntsmc_gym.spec import task_spec

__all__ = ["arm_covariances", "chi2_quantile", "default_covariances"]


def chi2_quantile(dof: int, p: float = 0.999) -> float:
    """Wilson-Hilferty approximation of the chi-square ``p`` quantile (``p`` in {.99,.999})."""
    z = {0.99: 2.3263, 0.999: 3.0902}[p]
    a = 2.0 / (9.0 * dof)
    return float(dof * (1.0 - a + z * np.sqrt(a)) ** 3)


def arm_covariances(
    model: Any,
    torque_limits: np.ndarray,
    q_home: np.ndarray,
    control_dt: float,
    *,
    measure_velocity: bool = False,
    torque_noise_fraction: float = 0.1,
    position_std: float = 1e-3,
    velocity_std: float = 0.03,
    cross_terms: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """Default ``(Q (2n, 2n), R (n or 2n, n or 2n))`` from the nominal ``model``
    (a :class:`~ntsmc_gym.dynamics.NominalModel`), torque limits (N·m), a representative
    configuration (rad) and the control period (s); see the module doc for the reasoning.

    ``Q`` is the discrete white-noise-acceleration block per joint,
    ``sigma_a^2 [[dt^4/4, dt^3/2], [dt^3/2, dt^2]]`` in the state order ``[q, dq]``
    (``cross_terms=False``: its diagonal only, the behaviour before the fix). ``R`` is
    diagonal."""
    for name, v in (("torque_noise_fraction", torque_noise_fraction),
                    ("position_std", position_std), ("velocity_std", velocity_std),
                    ("control_dt", control_dt)):
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be a positive finite number, got {v!r}")
    n = model.n
    sig_tau = torque_noise_fraction * np.asarray(torque_limits, dtype=float)
    Minv = np.linalg.inv(model.mass_matrix(np.asarray(q_home, dtype=float)))
    var_a = np.diag(Minv @ np.diag(sig_tau**2) @ Minv.T)
    dt = float(control_dt)
    Q = np.diag(np.concatenate([0.25 * dt**4 * var_a, dt**2 * var_a]))
    if cross_terms:
        idx = np.arange(n)
        Q[idx, n + idx] = Q[n + idx, idx] = 0.5 * dt**3 * var_a
    r = [position_std**2] * n + ([velocity_std**2] * n if measure_velocity else [])
    return Q, np.diag(r)


def default_covariances(
    env: gym.Env,
    *,
    torque_noise_fraction: float = 0.1,
    position_std: float = 1e-3,
    velocity_std: float = 0.03,
    measure_velocity: bool | None = None,
    cross_terms: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`arm_covariances` for an ``ArmTracking-v0`` env (at the robot's home pose)."""
    spec = task_spec(env)
    if measure_velocity is None:
        measure_velocity = spec.measures_velocity
    return arm_covariances(spec.nominal_model(), spec.torque_limits, spec.home, spec.control_dt,
                           measure_velocity=measure_velocity,
                           torque_noise_fraction=torque_noise_fraction,
                           position_std=position_std, velocity_std=velocity_std,
                           cross_terms=cross_terms)


def _as_matrix(name: str, value: Any, dim: int) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape == (dim,):
        arr = np.diag(arr)
    if arr.shape != (dim, dim):
        raise ValueError(f"{name} must have shape ({dim},) (diagonal) or ({dim}, {dim}), "
                         f"got {arr.shape}")
    return arr


def _positive(name: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float | np.floating) or not (
            np.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be a positive finite number, got {v!r}")
    return float(v)

