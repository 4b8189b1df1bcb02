"""The arm-tracking environment and its parts (references, noise, disturbances, scenarios)."""

from ntsmc_gym.envs.arm_tracking import ArmTrackingEnv
from ntsmc_gym.envs.scenarios import SCENARIOS, ArmTrackingConfig

__all__ = ["ArmTrackingEnv", "ArmTrackingConfig", "SCENARIOS"]
