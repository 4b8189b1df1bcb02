"""Sensor latency ``measurement_delay``: the observed q (and dq) at step t is the undelayed
observation of step t - k of the same seed, exactly; the truth is not delayed; vector rows equal
the single env; bad values are refused naming them."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import ntsmc_gym
from ntsmc_gym.envs import SCENARIOS, ArmTrackingConfig
from ntsmc_gym.envs.vector import ArmTrackingVectorEnv

#: noise with drift, outliers and quantization, disturbances, mismatch and friction
KNOBS = dict(scenario="full", episode_seconds=0.1)  # 50 steps
TRUTH = ("t", "q", "dq", "q_ref", "dq_ref", "tau", "tau_dist", "noise_std", "velocity_noise_std")


def _gravity(env, q):
    u = env.unwrapped
    return np.clip(u.nominal_model().gravity(q) / u.robot.torque_limits, -1.0, 1.0)


def _episodes(seed: int, episodes: int = 1, **kw) -> list[dict[str, np.ndarray]]:
    """Episodes of the single env (the first seeded, the next ones continuing its stream);
    actions from the true state, which the delay does not touch, so every run steps the same
    plant trajectory."""
    env = gym.make(ntsmc_gym.ENV_ID, **{**KNOBS, **kw})
    out = []
    try:
        for e in range(episodes):
            obs, info = env.reset(seed=seed if e == 0 else None)
            rec = {"obs": [obs], "r": [], "ended": []}
            rec.update({k: [info[k]] for k in TRUTH})
            while True:
                obs, r, term, trunc, info = env.step(_gravity(env, info["q"]))
                rec["obs"].append(obs)
                rec["r"].append(r)
                rec["ended"].append((term, trunc))
                for k in TRUTH:
                    rec[k].append(info[k])
                if term or trunc:
                    break
            out.append({k: np.asarray(v) for k, v in rec.items()})
    finally:
        env.close()
    return out


@pytest.mark.parametrize("measure_velocity", [False, True])
@pytest.mark.parametrize("k", [0, 1, 2, 3])
def test_observed_measurement_is_the_undelayed_one_k_steps_earlier(k, measure_velocity):
    (base,) = _episodes(7, measure_velocity=measure_velocity)
    (late,) = _episodes(7, measure_velocity=measure_velocity, measurement_delay=k)
    n = 6
    meas = slice(0, 2 * n if measure_velocity else n)  # q (and dq)
    ref = slice(meas.stop, None)
    T = base["obs"].shape[0]
    assert late["obs"].shape[0] == T == 51
    for t in range(T):
        np.testing.assert_array_equal(late["obs"][t, meas], base["obs"][max(t - k, 0), meas],
                                      err_msg=f"k={k}, t={t}")
    np.testing.assert_array_equal(late["obs"][:, ref], base["obs"][:, ref])  # not delayed
    for key in TRUTH:
        np.testing.assert_array_equal(late[key], base[key], err_msg=key)  # truth not delayed
    np.testing.assert_array_equal(late["r"], base["r"])
    assert late["ended"].tolist() == base["ended"].tolist()
    if k:  # the noise travels with its sample: the delayed one is not a fresh measurement
        assert not np.array_equal(late["obs"][k:, meas], base["obs"][k:, meas])


def test_seconds_give_the_same_delay_and_the_first_measurement_repeats_after_every_reset():
    steps = _episodes(3, episodes=2, measurement_delay=3)
    seconds = _episodes(3, episodes=2, measurement_delay_s=0.006)  # 3 periods at 500 Hz
    base = _episodes(3, episodes=2)
    for a, b, c in zip(steps, seconds, base, strict=True):
        np.testing.assert_array_equal(a["obs"], b["obs"])
        # the second episode starts from its own first measurement, not the first episode's
        for t in range(3):
            np.testing.assert_array_equal(a["obs"][t, :6], c["obs"][0, :6])
        np.testing.assert_array_equal(a["obs"][3:, :6], c["obs"][:-3, :6])
    assert not np.array_equal(steps[0]["obs"][0, :6], steps[1]["obs"][0, :6])


def test_config_stores_control_steps():
    cfg = ArmTrackingConfig.from_scenario("noise", measurement_delay_s=0.006)
    assert cfg.noise.measurement_delay == 3 and cfg.flat()["measurement_delay"] == 3
    assert "measurement_delay_s" not in cfg.flat()
    fast = ArmTrackingConfig.from_scenario("noise", control_freq=1000, measurement_delay_s=0.006)
    assert fast.noise.measurement_delay == 6
    assert cfg.replace(measurement_delay_s=0.004).noise.measurement_delay == 2
    assert cfg.replace(measurement_delay=1).noise.measurement_delay == 1
    for name in SCENARIOS:
        assert ArmTrackingConfig.from_scenario(name).noise.measurement_delay == 0
    env = gym.make(ntsmc_gym.ENV_ID, measurement_delay=4)
    try:
        assert env.unwrapped.measurement_delay == 4
    finally:
        env.close()


# ---------------------------------------------------------------------- vector env
@pytest.mark.parametrize("k", [0, 2])
def test_vector_rows_equal_the_single_env_and_autoreset_refills_one_row(k):
    """Three rows; row 0 runs into a joint limit (full torque) and is autoreset ("NextStep")
    while the others are mid-episode; every row's episodes equal the single env's (its seed,
    then its next episode), observations bit for bit, with and without delay."""
    seeds = [3, 5, 7]
    kw = dict(scenario="full", measure_velocity=True, episode_seconds=0.3, measurement_delay=k)
    venv = gym.make_vec(ntsmc_gym.ENV_ID, num_envs=3, vectorization_mode="vector_entry_point",
                        **kw)
    model = venv.rows[0].nominal_model()
    tau_max = venv.rows[0].robot.torque_limits
    obs, info = venv.reset(seed=seeds)
    traces = [[[obs[i].copy()]] for i in range(3)]  # row -> episodes -> observations
    first_episode = np.ones(3, dtype=bool)
    try:
        while len(traces[0]) < 2 or len(traces[0][1]) < 20:
            actions = np.stack([np.clip(model.gravity(info["q"][i]) / tau_max, -1, 1)
                                for i in range(3)])
            actions[0] = 1.0 if first_episode[0] else actions[0]
            obs, _, term, trunc, info = venv.step(actions)
            for i in range(3):
                if info["episode_start"][i]:
                    traces[i].append([obs[i].copy()])
                    first_episode[i] = False
                elif info["stepped"][i]:
                    traces[i][-1].append(obs[i].copy())
            assert not (term[1:] | trunc[1:]).any()  # only row 0 ends in this test
    finally:
        venv.close()
    assert len(traces[0][0]) < 150  # row 0 really ended early
    for i, s in enumerate(seeds):
        env = gym.make(ntsmc_gym.ENV_ID, **kw)
        try:
            for e, got in enumerate(traces[i]):
                o, inf = env.reset(seed=s if e == 0 else None)
                ref = [o]
                for _ in range(len(got) - 1):
                    a = np.clip(model.gravity(inf["q"]) / tau_max, -1, 1)
                    o, _, term, trunc, inf = env.step(
                        np.ones(6) if (i == 0 and e == 0) else a)
                    ref.append(o)
                np.testing.assert_array_equal(np.asarray(got), np.asarray(ref),
                                              err_msg=f"row {i}, episode {e}")
        finally:
            env.close()


# ---------------------------------------------------------------------- bad values
@pytest.mark.parametrize("bad", [-1, 1.5, 2.0, math.nan, math.inf, True, "2", None, 1001])
def test_bad_step_delays_are_refused_naming_the_value(bad):
    for make in (lambda: gym.make(ntsmc_gym.ENV_ID, measurement_delay=bad),
                 lambda: ArmTrackingVectorEnv(num_envs=1, measurement_delay=bad)):
        with pytest.raises(ValueError) as exc:
            make()
        assert "measurement_delay" in str(exc.value) and repr(bad) in str(exc.value)


@pytest.mark.parametrize("bad", [-0.002, math.nan, math.inf, 0.003, 0.0021, True, "0.002",
                                 None, 10.0])
def test_bad_second_delays_are_refused_naming_the_value(bad):
    with pytest.raises(ValueError) as exc:
        gym.make(ntsmc_gym.ENV_ID, measurement_delay_s=bad)
    assert "measurement_delay_s" in str(exc.value) and repr(bad) in str(exc.value), exc.value


def test_steps_and_seconds_together_are_refused():
    with pytest.raises(ValueError,
                       match="not both.*measurement_delay=2.*measurement_delay_s=0.004"):
        gym.make(ntsmc_gym.ENV_ID, measurement_delay=2, measurement_delay_s=0.004)
    with pytest.raises(ValueError, match="not both"):
        ArmTrackingConfig().replace(measurement_delay=1, measurement_delay_s=0.002)
