import signal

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
