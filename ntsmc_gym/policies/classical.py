"""Model-based baselines without a sliding surface: PD plus gravity and computed torque.

Tracking error ``e = q − q_d``, ``ė = q̇ − q̇_d`` (rad, rad/s); ``M0, C0, G0`` the nominal
model (:class:`~ntsmc_gym.dynamics.NominalModel`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._base import ControllerPolicy, per_joint

__all__ = ["CTCConfig", "ComputedTorquePolicy", "PDGravityConfig", "PDGravityPolicy"]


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
