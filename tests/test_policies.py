"""Tests for ntsmc_gym.policies: SB3 protocol, NTSMC finite-time convergence against the
bound of Feng et al. (2002), NN-NTSMC vs the baselines on the ``full`` scenario through the
adaptive UKF, exponent validation, batching, per-env memory and independence from ``info``."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

import ntsmc_gym  # noqa: F401  (registers the env id)
from ntsmc_gym.apps.evaluation.metrics import chattering
from ntsmc_gym.policies import (
    NNNTSMCPolicy,
    NTSMCPolicy,
    available_policies,
    check_exponents,
    make_policy,
    reaching_time_bound,
    sig,
)
from ntsmc_gym.wrappers import make_observer

ENV_ID = "ntsmc_gym/ArmTracking-v0"


def make_env(**kw):
    return gym.make(ENV_ID, **kw)


class StripInfo(gym.Wrapper):
    """Hands the policy side nothing but observations: every info dict is empty."""

    def reset(self, **kw):
        obs, _ = self.env.reset(**kw)
        return obs, {}

    def step(self, action):
        obs, r, term, trunc, _ = self.env.step(action)
        return obs, r, term, trunc, {}


def run_episode(env, policy, seed):
    """Roll out one episode; returns (true errors (T, n), applied torques (T, n), actions)."""
    obs, info = env.reset(seed=seed)
    errs, taus, acts = [], [], []
    start = True
    while True:
        a, _ = policy.predict(obs, episode_start=np.array([start]) if start else None)
        start = False
        acts.append(a)
        obs, _, term, trunc, info = env.step(a)
        errs.append(info["q"] - info["q_ref"])
        taus.append(info["tau"])
        if term or trunc:
            assert not term, info.get("termination")
            break
    return np.array(errs), np.array(taus), np.array(acts)


# ---------------------------------------------------------------------------- SB3 protocol
def test_evaluate_policy_runs_every_policy_on_a_vec_env():
    venv = DummyVecEnv([lambda: Monitor(make_env(measure_velocity=True, episode_seconds=0.5))] * 2)
    try:
        assert available_policies() == ["pd", "ctc", "smc", "ntsmc", "ntsmc-sat", "nn-ntsmc",
                                        "pid", "sta", "zero", "nn-off"]
        for name in available_policies():
            if name == "zero":  # the sanity row does not track (tests/test_new_controllers.py)
                continue
            policy = make_policy(name, venv)  # built from the VecEnv itself
            mean, std = evaluate_policy(policy, venv, n_eval_episodes=2, deterministic=True)
            # reward = exp(-||e|| / 0.1) - small effort term: near 1 only if tracking works
            assert np.isfinite(mean) and mean > 0.8 * 250, (name, mean)
            assert policy.n_envs == 2
            if name in ("pd", "ctc", "pid"):
                assert policy.sliding_variable is None
            else:
                assert policy.sliding_variable.shape == (2, 6)
    finally:
        venv.close()


def test_single_and_batch_shapes_and_dtype():
    env = make_env(measure_velocity=True, scenario="noise")
    obs, _ = env.reset(seed=3)
    for name in available_policies():
        policy = make_policy(name, env)
        a, state = policy.predict(obs)
        assert a.shape == (6,) and a.dtype == np.float32 and state is None
        batch = np.stack([obs, obs * 1.01, obs * 0.99])
        b, _ = policy.predict(batch, episode_start=np.ones(3, bool))
        assert b.shape == (3, 6) and b.dtype == np.float32
        assert np.all(np.abs(b) <= 1.0)
        # the batch's first row is the same computation as the single observation
        fresh = make_policy(name, env)
        np.testing.assert_allclose(b[0], fresh.predict(obs)[0], rtol=1e-6, atol=1e-7)
    with pytest.raises(ValueError, match="episode_start"):
        policy.predict(batch, episode_start=np.ones(2, bool))
    with pytest.raises(ValueError, match="entries"):
        policy.predict(obs[:-1])
    env.close()


def test_missing_velocity_is_a_clear_error():
    env = make_env()  # positions only, no observer
    for name in available_policies():
        if name == "zero":  # needs no velocity
            make_policy(name, env)
            continue
        with pytest.raises(ValueError, match="measure_velocity=True"):
            make_policy(name, env)
    with pytest.raises(ValueError, match="unknown policy"):
        make_policy("lqr", env)
    env.close()
    env = make_env(measure_velocity=True)
    with pytest.raises(ValueError, match="unknown NNNTSMCPolicy parameter"):
        make_policy("nn-ntsmc", env, gamma=3.0)
    with pytest.raises(ValueError, match="fixes"):
        make_policy("ntsmc", env, switching="sat")
    env.close()


# ---------------------------------------------------------------------------- NTSMC
def test_signed_power_and_exponent_validation():
    x = np.array([-8.0, -1e-12, 0.0, 1e-12, 8.0])
    y = sig(x, 5 / 3)
    assert np.all(np.isfinite(y))
    np.testing.assert_allclose(y, [-32.0, -(1e-12) ** (5 / 3), 0.0, (1e-12) ** (5 / 3), 32.0])
    assert check_exponents(5, 3) == pytest.approx(5 / 3)
    for p, q in ((4, 3), (5, 2), (3, 5), (7, 3), (3, 3), (5.0, 3), (-5, 3)):
        with pytest.raises(ValueError, match=f"p={p!r}|p={p}"):
            check_exponents(p, q)
    env = make_env(measure_velocity=True)
    with pytest.raises(ValueError, match="p/q"):
        NTSMCPolicy.from_env(env, p=7, q=3)
    with pytest.raises(ValueError, match="odd"):
        NNNTSMCPolicy.from_env(env, p=6, q=5)
    env.close()


def test_ntsmc_finite_time_convergence_matches_the_bound():
    """Nominal plant = nominal model, exact velocities, no noise, 0.05 rad initial error.

    Reaching phase: ė(0) = 0, so s(0) = e(0); ``sign`` switching drives s through zero at
    t_r (first sign change of s; the allowance for this phase is asserted below, 0.1 s).
    Sliding phase: from e(t_r) the continuous-time law reaches e = 0 in
    t_s = p/(p−q) β^{−q/p} |e(t_r)|^{1−q/p}, hence the 1e-3 band at
    t_r + t_s(e_r) − t_s(1e-3). The measured time must not exceed t_r + t_s(e_r) (plus two
    control periods of sampling) and must agree with the predicted band time within 20 %
    (a law that converged much faster or slower than this is not the law of the bound).
    """
    env = make_env(measure_velocity=True, initial_error=0.05, episode_seconds=0.8)
    policy = make_policy("ntsmc", env)
    dt = env.unwrapped.control_dt
    obs, info = env.reset(seed=0)
    errs, surf = [], []
    while True:
        a, _ = policy.predict(obs)
        errs.append(info["q"] - info["q_ref"])
        surf.append(policy.sliding_variable[0])
        obs, _, term, trunc, info = env.step(a)
        if term or trunc:
            break
    E, S = np.array(errs), np.array(surf)
    t = np.arange(len(E)) * dt
    assert np.all(np.abs(E[0]) == pytest.approx(0.05))
    p, q, beta, delta = policy.config.p, policy.config.q, policy.beta, 1e-3
    for j in range(E.shape[1]):
        k_r = int(np.argmax(np.sign(S[:, j]) != np.sign(S[0, j])))
        assert 0 < k_r and t[k_r] < 0.1, (j, t[k_r])
        outside = np.flatnonzero(np.abs(E[:, j]) >= delta)
        k_c = outside[-1] + 1
        assert k_c < len(E) - 100  # converged, and stays below 1e-3 rad to the end
        t_s = reaching_time_bound(E[k_r, j], beta[j], p, q)
        assert t[k_c] <= t[k_r] + t_s + 2 * dt, (j, t[k_c], t[k_r], t_s)
        predicted = t[k_r] + t_s - reaching_time_bound(delta, beta[j], p, q)
        assert abs(t[k_c] - predicted) <= 0.2 * predicted, (j, t[k_c], predicted)
    assert np.abs(E[-100:]).max() < delta
    env.close()


# ---------------------------------------------------------------------------- NN-NTSMC
@pytest.mark.slow
def test_nn_ntsmc_beats_baselines_on_full_scenario_and_is_smooth():
    """``full`` scenario (noise, disturbances, mismatch) through the adaptive UKF, 2 seeds of
    2.5 s. RMSE of the true tracking error (from info, here in the test only)."""
    seeds, names = (0, 1), ("pd", "ctc", "smc", "ntsmc", "nn-ntsmc")
    rmse = {n: [] for n in names}
    chat = {n: [] for n in names}
    for name in names:
        env = make_observer(make_env(scenario="full", episode_seconds=2.5), "adaptive")
        policy = make_policy(name, env)
        for seed in seeds:
            E, U, _ = run_episode(env, policy, seed)
            rmse[name].append(float(np.sqrt(np.mean(E**2))))
            chat[name].append(chattering(U, env.unwrapped.control_dt))
        env.close()
    mean = {n: float(np.mean(v)) for n, v in rmse.items()}
    for base in ("pd", "ctc", "smc"):
        assert mean["nn-ntsmc"] < mean[base], (mean, base)
        for k in range(len(seeds)):
            assert rmse["nn-ntsmc"][k] < rmse[base][k], (rmse, base, k)
    assert np.mean(chat["nn-ntsmc"]) <= 0.2 * np.mean(chat["ntsmc"]), chat


def test_episode_start_resets_weights_per_env():
    env = make_env(measure_velocity=True, scenario="mismatch", episode_seconds=0.3)
    obs_seq = []
    obs, _ = env.reset(seed=5)
    policy = make_policy("nn-ntsmc", env)
    while True:
        obs_seq.append(obs)
        a, _ = policy.predict(obs)
        obs, _, term, trunc, _ = env.step(a)
        if term or trunc:
            break
    env.close()
    obs_seq = np.array(obs_seq)
    pol = make_policy("nn-ntsmc", env)
    for o in obs_seq[:50]:
        pol.predict(np.stack([o, o]))
    w = pol.weights
    assert w.shape == (2, 6, pol.n_basis) and np.abs(w).max() > 0
    np.testing.assert_array_equal(w[0], w[1])
    # env 0 starts a new episode: its weights restart from 0, env 1 keeps learning
    o_new = obs_seq[0]
    pol.predict(np.stack([o_new, obs_seq[50]]), episode_start=np.array([True, False]))
    fresh = make_policy("nn-ntsmc", env)
    fresh.predict(o_new)
    cont = make_policy("nn-ntsmc", env)
    for o in obs_seq[:51]:
        cont.predict(o)
    np.testing.assert_allclose(pol.weights[0], fresh.weights[0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(pol.weights[1], cont.weights[0], rtol=0, atol=1e-12)
    # single observations without episode_start: the first call starts, later calls continue
    assert np.abs(cont.weights).max() > np.abs(fresh.weights).max()


def test_policies_do_not_use_info_and_are_deterministic():
    kw = dict(measure_velocity=True, scenario="full", episode_seconds=0.4)
    for name in ("nn-ntsmc", "ntsmc-sat"):
        acts = []
        for strip in (False, True):
            env = make_env(**kw)
            env = StripInfo(env) if strip else env
            policy = make_policy(name, env)
            obs, _ = env.reset(seed=11)
            seq = []
            while True:
                a, _ = policy.predict(obs)
                seq.append(a)
                obs, _, term, trunc, _ = env.step(a)
                if term or trunc:
                    break
            acts.append(np.array(seq))
            env.close()
        np.testing.assert_array_equal(acts[0], acts[1])


def test_nn_ntsmc_converges_smoothly_on_the_exact_model():
    """Exact model and velocities: the NN-NTSMC reaches the 1e-3 rad band from a 0.05 rad
    error, and its sampling limit on the equivalent control removes the per-period limit
    cycle of ``(q/p) B sig^{2-p/q}(ė)`` (infinite slope at ė = 0): 10x less torque variation
    than the literal law, same accuracy."""
    out = {}
    for eq_limit in (0.5, None):
        env = make_env(measure_velocity=True, initial_error=0.05, episode_seconds=1.0)
        policy = make_policy("nn-ntsmc", env, eq_limit=eq_limit)
        E, U, _ = run_episode(env, policy, seed=0)
        out[eq_limit] = (np.abs(E[-250:]).max(), chattering(U[-250:], env.unwrapped.control_dt))
        env.close()
    assert out[0.5][0] < 1e-3 and out[None][0] < 1e-3, out
    assert out[0.5][1] < 0.1 * out[None][1], out


def test_defaults_also_track_the_ur5_through_the_ukf():
    env = make_observer(make_env(robot="ur5", scenario="noise", episode_seconds=1.0),
                        "adaptive")
    for name in ("ctc", "ntsmc-sat", "nn-ntsmc"):
        E, _, _ = run_episode(env, make_policy(name, env), seed=0)
        assert np.sqrt(np.mean(E**2)) < 3e-3, (name, np.sqrt(np.mean(E**2)))
    env.close()


@pytest.mark.slow  # end-to-end bench command
def test_bench_policies_smoke(capsys):
    import json

    from ntsmc_gym.apps.bench import policies as bench

    assert bench.main(["--steps", "20", "--repeats", "1", "--seeds", "0", "--seconds", "0.2",
                       "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out["timing"]["policies"]) == set(available_policies())
    for m in out["timing"]["policies"].values():
        assert m["fraction_of_control_period"] > 0 and m["ratio_to_rnea"] > 0


# -------------------------------------------------------- disturbance feed-forward
def test_disturbance_feedforward_cancels_the_estimate_and_is_stated():
    aug = make_observer(make_env(scenario="nominal", episode_seconds=0.1), "augmented")
    ada = make_observer(make_env(scenario="nominal", episode_seconds=0.1), "adaptive")
    lay = aug.get_wrapper_attr("obs_layout")
    obs, _ = aug.reset(seed=0)
    obs = obs.astype(float)
    tau_max = aug.get_wrapper_attr("task_spec").torque_limits
    d_hat = 0.01 * tau_max * np.array([1.0, -1.0, 0.5, -0.5, 0.2, -0.2])
    obs[lay["tau_dist_hat"]] = d_hat
    for name in available_policies():
        if name == "zero":  # no feed-forward option: zero torque stays zero
            assert not make_policy(name, aug).disturbance_feedforward
            continue
        on, off = make_policy(name, aug), make_policy(name, aug, disturbance_feedforward=False)
        assert on.disturbance_feedforward and not off.disturbance_feedforward
        assert "disturbance feed-forward on" in repr(on)
        assert "disturbance feed-forward off" in repr(off)
        assert on.config.disturbance_feedforward == "auto"  # as configured; resolved above
        a_on, _ = on.predict(obs)
        a_off, _ = off.predict(obs)
        unclipped = np.abs(a_off) < 0.9
        np.testing.assert_allclose((a_on - a_off)[unclipped], (-d_hat / tau_max)[unclipped],
                                   atol=1e-6, err_msg=name)
        # "auto" without an estimate is off; True without one is an error
        assert not make_policy(name, ada).disturbance_feedforward
        with pytest.raises(ValueError, match="tau_dist_hat"):
            make_policy(name, ada, disturbance_feedforward=True)
    with pytest.raises(ValueError, match="disturbance_feedforward must be 'auto', True or False"):
        make_policy("ctc", aug, disturbance_feedforward="yes")
    aug.close()
    ada.close()
