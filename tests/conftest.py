import signal
import sys
from pathlib import Path

import gymnasium as gym
import pytest

import ntsmc_gym  # noqa: F401 - registers the env id

# A runner that starts the suite in the background (`nohup ... &`, some CI agents) leaves
# SIGINT ignored, and every child process inherits that: the Ctrl-C tests, which send SIGINT
# the way a terminal does, would then test nothing but the runner. Restore Python's handler so
# that children start with the default disposition, as under a terminal.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.fixture
def cli_command() -> list[str]:
    """The ``ntsmc-gym`` command as a subprocess argv prefix (the venv's script, or ``python
    -m`` when the package is not installed as a script)."""
    exe = Path(sys.executable).with_name("ntsmc-gym")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "ntsmc_gym.apps.cli"]


@pytest.fixture
def make_env():
    """``make_env(**kwargs)`` -> env; every env made is closed after the test."""
    made = []

    def _make(**kwargs):
        env = gym.make(ntsmc_gym.ENV_ID, **kwargs)
        made.append(env)
        return env

    yield _make
    for env in made:
        env.close()


@pytest.fixture(scope="session")
def ray_local():
    """One local Ray (2 CPUs) for the whole session, shut down after; the ``--backend ray``
    code reuses it instead of starting its own."""
    import logging

    import ray

    started = not ray.is_initialized()
    if started:
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False,
                 logging_level=logging.ERROR)
    yield ray
    if started:
        ray.shutdown()


@pytest.fixture(scope="session")
def untrained_ppo_checkpoint(tmp_path_factory):
    """Path of an untrained PPO ``model.zip`` (tiny network) on ``full`` with the adaptive UKF,
    with its observation statistics beside it, made non-trivial by 20 zero-action steps.
    Tests may add files beside it but must not change these two."""
    import numpy as np
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from ntsmc_gym.apps.agents.obs_stats import save_obs_stats
    from ntsmc_gym.apps.agents.paths import obs_stats_path
    from ntsmc_gym.apps.training import make_env_fn

    d = tmp_path_factory.mktemp("ppo")
    venv = VecNormalize(DummyVecEnv([make_env_fn({"scenario": "full", "episode_seconds": 0.1},
                                                 "adaptive", 0)]))
    venv.reset()
    for _ in range(20):
        venv.step(np.zeros((1, 6), dtype=np.float32))
    model = PPO("MlpPolicy", venv, n_steps=16, batch_size=16, seed=0, device="cpu",
                policy_kwargs={"net_arch": [8]})
    path = d / "model.zip"
    model.save(str(path))
    save_obs_stats(venv, obs_stats_path(path))
    venv.close()
    return path
