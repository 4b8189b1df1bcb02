"""Model-based baselines without a sliding surface: PD plus gravity, PID plus gravity (with
anti-windup), computed torque, and the zero-torque sanity row.

Tracking error ``e = q − q_d``, ``ė = q̇ − q̇_d`` (rad, rad/s); ``M0, C0, G0`` the nominal
model (:class:`~ntsmc_gym.dynamics.NominalModel`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._base import ControllerPolicy, per_joint

__all__ = ["CTCConfig", "ComputedTorquePolicy", "PDGravityConfig", "PDGravityPolicy",
           "PIDGravityConfig", "PIDGravityPolicy", "ZeroConfig", "ZeroTorquePolicy"]


@dataclass(frozen=True)
class PDGravityConfig:
    """Gains of PD + gravity compensation.

    ``omega`` (rad/s) and ``zeta`` set ``K_p = ω² m``, ``K_d = 2ζω m`` with ``m`` the diagonal
    of ``M0(q_home)`` (kg·m²), so that every joint has about the same bandwidth on any arm.
    ``kp`` / ``kd`` (N·m/rad, N·m·s/rad; scalar or (n,)) override them.
    ``disturbance_feedforward`` (``"auto"``, ``True``, ``False``): add ``−tau_dist_hat`` to the
    torque; ``"auto"`` = when the observation has it (``ntsmc_gym.policies._base``).
    """

    omega: float | tuple[float, ...] = 30.0
    zeta: float | tuple[float, ...] = 1.0
    kp: float | tuple[float, ...] | None = None
    kd: float | tuple[float, ...] | None = None
    disturbance_feedforward: str | bool = "auto"



class PDGravityPolicy(ControllerPolicy):
    """PD with nominal gravity compensation: ``τ = G0(q) − K_p e − K_d ė``.

    No feed-forward of the reference acceleration: the simplest model-based law, the floor
    any other controller should beat. No memory.
    """

    config_class = PDGravityConfig
    name = "pd"

    def _setup(self) -> None:
        c, n = self.config, self.n
        m = np.diag(self.model.mass_matrix(self.specs.home))
        w = per_joint("omega", c.omega, n)
        z = per_joint("zeta", c.zeta, n)
        self.kp = per_joint("kp", c.kp, n) if c.kp is not None else w * w * m
        self.kd = per_joint("kd", c.kd, n) if c.kd is not None else 2.0 * z * w * m

    def _control(self, q, dq, q_d, dq_d, ddq_d):
        return self.model.gravity(q) - self.kp * (q - q_d) - self.kd * (dq - dq_d)


@dataclass(frozen=True)
class PIDGravityConfig:
    """Gains of PID + gravity compensation.

    ``omega`` (rad/s), ``zeta`` as :class:`PDGravityConfig` (``K_p = ω² m``, ``K_d = 2ζω m``,
    ``m = diag M0(q_home)``, kg·m²); integral gain ``K_i = ki_ratio · ω · K_p`` (N·m/(rad·s)),
    i.e. the "ω/3 rule" for ``ki_ratio = 1/3``: the loop ``m s³ + K_d s² + K_p s + K_i`` is
    ``m (s³ + 2ζω s² + ω² s + ki_ratio ω³)``, Hurwitz (Routh) iff ``2ζ > ki_ratio``.
    ``kp`` / ``kd`` / ``ki`` (scalar or (n,)) override them.
    ``disturbance_feedforward`` (``"auto"``, ``True``, ``False``): add ``−tau_dist_hat`` to the
    torque; ``"auto"`` = when the observation has it (``ntsmc_gym.policies._base``).
    """

    omega: float | tuple[float, ...] = 30.0
    zeta: float | tuple[float, ...] = 1.0
    ki_ratio: float = 1.0 / 3.0
    kp: float | tuple[float, ...] | None = None
    kd: float | tuple[float, ...] | None = None
    ki: float | tuple[float, ...] | None = None
    disturbance_feedforward: str | bool = "auto"


class PIDGravityPolicy(PDGravityPolicy):
    """PID with nominal gravity compensation and conditional-integration anti-windup::

        τ = G0(q) − K_p e − K_d ė − K_i z,      z = ∫ e dt   (rad·s, per env and joint)

    Anti-windup (conditional integration, a.k.a. clamping; Åström & Hägglund, *Advanced PID
    Control*, ISA 2006, §3.5; Visioli, *Practical PID Control*, Springer 2006, ch. 3): after
    the torque is computed, ``z ← z + Δt e`` (explicit Euler) on every joint **except** where
    the unsaturated torque is beyond its limit ``|τ_j| ≥ τ_max,j`` and integrating would push
    it further (``sign(τ_j) = −sign(e_j)``, since ``−K_i z`` moves by ``−K_i Δt e``). In
    addition the integral torque is clamped, ``|K_i z| ≤ τ_max``, so the integrator stays
    bounded whatever the saturation history. ``z = 0`` at every episode start.
    """

    config_class = PIDGravityConfig
    name = "pid"

    def _setup(self) -> None:
        super()._setup()
        c, n = self.config, self.n
        if not (np.isfinite(c.ki_ratio) and c.ki_ratio >= 0):
            raise ValueError(f"ki_ratio must be a finite number >= 0, got {c.ki_ratio!r}")
        w = per_joint("omega", c.omega, n)
        self.ki = (per_joint("ki", c.ki, n, allow_zero=True) if c.ki is not None
                   else c.ki_ratio * w * self.kp)
        with np.errstate(divide="ignore"):
            self._z_max = np.where(self.ki > 0, self.torque_limits / self.ki, 0.0)
        self._z = np.zeros((0, n))

    def _allocate(self, n_envs: int) -> None:
        self._z = np.zeros((n_envs, self.n))

    def _reset_envs(self, mask: np.ndarray) -> None:
        self._z[mask] = 0.0

    @property
    def integrator(self) -> np.ndarray:
        """The integral of the error ``z``, (n_envs, n), rad·s."""
        return self._z.copy()

    def _control(self, q, dq, q_d, dq_d, ddq_d):
        e = q - q_d
        tau = self.model.gravity(q) - self.kp * e - self.kd * (dq - dq_d) - self.ki * self._z
        winding = (np.abs(tau) >= self.torque_limits) & (np.sign(tau) == -np.sign(e))
        z = self._z + np.where(winding, 0.0, self.dt * e)
        np.maximum(z, -self._z_max, out=z)  # clip, cheaper than np.clip here
        self._z = np.minimum(z, self._z_max, out=z)
        return tau


@dataclass(frozen=True)
class ZeroConfig:
    """No gains: the zero-torque law has nothing to configure (nor to tune)."""


class ZeroTorquePolicy(ControllerPolicy):
    """``τ = 0``: the sanity row of a benchmark (the arm falls under gravity; the score of
    doing nothing). Needs no velocity and never adds the disturbance feed-forward."""

    config_class = ZeroConfig
    name = "zero"
    needs_velocity = False

    def _control(self, q, dq, q_d, dq_d, ddq_d):
        return np.zeros_like(q)


@dataclass(frozen=True)
class CTCConfig:
    """Computed-torque gains: error dynamics ``ë + 2ζω ė + ω² e = 0`` (ω rad/s).
    ``disturbance_feedforward`` (``"auto"``, ``True``, ``False``): add ``−tau_dist_hat`` to the
    torque; ``"auto"`` = when the observation has it (``ntsmc_gym.policies._base``).
    """

    omega: float | tuple[float, ...] = 30.0
    zeta: float | tuple[float, ...] = 1.0
    disturbance_feedforward: str | bool = "auto"



class ComputedTorquePolicy(ControllerPolicy):
    """Computed torque (inverse dynamics) on the nominal model:
    ``τ = M0(q)(q̈_d − 2ζω ė − ω² e) + C0(q, q̇) q̇ + G0(q)``. No memory, no robust term."""

    config_class = CTCConfig
    name = "ctc"

    def _setup(self) -> None:
        w = per_joint("omega", self.config.omega, self.n)
        z = per_joint("zeta", self.config.zeta, self.n)
        self.kp = w * w
        self.kd = 2.0 * z * w

    def _control(self, q, dq, q_d, dq_d, ddq_d):
        v = ddq_d - self.kp * (q - q_d) - self.kd * (dq - dq_d)
        return self.model.inverse_dynamics(q, dq, v)  # M0 v + C0 q̇ + G0 (RNEA)
