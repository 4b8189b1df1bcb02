"""Arithmetic of the learning-agent wrappers, on tiny stand-in environments where the expected
numbers follow from the definitions (residual authority, action repeat), plus the augmented
UKF's process model and covariance blocks against the nominal model. Written to kill the
mutants mutation testing left alive in ``wrappers/residual.py`` and ``wrappers/augmented.py``
(docs/testing.md)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

from ntsmc_gym.spec import task_spec
from ntsmc_gym.wrappers import ActionRepeat, ResidualAction, residual_command
from ntsmc_gym.wrappers.augmented import AugmentedUKFObservation


class _Recorder(gym.Env):
    """Records the actions it receives; reward = step index; ends after ``horizon`` steps."""

    def __init__(self, n: int = 3, horizon: int = 100, dtype=np.float32,
                 terminate_at: int | None = None) -> None:
        self.action_space = spaces.Box(-1.0, 1.0, shape=(n,), dtype=dtype)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(1,), dtype=np.float64)
        self.horizon, self.terminate_at = horizon, terminate_at
        self.actions: list[np.ndarray] = []
        self.t = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        self.options = options
        return np.array([0.0]), {"reset": True}

    def step(self, action):
        self.actions.append(np.array(action))
        self.t += 1
        terminated = self.terminate_at is not None and self.t >= self.terminate_at
        truncated = self.t >= self.horizon
        return np.array([float(self.t)]), float(self.t), terminated, truncated, {"t": self.t}


class _Base:
    """A base controller returning a fixed action; records its call arguments."""

    def __init__(self, action) -> None:
        self.action = np.asarray(action, dtype=np.float64)
        self.calls: list[dict] = []

    def predict(self, obs, state=None, episode_start=None, deterministic=False):
        self.calls.append({"obs": np.array(obs), "state": state,
                           "episode_start": np.array(episode_start),
                           "deterministic": deterministic})
        return self.action.copy(), None


# ------------------------------------------------------------- residual_command
def test_residual_is_clipped_to_unit_before_scaling_and_the_sum_after():
    base = np.array([0.0, 0.5, -0.5, 0.98])
    # residual 5 counts as 1: 0.2 * 1, not 0.2 * 5
    out = residual_command(base, np.array([5.0, -5.0, 0.5, 1.0]), 0.2)
    np.testing.assert_allclose(out, [0.2, 0.3, -0.4, 1.0], rtol=1e-6)
    assert out.dtype == np.float32
    out64 = residual_command(base, np.array([0.25, 0.0, 0.0, -1.0]), 0.5, dtype=np.float64)
    assert out64.dtype == np.float64
    np.testing.assert_allclose(out64, [0.125, 0.5, -0.5, 0.48], rtol=1e-15)
    # the result never leaves [-1, 1]
    assert residual_command([-0.9], [-1.0], 1.0)[0] == -1.0
    # a (1, n) action is flattened like the base
    np.testing.assert_allclose(residual_command([[0.1, 0.2]], [[1.0, 1.0]], 0.1), [0.2, 0.3],
                               rtol=1e-6)


def test_residual_shape_mismatch_names_both_shapes():
    with pytest.raises(ValueError, match=r"residual must have shape \(3,\), got \(2,\)"):
        residual_command(np.zeros(3), np.zeros(2), 0.1)


# ------------------------------------------------------------- ResidualAction
def test_residual_action_applies_base_plus_alpha_times_residual():
    env = _Recorder(n=2)
    base = _Base([0.5, -0.25])
    w = ResidualAction(env, base, alpha=0.25)
    assert w.alpha == 0.25 and isinstance(w.alpha, float)
    assert w.action_space == spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
    assert w.last_base_action is None
    obs, info = w.reset(seed=3)
    assert info == {"reset": True}
    obs1, r, term, trunc, info = w.step(np.array([1.0, 1.0], dtype=np.float32))
    np.testing.assert_allclose(env.actions[-1], [0.75, 0.0], rtol=1e-6)
    assert (r, term, trunc, info) == (1.0, False, False, {"t": 1})
    np.testing.assert_array_equal(w.last_base_action, np.float32([0.5, -0.25]))
    assert w.last_base_action.dtype == np.float32
    w.step(np.array([-1.0, 0.0], dtype=np.float32))
    np.testing.assert_allclose(env.actions[-1], [0.25, -0.25], rtol=1e-6)
    # the base saw the env's observations (the reset one, then the first step's), an episode
    # start only on the first call, and was asked for its deterministic action
    np.testing.assert_array_equal(base.calls[0]["obs"], obs)
    np.testing.assert_array_equal(base.calls[1]["obs"], obs1)
    assert [bool(c["episode_start"][0]) for c in base.calls] == [True, False]
    assert all(c["deterministic"] is True and c["state"] is None for c in base.calls)
    assert all(c["episode_start"].shape == (1,) for c in base.calls)
    # a new episode is an episode start again; reset options reach the env
    w.reset(options={"x": 1})
    assert env.options == {"x": 1}
    w.step(np.zeros(2, dtype=np.float32))
    assert bool(base.calls[-1]["episode_start"][0]) is True


def test_residual_action_keeps_the_env_dtype():
    env = _Recorder(n=1, dtype=np.float64)
    w = ResidualAction(env, _Base([0.1]), alpha=1.0)
    w.reset()
    w.step(np.array([0.3]))
    assert env.actions[-1].dtype == np.float64
    assert env.actions[-1][0] == pytest.approx(0.4, rel=1e-15)
    assert w.last_base_action.dtype == np.float64


def test_residual_action_step_before_reset_is_an_error():
    w = ResidualAction(_Recorder(), _Base([0.0, 0.0, 0.0]))
    with pytest.raises(RuntimeError, match="ResidualAction.step before reset"):
        w.step(np.zeros(3, dtype=np.float32))


@pytest.mark.parametrize("alpha", [0, 0.0, -0.1, 1.0001, np.nan, np.inf, True, "0.1", None])
def test_residual_authority_must_be_in_the_unit_interval(alpha):
    with pytest.raises(ValueError, match=f"alpha must be in \\(0, 1\\], got {alpha!r}"):
        ResidualAction(_Recorder(), _Base([0.0, 0.0, 0.0]), alpha=alpha)


@pytest.mark.parametrize("alpha", [1, 1.0, 1e-6])
def test_residual_authority_limits_are_accepted(alpha):
    assert ResidualAction(_Recorder(), _Base([0, 0, 0]), alpha=alpha).alpha == float(alpha)


def test_residual_action_default_authority_is_a_tenth():
    env = _Recorder(n=1)
    w = ResidualAction(env, _Base([0.0]))
    assert w.alpha == 0.1


def test_residual_action_validates_base_and_action_space():
    with pytest.raises(ValueError, match="base must have a predict.*got object"):
        ResidualAction(_Recorder(), object())
    env = _Recorder()
    env.action_space = spaces.Discrete(3)
    with pytest.raises(ValueError, match="ResidualAction needs a 1-D Box action space, got"):
        ResidualAction(env, _Base([0.0]))
    env2 = _Recorder()
    env2.action_space = spaces.Box(-1.0, 1.0, shape=(2, 2))
    with pytest.raises(ValueError, match="1-D Box"):
        ResidualAction(env2, _Base([0.0]))


# ------------------------------------------------------------- ActionRepeat
def test_action_repeat_sums_rewards_over_the_repeated_steps():
    env = _Recorder(n=1)
    w = ActionRepeat(env, repeat=3)
    w.reset()
    obs, total, term, trunc, info = w.step(np.array([0.5]))
    assert total == 1.0 + 2.0 + 3.0 and isinstance(total, float)
    assert info == {"t": 3, "repeat_steps": 3}
    assert obs[0] == 3.0 and not term and not trunc
    assert len(env.actions) == 3 and all(a[0] == 0.5 for a in env.actions)
    _, total, *_ = w.step(np.array([0.1]))
    assert total == 4.0 + 5.0 + 6.0


@pytest.mark.parametrize("end", ["terminated", "truncated"])
def test_action_repeat_stops_when_the_episode_ends(end):
    env = _Recorder(n=1, horizon=5 if end == "truncated" else 100,
                    terminate_at=5 if end == "terminated" else None)
    w = ActionRepeat(env, repeat=4)
    w.reset()
    w.step(np.array([0.0]))  # steps 1-4
    obs, total, term, trunc, info = w.step(np.array([0.0]))  # step 5 ends it
    assert info["repeat_steps"] == 1 and total == 5.0
    assert (term, trunc) == ((True, False) if end == "terminated" else (False, True))
    assert len(env.actions) == 5


def test_action_repeat_default_and_validation():
    assert ActionRepeat(_Recorder()).repeat == 4
    assert ActionRepeat(_Recorder(), repeat=np.int64(1)).repeat == 1
    for bad in (0, -1, 2.0, True, "3"):
        with pytest.raises(ValueError, match=f"repeat must be an integer >= 1, got {bad!r}"):
            ActionRepeat(_Recorder(), repeat=bad)


def test_action_repeat_of_one_is_the_plain_env():
    env = _Recorder(n=1)
    w = ActionRepeat(env, repeat=1)
    w.reset()
    _, total, _, _, info = w.step(np.array([0.2]))
    assert total == 1.0 and info["repeat_steps"] == 1


# ------------------------------------------------------------- augmented UKF
@pytest.fixture(scope="module")
def augmented():
    env = AugmentedUKFObservation(gym.make("ntsmc_gym/ArmTracking-v0", episode_seconds=0.1),
                                  disturbance_std=2e-3, initial_disturbance_std=0.04,
                                  state_noise_scale=0.5)
    yield env
    env.close()


def test_augmented_covariance_blocks(augmented):
    env = augmented
    n = env.n
    tau_max = np.asarray(task_spec(env).torque_limits, dtype=float)
    np.testing.assert_allclose(env.sigma_d, 2e-3 * tau_max)
    Q = env.ukf.Q
    assert Q.shape == (3 * n, 3 * n)
    np.testing.assert_allclose(Q[2 * n:, 2 * n:], np.diag((2e-3 * tau_max) ** 2))
    np.testing.assert_array_equal(Q[:2 * n, 2 * n:], 0.0)
    np.testing.assert_array_equal(Q[2 * n:, :2 * n], 0.0)
    P0 = env._P0()
    np.testing.assert_allclose(P0[2 * n:, 2 * n:], np.diag((0.04 * tau_max) ** 2))
    np.testing.assert_array_equal(P0[:2 * n, 2 * n:], 0.0)
    # the [q, dq] block is the plain UKF's P0
    from ntsmc_gym.wrappers.ukf_observation import UKFObservation
    np.testing.assert_allclose(P0[:2 * n, :2 * n], UKFObservation._P0(env))
    _, info = env.reset(seed=0)
    np.testing.assert_allclose(info["ukf"]["P_d"], info["ukf"]["P_diag"][2 * n:])
    assert info["ukf"]["P_d"].shape == (n,)
    assert info["ukf"]["reinitialized"] is False  # a plain step, no numerical failure
    _, _, _, _, info = env.step(np.zeros(n, dtype=np.float32))
    assert info["ukf"]["reinitialized"] is False


def test_augmented_records_its_arguments_and_passes_R_through():
    base = gym.make("ntsmc_gym/ArmTracking-v0", episode_seconds=0.1)
    n = task_spec(base).n_joints
    R = np.full(n, 4e-6)
    env = AugmentedUKFObservation(base, covariances="fixed", R=R, state_noise_scale=0.3,
                                  initial_disturbance_std=0.02)
    np.testing.assert_allclose(env.ukf.R, np.diag(R))  # the override reaches the filter
    kw = env._saved_kwargs
    assert kw["covariances"] == "fixed" and kw["Q"] is None
    np.testing.assert_array_equal(kw["R"], R)
    assert kw["state_noise_scale"] == 0.3 and kw["initial_disturbance_std"] == 0.02
    assert kw["disturbance_std"] == 1e-3
    env.close()


def test_augmented_process_model_adds_the_disturbance_to_the_torque():
    # its own env: the process model is built in the constructor, which this test must call
    env = AugmentedUKFObservation(gym.make("ntsmc_gym/ArmTracking-v0", episode_seconds=0.1))
    n, B = env.n, env.points.num_sigmas()
    rng = np.random.default_rng(0)
    q = rng.uniform(-0.5, 0.5, (B, n))
    dq = rng.uniform(-1.0, 1.0, (B, n))
    d = rng.uniform(-5.0, 5.0, (B, n))
    tau = rng.uniform(-10.0, 10.0, n)
    X = np.concatenate([q, dq, d], axis=1)
    out = env._fx(X, tau)
    assert out.shape == (B, 3 * n)
    np.testing.assert_array_equal(out[:, 2 * n:], d)  # random walk: the mean is kept
    # the [q, dq] rows are the nominal model's step under tau + d_i, point by point
    step = env.model.batch_stepper(B, env.control_dt)
    q1, dq1 = np.empty((B, n)), np.empty((B, n))
    step(q, dq, tau + d, q1, dq1)
    np.testing.assert_allclose(out[:, :n], q1, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(out[:, n:2 * n], dq1, rtol=1e-12, atol=1e-15)
    # a non-contiguous batch (a column slice) gives the same numbers
    wide = np.concatenate([X, np.zeros((B, 1))], axis=1)[:, :3 * n]
    assert not wide.flags.c_contiguous
    np.testing.assert_array_equal(env._fx(wide, tau), out)
    # a new array per call: the filter keeps earlier outputs
    assert env._fx(X, tau) is not out
    env.close()


def test_augmented_estimate_is_split_into_q_dq_and_d(augmented):
    env = augmented
    n = env.n
    env.reset(seed=1)
    x = np.arange(3 * n, dtype=float)
    env.ukf.x = x
    q, dq, d = env._estimate()
    np.testing.assert_array_equal(q, x[:n])
    np.testing.assert_array_equal(dq, x[n:2 * n])
    np.testing.assert_array_equal(d, x[2 * n:])


def test_augmented_rejects_unknown_covariance_modes():
    base = gym.make("ntsmc_gym/ArmTracking-v0", episode_seconds=0.1)
    for bad in ("tuned", 3, None):
        with pytest.raises(ValueError, match=f"covariances must be 'adaptive' or 'fixed' for "
                                             f"the augmented filter .*got {bad!r}"):
            AugmentedUKFObservation(base, covariances=bad)
    env = AugmentedUKFObservation(base, covariances="fixed")
    assert env.ukf.noise_estimator is None
    env.close()
