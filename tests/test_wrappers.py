"""Tests for ntsmc_gym.wrappers on the PyBullet arm: estimation quality against the oracle
and finite differences, Gymnasium/SB3 compatibility, reset semantics, tuned files."""

from __future__ import annotations

import json
import warnings

import gymnasium as gym
import numpy as np
import pytest

import ntsmc_gym  # noqa: F401  (registers the env id)
from ntsmc_gym.spec import task_spec
from ntsmc_gym.wrappers import (
    AugmentedUKFObservation,
    FiniteDifferenceObservation,
    OracleUKFObservation,
    UKFObservation,
    arm_covariances,
    chi2_quantile,
    default_covariances,
    load_tuned_covariances,
    make_observer,
    save_tuned_covariances,
)

SIGMA = 2e-3  # rad; the filters are not told (initial R guess is 1e-3 rad std)


def make_env(**kw):
    opts = dict(scenario="noise", noise_std=(SIGMA, SIGMA), noise_drift=0.0, outlier_prob=0.0,
                noise_distribution="gaussian", episode_seconds=3.0)
    opts.update(kw)
    return gym.make("ntsmc_gym/ArmTracking-v0", **opts)


def pd_gravity_on_estimate(env, obs):
    """Test driver: computed torque on the wrapper's own estimate (never on info truth)."""
    lay = env.get_wrapper_attr("obs_layout")
    base = env.unwrapped
    model = base.nominal_model()
    q, dq = obs[lay["q"]].astype(float), obs[lay["dq"]].astype(float)
    e, de = obs[lay["q_ref"]] - q, obs[lay["dq_ref"]] - dq
    tau = model.mass_matrix(q) @ (obs[lay["ddq_ref"]] + 100.0 * e + 20.0 * de) + model.gravity(q)
    return (tau / base.robot.torque_limits).astype(np.float32)


def run_episode(env, seed, actions=None):
    """Returns (actions, dq errors (T, n), R diagonals (T, m) or None)."""
    obs, info = env.reset(seed=seed)
    acts, dq_err, r_hist = [], [], []
    lay = env.get_wrapper_attr("obs_layout")
    k = 0
    while True:
        a = pd_gravity_on_estimate(env, obs) if actions is None else actions[k]
        k += 1
        acts.append(a)
        obs, _, term, trunc, info = env.step(a)
        dq_err.append(obs[lay["dq"]] - info["dq"])
        if "ukf" in info:
            r_hist.append(np.diag(info["ukf"]["R"]))
        if term or trunc:
            break
    assert not term, info.get("termination")
    return acts, np.array(dq_err), (np.array(r_hist) if r_hist else None)


@pytest.fixture(scope="module")
def estimation_runs():
    """The same episode (same seed, same actions) seen by four estimators."""
    seed = 3
    env = OracleUKFObservation(make_env())
    actions, err_oracle, r_oracle = run_episode(env, seed)
    env.close()
    out = {"oracle": (err_oracle, r_oracle)}
    for name, wrap in (("adaptive", UKFObservation), ("fd", FiniteDifferenceObservation)):
        env = wrap(make_env())
        _, err, r = run_episode(env, seed, actions)
        env.close()
        out[name] = (err, r)
    return out


def _rmse(err, burn=250):
    return float(np.sqrt(np.mean(err[burn:] ** 2)))


@pytest.mark.slow
def test_oracle_uses_true_noise_level(estimation_runs):
    _, r = estimation_runs["oracle"]
    np.testing.assert_allclose(r, SIGMA**2, rtol=1e-9)


def test_adaptive_R_converges_to_true_variance(estimation_runs):
    _, r = estimation_runs["adaptive"]
    assert r[0].mean() < 0.6 * SIGMA**2  # starts near the (wrong) guess, 4x too small
    late = r[-500:].mean(axis=0)  # last second at 500 Hz
    np.testing.assert_allclose(late, SIGMA**2, rtol=0.2)
    np.testing.assert_allclose(r[-1], SIGMA**2, rtol=0.3)


def test_adaptive_velocity_rmse_near_oracle_and_beats_finite_differences(estimation_runs):
    ada = _rmse(estimation_runs["adaptive"][0])
    orc = _rmse(estimation_runs["oracle"][0])
    fd = _rmse(estimation_runs["fd"][0])
    assert ada <= 1.25 * orc, (ada, orc)
    assert 2.0 * ada <= fd, (ada, fd)


@pytest.mark.slow
def test_fixed_R_guess_is_worse_than_adaptive(estimation_runs):
    # the fixed filter trusts the measurements 4x too much: noticeably noisier velocity
    seed = 3
    env = OracleUKFObservation(make_env())
    actions, _, _ = run_episode(env, seed)
    env.close()
    env = UKFObservation(make_env(), "fixed")
    _, err, r = run_episode(env, seed, actions)
    env.close()
    np.testing.assert_allclose(r, 1e-6)  # fixed: R never moves
    assert _rmse(err) > 1.2 * _rmse(estimation_runs["adaptive"][0])


