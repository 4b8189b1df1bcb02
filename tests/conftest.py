import gymnasium as gym
import pytest

import ntsmc_gym  # noqa: F401 - registers the env id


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
