"""Wrappers of the RL baselines: residual action (zero residual = its base, bit for bit),
tracking observation (layout, values, validation), action repeat, tracking reward, and the
agent predictor reproducing the training stack step for step."""

from __future__ import annotations

import numpy as np
import pytest

from ntsmc_gym.policies import make_policy
from ntsmc_gym.rollout import make_env, rollout
from ntsmc_gym.spec import task_spec
from ntsmc_gym.wrappers import (
    ActionRepeat,
    ResidualAction,
    TrackingConfig,
    TrackingObservation,
    TrackingReward,
    residual_command,
)

SHORT = 0.1  # s: 50 control steps


class _Zero:
    """A predictor that always returns a zero residual."""

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        return np.zeros(6, dtype=np.float32), state


@pytest.mark.parametrize("base", ["pd", "pid"])
def test_zero_residual_equals_its_base_bit_for_bit(base):
    """Same seed, same plant: the base alone and base + zero residual apply identical torques
    and reach identical states (pid also checks that the base's memory is reset)."""
    plain = make_env("puma560", "full", "adaptive", episode_seconds=SHORT)
    inner = make_env("puma560", "full", "adaptive", episode_seconds=SHORT)
    wrapped = ResidualAction(inner, make_policy(base, inner), alpha=0.1)
    policy = make_policy(base, plain)
    try:
        for seed in (1000, 1001):  # two episodes: the base's memory is reset at the second
            a = rollout(plain, policy, seed)
            b = rollout(wrapped, _Zero(), seed)
            np.testing.assert_array_equal(a.tau, b.tau)
            np.testing.assert_array_equal(a.q, b.q)
            assert not np.all(b.tau == 0)
    finally:
        plain.close()
        wrapped.close()


def test_residual_command_and_validation():
    base = np.array([0.5, -0.95, 0.0], dtype=np.float32)
    np.testing.assert_array_equal(residual_command(base, np.zeros(3), 0.1), base)
    np.testing.assert_allclose(residual_command(base, np.ones(3), 0.1), [0.6, -0.85, 0.1],
                               rtol=1e-6)
    assert residual_command(np.ones(3), np.ones(3) * 5, 0.1).max() == 1.0  # clipped
    env = make_env("puma560", "nominal", "adaptive", episode_seconds=SHORT)
    try:
        with pytest.raises(ValueError, match="alpha must be in"):
            ResidualAction(env, make_policy("pd", env), alpha=0.0)
        with pytest.raises(ValueError, match="predict"):
            ResidualAction(env, object())
        with pytest.raises(ValueError, match="repeat must be an integer"):
            ActionRepeat(env, 0)
    finally:
        env.close()


