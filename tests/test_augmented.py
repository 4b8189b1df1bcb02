"""Tests for the disturbance-augmented UKF (``make_observer(env, "augmented")``): the exact
Kalman filter on a linear system with augmented state, positive definiteness over 1e5 steps
with outliers and Student-t noise, recovery of a constant and a stepped joint torque on the
arm, and the closed-loop comparison with the adaptive UKF on ``full``."""

from __future__ import annotations

import doctest
import warnings

import gymnasium as gym
import numpy as np
import pytest

import ntsmc_gym  # noqa: F401  (registers the env id)
import ntsmc_gym.wrappers.augmented as augmented_module
from ntsmc_gym.filters import MerweScaledSigmaPoints, SageHusaNoiseEstimator, UnscentedKalmanFilter
from ntsmc_gym.policies import make_policy
from ntsmc_gym.rollout import make_env, rollout
from ntsmc_gym.spec import task_spec
from ntsmc_gym.wrappers import AugmentedUKFObservation, UKFObservation, make_observer

DT = 0.01


# ------------------------------------------------------ a linear augmented system
def _linear_augmented(n_joints: int = 2):
    """Double integrators with an unknown input torque ``d`` (random walk), state
    ``[p, v, d]`` per joint block; ``z = p``. Returns ``(F, B, H, Q)``."""
    k = n_joints
    inertia = np.linspace(1.0, 2.0, k)
    F = np.eye(3 * k)
    B = np.zeros((3 * k, k))
    for j in range(k):
        p, v, d = j, k + j, 2 * k + j
        F[p, v] = DT
        F[p, d] = 0.5 * DT**2 / inertia[j]
        F[v, d] = DT / inertia[j]
        B[p, j] = 0.5 * DT**2 / inertia[j]
        B[v, j] = DT / inertia[j]
    H = np.eye(k, 3 * k)
    sig_a, sig_d = 0.5, 0.05
    Q = np.zeros((3 * k, 3 * k))
    for j in range(k):  # discrete white-noise acceleration (rank 1 per joint) + random walk
        p, v, d = j, k + j, 2 * k + j
        Q[np.ix_([p, v], [p, v])] = sig_a**2 * np.array([[DT**4 / 4, DT**3 / 2],
                                                         [DT**3 / 2, DT**2]])
        Q[d, d] = sig_d**2
    return F, B, H, Q


@pytest.mark.parametrize("linear_h", [False, True], ids=["hx", "H"])
def test_equals_exact_kalman_filter_on_linear_augmented_system(linear_h):
    rng = np.random.default_rng(4)
    F, B, H, Q = _linear_augmented()
    L, m = F.shape[0], H.shape[0]
    R = np.diag([1e-4, 4e-4])
    x0 = np.zeros(L)
    P0 = np.diag([1e-4] * m + [1.0] * m + [4.0] * m)
    fx = lambda X, u: X @ F.T + u @ B.T  # noqa: E731
    kw = {"H": H} if linear_h else {}
    ukf = UnscentedKalmanFilter(fx, None if linear_h else (lambda X: X @ H.T),
                                MerweScaledSigmaPoints(L), Q, R, x0, P0, **kw)
    x, P = x0.copy(), P0.copy()
    truth = np.concatenate([np.zeros(2 * m), [1.5, -0.7]])  # a constant unknown torque
    for k in range(400):
        u = np.array([np.sin(0.05 * k), np.cos(0.03 * k)])
        truth = F @ truth + B @ u
        z = H @ truth + rng.normal(0.0, np.sqrt(np.diag(R)))
        x, P = F @ x + B @ u, F @ P @ F.T + Q  # the exact Kalman filter
        S = H @ P @ H.T + R
        K = P @ H.T @ np.linalg.inv(S)
        nu = z - H @ x
        nis = nu @ np.linalg.solve(S, nu)
        x, P = x + K @ nu, (np.eye(L) - K @ H) @ P
        P = 0.5 * (P + P.T)
        ukf.predict(u)
        ukf.update(z)
        np.testing.assert_allclose(ukf.x, x, rtol=1e-8, atol=1e-10)
        np.testing.assert_allclose(ukf.P, P, rtol=1e-8, atol=1e-13)
        np.testing.assert_allclose(ukf.K, K, rtol=1e-8, atol=1e-10)
        assert ukf.nis == pytest.approx(nis, rel=1e-7)
    np.testing.assert_allclose(ukf.x[2 * m:], truth[2 * m:], atol=0.25)  # it found d


