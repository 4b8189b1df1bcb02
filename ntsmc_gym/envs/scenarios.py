"""Configuration of the arm-tracking task and the named scenarios.

Every knob is a field of :class:`ArmTrackingConfig` and a keyword argument of the environment;
a scenario is only a set of defaults for some of them (:data:`SCENARIOS`). Fractions refer to
each joint's torque limit so that the same scenario suits any arm.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ntsmc_gym.envs.disturbances import DisturbanceConfig
from ntsmc_gym.envs.noise import NoiseConfig
from ntsmc_gym.envs.trajectories import TrajectoryConfig


@dataclass(frozen=True)
class ArmTrackingConfig:
    """All knobs of ``ntsmc_gym/ArmTracking-v0``.

    Robot and timing:
        robot: ``"puma560"``, ``"ur5"`` or a URDF path. armature: PUMA motor armature
        (``None`` = robot default, on for the PUMA 560). physics_freq / control_freq: Hz, the
        first a multiple of the second. episode_seconds: episode length, s.
    Observation:
        measure_velocity: also measure joint velocities (noisy) instead of positions only.
    Reference:
        trajectory: ``"sine"``, ``"multisine"``, ``"minjerk"`` or a callable
        ``t -> (q_d, dq_d, ddq_d)``. traj_amplitude (rad) and traj_frequency (Hz): (lo, hi)
        ranges drawn per joint per episode. initial_error: rad, added to q_d(0) with a random
        sign per joint.
    Measurement noise (hidden from the controller):
        noise_std: (lo, hi) std range of position noise, rad, drawn per joint per episode.
        velocity_noise_std: same for velocities, rad/s. noise_distribution: ``"gaussian"`` or
        ``"student_t"`` (with noise_dof). noise_drift: relative amplitude of a slow sinusoidal
        drift of the std, period noise_drift_period s. outlier_prob / outlier_scale: rare
        outliers of outlier_scale std. quantization: encoder resolution, rad.
    Disturbances (fractions of the torque limits):
        dist_sine (+ dist_sine_freq Hz range), dist_step (from dist_step_time s), dist_ou
        (Ornstein-Uhlenbeck std, correlation time dist_ou_tau s), ee_force (N, world frame, at
        the tool from ee_force_time s).
    Model mismatch (plant only, never in the nominal model):
        payload_mass: kg at the tool. link_mass_scale: (lo, hi) factor on every link's mass and
        inertia, drawn per episode. viscous_friction: N·m·s/rad per unit torque limit.
        coulomb_friction: fraction of the torque limit.
    Reward (for RL; the metrics do not use it):
        ``r = exp(-||e|| / reward_error_scale) - reward_effort_weight * mean(a²)``.
    """

    robot: str = "puma560"
    armature: bool | None = None
    physics_freq: int = 1000
    control_freq: int = 500
    episode_seconds: float = 4.0
    measure_velocity: bool = False
    trajectory: str | Callable = "sine"
    traj_amplitude: tuple[float, float] = (0.2, 0.5)
    traj_frequency: tuple[float, float] = (0.1, 0.4)
    initial_error: float | tuple[float, ...] = 0.0
    noise_std: tuple[float, float] = (0.0, 0.0)
    velocity_noise_std: tuple[float, float] = (0.0, 0.0)
    noise_distribution: str = "gaussian"
    noise_dof: float = 3.0
    noise_drift: float = 0.0
    noise_drift_period: float = 4.0
    outlier_prob: float = 0.0
    outlier_scale: float = 20.0
    quantization: float = 0.0
    dist_sine: float = 0.0
    dist_sine_freq: tuple[float, float] = (0.5, 2.0)
    dist_step: float = 0.0
    dist_step_time: float = 1.0
    dist_ou: float = 0.0
    dist_ou_tau: float = 0.05
    ee_force: tuple[float, float, float] = (0.0, 0.0, 0.0)
    ee_force_time: float = 1.5
    payload_mass: float = 0.0
    link_mass_scale: tuple[float, float] = (1.0, 1.0)
    viscous_friction: float = 0.0
    coulomb_friction: float = 0.0
    reward_error_scale: float = 0.1
    reward_effort_weight: float = 0.01
    scenario: str = field(default="nominal")

    # ------------------------------------------------------------------ derived pieces
    def noise(self) -> NoiseConfig:
        return NoiseConfig(
            std_range=tuple(self.noise_std),
            velocity_std_range=tuple(self.velocity_noise_std),
            distribution=self.noise_distribution,
            dof=self.noise_dof,
            drift=self.noise_drift,
            drift_period=self.noise_drift_period,
            outlier_prob=self.outlier_prob,
            outlier_scale=self.outlier_scale,
            quantization=self.quantization,
        )

    def disturbance(self) -> DisturbanceConfig:
        return DisturbanceConfig(
            sine_amplitude=self.dist_sine,
            sine_frequency=tuple(self.dist_sine_freq),
            step_amplitude=self.dist_step,
            step_time=self.dist_step_time,
            ou_std=self.dist_ou,
            ou_tau=self.dist_ou_tau,
            ee_force=tuple(float(f) for f in self.ee_force),
            ee_force_time=self.ee_force_time,
        )

    def trajectory_config(self) -> TrajectoryConfig:
        return TrajectoryConfig(
            kind=self.trajectory,
            amplitude=tuple(self.traj_amplitude),
            frequency=tuple(self.traj_frequency),
        )

    def validate(self) -> None:
        """Raise ``ValueError`` naming the first bad value."""
        for name in ("physics_freq", "control_freq"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | np.integer) or v <= 0:
                raise ValueError(f"{name} must be a positive integer (Hz), got {v!r}")
        if self.physics_freq % self.control_freq != 0:
            raise ValueError(
                f"physics_freq={self.physics_freq} must be a multiple of "
                f"control_freq={self.control_freq}"
            )
        if not (np.isfinite(self.episode_seconds) and self.episode_seconds > 0):
            raise ValueError(f"episode_seconds must be positive, got {self.episode_seconds!r}")
        kinds = ("sine", "multisine", "minjerk")
        if not callable(self.trajectory) and self.trajectory not in kinds:
            raise ValueError(
                f"unknown trajectory {self.trajectory!r}: expected 'sine', 'multisine', "
                "'minjerk' or a callable t -> (q_d, dq_d, ddq_d)"
            )
        for name in ("traj_amplitude", "traj_frequency", "link_mass_scale"):
            lo, hi = getattr(self, name)
            if not (np.isfinite(lo) and np.isfinite(hi)) or lo < 0 or hi < lo:
                raise ValueError(f"{name} must satisfy 0 <= lo <= hi, got {(lo, hi)!r}")
        if self.link_mass_scale[0] <= 0:
            raise ValueError(f"link_mass_scale must be positive, got {self.link_mass_scale!r}")
        e0 = np.asarray(self.initial_error, dtype=float)
        if not np.all(np.isfinite(e0)):
            raise ValueError(f"initial_error must be finite, got {self.initial_error!r}")
        for name in ("payload_mass", "viscous_friction", "coulomb_friction"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be a finite value >= 0, got {v!r}")
        if not self.reward_error_scale > 0:
            raise ValueError(f"reward_error_scale must be > 0, got {self.reward_error_scale!r}")
        self.noise().validate()
        self.disturbance().validate()

    @classmethod
    def from_scenario(cls, scenario: str = "nominal", **overrides) -> ArmTrackingConfig:
        """The scenario's defaults, then ``overrides`` (any field). Unknown keys raise."""
        if scenario not in SCENARIOS:
            raise ValueError(f"unknown scenario {scenario!r}: expected one of {list(SCENARIOS)}")
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(overrides) - names)
        if unknown:
            raise ValueError(f"unknown environment option(s) {unknown}; valid: {sorted(names)}")
        return cls(**{**SCENARIOS[scenario], **overrides, "scenario": scenario})


_NOISE = dict(
    noise_std=(1e-3, 3e-3),
    velocity_noise_std=(0.02, 0.05),
    noise_drift=0.2,
    outlier_prob=1e-3,
    outlier_scale=10.0,
    quantization=2 * np.pi / 2**16,
)
_DISTURBANCE = dict(
    dist_sine=0.02,
    dist_step=0.02,
    dist_ou=0.02,
    ee_force=(0.0, 0.0, -10.0),
)
_MISMATCH = dict(
    payload_mass=1.0,
    link_mass_scale=(1.0, 1.2),
    viscous_friction=0.01,
    coulomb_friction=0.01,
)

SCENARIOS: dict[str, dict] = {
    "nominal": {},
    "noise": dict(_NOISE),
    "disturbance": dict(_DISTURBANCE),
    "mismatch": dict(_MISMATCH),
    "full": {**_NOISE, **_DISTURBANCE, **_MISMATCH},
}
"""Scenario name -> field overrides (see the README's table)."""
