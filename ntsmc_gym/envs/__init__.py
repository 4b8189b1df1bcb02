"""The arm-tracking environment and its parts (references, noise, disturbances, scenarios)."""

from ntsmc_gym.envs.arm_tracking import ArmTrackingEnv
from ntsmc_gym.envs.disturbances import DisturbanceConfig
from ntsmc_gym.envs.noise import NoiseConfig
from ntsmc_gym.envs.scenarios import (
    FLAT_KNOBS,
    SCENARIOS,
    ArmTrackingConfig,
    MismatchConfig,
    RewardConfig,
    scenario_table_markdown,
)
from ntsmc_gym.envs.trajectories import TrajectoryConfig

__all__ = ["ArmTrackingEnv", "ArmTrackingConfig", "SCENARIOS", "FLAT_KNOBS", "NoiseConfig",
           "DisturbanceConfig", "TrajectoryConfig", "MismatchConfig", "RewardConfig",
           "scenario_table_markdown"]
