"""The benchmark's added controllers: ``pid`` (anti-windup), ``sta`` (super-twisting),
``zero`` (sanity row) and ``nn-off`` (NN-NTSMC without its network)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import ntsmc_gym  # noqa: F401  (registers the env id)
from ntsmc_gym.apps.tuning.policy import PolicyTuningConfig
from ntsmc_gym.policies import make_policy, sta_condition, sta_gains
from ntsmc_gym.rollout import rollout

ENV_ID = "ntsmc_gym/ArmTracking-v0"
NEW = ("pid", "sta", "nn-off")


def raw_env(**kw) -> gym.Env:
    return gym.make(ENV_ID, measure_velocity=True, **kw)


@pytest.mark.parametrize("name", NEW)
def test_converges_on_nominal_from_an_initial_error(name: str) -> None:
    env = raw_env(initial_error=0.02, episode_seconds=1.5)
    try:
        tr = rollout(env, make_policy(name, env), seed=0)
    finally:
        env.close()
    assert not tr.terminated
    e = tr.q - tr.q_ref
    late = float(np.sqrt(np.mean(e[-250:] ** 2)))  # last 0.5 s
    assert late < 5e-3, (name, late)
    assert np.abs(e[-1]).max() < np.abs(e[0]).max(), name


@pytest.mark.parametrize("name", (*NEW, "zero"))
def test_batch_invariance_and_per_env_reset(name: str) -> None:
    env = raw_env(scenario="noise", episode_seconds=0.1)
    obs, _ = env.reset(seed=1)
    obs2, *_ = env.step(np.zeros(6, np.float32))
    env.close()
    single, batch = make_policy(name, env), make_policy(name, env)
    a1 = [single.predict(obs)[0], single.predict(obs2)[0]]
    b = [batch.predict(np.stack([obs] * 3))[0], batch.predict(np.stack([obs2] * 3))[0]]
    for a, bb in zip(a1, b, strict=True):
        np.testing.assert_allclose(bb, np.broadcast_to(a, bb.shape), rtol=0, atol=1e-7)
    # episode_start resets env 1 only: it acts as a fresh policy on obs2
    fresh = make_policy(name, env).predict(obs2)[0]
    c, _ = batch.predict(np.stack([obs2] * 3), episode_start=np.array([False, True, False]))
    np.testing.assert_allclose(c[1], fresh, rtol=0, atol=1e-7)
    cont = make_policy(name, env)
    cont.predict(obs), cont.predict(obs2)
    np.testing.assert_allclose(c[0], cont.predict(obs2)[0], rtol=0, atol=1e-7)


def test_pid_anti_windup_bounds_the_integrator_under_saturation() -> None:
    env = raw_env(episode_seconds=0.1)
    obs, _ = env.reset(seed=0)
    lay = env.get_wrapper_attr("obs_layout")
    pol = make_policy("pid", env)
    free = make_policy("pid", env)
    env.close()
    far = obs.copy()
    far[lay["q"]] += 1.0  # 1 rad error on every joint: the PD part alone saturates
    for _ in range(500):  # 1 s
        a, _ = pol.predict(far)
    assert np.all(np.abs(a) == 1.0)
    # conditional integration: the error pushes the torque further into saturation, so z
    # never integrates; with clamping alone it would be at most τ_max / K_i
    assert np.all(pol.integrator == 0.0)
    assert np.all(np.abs(pol.integrator * pol.ki) <= pol.torque_limits + 1e-9)
    # unsaturated: the integrator integrates e (explicit Euler)
    small = obs.copy()
    small[lay["q"]] += 1e-4
    for _ in range(10):
        free.predict(small)
    np.testing.assert_allclose(free.integrator, 10 * free.dt * 1e-4, rtol=2e-3)  # float32 obs


def test_zero_returns_zeros_without_velocity_and_cannot_be_tuned() -> None:
    env = gym.make(ENV_ID, episode_seconds=0.1)  # positions only: zero needs no velocity
    obs, _ = env.reset(seed=0)
    pol = make_policy("zero", env)
    env.close()
    a, _ = pol.predict(obs)
    assert a.dtype == np.float32 and np.all(a == 0.0)
    assert np.all(pol.predict(np.stack([obs] * 4))[0] == 0.0)
    with pytest.raises(ValueError, match="cannot be tuned"):
        PolicyTuningConfig(policy="zero")


def test_nn_off_keeps_zero_weights_while_nn_ntsmc_learns() -> None:
    weights = {}
    for name in ("nn-off", "nn-ntsmc"):
        env = raw_env(scenario="disturbance", initial_error=0.02, episode_seconds=0.2)
        pol = make_policy(name, env)
        rollout(env, pol, seed=0)
        env.close()
        weights[name] = np.abs(pol.weights).max()
        assert pol.config.learn == (name == "nn-ntsmc")
    assert weights["nn-off"] == 0.0 and weights["nn-ntsmc"] > 1e-3, weights
    with pytest.raises(ValueError, match="fixes"):
        make_policy("nn-off", raw_env(), learn=True)


def test_sta_gain_condition() -> None:
    k1, k2 = sta_gains(10.0)
    assert k2 == pytest.approx(11.0) and sta_condition(k1, k2, 10.0)
    assert not sta_condition(0.99 * k1 / np.sqrt(1.1), k2, 10.0)
    assert not sta_condition(k1, 10.0, 10.0)
    assert sta_condition(12.0, 100.0, 22.6) and not sta_condition(12.0, 100.0, 22.8)
