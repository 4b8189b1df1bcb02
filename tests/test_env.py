"""The arm environment: API conformance, determinism, plant/model agreement, errors, leaks."""

from __future__ import annotations

import gc

import gymnasium as gym
import numpy as np
import pybullet as pb
import pytest
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import ntsmc_gym
from ntsmc_gym.envs import SCENARIOS, ArmTrackingConfig
from ntsmc_gym.robots import load_robot, write_builtin_assets
from ntsmc_gym.spec import task_spec


@pytest.mark.parametrize("robot", ["puma560", "ur5"])
@pytest.mark.parametrize("scenario", list(SCENARIOS))
def test_check_env_every_scenario(make_env, robot, scenario):
    env = make_env(robot=robot, scenario=scenario, episode_seconds=0.2)
    check_env(env.unwrapped, skip_render_check=True)
    sb3_check_env(env.unwrapped, warn=False)


def _rollout(env, seed, steps=300):
    obs, info = env.reset(seed=seed)
    model = env.unwrapped.nominal_model()
    tau_max = env.unwrapped.robot.torque_limits
    out = [obs]
    q = obs[:6].astype(float)
    for _ in range(steps):
        action = np.clip(model.gravity(q) / tau_max, -1, 1)
        obs, _, term, trunc, info = env.step(action)
        out.append(obs)
        out.append(info["q"])
        out.append(info["tau_dist"])
        q = obs[:6].astype(float)
        if term or trunc:
            break
    return np.concatenate([np.ravel(o) for o in out]), info


def test_same_seed_same_episode_bit_for_bit(make_env):
    env = make_env(scenario="full")
    a, info_a = _rollout(env, seed=3)
    b, info_b = _rollout(env, seed=3)
    other = make_env(scenario="full")
    c, _ = _rollout(other, seed=3)
    assert np.array_equal(a, b) and np.array_equal(a, c)
    assert info_a["link_mass_scale"] == info_b["link_mass_scale"]
    d, _ = _rollout(env, seed=4)
    assert not np.array_equal(a[: d.size], d[: a.size])


def test_layout_and_info_contract(make_env):
    env = make_env(scenario="noise", measure_velocity=True)
    obs, info = env.reset(seed=0)
    layout = env.get_wrapper_attr("obs_layout")
    assert list(layout) == ["q", "dq", "q_ref", "dq_ref", "ddq_ref"]
    assert obs.dtype == np.float32 and obs.shape == (30,)
    for key in ("t", "q", "dq", "tau", "tau_dist", "noise_std"):
        assert key in info
    std = info["noise_std"]  # drawn in [1e-3, 3e-3], drifting by ±20%
    assert np.all((std >= 0.8e-3 - 1e-12) & (std <= 3e-3 * 1.2 + 1e-12))
    robot = env.unwrapped.robot
    assert robot.n_joints == 6 and robot.joint_limits.shape == (6, 2)
    assert robot.torque_limits.shape == (6,) and robot.urdf_path.endswith(".urdf")
    # Reference is exact: the observation's q_ref equals the truth's.
    np.testing.assert_allclose(obs[layout["q_ref"]], info["q_ref"], atol=1e-6)
    # Position noise has the stated std at every step: normalized by that step's std (the
    # drift) and measured robustly (the 10-sigma outliers; each component is checked apart in
    # test_env_physics.py), it is the unit Gaussian.
    z = []
    for _ in range(400):
        obs, _, term, trunc, info = env.step(np.zeros(6))
        z.append((obs[layout["q"]] - info["q"]) / info["noise_std"])
        if term or trunc:
            env.reset()
    z = np.ravel(z)
    mad_std = 1.4826 * np.median(np.abs(z - np.median(z)))
    assert mad_std == pytest.approx(1.0, rel=0.08)
    assert abs(np.median(z)) < 0.1


