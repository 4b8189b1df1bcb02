"""Training of the Stable-Baselines3 baselines."""

from .sb3 import *  # noqa: F403
from .sb3 import (  # noqa: F401
    _EnvThunk,
    algo_class,
    export_baseline,
    replay_buffer_path,
    vecnormalize_path,
)