def test_adaptive_R_matches_the_true_variance_on_the_noise_scenario():
    """The full ``noise`` scenario (drifting std, 10-sigma outliers, quantization): averaged
    over the episode's second half, Sage-Husa R is within 20 % of the true variance
    (``info["noise_std"]**2``), median over joints."""
    from ntsmc_gym.policies import make_policy
    from ntsmc_gym.rollout import make_env as make_task
    from ntsmc_gym.rollout import rollout

    env = make_task("puma560", "noise", "adaptive")
    trace = rollout(env, make_policy("pd", env), seed=0, keep_infos=True)
    env.close()
    half = trace.infos[len(trace.infos) // 2:]
    r = np.mean([np.diag(i["ukf"]["R"]) for i in half], axis=0)
    var = np.mean([np.asarray(i["noise_std"]) ** 2 for i in half], axis=0)
    ratio = r / var
    assert abs(np.median(ratio) - 1.0) <= 0.2, ratio
    assert np.all(np.abs(ratio - 1.0) <= 0.5), ratio  # and no joint far off


def test_default_Q_is_the_discrete_white_acceleration_block():
    env = make_env()
    spec = task_spec(env)
    n, dt = spec.n_joints, spec.control_dt
    Q, R = default_covariances(env)
    var_a = np.diag(Q)[n:] / dt**2
    assert np.all(var_a > 0) and R.shape == (n, n)
    np.testing.assert_allclose(np.diag(Q)[:n], dt**4 / 4 * var_a)
    np.testing.assert_allclose(Q[np.arange(n), n + np.arange(n)], dt**3 / 2 * var_a)
    np.testing.assert_array_equal(Q, Q.T)
    off = Q.copy()
    off[np.arange(n), n + np.arange(n)] = off[n + np.arange(n), np.arange(n)] = 0.0
    np.testing.assert_array_equal(off, np.diag(np.diag(Q)))  # no other couplings
    w = np.linalg.eigvalsh(Q)  # rank n: position and velocity noise fully correlated
    assert np.sum(w > 1e-12 * w[-1]) == n and w[0] > -1e-12 * w[-1]
    model = spec.nominal_model()
    Qd, _ = arm_covariances(model, spec.torque_limits, spec.home, dt, cross_terms=False)
    np.testing.assert_allclose(Qd, np.diag(np.diag(Q)))  # the old, diagonal Q
    env.close()


# ------------------------------------------------------------ gym / SB3 plumbing
def test_layout_space_and_info():
    base = make_env()
    inner_obs, _ = base.reset(seed=0)
    inner_layout = dict(task_spec(base).obs_layout)
    env = UKFObservation(base)
    obs, info = env.reset(seed=0)
    spec = task_spec(env)
    n = spec.n_joints
    lay = env.get_wrapper_attr("obs_layout")
    assert lay is env.obs_layout and dict(spec.obs_layout) == lay  # the wrapper's own contract
    assert dict(task_spec(base).obs_layout) == inner_layout  # the inner one is untouched
    assert spec.obs_dim == 5 * n and task_spec(base).obs_dim == 4 * n
    assert list(lay) == ["q", "dq", "q_ref", "dq_ref", "ddq_ref"]
    assert obs.dtype == np.float32 and obs.shape == (5 * n,) and env.observation_space.contains(obs)
    # the reference part is passed through unchanged (same seed, same reference)
    np.testing.assert_array_equal(obs[lay["q_ref"]], inner_obs[inner_layout["q_ref"]])
    np.testing.assert_array_equal(obs[lay["dq"]], 0.0)  # dq starts at 0
    ukf = info["ukf"]
    assert ukf["P_diag"].shape == (2 * n,) and ukf["R"].shape == (n, n)
    assert ukf["Q"].shape == (2 * n, 2 * n)
    obs, _, _, _, info = env.step(env.action_space.sample() * 0)
    assert env.observation_space.contains(obs) and np.all(info["ukf"]["P_diag"] > 0)
    env.close()


def test_gymnasium_and_sb3_check_env():
    from gymnasium.utils.env_checker import check_env as gym_check
    from stable_baselines3.common.env_checker import check_env as sb3_check

    for wrap in (UKFObservation, FiniteDifferenceObservation, OracleUKFObservation):
        env = wrap(make_env(episode_seconds=0.1))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # warnings about wrappers / render modes
            gym_check(env, skip_render_check=True)
            sb3_check(env, warn=False)
        env.close()


def test_dummy_vec_env_and_auto_reset():
    from stable_baselines3.common.vec_env import DummyVecEnv

    vec = DummyVecEnv([lambda: UKFObservation(make_env(episode_seconds=0.02))] * 2)
    vec.seed(5)
    obs = vec.reset()
    n = 6
    assert obs.shape == (2, 5 * n) and obs.dtype == np.float32
    dones_seen = 0
    for _ in range(25):  # 10 control steps per episode: crosses two auto-resets
        obs, _, dones, infos = vec.step(np.zeros((2, n), dtype=np.float32))
        dones_seen += int(dones.sum())
        for i, (done, info) in enumerate(zip(dones, infos, strict=True)):
            # the estimate is the filtered truth (nan_to_num would make any garbage finite)
            assert np.max(np.abs(obs[i, :n] - info["q"])) < 5 * SIGMA or done
            if done:
                assert info["terminal_observation"].shape == (5 * n,)
                np.testing.assert_array_equal(obs[i, n:2 * n], 0.0)  # filter re-initialized
            else:
                assert np.any(obs[i, n:2 * n] != 0.0)
    assert dones_seen >= 4
    assert vec.get_attr("obs_layout")[0]["dq"] == slice(n, 2 * n)
    vec.close()


def test_reset_reinitializes_filter_and_is_deterministic():
    env = UKFObservation(make_env())
    obs0, info0 = env.reset(seed=11)
    obs = obs0
    for _ in range(200):
        obs, _, _, _, info = env.step(pd_gravity_on_estimate(env, obs))
    assert not np.allclose(info["ukf"]["P_diag"], info0["ukf"]["P_diag"])
    assert not np.allclose(info["ukf"]["R"], info0["ukf"]["R"])  # adaptive R moved
    obs1, info1 = env.reset(seed=11)
    np.testing.assert_array_equal(obs1, obs0)
    np.testing.assert_array_equal(info1["ukf"]["P_diag"], info0["ukf"]["P_diag"])
    np.testing.assert_array_equal(info1["ukf"]["R"], info0["ukf"]["R"])
    env.close()


def test_measured_velocity_env():
    env = UKFObservation(make_env(measure_velocity=True, velocity_noise_std=(0.03, 0.03)))
    obs, info = env.reset(seed=1)
    n = 6
    assert info["ukf"]["R"].shape == (2 * n, 2 * n)
    # starts from the measured velocity (within its noise), not from 0
    dq0 = obs[env.obs_layout["dq"]]
    assert np.all(np.abs(dq0 - info["dq"]) < 5 * 0.03) and np.any(np.abs(dq0) > 0.2)
    np.testing.assert_allclose(info["ukf"]["P_diag"][n:], 0.03**2)
    obs, _, _, _, info = env.step(np.zeros(n))
    assert env.observation_space.contains(obs)
    env.close()
    oracle = OracleUKFObservation(make_env(measure_velocity=True, velocity_noise_std=(0.03, 0.03)))
    oracle.reset(seed=1)
    _, _, _, _, info = oracle.step(np.zeros(n))
    np.testing.assert_allclose(np.diag(info["ukf"]["R"]), [SIGMA**2] * n + [0.03**2] * n)
    oracle.close()
    fd = FiniteDifferenceObservation(make_env(measure_velocity=True,
                                              velocity_noise_std=(0.03, 0.03)))
    fd.reset(seed=1)
    obs, _, _, _, info = fd.step(np.zeros(n))
    # low-passes the measured velocity (no differencing): dq_hat_1 = beta * z_dq_1
    err = obs[fd.obs_layout["dq"]] - fd.beta * info["dq"]
    assert np.all(np.abs(err) < fd.beta * 5 * 0.03)
    fd.close()


def test_recovers_from_numerical_failure(monkeypatch):
    env = UKFObservation(make_env(), "fixed")
    env.reset(seed=0)
    bank = env.core.bank  # the filter reports a failed step (a non-finite propagation)
    monkeypatch.setattr(bank, "fx", lambda X, u: np.full_like(X, np.nan))
    obs, _, _, _, info = env.step(np.zeros(6))
    assert info["ukf"]["reinitialized"] and env.n_reinit == 1
    # re-initialized from the measurement: the estimate is the truth up to the noise
    assert np.max(np.abs(obs[:6] - info["q"])) < 5 * SIGMA
    monkeypatch.undo()
    obs, _, _, _, info = env.step(np.zeros(6))
    assert not info["ukf"]["reinitialized"] and env.n_reinit == 1
    assert np.all(np.isfinite(obs))
    env.close()


# ----------------------------------------------------------------- tuned files
def test_tuned_json_round_trip_and_use(tmp_path):
    env = make_env()
    Q, R = default_covariances(env)
    path = tmp_path / "tuned.json"
    save_tuned_covariances(path, 2 * np.diag(Q), 3 * np.diag(R), scenario="noise", cost=0.5,
                           seeds=[0, 1], robot="puma560", evaluations=120)
    tuned = load_tuned_covariances(path)
    assert tuned.extra == {"evaluations": 120} and tuned.seeds == (0, 1)
    wrapped = make_observer(env, str(path))
    assert isinstance(wrapped, UKFObservation) and wrapped.mode == "tuned"
    _, info = wrapped.reset(seed=0)
    # a tuned file holds diagonals only (the default Q has the white-acceleration cross terms)
    np.testing.assert_allclose(info["ukf"]["Q"], 2 * np.diag(np.diag(Q)))
    np.testing.assert_allclose(info["ukf"]["R"], 3 * R)
    wrapped.close()


def test_tuned_json_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="tuned covariance file not found"):
        load_tuned_covariances(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ValueError, match="not a valid tuned-covariance JSON"):
        load_tuned_covariances(bad)
    good = {"Q_diag": [1e-6] * 12, "R_diag": [1e-6] * 6, "scenario": "noise", "cost": 1.0,
            "seeds": [0], "robot": "puma560"}
    for key, value, match in [("Q_diag", [1e-6] * 11, "Q_diag must have 2n"),
                              ("R_diag", [1e-6] * 5, "R_diag must have 6 or 12"),
                              ("R_diag", [1e-6] * 5 + [-1.0], "R_diag entries must be"),
                              ("cost", float("nan"), "cost"), ("seeds", [0.5], "seeds")]:
        bad.write_text(json.dumps({**good, key: value}).replace("NaN", '"nan"'))
        with pytest.raises(ValueError, match=match):
            load_tuned_covariances(bad)
    bad.write_text(json.dumps({k: v for k, v in good.items() if k != "robot"}))
    with pytest.raises(ValueError, match="missing key"):
        load_tuned_covariances(bad)
    bad.write_text(json.dumps({**good, "R_diag": [1e-6] * 12}))  # env measures q only
    env = make_env()
    with pytest.raises(ValueError, match="R_diag has 12 entries"):
        UKFObservation(env, bad)
    env.close()