@pytest.mark.parametrize("robot,armature", [("puma560", True), ("puma560", False), ("ur5", None)])
def test_nominal_model_matches_plant(make_env, robot, armature):
    env = make_env(robot=robot, armature=armature)
    _, info = env.reset(seed=1)
    spec = task_spec(env)
    model = spec.nominal_model()
    # PyBullet's own view of the published URDF, in a client of the test's (the plant's
    # dynamics are compared through the environment's steps below). The URDF carries the
    # links only; the rotor inertia is the spec's diagonal term (model.armature).
    arm = np.diag(env.unwrapped.robot.armature)
    assert (np.any(arm > 0)) == (armature is not False)
    client = pb.connect(pb.DIRECT)
    try:
        pb.setGravity(0.0, 0.0, -9.81, physicsClientId=client)
        body = pb.loadURDF(spec.urdf_path, useFixedBase=True, flags=pb.URDF_USE_INERTIA_FROM_FILE,
                           physicsClientId=client)
        rng = np.random.default_rng(0)
        for _ in range(5):
            q = spec.home + rng.uniform(-0.5, 0.5, 6)
            dq = rng.uniform(-1, 1, 6)
            m_pb = np.array(pb.calculateMassMatrix(body, q.tolist(), physicsClientId=client))
            h_pb = np.array(pb.calculateInverseDynamics(
                body, q.tolist(), dq.tolist(), [0.0] * 6, physicsClientId=client))
            np.testing.assert_allclose(model.mass_matrix(q), m_pb + arm, rtol=0, atol=1e-9)
            np.testing.assert_allclose(model.bias(q, dq), h_pb, rtol=0, atol=1e-9)
    finally:
        pb.disconnect(physicsClientId=client)
    # One control step of the plant equals one nominal step (2 physics substeps).
    q0, dq0 = info["q"], info["dq"]
    # Small torques without rotor inertia: the PUMA wrist is then so light (4e-5 kg·m²) that
    # larger ones hit PyBullet's joint-velocity clamp (100 rad/s) within one step.
    action = rng.uniform(-0.02, 0.02, 6) if armature is False else rng.uniform(-0.3, 0.3, 6)
    _, _, _, _, info = env.step(action)
    np.testing.assert_array_equal(info["tau"], action * spec.torque_limits)
    q1, dq1 = model.step(q0, dq0, info["tau"], spec.control_dt)
    np.testing.assert_allclose(info["q"], q1, rtol=0, atol=1e-10)
    np.testing.assert_allclose(info["dq"], dq1, rtol=0, atol=1e-8)


def test_batched_model_equals_single():
    spec = load_robot("puma560")
    from ntsmc_gym.dynamics import NominalModel

    model = NominalModel(spec.urdf_path)
    rng = np.random.default_rng(1)
    q, dq, tau = (rng.uniform(-1, 1, (25, 6)) for _ in range(3))
    single = np.array([model.forward_dynamics(q[i], dq[i], tau[i]) for i in range(25)])
    np.testing.assert_allclose(model.forward_dynamics(q, dq, tau), single, rtol=1e-12, atol=1e-9)
    qn, dqn = model.step(q, dq, tau, 0.002)
    q0n, dq0n = model.step(q[0], dq[0], tau[0], 0.002)
    np.testing.assert_allclose(qn[0], q0n, atol=1e-12)
    assert model.mass_matrix(q).shape == (25, 6, 6)
    np.testing.assert_allclose(
        model.inverse_dynamics(q, dq, model.forward_dynamics(q, dq, tau)), tau, atol=1e-9)
    with pytest.raises(ValueError, match="shape"):
        model.gravity(np.zeros(5))


@pytest.mark.parametrize("batch", [1, 3, 25])
@pytest.mark.parametrize("dt", [0.002, 0.001, 0.0033])
def test_batch_stepper_equals_step_bit_for_bit(batch, dt):
    """The observers' validated-once step is ``NominalModel.step``, to the last bit, on
    column slices of one state matrix (as the sigma points are passed)."""
    from ntsmc_gym.dynamics import NominalModel

    model = NominalModel(load_robot("puma560").urdf_path, integration_dt=1e-3)
    rng = np.random.default_rng(batch)
    X = rng.uniform(-1, 1, (batch, 12))
    tau = rng.uniform(-20, 20, (batch, 6))
    q1, dq1 = model.step(X[:, :6], X[:, 6:], tau, dt)
    out = np.full((batch, 12), np.nan)
    model.batch_stepper(batch, dt)(X[:, :6], X[:, 6:], tau, out[:, :6], out[:, 6:])
    assert np.array_equal(out[:, :6], q1) and np.array_equal(out[:, 6:], dq1)
    for bad in ({"batch": 0, "dt": dt}, {"batch": 2.5, "dt": dt}, {"batch": 3, "dt": 0.0},
                {"batch": 3, "dt": float("nan")}):
        with pytest.raises(ValueError, match="batch|dt"):
            model.batch_stepper(**bad)


