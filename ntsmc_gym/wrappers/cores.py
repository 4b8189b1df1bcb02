"""Batched observer cores: the estimation logic of every state observer, once, on ``B`` rows.

A core holds the estimator state of ``B`` episodes (rows) that run in lockstep and knows
nothing of Gymnasium: the shells do the env plumbing, :class:`~ntsmc_gym.wrappers.
EstimatorObservation` (one episode, ``B = 1``) and :class:`~ntsmc_gym.wrappers.
VectorEstimatorObservation` (a vector env). Every call takes a (B,) bool mask ``rows`` of the
rows it acts on and leaves the other rows exactly as they were:

* :meth:`ObserverCore.start` ``(rows, z, info)``: a new episode's first measurement;
* :meth:`ObserverCore.advance` ``(rows, z, tau, info)``: one control period under the applied
  torque ``tau`` (B, n) N·m, then the new measurement;
* :meth:`ObserverCore.estimate`: ``(q_hat, dq_hat, *extras)``, (B, n) each, in the order of
  ``OUTPUT_KEYS[:2] + extra_keys``;
* :meth:`ObserverCore.record`: the ``info["ukf"]`` record as a dict of (B, ...) arrays (or
  ``None`` for an observer without one).

``z`` (B, m) is the measured part of the observation (``q``, or ``[q, dq]`` when the env
measures velocities, ``m = n`` or ``2n``), float64. ``info`` maps the keys in
:attr:`ObserverCore.info_keys` to per-row arrays ``(B, ...)`` (the vector env's stacked info;
the single shell stacks its one info).

Cores: :class:`FiniteDifferenceCore` here; the UKF cores in :mod:`.ukf_core`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from ntsmc_gym.spec import ArmTaskSpec

__all__ = ["FiniteDifferenceCore", "ObserverCore"]


class ObserverCore:
    """Base class of the batched observers (see the module doc).

    Args:
        spec: the inner env's task contract (layout, joints, control period).
        batch: ``B``, the number of episodes (rows), >= 1.
    """

    #: estimated quantities after ``[q, dq]`` (n entries each), in output order
    extra_keys: tuple[str, ...] = ()
    #: per-row ``info`` entries the core reads (``(B, ...)`` arrays)
    info_keys: tuple[str, ...] = ()

    def __init__(self, spec: ArmTaskSpec, batch: int) -> None:
        if not isinstance(spec, ArmTaskSpec):
            raise ValueError(f"spec must be an ArmTaskSpec, got {type(spec).__name__}")
        if isinstance(batch, bool) or not isinstance(batch, int | np.integer) or batch < 1:
            raise ValueError(f"batch must be a positive integer, got {batch!r}")
        self.spec = spec
        self.batch = int(batch)
        self.n = int(spec.n_joints)
        self.measures_velocity = bool(spec.measures_velocity)
        self.control_dt = float(spec.control_dt)
        #: measured channels per row: q (n), plus dq (n) when velocities are measured
        self.dim_z = 2 * self.n if self.measures_velocity else self.n

    def start(self, rows: np.ndarray, z: np.ndarray, info: Mapping[str, Any]) -> None:
        """(Re)start the rows in ``rows`` from their first measurement ``z`` (B, m)."""
        raise NotImplementedError

    def advance(self, rows: np.ndarray, z: np.ndarray, tau: np.ndarray,
                info: Mapping[str, Any]) -> None:
        """Advance the rows in ``rows`` by one control period under ``tau`` (B, n), N·m,
        and take in the new measurement ``z`` (B, m)."""
        raise NotImplementedError

    def estimate(self) -> tuple[np.ndarray, ...]:
        """``(q_hat, dq_hat, *extras)``, (B, n) each (rad, rad/s, ...): shared, read-only."""
        raise NotImplementedError

    def record(self) -> dict[str, np.ndarray] | None:
        """The per-row ``info["ukf"]`` record (new arrays), or ``None``."""
        return None

    def _check_torque(self, tau: np.ndarray) -> np.ndarray:
        tau = np.asarray(tau, dtype=float)
        if tau.shape != (self.batch, self.n):
            raise ValueError(f"tau must have shape ({self.batch}, {self.n}), got {tau.shape}")
        return tau


class FiniteDifferenceCore(ObserverCore):
    """``q_hat = z_q``, ``dq_hat`` a first-order low-pass of the finite difference (or of the
    measured velocity), per row; see :class:`~ntsmc_gym.wrappers.FiniteDifferenceObservation`.

    Args:
        spec, batch: as :class:`ObserverCore`.
        cutoff_hz: low-pass corner frequency, Hz, ``> 0``.
    """

    def __init__(self, spec: ArmTaskSpec, batch: int, cutoff_hz: float = 10.0) -> None:
        super().__init__(spec, batch)
        if isinstance(cutoff_hz, bool) or not isinstance(cutoff_hz, int | float | np.floating) \
                or not (np.isfinite(cutoff_hz) and cutoff_hz > 0):
            raise ValueError(f"cutoff_hz must be a positive finite number, got {cutoff_hz!r}")
        self.cutoff_hz = float(cutoff_hz)
        #: low-pass gain per control step, ``1 - exp(-2 pi cutoff_hz dt)``
        self.beta = float(1.0 - np.exp(-2.0 * np.pi * self.cutoff_hz * self.control_dt))
        self._q_prev = np.zeros((self.batch, self.n))
        self._dq = np.zeros((self.batch, self.n))

    def start(self, rows: np.ndarray, z: np.ndarray, info: Mapping[str, Any]) -> None:
        z = np.nan_to_num(z)
        self._q_prev = np.where(rows[:, None], z[:, : self.n], self._q_prev)
        self._dq = np.where(rows[:, None], 0.0, self._dq)

    def advance(self, rows: np.ndarray, z: np.ndarray, tau: np.ndarray,
                info: Mapping[str, Any]) -> None:
        n = self.n
        flat = z.reshape(-1)
        if not math.isfinite(np.dot(flat, flat)):  # (a square sum: cheaper than all(isfinite))
            z = np.nan_to_num(z)
        v = z[:, n:] if self.measures_velocity else (z[:, :n] - self._q_prev) / self.control_dt
        dq = self._dq + self.beta * (v - self._dq)
        self._dq = np.where(rows[:, None], dq, self._dq)
        self._q_prev = np.where(rows[:, None], z[:, :n], self._q_prev)

    def estimate(self) -> tuple[np.ndarray, np.ndarray]:
        return self._q_prev, self._dq
