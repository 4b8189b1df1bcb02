"""Measurement noise whose statistics the controller is not told, and the sensor latency.

Per episode a standard deviation is drawn per joint from ``noise_std``; it may drift during the
episode (a slow sinusoid of relative amplitude ``noise_drift`` and period ``noise_drift_period``).
The distribution is Gaussian or Student-t (scaled to the same standard deviation), rare outliers
of ``outlier_scale`` standard deviations are added with probability ``outlier_prob`` per sample,
and the encoder quantizes the position to ``quantization`` rad. The observation then carries
the measurement of ``measurement_delay`` control steps earlier (its noise included: a delayed
sample is the noisy sample of its own time); the environment applies the delay.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ntsmc_gym.envs.knobs import check_fields, choice, documented, knob, number, span

#: Longest sensor latency, control steps (the delay line holds that many measurements per row).
MAX_MEASUREMENT_DELAY = 1000


@documented
@dataclass(frozen=True)
class NoiseConfig:
    """Measurement-noise section of :class:`~ntsmc_gym.envs.ArmTrackingConfig`.

    Field names are the environment's keyword arguments. Bounds keep every observation finite
    (a std above 1 rad is no longer a measurement).
    """

    noise_std: tuple[float, float] = knob(
        (0.0, 0.0), "rad (std range, per joint)",
        "position-noise std, drawn per joint per episode in [a, b]", span(0.0, 1.0))
    velocity_noise_std: tuple[float, float] = knob(
        (0.0, 0.0), "rad/s (std range, only with measure_velocity)",
        "velocity-noise std, drawn per joint per episode", span(0.0, 100.0))
    noise_distribution: str = knob(
        "gaussian", "-", "`gaussian` or `student_t` (scaled to the same std)",
        choice(("gaussian", "student_t")))
    noise_dof: float = knob(
        3.0, "-", "Student-t degrees of freedom (> 2: finite variance)",
        number(2.0, None, lo_open=True))
    noise_drift: float = knob(
        0.0, "relative", "amplitude of a slow sinusoidal drift of the std, in [0, 1)",
        number(0.0, 1.0, hi_open=True))
    noise_drift_period: float = knob(
        4.0, "s", "period of the drift", number(1e-3, None))
    outlier_prob: float = knob(
        0.0, "per sample", "probability of an outlier", number(0.0, 1.0))
    outlier_scale: float = knob(
        20.0, "× std", "std of an outlier, in multiples of the noise std", number(0.0, 1e3))
    quantization: float = knob(
        0.0, "rad", "encoder resolution (0 = off; 1e-12 to 1 rad)",
        number(1e-12, 1.0, zero_ok=True))
    measurement_delay: int = knob(
        0, "control steps", "sensor latency: the observation's q (and dq) is the measurement of "
        "that many control steps earlier, noise included; the first one is repeated until that "
        "many exist; `measurement_delay_s` gives it in s instead (a whole number of control "
        "periods)", number(0, MAX_MEASUREMENT_DELAY, integer=True))

    def __post_init__(self) -> None:
        check_fields(self)


class MeasurementNoise:
    """Draws this episode's noise levels and corrupts measurements with them."""

    def __init__(self, config: NoiseConfig, n: int, rng: np.random.Generator) -> None:
        self.config = config
        self.rng = rng
        self.base_std = rng.uniform(*config.noise_std, size=n)
        self.base_velocity_std = rng.uniform(*config.velocity_noise_std, size=n)
        self.drift_phase = rng.uniform(0.0, 2 * np.pi, size=n)
        dof = config.noise_dof
        self._scale_t = np.sqrt((dof - 2.0) / dof)

    def level(self, times: np.ndarray) -> np.ndarray:
        """Relative noise level (k, n) at times (k,) s (ones without drift)."""
        c = self.config
        times = np.asarray(times, dtype=float)[:, None]
        if c.noise_drift == 0.0:
            return np.ones((times.shape[0], self.base_std.shape[0]))
        return 1.0 + c.noise_drift * np.sin(2 * np.pi * times / c.noise_drift_period
                                            + self.drift_phase)

    def _sample(self, std: np.ndarray) -> np.ndarray:
        c = self.config
        if c.noise_distribution == "student_t":
            e = self.rng.standard_t(c.noise_dof, size=std.shape) * self._scale_t
        else:
            e = self.rng.standard_normal(std.shape)
        e = e * std
        if c.outlier_prob > 0.0:
            hit = self.rng.random(std.shape) < c.outlier_prob
            e = e + hit * self.rng.standard_normal(std.shape) * c.outlier_scale * std
        return e

    def position_block(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Additive position noise (k, n) rad for the measurements at ``times`` (k,), and the
        true std (k, n) at those times. Quantization is applied by :meth:`quantize`."""
        std = self.base_std * self.level(times)
        return self._sample(std), std

    def velocity_block(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Additive velocity noise (k, n) rad/s and its true std (k, n) at ``times`` (k,)."""
        std = self.base_velocity_std * self.level(times)
        return self._sample(std), std

    def quantize(self, z: np.ndarray) -> np.ndarray:
        """Positions ``z`` rounded to the encoder resolution (unchanged when it is 0)."""
        step = self.config.quantization
        return np.rint(z / step) * step if step > 0.0 else z