def test_inverse_dynamics_fast_path_equals_the_general_path():
    """A (B, n) float64 batch skips the argument conversion (the controllers' call); the
    torques are the checked path's to the last bit, and bad shapes still raise."""
    import pinocchio as pin

    from ntsmc_gym.dynamics import NominalModel

    model = NominalModel(load_robot("puma560").urdf_path)
    rng = np.random.default_rng(7)
    for batch in (1, 3):
        q, dq, ddq = (rng.uniform(-1, 1, (batch, 6)) for _ in range(3))
        fast = model.inverse_dynamics(q, dq, ddq)
        general = model.inverse_dynamics(q.tolist(), dq.tolist(), ddq.tolist())
        rows = np.array([pin.rnea(model.model, model.data, *x) for x in zip(q, dq, ddq,
                                                                           strict=True)])
        assert fast.shape == (batch, 6) and np.array_equal(fast, general)
        assert np.array_equal(fast, rows)
    obs = rng.uniform(-1, 1, (1, 18))  # column slices of one observation, as predict passes
    assert np.array_equal(model.inverse_dynamics(obs[:, :6], obs[:, 6:12], obs[:, 12:]),
                          model.inverse_dynamics(obs[0, :6], obs[0, 6:12], obs[0, 12:])[None])
    with pytest.raises(ValueError, match="shape"):
        model.inverse_dynamics(np.zeros((1, 5)), np.zeros((1, 5)), np.zeros((1, 5)))
    with pytest.raises(ValueError, match="batch sizes"):
        model.inverse_dynamics(np.zeros((2, 6)), np.zeros((1, 6)), np.zeros((1, 6)))


def test_plant_solve_is_numpys_solve():
    from ntsmc_gym.envs.plant import _solve

    rng = np.random.default_rng(0)
    for k in range(1, 7):
        a = rng.standard_normal((k, k))
        a = a @ a.T + 0.1 * np.eye(k)
        b = rng.standard_normal(k)
        assert np.array_equal(_solve(a, b), np.linalg.solve(a, b))
    with pytest.raises(np.linalg.LinAlgError):
        _solve(np.zeros((2, 2)), np.ones(2))


def test_gravity_compensation_holds_the_arm(make_env):
    home, still = _PUMA_HOME, np.zeros(6)
    # A reference at rest (_rest_at_home): the episode starts at rest at home.
    env = make_env(scenario="nominal", episode_seconds=3.0, trajectory=_rest_at_home)
    _, info = env.reset(seed=0)
    spec = task_spec(env)
    model = spec.nominal_model()
    q0 = info["q"].copy()
    np.testing.assert_array_equal(q0, home)
    np.testing.assert_array_equal(info["dq"], still)
    q = q0
    for _ in range(round(2 / spec.control_dt)):  # 2 s; the controller sees the truth (a test)
        _, _, term, _, info = env.step(model.gravity(q) / spec.torque_limits)
        q = info["q"]
        assert not term
    assert np.max(np.abs(info["q"] - q0)) < 1e-6


def test_gravity_torques_match_the_literature():
    # Corke's Robotics Toolbox, p560.gravload(qn) = [0, 31.63988, 6.03514, 0, 0.02825, 0] N·m
    # (20 configurations, mass matrix too: tests/test_robots.py).
    from ntsmc_gym.dynamics import NominalModel

    spec = load_robot("puma560")
    g = NominalModel(spec.urdf_path, armature=spec.armature).gravity(spec.home)
    np.testing.assert_allclose(g, [0, 31.63988, 6.03514, 0, 0.02825, 0], atol=1e-3)


