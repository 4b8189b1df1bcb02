"""The native vector env: each row is the single env with the same seed, bit for bit."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import ntsmc_gym
from ntsmc_gym.envs.vector import ArmTrackingVectorEnv
from ntsmc_gym.policies import make_policy
from ntsmc_gym.spec import task_spec

FULL = dict(scenario="full", measure_velocity=True, episode_seconds=0.3)


def make_vec(num_envs: int, **kw) -> ArmTrackingVectorEnv:
    return gym.make_vec(ntsmc_gym.ENV_ID, num_envs=num_envs,
                        vectorization_mode="vector_entry_point", **kw)


def single_episode(seed: int, actions_of, **kw) -> dict[str, np.ndarray]:
    """One episode of the single env; ``actions_of(obs, first)`` gives the action."""
    env = gym.make(ntsmc_gym.ENV_ID, **kw)
    try:
        obs, info = env.reset(seed=seed)
        rec = {"obs": [obs], "q": [info["q"]], "dq": [info["dq"]], "r": [], "tau": []}
        first = True
        while True:
            obs, r, term, trunc, info = env.step(actions_of(obs, first))
            first = False
            for key, v in (("obs", obs), ("q", info["q"]), ("dq", info["dq"]), ("r", r),
                           ("tau", info["tau"])):
                rec[key].append(v)
            if term or trunc:
                rec["term"] = [term]
                break
    finally:
        env.close()
    return {k: np.asarray(v) for k, v in rec.items()}


def test_make_vec_builds_the_native_vector_env_with_the_task_contract():
    venv = make_vec(3, scenario="noise")
    try:
        assert isinstance(venv, ArmTrackingVectorEnv)
        assert venv.observation_space.shape == (3, 24) and venv.action_space.shape == (3, 6)
        assert task_spec(venv).obs_dim == 24
        obs, info = venv.reset(seed=5)
        assert obs.shape == (3, 24) and obs.dtype == np.float32
        assert info["episode_start"].all() and not info["stepped"].any()
        assert info["_q"].all() and info["q"].shape == (3, 6)
    finally:
        venv.close()


def test_task_spec_and_make_policy_accept_gymnasium_vector_envs():
    sync = gym.make_vec(ntsmc_gym.ENV_ID, num_envs=2, vectorization_mode="sync",
                        measure_velocity=True)
    native = make_vec(2, measure_velocity=True)
    try:
        for venv in (sync, native):
            assert task_spec(venv).obs_layout["dq"] == slice(6, 12)
            pol = make_policy("pd", venv)
            obs, _ = venv.reset(seed=0)
            action, _ = pol.predict(obs)
            assert action.shape == (2, 6)
    finally:
        sync.close()
        native.close()


def _pd_actions(venv_or_env):
    pol = make_policy("pd", venv_or_env)
    return pol


def test_each_row_equals_the_single_env_with_its_seed_including_a_restart_mid_batch():
    """Rows of a batch (full scenario: noise, disturbance, mismatch, friction, tool force)
    step bit for bit like the single env; a row that terminates (full torque: the arm runs
    to a joint limit) is restarted with a new seed while the others are mid-episode."""
    seeds = [3, 5, 7, 11]
    venv = make_vec(4, autoreset_mode="Disabled", **FULL)
    pol = make_policy("pd", venv)
    try:
        obs, info = venv.reset(seed=seeds)
        traces = {s: {"obs": [obs[i].copy()], "q": [info["q"][i].copy()], "r": []}
                  for i, s in enumerate(seeds)}
        row_seed = list(seeds)
        queue = [13]
        start = np.ones(4, dtype=bool)
        done = set()
        while len(done) < 5:
            action, _ = pol.predict(obs, episode_start=start)
            if row_seed[0] == 3:
                action[0] = 1.0  # full torque: a joint limit ends it early
            start[:] = False
            obs, rew, term, trunc, info = venv.step(action)
            for i in np.flatnonzero(info["stepped"]):
                tr = traces[row_seed[i]]
                tr["obs"].append(obs[i].copy())
                tr["q"].append(info["q"][i].copy())
                tr["r"].append(rew[i])
                if term[i] or trunc[i]:
                    tr["term"] = bool(term[i])
                    done.add(row_seed[i])
            ended = (term | trunc) & info["stepped"]
            if ended.any() and queue:
                i = int(np.flatnonzero(ended)[0])
                row_seed[i] = queue.pop()
                mask = np.zeros(4, dtype=bool)
                mask[i] = True
                obs, info = venv.reset(seed=[row_seed[i] if j == i else None
                                             for j in range(4)], options={"reset_mask": mask})
                assert info["episode_start"].tolist() == mask.tolist()
                traces[row_seed[i]] = {"obs": [obs[i].copy()], "q": [info["q"][i].copy()],
                                       "r": []}
                start = mask
    finally:
        venv.close()
    assert traces[3]["term"] and len(traces[3]["r"]) < 150  # really ended early
    assert len(traces[13]["r"]) == 150
    for s in [*seeds, 13]:
        env = gym.make(ntsmc_gym.ENV_ID, **FULL)
        pol1 = make_policy("pd", env)

        def act(o, first, pol1=pol1, s=s):
            a, _ = pol1.predict(o, episode_start=np.array([first]))
            return np.ones(6, dtype=np.float32) if s == 3 else a

        env.close()
        ref = single_episode(s, act, **FULL)
        got = traces[s]
        assert np.array_equal(ref["obs"], np.asarray(got["obs"])), s
        assert np.array_equal(ref["q"], np.asarray(got["q"])), s
        np.testing.assert_allclose(ref["r"], got["r"], rtol=0, atol=1e-12)


def test_next_step_autoreset_restarts_the_row_and_continues_its_seed_stream():
    kw = dict(scenario="noise", measure_velocity=True, episode_seconds=0.02)  # 10 steps
    venv = make_vec(2, **kw)
    try:
        obs, _ = venv.reset(seed=[1, 2])
        zero = np.zeros((2, 6))
        for _ in range(10):
            obs, rew, term, trunc, info = venv.step(zero)
        assert trunc.all() and info["stepped"].all()
        obs, rew, term, trunc, info = venv.step(zero)  # the autoreset step
        assert info["episode_start"].all() and not info["stepped"].any()
        assert not (term | trunc).any() and not rew.any()
    finally:
        venv.close()
    env = gym.make(ntsmc_gym.ENV_ID, **kw)
    try:
        env.reset(seed=1)
        second, _ = env.reset()  # the single env's next episode from the same stream
    finally:
        env.close()
    assert np.array_equal(second, obs[0])


@pytest.mark.parametrize("kwargs, match", [
    (dict(num_envs=0), "num_envs"),
    (dict(num_envs=2, autoreset_mode="SameStep"), "SameStep"),
    (dict(num_envs=2, autoreset_mode="sometimes"), "autoreset_mode"),
    (dict(num_envs=2, render_mode="rgb_array"), "render"),
    (dict(num_envs=2, noise_std=-1.0), "noise_std"),
])
def test_bad_construction_is_a_clear_error(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ArmTrackingVectorEnv(**kwargs)


def test_bad_step_and_reset_inputs_are_clear_errors():
    venv = make_vec(2)
    try:
        venv.reset(seed=0)
        with pytest.raises(ValueError, match=r"shape \(2, 6\)"):
            venv.step(np.zeros(6))
        bad = np.zeros((2, 6))
        bad[1, 2] = np.nan
        with pytest.raises(ValueError, match="row 1"):
            venv.step(bad)
        with pytest.raises(ValueError, match="reset_mask"):
            venv.reset(options={"reset_mask": np.array([True, False, True])})
        with pytest.raises(ValueError, match="2 seeds"):
            venv.reset(seed=[1, 2, 3])
        with pytest.raises(ValueError, match=">= 0"):
            venv.reset(seed=[1, -2])
    finally:
        venv.close()
    with pytest.raises(RuntimeError, match="closed"):
        venv.reset()
