"""The arm-tracking environment and its parts (references, noise, disturbances, scenarios)."""

from ntsmc_gym.envs.arm_tracking import ArmTrackingEnv, make_arm_tracking_env
from ntsmc_gym.envs.disturbances import DisturbanceConfig
from ntsmc_gym.envs.noise import NoiseConfig
from ntsmc_gym.envs.rendering import Camera
from ntsmc_gym.envs.scenarios import (
    DELAY_SECONDS_KEY,
    FLAT_KNOBS,
    SCENARIOS,
    ArmTrackingConfig,
    MismatchConfig,
    RewardConfig,
    measurement_delay_steps,
    scenario_table_markdown,
)
from ntsmc_gym.envs.trajectories import TrajectoryConfig

__all__ = ["ArmTrackingEnv", "ArmTrackingConfig", "Camera", "DELAY_SECONDS_KEY", "SCENARIOS",
           "FLAT_KNOBS", "NoiseConfig", "DisturbanceConfig", "TrajectoryConfig", "MismatchConfig",
           "RewardConfig", "make_arm_tracking_env", "measurement_delay_steps",
           "scenario_table_markdown"]