def test_make_observer_names_and_bad_inputs(tmp_path):
    env = make_env()
    assert make_observer(env, "none") is env
    assert type(make_observer(env, "fd")) is FiniteDifferenceObservation
    assert make_observer(env, "fixed").mode == "fixed"
    assert make_observer(env, "adaptive").mode == "adaptive"
    assert type(make_observer(env, "oracle")) is OracleUKFObservation
    assert type(make_observer(env, "augmented")) is AugmentedUKFObservation
    with pytest.raises(ValueError, match="unknown observer 'kalman'"):
        make_observer(env, "kalman")
    with pytest.raises(FileNotFoundError):
        make_observer(env, str(tmp_path / "nope.json"))
    with pytest.raises(ValueError, match="covariances must be"):
        UKFObservation(env, "bogus")
    with pytest.raises(ValueError, match="Q must be positive definite"):
        UKFObservation(env, "fixed", Q=-np.ones(12))
    with pytest.raises(ValueError, match="R must have shape"):
        UKFObservation(env, "fixed", R=np.ones(5))
    with pytest.raises(ValueError, match="cutoff_hz"):
        FiniteDifferenceObservation(env, cutoff_hz=0.0)
    assert chi2_quantile(6) == pytest.approx(22.46, rel=0.02)
    env.close()


