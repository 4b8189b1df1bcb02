"""Measurement noise whose statistics the controller is not told.

Per episode a standard deviation is drawn per joint from ``std_range``; it may drift during the
episode (a slow sinusoid of relative amplitude ``drift`` and period ``drift_period``). The
distribution is Gaussian or Student-t (scaled to the same standard deviation), rare outliers
of ``outlier_scale`` standard deviations are added with probability ``outlier_prob`` per sample,
and the encoder quantizes the position to ``quantization`` rad.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class NoiseConfig:
    """Measurement-noise knobs (positions in rad, velocities in rad/s)."""

    std_range: tuple[float, float] = (0.0, 0.0)
    velocity_std_range: tuple[float, float] = (0.0, 0.0)
    distribution: str = "gaussian"  # or "student_t"
    dof: float = 3.0
    drift: float = 0.0
    drift_period: float = 4.0
    outlier_prob: float = 0.0
    outlier_scale: float = 20.0
    quantization: float = 0.0

    def validate(self) -> None:
        for name in ("std_range", "velocity_std_range"):
            lo, hi = getattr(self, name)
            if not (np.isfinite(lo) and np.isfinite(hi)) or lo < 0 or hi < lo:
                raise ValueError(f"noise {name} must satisfy 0 <= lo <= hi, got {(lo, hi)!r}")
        if self.distribution not in ("gaussian", "student_t"):
            raise ValueError(
                f"noise distribution must be 'gaussian' or 'student_t', got {self.distribution!r}"
            )
        if self.distribution == "student_t" and not self.dof > 2:
            raise ValueError(f"student_t noise needs dof > 2 (finite variance), got {self.dof!r}")
        if not 0 <= self.drift < 1:
            raise ValueError(f"noise drift must be in [0, 1), got {self.drift!r}")
        if not self.drift_period > 0:
            raise ValueError(f"noise drift_period must be positive, got {self.drift_period!r}")
        if not 0 <= self.outlier_prob <= 1:
            raise ValueError(f"noise outlier_prob must be in [0, 1], got {self.outlier_prob!r}")
        if self.outlier_scale < 0:
            raise ValueError(f"noise outlier_scale must be >= 0, got {self.outlier_scale!r}")
        if self.quantization < 0:
            raise ValueError(f"noise quantization must be >= 0, got {self.quantization!r}")


class MeasurementNoise:
    """Draws this episode's noise levels and corrupts measurements with them."""

    def __init__(self, config: NoiseConfig, n: int, rng: np.random.Generator) -> None:
        self.config = config
        self.rng = rng
        self.base_std = rng.uniform(*config.std_range, size=n)
        self.base_velocity_std = rng.uniform(*config.velocity_std_range, size=n)
        self.drift_phase = rng.uniform(0.0, 2 * np.pi, size=n)
        self._scale_t = np.sqrt((config.dof - 2.0) / config.dof) if config.dof > 2 else 1.0

    def level(self, times: np.ndarray) -> np.ndarray:
        """Relative noise level (k, n) at times (k,) s (ones without drift)."""
        c = self.config
        times = np.asarray(times, dtype=float)[:, None]
        if c.drift == 0.0:
            return np.ones((times.shape[0], self.base_std.shape[0]))
        return 1.0 + c.drift * np.sin(2 * np.pi * times / c.drift_period + self.drift_phase)

    def _sample(self, std: np.ndarray) -> np.ndarray:
        c = self.config
        if c.distribution == "student_t":
            e = self.rng.standard_t(c.dof, size=std.shape) * self._scale_t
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
        std = self.base_velocity_std * self.level(times)
        return self._sample(std), std

    def quantize(self, z: np.ndarray) -> np.ndarray:
        step = self.config.quantization
        return np.rint(z / step) * step if step > 0.0 else z