@pytest.mark.slow
def test_positive_definite_over_1e5_steps_with_outliers_and_student_t():
    rng = np.random.default_rng(2025)
    F, B, H, Q = _linear_augmented()
    L, m = F.shape[0], H.shape[0]
    r_true = np.array([1e-4, 4e-4])
    est = SageHusaNoiseEstimator(b=0.99, method="innovation", diagonal=True, nis_clip=13.8,
                                 prior_count=20)
    ukf = UnscentedKalmanFilter(lambda X, u: X @ F.T + u @ B.T, None, MerweScaledSigmaPoints(L),
                                Q, np.diag(r_true), np.zeros(L), np.eye(L), est, H=H)
    steps = 100_000
    truth = np.zeros(L)
    noise = rng.standard_t(3, size=(steps, m)) * np.sqrt(r_true / 3.0)  # var r_true
    hit = rng.random(steps) < 0.01
    noise[hit] += rng.choice([-1.0, 1.0], size=(int(hit.sum()), m)) * 100 * np.sqrt(r_true)
    w = rng.multivariate_normal(np.zeros(L), Q, size=steps, method="eigh")
    err = np.empty((steps, L))
    for k in range(steps):
        u = np.array([np.sin(1e-3 * k), np.cos(7e-4 * k)])
        truth = F @ truth + B @ u + w[k]
        ukf.predict(u)
        ukf.update(H @ truth + noise[k])
        err[k] = ukf.x - truth
        if k % 1000 == 999:
            assert np.all(np.isfinite(ukf.P)) and np.linalg.eigvalsh(ukf.P)[0] > 0
            assert np.linalg.eigvalsh(ukf.R)[0] > 0
            np.testing.assert_array_equal(ukf.P, ukf.P.T)
    assert np.all(np.isfinite(err))
    # still estimating: the disturbance error stays far below its random-walk excursion
    d_err = np.sqrt(np.mean(err[steps // 2:, 2 * m:] ** 2))
    assert d_err < 0.2 * np.std(w[:, 2 * m:].cumsum(axis=0)), d_err
    assert 0 < est.n_clipped < 0.1 * steps  # heavy tails and outliers are down-weighted


# ------------------------------------------------------------- the arm wrapper
def test_doctest_example():
    result = doctest.testmod(augmented_module, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0


def test_layout_info_registry_and_validation():
    base = gym.make("ntsmc_gym/ArmTracking-v0", episode_seconds=0.1)
    env = make_observer(base, "augmented")
    assert isinstance(env, AugmentedUKFObservation) and isinstance(env, UKFObservation)
    spec = task_spec(env)
    n = spec.n_joints
    assert list(spec.obs_layout) == ["q", "dq", "q_ref", "dq_ref", "ddq_ref", "tau_dist_hat"]
    assert spec.obs_dim == 6 * n and env.observation_space.shape == (6 * n,)
    assert env.ukf.dim_x == 3 * n and env.points.num_sigmas() == 6 * n + 1
    obs, info = env.reset(seed=0)
    np.testing.assert_array_equal(obs[spec.obs_layout["tau_dist_hat"]], 0.0)  # d starts at 0
    tau_max = spec.torque_limits
    np.testing.assert_allclose(info["ukf"]["P_d"], (0.05 * tau_max) ** 2)
    Q = info["ukf"]["Q"]
    np.testing.assert_allclose(np.diag(Q)[2 * n:], (1e-3 * tau_max) ** 2)
    adaptive = make_observer(gym.make("ntsmc_gym/ArmTracking-v0"), "adaptive")
    np.testing.assert_allclose(Q[:2 * n, :2 * n], 0.1 * adaptive.ukf.Q)  # tenfold less
    adaptive.close()
    obs, _, _, _, info = env.step(np.zeros(n, dtype=np.float32))
    assert env.observation_space.contains(obs) and np.all(info["ukf"]["P_d"] > 0)
    assert info["ukf"]["P_diag"].shape == (3 * n,)
    for kwargs, match in [({"disturbance_std": -1.0}, "disturbance_std"),
                          ({"state_noise_scale": np.nan}, "state_noise_scale"),
                          ({"initial_disturbance_std": "big"}, "initial_disturbance_std"),
                          ({"covariances": "tuned.json"}, "covariances must be"),
                          ({"Q": np.eye(2 * n)}, "Q must have shape"),
                          ({"P0_velocity_std": 0.0}, "P0_velocity_std")]:
        with pytest.raises(ValueError, match=match):
            AugmentedUKFObservation(base, **kwargs)
    env.close()


def test_gymnasium_check_env_and_recorded_arguments():
    from gymnasium.utils.env_checker import check_env as gym_check
    from stable_baselines3.common.env_checker import check_env as sb3_check

    env = AugmentedUKFObservation(gym.make("ntsmc_gym/ArmTracking-v0", episode_seconds=0.1),
                                  disturbance_std=2e-3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        gym_check(env, skip_render_check=True)
        sb3_check(env, warn=False)
    assert env._saved_kwargs["disturbance_std"] == 2e-3  # RecordConstructorArgs
    env.close()


def _disturbance_run(dist_step_time: float, noise: float, seconds: float = 2.0):
    """PD + gravity (no feed-forward) through the augmented UKF on ``nominal`` with a 2 %
    joint-torque step at ``dist_step_time`` (0: constant); returns (t, d_hat, d, amplitude)."""
    env = make_env("puma560", "nominal", "augmented", dist_step=0.02,
                   dist_step_time=dist_step_time, episode_seconds=seconds,
                   noise_std=(noise, noise))
    try:
        trace = rollout(env, make_policy("pd", env, disturbance_feedforward=False), seed=1,
                        keep_infos=True)
        spec = task_spec(env)
    finally:
        env.close()
    assert not trace.terminated
    d_hat = trace.obs[:, spec.obs_layout["tau_dist_hat"]]
    d = np.array([i["tau_dist"] for i in trace.infos])
    return trace.t, d_hat, d, 0.02 * spec.torque_limits


def _window_error(t, d_hat, d, amp, t0, t1):
    """Largest per-joint |time-averaged error| over [t0, t1), as a fraction of the step."""
    sl = (t >= t0) & (t < t1)
    return float(np.max(np.abs((d_hat[sl] - d[sl]).mean(axis=0)) / amp))


@pytest.mark.parametrize("noise", [0.0, pytest.param(2e-3, marks=pytest.mark.slow)])
def test_recovers_a_constant_joint_torque(noise):
    t, d_hat, d, amp = _disturbance_run(0.0, noise)
    assert np.all(np.abs(d[-1]) == pytest.approx(amp))  # the disturbance is on from t = 0
    assert _window_error(t, d_hat, d, amp, 0.5, 2.0) < 0.1


@pytest.mark.parametrize("noise", [0.0, pytest.param(2e-3, marks=pytest.mark.slow)])
def test_recovers_a_stepped_joint_torque(noise):
    t, d_hat, d, amp = _disturbance_run(1.0, noise)
    assert np.all(d[t < 1.0] == 0.0) and np.all(np.abs(d[-1]) == pytest.approx(amp))
    assert _window_error(t, d_hat, d, amp, 0.5, 1.0) < 0.1  # nothing before the step
    assert _window_error(t, d_hat, d, amp, 1.5, 2.0) < 0.1  # the step, within 0.5 s
    # and the estimate has the step's sign on every joint right after it settles
    assert np.all(np.sign(d_hat[t >= 1.5].mean(axis=0)) == np.sign(d[-1]))


# ---------------------------------------------------- closed loop on ``full``
def _closed_loop(observer: str, seed: int, feedforward) -> tuple[float, np.ndarray]:
    """PD + gravity on ``full``: (largest per-joint mean velocity error rad/s, dq errors)."""
    env = make_env("puma560", "full", observer)
    try:
        trace = rollout(env, make_policy("pd", env, disturbance_feedforward=feedforward),
                        seed=seed)
    finally:
        env.close()
    assert not trace.terminated
    err = (trace.dq_hat - trace.dq)[trace.t >= 0.5]  # after the initial transient
    return float(np.max(np.abs(err.mean(axis=0)))), err


@pytest.mark.slow
@pytest.mark.parametrize("feedforward", [False, "auto"], ids=["no-ff", "ff"])
def test_closed_loop_velocity_bias_and_rmse_beat_the_adaptive_ukf(feedforward):
    biases, err_aug, err_ada = [], [], []
    for seed in (0, 1, 2):
        bias, err = _closed_loop("augmented", seed, feedforward)
        biases.append(bias)
        err_aug.append(err)
        err_ada.append(_closed_loop("adaptive", seed, "auto")[1])
    rmse_aug = np.sqrt(np.mean(np.concatenate(err_aug) ** 2))
    rmse_ada = np.sqrt(np.mean(np.concatenate(err_ada) ** 2))
    assert max(biases) <= 0.01, biases
    assert rmse_aug <= 0.8 * rmse_ada, (rmse_aug, rmse_ada)
