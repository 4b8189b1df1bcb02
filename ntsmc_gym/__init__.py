"""ntsmc-gym: robust model-based control and learned policies on the same simulated arm.

Importing the package registers the Gymnasium id ``ntsmc_gym/ArmTracking-v0``.
"""

from pathlib import Path

from gymnasium.envs.registration import register, registry

__version__ = "0.1.0"

ENV_ID = "ntsmc_gym/ArmTracking-v0"

#: the installed package directory (shipped data: baselines/, tuned/, robots/assets/)
PACKAGE_DIR = Path(__file__).resolve().parent

if ENV_ID not in registry:
    register(id=ENV_ID, entry_point="ntsmc_gym.envs.arm_tracking:ArmTrackingEnv",
             vector_entry_point="ntsmc_gym.envs.vector:ArmTrackingVectorEnv")

__all__ = ["ENV_ID", "PACKAGE_DIR", "__version__"]
