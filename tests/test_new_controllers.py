"""The benchmark's added controllers: ``pid`` (anti-windup), ``sta`` (super-twisting),
``zero`` (sanity row) and ``nn-off`` (NN-NTSMC without its network)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import ntsmc_gym  # noqa: F401  (registers the env id)
from ntsmc_gym.apps.tuning.policy import PolicyTuningConfig
from ntsmc_gym.policies import make_policy, sta_condition, sta_gains
from ntsmc_gym.policies.nn_ntsmc import INPUT_FORMS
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


# ------------------------------------------------ NN-NTSMC network inputs and robust gain
@pytest.mark.parametrize("inputs", INPUT_FORMS)
def test_nn_ntsmc_input_form_converges_on_nominal(inputs: str) -> None:
    env = raw_env(initial_error=0.02, episode_seconds=1.5)
    try:
        pol = make_policy("nn-ntsmc", env, inputs=inputs)
        tr = rollout(env, pol, seed=0)
    finally:
        env.close()
    assert not tr.terminated
    e = tr.q - tr.q_ref
    late = float(np.sqrt(np.mean(e[-250:] ** 2)))  # last 0.5 s
    assert late < 2e-3, (inputs, late)
    assert pol.weights.shape == (1, 6, pol.n_basis) and np.abs(pol.weights).max() > 0


@pytest.mark.parametrize("inputs", INPUT_FORMS)
def test_nn_ntsmc_input_form_is_batch_invariant(inputs: str) -> None:
    env = raw_env(scenario="noise", episode_seconds=0.1)
    obs = [env.reset(seed=1)[0]]
    for _ in range(3):
        obs.append(env.step(np.zeros(6, np.float32))[0])
    env.close()
    single = make_policy("nn-ntsmc", env, inputs=inputs)
    batch = make_policy("nn-ntsmc", env, inputs=inputs)
    other = np.stack([obs[0]] * 3)
    for k, o in enumerate(obs):
        a, _ = single.predict(o)
        # env 1 sees the same sequence; envs 0 and 2 repeat the first observation
        b_obs = other.copy()
        b_obs[1] = o
        b, _ = batch.predict(b_obs)
        np.testing.assert_allclose(b[1], a, rtol=0, atol=1e-7, err_msg=f"{inputs} step {k}")
    np.testing.assert_allclose(batch.weights[1], single.weights[0], rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(batch.weights[0], batch.weights[2])


def test_nn_ntsmc_bad_config_values_are_named() -> None:
    env = raw_env(episode_seconds=0.1)
    bad = {"inputs": "positions", "z_centres": 1, "dq_range": -1.0, "ddq_range": 0.0,
           "n_centres": 1.5, "gain": float("nan")}
    for field, value in bad.items():
        with pytest.raises(ValueError, match=f"{field} must .*{value!r}"):
            make_policy("nn-ntsmc", env, **{field: value})
    env.close()


def test_nn_ntsmc_reaching_gain_covers_the_bound() -> None:
    """``k_r_fraction`` c_r sizes the robust gain per joint from the bound of a torque
    uncertainty of c_r·τ_max in acceleration units, k_r,i = max(k_r, c_r τ_max,i / m_i); the
    robust term then dominates that bound wherever ``|s| ≥ φ·atanh(ρ̄/k_r)`` (tanh layer)."""
    env = raw_env(episode_seconds=0.1)
    pol = make_policy("nn-ntsmc", env, k_r=2.0, k_r_fraction=0.12)
    m = np.diag(pol.model.mass_matrix(pol.specs.home))
    bound = 0.12 * pol.torque_limits / m
    np.testing.assert_allclose(pol.k_r, np.maximum(2.0, bound))
    assert np.all(pol.k_r >= bound) and np.all(pol.k_r >= 2.0)
    s = np.linspace(0.0, 0.2, 2001)[:, None]
    u_r = pol.k_s * s + pol.k_r * np.tanh(s / pol.phi)
    eps = pol.phi * np.arctanh(np.minimum(0.999, 0.9 * bound / pol.k_r))
    assert np.all(u_r[s[:, 0] >= eps.max()] >= 0.9 * bound)  # dominates 90 % of the bound
    assert np.all(make_policy("nn-ntsmc", env).k_r == 2.0)  # off by default: today's law
    with pytest.raises(ValueError, match="k_r_fraction must be None or > 0, got -0.1"):
        make_policy("nn-ntsmc", env, k_r_fraction=-0.1)
    with pytest.raises(ValueError, match="nn_band must be None or > 0, got 0.0"):
        make_policy("nn-ntsmc", env, nn_band=0.0)
    env.close()


def test_nn_ntsmc_modulation_stops_learning_far_from_the_surface() -> None:
    env = raw_env(episode_seconds=0.1)
    obs, _ = env.reset(seed=0)
    lay = env.get_wrapper_attr("obs_layout")
    env.close()
    far = obs.copy()
    far[lay["q"]] += 0.2  # |s| ≈ 0.2 rad = 10 nn_band: m ≈ e^-50
    on = make_policy("nn-ntsmc", env, inputs="reference", nn_band=0.02)
    off = make_policy("nn-ntsmc", env, inputs="reference", nn_band=None)
    for _ in range(20):
        on.predict(far), off.predict(far)
    assert np.abs(on.weights).max() < 1e-12 < np.abs(off.weights).max()