@pytest.mark.parametrize(
    "kwargs,match",
    [
        (dict(robot="kuka9000"), "kuka9000"),
        (dict(physics_freq=1000, control_freq=300), "300"),
        (dict(noise_std=(-0.1, 0.1)), "-0.1"),
        (dict(physics_freq=0), "physics_freq"),
        (dict(trajectory="zigzag"), "zigzag"),
        (dict(scenario="windy"), "windy"),
        (dict(not_a_knob=1), "not_a_knob"),
        (dict(robot="/nonexistent/arm.urdf"), "nonexistent"),
    ],
)
def test_bad_configuration_raises(kwargs, match):
    with pytest.raises(ValueError, match=match):
        gym.make(ntsmc_gym.ENV_ID, **kwargs)


def test_bad_actions_raise(make_env):
    env = make_env()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(6,\)"):
        env.step(np.zeros(5))
    with pytest.raises(ValueError, match="nan"):
        env.step(np.array([0, 0, np.nan, 0, 0, 0]))


def test_control_freq_equal_physics_freq(make_env):
    env = make_env(physics_freq=500, control_freq=500)
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.zeros(6))
    assert info["t"] == pytest.approx(1 / 500)


def test_joint_limit_terminates_and_time_limit_truncates(make_env):
    env = make_env(episode_seconds=0.05)
    env.reset(seed=0)
    steps, trunc = 0, False
    while not trunc:
        _, _, term, trunc, _ = env.step(np.zeros(6))
        steps += 1
        assert not term
    assert steps == 25
    env = make_env(episode_seconds=5.0)
    env.reset(seed=0)
    for _ in range(2500):
        _, _, term, trunc, info = env.step(-np.ones(6))
        if term:
            break
    assert term and info["termination"] == "joint_limit"


@pytest.mark.parametrize("kind", ["sine", "multisine", "minjerk"])
def test_references_stay_inside_limits_and_are_consistent(make_env, kind):
    from ntsmc_gym.envs.trajectories import make_reference, sample_reference

    spec = load_robot("puma560")
    config = ArmTrackingConfig.from_scenario(trajectory=kind)
    t = np.arange(0, 6.0, 1e-3)
    for seed in range(3):
        ref = make_reference(config.reference, spec.home, spec.joint_limits,
                             np.random.default_rng(seed))
        q, dq, ddq = sample_reference(ref, t)
        margin = config.reference.traj_margin
        assert np.all(q >= spec.joint_limits[:, 0] + margin - 1e-12)
        assert np.all(q <= spec.joint_limits[:, 1] - margin + 1e-12)
        assert np.ptp(q, axis=0).max() > 0.2  # it moves
        np.testing.assert_allclose(np.gradient(q, t, axis=0)[1:-1], dq[1:-1], atol=2e-3)
        np.testing.assert_allclose(np.gradient(dq, t, axis=0)[5:-5], ddq[5:-5], atol=2e-2)
    # The environment publishes a consistent reference of that kind.
    env = make_env(trajectory=kind)
    obs, _ = env.reset(seed=2)
    layout, dt = task_spec(env).obs_layout, task_spec(env).control_dt
    rows = [obs]
    for _ in range(50):
        rows.append(env.step(np.zeros(6))[0])
    rows = np.array(rows, dtype=float)
    q_ref, dq_ref = rows[:, layout["q_ref"]], rows[:, layout["dq_ref"]]
    np.testing.assert_allclose(np.gradient(q_ref, dt, axis=0)[1:-1], dq_ref[1:-1], atol=2e-3)


def test_callable_reference_and_initial_error(make_env):
    home = load_robot("puma560").home

    def ref(t):
        return home + 0.1 * np.sin(t), 0.1 * np.cos(t) * np.ones(6), -0.1 * np.sin(t) * np.ones(6)

    env = make_env(trajectory=ref, initial_error=0.05)
    obs, info = env.reset(seed=0)
    np.testing.assert_allclose(np.abs(info["q"] - home), 0.05, atol=1e-9)
    np.testing.assert_allclose(obs[6:12], home, atol=1e-6)


