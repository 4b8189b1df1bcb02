"""Super-twisting sliding mode control (second-order sliding mode) in computed-torque form.

Super-twisting algorithm (STA): Levant, "Sliding order and sliding accuracy in sliding mode
control", *Int. J. Control* 58(6) (1993) 1247-1263; strict Lyapunov analysis: Moreno &
Osorio, "Strict Lyapunov functions for the super-twisting algorithm", *IEEE Trans. Automatic
Control* 57(4) (2012) 1035-1040.

Tracking error ``e = q − q_d``, ``ė = q̇ − q̇_d``; surface ``s = ė + λe`` (rad/s) per joint.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._base import ControllerPolicy, per_joint, sig

__all__ = ["STAConfig", "SuperTwistingPolicy", "sta_condition", "sta_gains"]


def sta_condition(k1: np.ndarray | float, k2: np.ndarray | float,
                  lipschitz: np.ndarray | float) -> np.ndarray:
    """Levant's (1993) sufficient condition for the STA ``ṡ = −k1 sig^½(s) + w + ρ``,
    ``ẇ = −k2 sign(s)`` with ``|ρ̇| ≤ L`` (rad/s³): ``k2 > L`` and
    ``k1² ≥ 4L (k2 + L) / (k2 − L)``. Elementwise bool."""
    k1, k2, L = (np.asarray(x, dtype=float) for x in (k1, k2, lipschitz))
    with np.errstate(divide="ignore", invalid="ignore"):
        need = np.where(k2 > L, 4.0 * L * (k2 + L) / (k2 - L), np.inf)
    return (k2 > L) & (k1 * k1 >= need)


def sta_gains(lipschitz: float, margin: float = 1.1) -> tuple[float, float]:
    """Gains meeting :func:`sta_condition` for ``|ρ̇| ≤ L`` with a margin on both:
    ``k2 = margin·L``, ``k1 = √(margin · 4L(k2 + L)/(k2 − L))`` (returns ``(k1, k2)``;
    margin > 1)."""
    if not (np.isfinite(lipschitz) and lipschitz > 0 and margin > 1):
        raise ValueError(f"need L > 0 and margin > 1, got L={lipschitz!r}, margin={margin!r}")
    k2 = margin * lipschitz
    k1 = float(np.sqrt(margin * 4.0 * lipschitz * (k2 + lipschitz) / (k2 - lipschitz)))
    return k1, float(k2)


@dataclass(frozen=True)
class STAConfig:
    """STA gains: ``lam`` λ (1/s) surface slope; ``k1`` (rad^½/s^{3/2}) of
    ``k1 sig^½(s)``; ``k2`` (rad/s³) the integral gain; ``w_max`` (rad/s²) safeguard bound on
    the integral term ``|w|`` (``None`` = unbounded; inactive while ``|ρ| < w_max``).
    Defaults λ = 30, k1 = 12, k2 = 100: Levant's condition holds for ``|ρ̇| ≤ L`` up to
    L ≈ 22.7 rad/s³ (:func:`sta_condition`); λ = 30 rather than 15 halves the offset
    ``e ≈ −b_v/λ`` left by the UKF's velocity bias ``b_v`` under ``full``.
    ``disturbance_feedforward`` (``"auto"``, ``True``, ``False``): add ``−tau_dist_hat`` to the
    torque; ``"auto"`` = when the observation has it (``ntsmc_gym.policies._base``).
    """

    lam: float | tuple[float, ...] = 30.0
    k1: float | tuple[float, ...] = 12.0
    k2: float | tuple[float, ...] = 100.0
    w_max: float | None = 200.0
    disturbance_feedforward: str | bool = "auto"


class SuperTwistingPolicy(ControllerPolicy):
    """Super-twisting SMC through the nominal model (computed-torque form)::

        s = ė + λe
        u = −k1 sig^½(s) + w,          ẇ = −k2 sign(s)        (w per env and joint, rad/s²)
        τ = M0(q)(q̈_d − λė + u) + C0(q, q̇) q̇ + G0(q)

    With ``M = M0`` the closed loop is ``ṡ = −k1 sig^½(s) + w + ρ``, ρ = M0⁻¹ times the
    lumped torque uncertainty (rad/s²): the STA. If ``|ρ̇| ≤ L``, ``k2 > L`` and
    ``k1² ≥ 4L(k2 + L)/(k2 − L)`` (Levant 1993, :func:`sta_condition`), ``s = ṡ = 0`` is
    reached in finite time (Moreno & Osorio 2012 give a strict quadratic Lyapunov function
    in ``[sig^½(s), w]``), then ``e → 0`` as ``e^{−λt}``. The control is continuous (the
    discontinuity is integrated); ``w`` is integrated by explicit Euler at the control
    period, clipped to ``±w_max``, and reset to 0 at episode start.
    ``sliding_variable``: last ``s`` (rad/s); :attr:`integral` the current ``w``.
    """

    config_class = STAConfig
    name = "sta"

    def _setup(self) -> None:
        c, n = self.config, self.n
        self.lam = per_joint("lam", c.lam, n)
        self.k1 = per_joint("k1", c.k1, n)
        self.k2 = per_joint("k2", c.k2, n)
        if c.w_max is not None and not (np.isfinite(c.w_max) and c.w_max > 0):
            raise ValueError(f"w_max must be None or > 0, got {c.w_max!r}")
        self._w = np.zeros((0, n))

    def _allocate(self, n_envs: int) -> None:
        self._w = np.zeros((n_envs, self.n))

    def _reset_envs(self, mask: np.ndarray) -> None:
        self._w[mask] = 0.0

    @property
    def integral(self) -> np.ndarray:
        """The integral term ``w``, (n_envs, n), rad/s²."""
        return self._w.copy()

    def _control(self, q, dq, q_d, dq_d, ddq_d):
        e, de = q - q_d, dq - dq_d
        s = de + self.lam * e
        self._sliding = s
        u = self._w - self.k1 * sig(s, 0.5)
        w = self._w - self.dt * self.k2 * np.sign(s)
        if self.config.w_max is not None:
            np.maximum(w, -self.config.w_max, out=w)  # clip, cheaper than np.clip here
            np.minimum(w, self.config.w_max, out=w)
        self._w = w
        v = ddq_d - self.lam * de + u
        return self.model.inverse_dynamics(q, dq, v)  # M0 v + C0 q̇ + G0 (RNEA)