def test_tracking_observation_layout_values_and_contract():
    inner = make_env("puma560", "full", "adaptive", episode_seconds=SHORT)
    env = TrackingObservation(inner, e_scale=0.005, integral_leak=2.0)
    try:
        raw, _ = inner.reset(seed=1000)
        lay_in = task_spec(inner).obs_layout
        obs, _ = env.reset(seed=1000)
        lay = env.layout
        assert obs.shape == (60,) and obs.dtype == np.float32
        assert [lay[k].start for k in ("e", "de", "sin_q", "int_e", "action")] == \
            [0, 6, 12, 48, 54]
        e = (raw[lay_in["q"]].astype(float) - raw[lay_in["q_ref"]]) / 0.005
        np.testing.assert_allclose(obs[lay["e"]], np.clip(e, -10, 10), rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(obs[lay["sin_q"]] ** 2 + obs[lay["cos_q"]] ** 2, 1, rtol=1e-6)
        assert not obs[lay["int_e"]].any() and not obs[lay["action"]].any()
        a = np.full(6, 0.25, dtype=np.float32)
        obs2, *_ = env.step(a)
        np.testing.assert_array_equal(obs2[lay["action"]], a)
        assert np.any(obs2[lay["int_e"]] != 0)
        with pytest.raises(ValueError, match="publishes no ArmTaskSpec"):
            task_spec(env)  # not the controllers' observation
    finally:
        env.close()


@pytest.mark.parametrize("kwargs, message", [
    (dict(e_scale=0.0), "e_scale"),
    (dict(clip=-1.0), "clip"),
    (dict(integral_leak=float("nan")), "integral_leak"),
    (dict(de_scale=True), "de_scale"),
])
def test_tracking_config_names_bad_values(kwargs, message):
    with pytest.raises(ValueError, match=message):
        TrackingConfig(**kwargs)


def test_tracking_observation_needs_velocities():
    env = make_env("puma560", "nominal", "none", episode_seconds=SHORT)
    try:
        with pytest.raises(ValueError, match="missing \\['dq'\\]"):
            TrackingObservation(env)
    finally:
        env.close()


def test_action_repeat_and_tracking_reward():
    inner = make_env("puma560", "nominal", "adaptive", episode_seconds=SHORT)
    env = TrackingReward(ActionRepeat(inner, 4), error_scale=0.01, action_rate_weight=0.05,
                         gamma=0.98)
    try:
        env.reset(seed=1000)
        a = np.zeros(6, dtype=np.float32)
        _, r, term, trunc, info = env.step(a)
        assert info["repeat_steps"] == 4 and info["t"] == pytest.approx(4 * 0.002)
        e = np.asarray(info["q"]) - np.asarray(info["q_ref"])
        assert r == pytest.approx(1 - min(np.mean((e / 0.01) ** 2), 10.0))
        _, r2, *_ = env.step(np.ones(6, dtype=np.float32))
        info2 = _[-1]
        e2 = np.asarray(info2["q"]) - np.asarray(info2["q_ref"])
        assert r2 == pytest.approx(1 - min(np.mean((e2 / 0.01) ** 2), 10.0) - 0.05)  # Δa = 1
        steps = 2
        while not (term or trunc):
            *_, term, trunc, info = env.step(a)
            steps += 1
        assert steps == 13 and trunc  # 50 control steps: 12 x 4 + 2
    finally:
        env.close()
    # surviving at the worst reward forever is (strictly) better than terminating
    assert env.termination_reward == pytest.approx(2 * -9.2 / 0.02)
    assert TrackingReward(inner, termination_reward=-460.0).termination_reward == -460.0
    with pytest.raises(ValueError, match="termination_reward must be"):
        TrackingReward(inner, termination_reward=0.0)
    with pytest.raises(ValueError, match="gamma"):
        TrackingReward(inner, gamma=1.0)


def test_tracking_reward_action_weight_penalizes_the_action():
    """The effort term costs action_weight·mean(a²) on top of the error and Δa terms, moves
    the termination reward with the worst step, and rejects negative weights."""
    inner = make_env("puma560", "nominal", "adaptive", episode_seconds=SHORT)
    env = TrackingReward(inner, error_scale=0.01, action_rate_weight=0.0, gamma=0.98,
                         action_weight=2.0)
    try:
        env.reset(seed=1000)
        a = np.array([0.5, -0.5, 0.0, 0.0, 1.0, 0.0], dtype=np.float32)
        _, r, _, _, info = env.step(a)
        e = np.asarray(info["q"]) - np.asarray(info["q_ref"])
        expected = 1 - min(np.mean((e / 0.01) ** 2), 10.0) - 2.0 * np.mean(a.astype(float) ** 2)
        assert r == pytest.approx(expected, abs=1e-12)
        assert 2.0 * np.mean(a.astype(float) ** 2) == pytest.approx(0.5)
    finally:
        env.close()
    assert env.termination_reward == pytest.approx(2 * (1 - 10 - 2.0) / 0.02)
    with pytest.raises(ValueError, match="action_weight must be"):
        TrackingReward(inner, action_weight=-0.1)


def test_agent_predictor_reproduces_the_training_stack():
    """A (random) SAC policy driven through the wrapper stack and the same policy run by
    AgentPredictor on the plain observed env apply identical torques, bit for bit."""
    from stable_baselines3 import SAC

    from ntsmc_gym.apps.training import AgentPredictor, AgentSpec

    spec = AgentSpec(algo="sac", base="pid", action_repeat=4, alpha=0.3,
                     tracking={"e_scale": 0.02})
    stack = spec.wrap_env(make_env("puma560", "full", "adaptive", episode_seconds=SHORT))
    plain = make_env("puma560", "full", "adaptive", episode_seconds=SHORT)
    try:
        model = SAC("MlpPolicy", stack, seed=3, device="cpu",
                    policy_kwargs={"net_arch": [16, 16]})
        obs, _ = stack.reset(seed=1001)
        taus, qs, done = [], [], False
        while not done:
            a, _ = model.predict(obs, deterministic=True)
            obs, _, term, trunc, info = stack.step(a)
            taus.append(np.asarray(info["tau"]))  # the last control step of each decision
            qs.append(np.asarray(info["q"]))
            done = term or trunc
        trace = rollout(plain, AgentPredictor(model, None, spec, plain), 1001)
        assert trace.n_steps == 50 and len(taus) == 13
        ends = [min(4 * (k + 1), 50) for k in range(13)]
        np.testing.assert_array_equal(trace.tau[[i - 1 for i in ends]], np.array(taus))
        np.testing.assert_array_equal(trace.q[ends], np.array(qs))
        assert np.any(np.abs(trace.actions - trace.actions[0]) > 0)
    finally:
        stack.close()
        plain.close()