def test_custom_urdf_path(make_env, tmp_path):
    paths = write_builtin_assets(tmp_path)
    env = make_env(robot=str(paths[-1]))  # ur5 copy
    assert env.unwrapped.robot.n_joints == 6
    env.reset(seed=0)
    env.step(np.zeros(6))


def test_render_rgb_array_headless(make_env):
    env = make_env(render_mode="rgb_array")
    env.reset(seed=0)
    img = env.render()
    assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3
    assert img.std() > 1.0  # not a blank frame


def test_builtin_assets_are_up_to_date(tmp_path):
    for path in write_builtin_assets(tmp_path):
        committed = load_robot.__globals__["ASSET_DIR"] / path.name
        assert committed.read_text() == path.read_text(), f"regenerate {path.name}"


_MAX_PB_CLIENTS = 1024  # PyBullet's MAX_PHYSICS_CLIENTS


def _connected_clients() -> set[int]:
    return {c for c in range(_MAX_PB_CLIENTS) if pb.isConnected(physicsClientId=c)}


@pytest.mark.slow
def test_make_close_cycles_leave_no_connections():
    gc.collect()
    before = _connected_clients()
    for i in range(200):
        env = gym.make(ntsmc_gym.ENV_ID)
        env.reset(seed=0)
        if i % 50 == 0:
            assert len(_connected_clients() - before) == 1  # an open env holds one connection
        env.close()
    gc.collect()
    assert _connected_clients() == before


def test_closed_env_raises_clear_errors(make_env):
    env = make_env(render_mode="rgb_array")
    env.reset(seed=0)
    env.step(np.zeros(6))
    env.close()
    env.close()  # twice is fine
    for call in (lambda: env.reset(seed=0), lambda: env.step(np.zeros(6)), env.render):
        with pytest.raises(RuntimeError, match="environment is closed; make a new one"):
            call()
    never_reset = make_env()
    never_reset.close()
    with pytest.raises(RuntimeError, match="closed"):
        never_reset.reset()
    with pytest.raises(RuntimeError, match="closed"):  # the env itself, past Gymnasium's checks
        never_reset.unwrapped.step(np.zeros(6))


def test_continuous_joint_urdf_is_refused(tmp_path):
    ur5 = next(p for p in write_builtin_assets(tmp_path) if p.name == "ur5.urdf")
    text = ur5.read_text()
    joint = load_robot(str(ur5)).joint_names[3]
    start = text.index(f'<joint name="{joint}"')
    head, tail = text[:start], text[start:]
    bad = tmp_path / "continuous.urdf"
    bad.write_text(head + tail.replace('type="revolute"', 'type="continuous"', 1))
    with pytest.raises(ValueError, match=f"{joint}.*continuous"):
        gym.make(ntsmc_gym.ENV_ID, robot=str(bad))
    with pytest.raises(ValueError, match=joint):
        load_robot(str(bad))


def test_initial_error_per_joint_must_match_the_robot(make_env):
    env = make_env(initial_error=(0.01, 0.02, 0.03, 0.04, 0.05, 0.06), trajectory=_rest_at_home)
    _, info = env.reset(seed=0)
    np.testing.assert_allclose(np.abs(info["q"] - _PUMA_HOME),
                               [0.01, 0.02, 0.03, 0.04, 0.05, 0.06], atol=1e-12)
    with pytest.raises(ValueError, match=r"initial_error.*\(0\.1, 0\.2\)"):
        gym.make(ntsmc_gym.ENV_ID, initial_error=(0.1, 0.2))


_PUMA_HOME = load_robot("puma560").home


def _rest_at_home(t):
    return _PUMA_HOME, np.zeros(6), np.zeros(6)


@pytest.mark.parametrize("robot,armature", [("puma560", True), ("puma560", False), ("ur5", None)])
def test_plant_loads_without_inertia_warnings(capfd, robot, armature):
    # PyBullet prints (at C level) and zeroes a tensor that violates the triangle inequality.
    env = gym.make(ntsmc_gym.ENV_ID, robot=robot, armature=armature)
    try:
        env.reset(seed=0)
    finally:
        env.close()
    out, err = capfd.readouterr()
    assert "inertia" not in (out + err).lower()
