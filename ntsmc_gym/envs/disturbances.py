"""External disturbances on the plant, N·m per joint (and N at the end effector).

``tau_d(t) = sine + step + Ornstein-Uhlenbeck`` (band-limited random with correlation time
``dist_ou_tau``); each amplitude is a fraction of the joint's torque limit so that one setting
suits any arm. An external force (world frame, N) acts at the tool from ``ee_force_time`` on.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ntsmc_gym.envs.knobs import check_fields, documented, knob, number, span, vector


@documented
@dataclass(frozen=True)
class DisturbanceConfig:
    """Disturbance section of :class:`~ntsmc_gym.envs.ArmTrackingConfig`; amplitudes are
    fractions of each joint's torque limit τ_max. Field names are the environment's keywords."""

    dist_sine: float = knob(
        0.0, "× τ_max", "amplitude of a sinusoidal joint torque", number(0.0, None))
    dist_sine_freq: tuple[float, float] = knob(
        (0.5, 2.0), "Hz (range)", "its frequency, drawn per joint per episode (random phase)",
        span(0.0, None))
    dist_step: float = knob(
        0.0, "× τ_max", "amplitude of a torque step with a random sign per joint",
        number(0.0, None))
    dist_step_time: float = knob(
        1.0, "s", "time of the step", number(0.0, None))
    dist_ou: float = knob(
        0.0, "× τ_max (std)", "stationary std of an Ornstein-Uhlenbeck torque",
        number(0.0, None))
    dist_ou_tau: float = knob(
        0.05, "s", "its correlation time", number(0.0, None, lo_open=True))
    ee_force: tuple[float, float, float] = knob(
        (0.0, 0.0, 0.0), "N (world frame)", "external force at the tool", vector(3))
    ee_force_time: float = knob(
        1.5, "s", "time from which the force acts", number(0.0, None))

    def __post_init__(self) -> None:
        check_fields(self)

    @property
    def active(self) -> bool:
        """Whether any joint-torque disturbance is on (``ee_force`` is handled apart)."""
        return self.dist_sine > 0 or self.dist_step > 0 or self.dist_ou > 0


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
        self.sine_amp = config.dist_sine * torque_limits
        self.sine_w = 2 * np.pi * rng.uniform(*config.dist_sine_freq, size=n)
        self.sine_phase = rng.uniform(0.0, 2 * np.pi, size=n)
        self.step = config.dist_step * torque_limits * rng.choice([-1.0, 1.0], size=n)
        self.ou_std = config.dist_ou * torque_limits
        self._ou_decay = np.exp(-dt / config.dist_ou_tau)
        self._ou_kick = self.ou_std * np.sqrt(1.0 - self._ou_decay**2)
        self.ou = self.ou_std * rng.standard_normal(n) if config.dist_ou > 0 else np.zeros(n)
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
        if c.dist_step > 0:
            tau = tau + (times[:, None] >= c.dist_step_time) * self.step
        if c.dist_ou > 0:
            from scipy.signal import lfilter  # scipy.signal takes ~1 s to import: on first use

            kicks = self._ou_kick * self.rng.standard_normal((k, n))
            ou = lfilter([1.0], [1.0, -self._ou_decay], kicks, axis=0,
                         zi=(self._ou_decay * self.ou)[None, :])[0]
            self.ou = ou[-1].copy()
            tau = tau + ou
        return tau
