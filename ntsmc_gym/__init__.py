"""ntsmc-gym: robust model-based control and learned policies on the same simulated arm.

Importing the package registers the Gymnasium id ``ntsmc_gym/ArmTracking-v0``. Its entry
point, :func:`ntsmc_gym.envs.arm_tracking.make_arm_tracking_env`, wraps the env in a
``TimeLimit`` of the configured episode length (``episode_seconds · control_freq`` steps), so
``gym.make(ENV_ID, **knobs).spec.max_episode_steps`` is that length; the registry's spec has
``max_episode_steps=None``, because a fixed value would be wrong for any other
``episode_seconds`` (see the env's docstring, "Episode end").
"""

from pathlib import Path

from gymnasium.envs.registration import register, registry

__version__ = "0.1.0"

ENV_ID = "ntsmc_gym/ArmTracking-v0"

#: the installed package directory (shipped data: baselines/, tuned/, robots/assets/)
PACKAGE_DIR = Path(__file__).resolve().parent

if ENV_ID not in registry:
    register(id=ENV_ID, entry_point="ntsmc_gym.envs.arm_tracking:make_arm_tracking_env",
             vector_entry_point="ntsmc_gym.envs.vector:ArmTrackingVectorEnv",
             max_episode_steps=None)  # set per env by the entry point (TimeLimit)

__all__ = ["ENV_ID", "PACKAGE_DIR", "__version__"]