def test_bench_ukf_agrees_with_filterpy_on_the_arm(capsys):
    """The 12-state arm UKF (batched nominal model) equals filterpy's to round-off."""
    from ntsmc_gym.apps.bench.ukf import main

    assert main(["--steps", "20", "--repeats", "1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["state_dim"] == 12 and out["sigma_points"] == 25
    assert out["max_abs_estimate_difference"] < 1e-9
    assert out["ours_us_per_step"] > 0 and out["filterpy_us_per_step"] > 0


class _HalfAction(gym.ActionWrapper):
    """An action wrapper below the estimator (as residual RL or action scaling would be)."""

    def action(self, action):
        return 0.5 * np.asarray(action)


def test_estimator_stays_in_sync_under_an_action_wrapper():
    """The UKF reads the applied torque from the env (info["tau"]), not from the action it
    sees: UKF(HalfAction(env)) fed a must equal UKF(env) fed a/2 exactly."""
    below = UKFObservation(_HalfAction(make_env(scenario="noise")))
    direct = UKFObservation(make_env(scenario="noise"))
    rng = np.random.default_rng(0)
    ob, _ = below.reset(seed=3)
    od, _ = direct.reset(seed=3)
    for _ in range(40):
        a = rng.uniform(-0.2, 0.2, size=6).astype(np.float32)
        ob, *_ = below.step(a)
        od, *_ = direct.step(0.5 * a)
    np.testing.assert_array_equal(ob, od)
    below.close()
    direct.close()
