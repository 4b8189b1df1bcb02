"""Sliding-mode controllers: classical SMC with a boundary layer, and the non-singular
terminal sliding mode controller (NTSMC) of Feng, Yu & Man, *Automatica* 38 (2002) 2159-2167.

Tracking error ``e = q − q_d``, ``ė = q̇ − q̇_d``. All switching gains are accelerations
(rad/s²): the switching part enters as ``M0 u_s``, so it compensates a lumped uncertainty
``M0⁻¹ρ`` (docs/algorithms.md, "NTSMC").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._base import ControllerPolicy, per_joint, sig

__all__ = [
    "NTSMCConfig",
    "NTSMCPolicy",
    "SMCConfig",
    "SMCPolicy",
    "check_exponents",
    "ntsmc_equivalent",
    "ntsmc_gain",
    "ntsmc_surface",
    "reaching_time_bound",
]


def check_exponents(p: int, q: int) -> float:
    """Validate ``p > q`` positive odd integers with ``1 < p/q < 2``; return ``p/q``."""
    for name, v in (("p", p), ("q", q)):
        if isinstance(v, bool) or not isinstance(v, int | np.integer) or v <= 0 or v % 2 == 0:
            raise ValueError(f"{name} must be a positive odd integer, got {name}={v!r} "
                             f"(p={p!r}, q={q!r})")
    ratio = p / q
    if not 1.0 < ratio < 2.0:
        raise ValueError(f"NTSMC exponents need 1 < p/q < 2, got p={p}, q={q} (p/q={ratio:.4g})")
    return float(ratio)


def ntsmc_surface(e: np.ndarray, de: np.ndarray, beta: np.ndarray, gamma: float) -> np.ndarray:
    """``s = e + β⁻¹ sig^γ(ė)``, γ = p/q (rad)."""
    return e + sig(de, gamma) / beta


def ntsmc_equivalent(de: np.ndarray, beta: np.ndarray, gamma: float) -> np.ndarray:
    """The non-singular equivalent-control acceleration ``(q/p) β sig^{2−p/q}(ė)`` (rad/s²)."""
    return beta * sig(de, 2.0 - gamma) / gamma


def ntsmc_gain(de: np.ndarray, beta: np.ndarray, gamma: float) -> np.ndarray:
    """Diagonal of ``N(ė) = (p/q) β⁻¹ |ė|^{p/q−1}`` (≥ 0, unsigned power: p/q − 1 has an even
    numerator), so that ``ṡ = N(ė)(M0⁻¹ρ − u_s)``."""
    return gamma * np.abs(de) ** (gamma - 1.0) / beta


def reaching_time_bound(e_r: np.ndarray, beta: np.ndarray, p: int, q: int) -> np.ndarray:
    """Finite time from ``s = 0`` to ``e = 0`` (Feng et al. 2002):
    ``t_s = p/(p−q) · β^{−q/p} · |e(t_r)|^{1−q/p}`` (s), per joint."""
    return p / (p - q) * np.asarray(beta, float) ** (-q / p) * np.abs(e_r) ** (1.0 - q / p)


def _switch(s: np.ndarray, mode: str, phi: np.ndarray) -> np.ndarray:
    if mode == "sign":
        return np.sign(s)
    return _sat(s / phi)


def _sat(x: np.ndarray) -> np.ndarray:
    """``clip(x, −1, 1)`` in place (two ufunc calls: cheaper than ``np.clip`` on tiny arrays)."""
    np.maximum(x, -1.0, out=x)
    return np.minimum(x, 1.0, out=x)


@dataclass(frozen=True)
class SMCConfig:
    """Classical SMC: surface ``s = ė + λ e`` (rad/s), gain ``k`` (rad/s²), boundary layer
    ``phi`` (rad/s) of ``sat(s/φ)``.
    ``disturbance_feedforward`` (``"auto"``, ``True``, ``False``): add ``−tau_dist_hat`` to the
    torque; ``"auto"`` = when the observation has it (``ntsmc_gym.policies._base``).
    """

    lam: float | tuple[float, ...] = 15.0
    k: float | tuple[float, ...] = 40.0
    phi: float | tuple[float, ...] = 0.3
    disturbance_feedforward: str | bool = "auto"



class SMCPolicy(ControllerPolicy):
    """Boundary-layer sliding mode control (Slotine & Li):
    ``τ = M0(q)(q̈_d − λ ė − k sat(s/φ)) + C0 q̇ + G0``, ``s = ė + λ e``.

    Inside the layer it is a PD law of gains ``λ + k/φ`` and ``λ k/φ`` on ``ė`` and ``e``.
    ``sliding_variable``: last ``s`` (rad/s).
    """

    config_class = SMCConfig
    name = "smc"

    def _setup(self) -> None:
        c, n = self.config, self.n
        self.lam = per_joint("lam", c.lam, n)
        self.k = per_joint("k", c.k, n, allow_zero=True)
        self.phi = per_joint("phi", c.phi, n)

    def _control(self, q, dq, q_d, dq_d, ddq_d):
        e, de = q - q_d, dq - dq_d
        s = de + self.lam * e
        self._sliding = s
        v = ddq_d - self.lam * de - self.k * _sat(s / self.phi)
        return self.model.inverse_dynamics(q, dq, v)  # M0 v + C0 q̇ + G0 (RNEA)


@dataclass(frozen=True)
class NTSMCConfig:
    """NTSMC gains: odd ``p > q`` with ``1 < p/q < 2``; ``beta`` (B = diag β > 0); switching
    gain ``k`` (rad/s²; must exceed the uncertainty ``|M0⁻¹ρ|``); ``switching`` ``"sign"``
    or ``"sat"`` with boundary layer ``phi`` (rad, units of s).
    ``disturbance_feedforward`` (``"auto"``, ``True``, ``False``): add ``−tau_dist_hat`` to the
    torque; ``"auto"`` = when the observation has it (``ntsmc_gym.policies._base``).
    """

    p: int = 5
    q: int = 3
    beta: float | tuple[float, ...] = 10.0
    k: float | tuple[float, ...] = 40.0
    switching: str = "sign"
    phi: float | tuple[float, ...] = 0.02
    disturbance_feedforward: str | bool = "auto"



class NTSMCPolicy(ControllerPolicy):
    """Non-singular terminal sliding mode control (Feng, Yu & Man 2002).

    Surface ``s = e + B⁻¹ sig^{p/q}(ė)``; control
    ``τ = M0(q)[q̈_d − (q/p) B sig^{2−p/q}(ė) − u_s] + C0(q, q̇) q̇ + G0(q)`` with
    ``u_s = K sign(s)`` (``switching="sign"``) or ``K sat(s/φ)`` (``"sat"``). With M = M0 the
    closed loop is ``ṡ = N(ė)(M0⁻¹ρ − u_s)``, ``N = (p/q) B⁻¹ diag|ė|^{p/q−1}``; only
    non-negative powers of ``|ė|`` appear (non-singular). On ``s = 0`` each joint reaches
    ``e = 0`` within :func:`reaching_time_bound`. ``sliding_variable``: last ``s`` (rad).
    """

    config_class = NTSMCConfig
    name = "ntsmc"

    def _setup(self) -> None:
        c, n = self.config, self.n
        self.gamma = check_exponents(c.p, c.q)
        self.beta = per_joint("beta", c.beta, n)
        self.k = per_joint("k", c.k, n, allow_zero=True)
        self.phi = per_joint("phi", c.phi, n)
        if c.switching not in ("sign", "sat"):
            raise ValueError(f"switching must be 'sign' or 'sat', got {c.switching!r}")

    def _control(self, q, dq, q_d, dq_d, ddq_d):
        e, de = q - q_d, dq - dq_d
        s = ntsmc_surface(e, de, self.beta, self.gamma)
        self._sliding = s
        u_s = self.k * _switch(s, self.config.switching, self.phi)
        v = ddq_d - ntsmc_equivalent(de, self.beta, self.gamma) - u_s
        return self.model.inverse_dynamics(q, dq, v)  # M0 v + C0 q̇ + G0 (RNEA)
