"""External disturbances on the plant, N·m per joint (and N at the end effector).

``tau_d(t) = sine + step + Ornstein-Uhlenbeck`` (band-limited random with correlation time
``ou_tau``); each amplitude is a fraction of the joint's torque limit so that one setting
suits any arm. An external force (world frame, N) acts at the tool from ``ee_force_time`` on.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import lfilter


@dataclass(frozen=True)
class DisturbanceConfig:
    """Disturbance knobs; amplitudes as fractions of the torque limits."""

    sine_amplitude: float = 0.0
    sine_frequency: tuple[float, float] = (0.5, 2.0)  # Hz, drawn per joint per episode
    step_amplitude: float = 0.0
    step_time: float = 1.0  # s
    ou_std: float = 0.0  # stationary std
    ou_tau: float = 0.05  # correlation time, s
    ee_force: tuple[float, float, float] = (0.0, 0.0, 0.0)  # N, world frame
    ee_force_time: float = 1.0  # s

    def validate(self) -> None:
        for name in ("sine_amplitude", "step_amplitude", "ou_std"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"disturbance {name} must be a finite value >= 0, got {v!r}")
        if not self.ou_tau > 0:
            raise ValueError(f"disturbance ou_tau must be positive, got {self.ou_tau!r}")
        lo, hi = self.sine_frequency
        if not 0 <= lo <= hi:
            raise ValueError(f"disturbance sine_frequency must be 0 <= lo <= hi, got {(lo, hi)!r}")
        if len(self.ee_force) != 3 or not np.all(np.isfinite(self.ee_force)):
            raise ValueError(f"ee_force must be 3 finite numbers (N), got {self.ee_force!r}")

    @property
    def active(self) -> bool:
        return self.sine_amplitude > 0 or self.step_amplitude > 0 or self.ou_std > 0


class JointDisturbance:
    """One episode's disturbance process, advanced once per physics step."""

    def __init__(
        self,
        config: DisturbanceConfig,
        torque_limits: np.ndarray,
        dt: float,
        rng: np.random.Generator,
    ) -> None:
        n = torque_limits.shape[0]
        self.config = config
        self.rng = rng
        self.sine_amp = config.sine_amplitude * torque_limits
        self.sine_w = 2 * np.pi * rng.uniform(*config.sine_frequency, size=n)
        self.sine_phase = rng.uniform(0.0, 2 * np.pi, size=n)
        self.step = config.step_amplitude * torque_limits * rng.choice([-1.0, 1.0], size=n)
        self.ou_std = config.ou_std * torque_limits
        self._ou_decay = np.exp(-dt / config.ou_tau)
        self._ou_kick = self.ou_std * np.sqrt(1.0 - self._ou_decay**2)
        self.ou = self.ou_std * rng.standard_normal(n) if config.ou_std > 0 else np.zeros(n)
        self.zero = np.zeros(n)

    def block(self, times: np.ndarray) -> np.ndarray:
        """Disturbance torques (k, n) N·m at consecutive physics-step times (k,) s; the random
        part continues from the previous block."""
        c = self.config
        times = np.asarray(times, dtype=float)
        k, n = times.shape[0], self.zero.shape[0]
        if not c.active:
            return np.zeros((k, n))
        tau = self.sine_amp * np.sin(self.sine_w * times[:, None] + self.sine_phase)
        if c.step_amplitude > 0:
            tau = tau + (times[:, None] >= c.step_time) * self.step
        if c.ou_std > 0:
            kicks = self._ou_kick * self.rng.standard_normal((k, n))
            ou = lfilter([1.0], [1.0, -self._ou_decay], kicks, axis=0,
                         zi=(self._ou_decay * self.ou)[None, :])[0]
            self.ou = ou[-1].copy()
            tau = tau + ou
        return tau
