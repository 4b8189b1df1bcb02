"""The built-in robots and the plant: published PUMA 560 dynamics, rotor inertia as a diagonal
joint inertia in plant and model, exact Coulomb friction, physical UR5 inertias, UR5 tracking.

Reference values of Corke's Robotics Toolbox are stored in ``tests/data/puma560_corke.json``
(made by ``scripts/make_puma560_reference.py``; the toolbox is not needed to run the tests).
"""

from __future__ import annotations

import itertools
import json
import xml.etree.ElementTree as ET
from pathlib import Path

import gymnasium as gym
import numpy as np
import pybullet as pb
import pytest

import ntsmc_gym
from ntsmc_gym.envs.plant import coulomb_impulse
from ntsmc_gym.robots import builtin_armature, load_robot
from ntsmc_gym.robots.models import PUMA560_ARMATURE, UR5_ARMATURE, puma560, ur5
from ntsmc_gym.spec import task_spec

CORKE = json.loads((Path(__file__).parent / "data" / "puma560_corke.json").read_text())


def _model(make_env, **kwargs):
    env = make_env(**kwargs)
    return env, task_spec(env).nominal_model()


# ---------------------------------------------------------------------- model = published PUMA
@pytest.mark.parametrize("armature,key", [(None, "inertia"), (False, "inertia_no_rotor")])
def test_puma_mass_matrix_and_gravity_equal_corke(make_env, armature, key):
    _, model = _model(make_env, armature=armature)
    configs = CORKE["configurations"]
    assert len(configs) == 20
    for c in configs:
        q, m_ref = np.array(c["q"]), np.array(c[key])
        err = np.abs(model.mass_matrix(q) - m_ref).max() / np.abs(m_ref).max()
        assert err < 2e-3, (c["name"], err)
        np.testing.assert_allclose(model.gravity(q), c["gravity"], rtol=0, atol=1e-3)


def test_puma_rotor_inertia_is_corke_jm_g2_on_the_diagonal(make_env):
    jm, g = np.array(CORKE["Jm"]), np.array(CORKE["G"])
    np.testing.assert_allclose(PUMA560_ARMATURE, jm * g**2, rtol=1e-12)
    _, with_rotor = _model(make_env)
    _, bare = _model(make_env, armature=False)
    for c in CORKE["configurations"][:5]:
        q = np.array(c["q"])
        np.testing.assert_allclose(with_rotor.mass_matrix(q) - bare.mass_matrix(q),
                                   np.diag(jm * g**2), rtol=0, atol=1e-12)
        # Corke's own difference is the same diagonal (no coupling from the rotors).
        np.testing.assert_allclose(np.array(c["inertia"]) - np.array(c["inertia_no_rotor"]),
                                   np.diag(jm * g**2), rtol=0, atol=1e-12)


@pytest.mark.parametrize("name", ["puma560", "ur5"])
def test_urdf_carries_the_links_only(name):
    """No rotor lumped into a link: each URDF tensor is the table's (rotated into the joint
    frame; PUMA link 3 made physical), and the spec carries J_a."""
    spec = load_robot(name)
    table = {"puma560": puma560, "ur5": ur5}[name]()
    root = ET.parse(spec.urdf_path).getroot()
    for i, link in enumerate(table.links, start=1):
        inertia = root.find(f"link[@name='link{i}']/inertial/inertia")
        diag = sorted(float(inertia.get(k)) for k in ("ixx", "iyy", "izz"))
        tabulated = sorted(link.inertia[:3])
        if not (name == "puma560" and i == 3):
            np.testing.assert_allclose(diag, tabulated, rtol=1e-12, atol=1e-15)
        assert max(diag) < 0.6  # a lumped PUMA rotor would add up to 2.3 kg·m²
    np.testing.assert_array_equal(spec.armature, builtin_armature(name))
    assert not load_robot(name, armature=False).armature.any()


def test_ur5_inertias_are_physical():
    table = ur5()
    for link in table.links:
        ixx, iyy, izz = link.inertia[:3]
        assert min(ixx, iyy, izz) > 0
        assert ixx <= iyy + izz and iyy <= ixx + izz and izz <= ixx + iyy
        # Radius of gyration about the COM below 0.13 m: no inflated cylinders.
        assert np.sqrt(max(ixx, iyy, izz) / link.mass) < 0.13
    assert UR5_ARMATURE == (0.1,) * 6
    assert all(lk.armature == 0.1 for lk in table.links)


# ---------------------------------------------------------------------- plant = model
@pytest.mark.parametrize("robot", ["puma560", "ur5"])
def test_one_control_step_of_the_plant_equals_the_nominal_model(make_env, robot):
    env, model = _model(make_env, robot=robot, scenario="nominal")
    spec = task_spec(env)
    assert spec.model_factory.armature is not None and model.model.armature.any()
    _, info = env.reset(seed=0)
    rng = np.random.default_rng(1)
    for _ in range(100):
        q0, dq0 = info["q"], info["dq"]
        hold = model.gravity(q0) / spec.torque_limits
        _, _, term, _, info = env.step(np.clip(hold + rng.uniform(-0.3, 0.3, 6), -1, 1))
        assert not term
        q1, dq1 = model.step(q0, dq0, info["tau"], spec.control_dt)
        np.testing.assert_allclose(info["q"], q1, rtol=0, atol=1e-7)
        np.testing.assert_allclose(info["dq"], dq1, rtol=0, atol=1e-7)


@pytest.mark.parametrize("robot", ["puma560", "ur5"])
def test_true_plant_copy_equals_the_pybullet_body(make_env, robot):
    """The Pinocchio copy of the true plant (payload, mass scale) is the body PyBullet steps."""
    env = make_env(robot=robot, scenario="mismatch", link_mass_scale=(1.15, 1.15))
    env.reset(seed=0)
    plant = env.unwrapped.plant
    assert plant.exact
    import pinocchio as pin

    data = plant.model.createData()
    rng = np.random.default_rng(2)
    for _ in range(5):
        q = env.unwrapped.robot.home + rng.uniform(-0.5, 0.5, 6)
        dq = rng.uniform(-1, 1, 6)
        m_pb = np.array(pb.calculateMassMatrix(plant.body, q.tolist(),
                                               physicsClientId=plant.client))
        h_pb = np.array(pb.calculateInverseDynamics(plant.body, q.tolist(), dq.tolist(),
                                                    [0.0] * 6, physicsClientId=plant.client))
        m_pin = pin.crba(plant.model, data, q)
        m_pin = np.triu(m_pin) + np.triu(m_pin, 1).T
        np.testing.assert_allclose(m_pin, m_pb + np.diag(plant.armature), rtol=0, atol=1e-9)
        np.testing.assert_allclose(pin.nonLinearEffects(plant.model, data, q, dq), h_pb,
                                   rtol=0, atol=1e-9)


@pytest.mark.parametrize("robot", ["puma560", "ur5"])
def test_plant_step_is_the_rotor_equation_with_mismatch(make_env, robot):
    """Independent check with PyBullet's own M, h and Jacobian of the body (payload, mass
    scale, viscous friction, end-effector force): q̈ = (M + J_a)⁻¹(τ − c_v q̇ + Jᵀf − h)."""
    env = make_env(robot=robot, scenario="mismatch", coulomb_friction=0.0,
                   ee_force=(3.0, -2.0, -10.0), ee_force_time=0.0, physics_freq=1000,
                   control_freq=1000)
    _, info = env.reset(seed=3)
    u = env.unwrapped
    plant, c = u.plant, u.plant.client
    arm = np.diag(u.robot.armature)
    viscous = u.config.mismatch.viscous_friction * u.robot.torque_limits
    rng = np.random.default_rng(4)
    for _ in range(30):
        q, dq = info["q"], info["dq"]
        action = rng.uniform(-0.2, 0.2, 6)
        m = np.array(pb.calculateMassMatrix(plant.body, q.tolist(), physicsClientId=c))
        h = np.array(pb.calculateInverseDynamics(plant.body, q.tolist(), dq.tolist(), [0.0] * 6,
                                                 physicsClientId=c))
        jac, _ = pb.calculateJacobian(plant.body, plant.tool_id, [0.0, 0.0, 0.0], q.tolist(),
                                      [0.0] * 6, [0.0] * 6, physicsClientId=c)
        tau = action * u.robot.torque_limits - viscous * dq + np.array(jac).T @ [3.0, -2.0, -10.0]
        acc = np.linalg.solve(m + arm, tau - h)
        _, _, _, _, info = env.step(action)
        np.testing.assert_allclose(info["dq"], dq + u.physics_dt * acc, rtol=0, atol=1e-9)
        np.testing.assert_allclose(info["q"], q + u.physics_dt * info["dq"], rtol=0,
                                   atol=1e-12)


# ---------------------------------------------------------------------- Coulomb friction
def _brute_force_impulse(w, v_free, bound):
    """Try every stuck / at-lower / at-upper pattern; the one satisfying KKT is the answer."""
    n = len(v_free)
    for pattern in itertools.product((0, -1, 1), repeat=n):
        pattern = np.array(pattern)
        stuck = pattern == 0
        p = np.where(pattern == -1, -bound, np.where(pattern == 1, bound, 0.0))
        if stuck.any():
            s = np.flatnonzero(stuck)
            rhs = -(v_free[s] + w[np.ix_(s, ~stuck)] @ p[~stuck])
            p[s] = np.linalg.solve(w[np.ix_(s, s)], rhs)
        g = v_free + w @ p
        ok = (np.all(np.abs(p[stuck]) <= bound[stuck] + 1e-12)
              and np.all(g[pattern == -1] >= -1e-12) and np.all(g[pattern == 1] <= 1e-12))
        if ok:
            return p
    raise AssertionError("no KKT point")  # pragma: no cover


def test_coulomb_impulse_is_the_unique_kkt_point():
    rng = np.random.default_rng(0)
    for trial in range(60):
        n = 4
        a = rng.normal(size=(n, n))
        w = a @ a.T + 0.1 * np.eye(n)
        v_free = rng.normal(size=n) * rng.choice([0.01, 1.0])
        bound = rng.uniform(0.0, 1.0, n) * (rng.random(n) > 0.2)
        warm = rng.uniform(-1, 1, n) if trial % 2 else None
        p = coulomb_impulse(w, v_free, bound, warm)
        np.testing.assert_allclose(p, _brute_force_impulse(w, v_free, bound), atol=1e-10)


def test_coulomb_friction_sticks_below_and_slides_above_its_level(make_env):
    """A joint at rest under a torque below its Coulomb level stays at rest; above it, it
    accelerates by (τ − F) / (M + J_a) — the rotor's inertia, not the wrist link's."""
    level = 0.05  # × τ_max
    env = make_env(scenario="nominal", coulomb_friction=level, physics_freq=1000,
                   control_freq=1000, trajectory=lambda t: (_HOME, np.zeros(6), np.zeros(6)))
    _, info = env.reset(seed=0)
    spec = task_spec(env)
    model = spec.nominal_model()
    assert np.array_equal(info["dq"], np.zeros(6))
    for _ in range(50):  # gravity held, wrist joint 6 pushed at 0.8 of its friction level
        push = np.zeros(6)
        push[5] = 0.8 * level
        _, _, _, _, info = env.step(model.gravity(info["q"]) / spec.torque_limits + push)
    np.testing.assert_allclose(info["dq"], 0.0, atol=1e-9)
    np.testing.assert_allclose(info["q"], _HOME, atol=1e-9)
    push[5] = 2.0 * level  # twice the level: joint 6 slides at (2F - F) / (M + J_a)_66,
    q0 = info["q"]  # the others stay stuck (their share of the coupling is below F)
    _, _, _, _, info = env.step(model.gravity(q0) / spec.torque_limits + push)
    inertia = model.mass_matrix(q0)[5, 5]
    assert inertia > 0.19  # rotor 0.194 kg·m², link 4e-5 kg·m²
    expected = np.zeros(6)
    expected[5] = spec.physics_dt * level * spec.torque_limits[5] / inertia
    np.testing.assert_allclose(info["dq"], expected, rtol=1e-9, atol=1e-15)


_HOME = load_robot("puma560").home


def test_friction_shortcuts_equal_the_general_solution(make_env, monkeypatch):
    """The per-step shortcuts (last step's stick/slip pattern kept) give what the active-set
    solver gives from scratch, through sliding, sticking and mixed phases."""
    from ntsmc_gym.envs.plant import ArmPlant

    def run(general: bool):
        env = make_env(scenario="nominal", coulomb_friction=0.01, physics_freq=1000,
                       control_freq=1000,
                       trajectory=lambda t: (_HOME, np.zeros(6), np.zeros(6)))
        spec = task_spec(env)
        model = spec.nominal_model()
        _, info = env.reset(seed=5)  # at rest at home: every joint stuck at first
        plant, seen, rows = env.unwrapped.plant, set(), []
        push = 0.03 * np.array([1.0, 0.5, 1.0, 1.5, 1.0, 2.0])
        for k in range(1500):
            seen.add(plant._pattern)
            if general:
                plant._pattern = "none"  # no shortcut: straight to the active-set solver
            action = model.gravity(info["q"]) / spec.torque_limits + push * np.sin(k / 150)
            _, _, term, _, info = env.step(np.clip(action, -1, 1))
            rows.append(np.concatenate([info["q"], info["dq"]]))
            if term:
                break
        return np.array(rows), seen

    fast, seen = run(False)
    assert seen == {"slide", "stuck", "mixed"}
    monkeypatch.setattr(ArmPlant, "_pivot", lambda self, tau: None)
    general, _ = run(True)
    assert fast.shape == general.shape
    np.testing.assert_allclose(fast, general, rtol=0, atol=1e-9)


def test_reset_is_deterministic_with_every_plant_term(make_env):
    env = make_env(robot="ur5", scenario="full", physics_freq=1000, control_freq=1000)
    runs = []
    for _ in range(2):
        _, info = env.reset(seed=7)
        rows = []
        for k in range(400):
            _, _, term, trunc, info = env.step(np.full(6, 0.05 * np.sin(k / 30)))
            rows.append(np.concatenate([info["q"], info["dq"]]))
            if term or trunc:
                break
        runs.append(np.array(rows))
    assert np.array_equal(runs[0], runs[1])


# ---------------------------------------------------------------------- UR5 tracking
@pytest.mark.slow
def test_ur5_full_scenario_tracked_through_the_adaptive_ukf():
    from ntsmc_gym.policies import make_policy
    from ntsmc_gym.rollout import make_env, rollout

    env = make_env("ur5", "full", "adaptive")
    try:
        spec = task_spec(env)
        lo, hi = spec.joint_limits[:, 0], spec.joint_limits[:, 1]
        for name in ("pd", "nn-ntsmc"):
            for seed in range(3):
                trace = rollout(env, make_policy(name, env), seed=seed, policy=name)
                assert not trace.terminated, (name, seed, trace.termination)
                assert trace.n_steps == spec.max_steps
                assert np.all((trace.q >= lo) & (trace.q <= hi))
                if name == "nn-ntsmc":
                    rmse = float(np.sqrt(np.mean((trace.q - trace.q_ref) ** 2)))
                    assert rmse <= 10e-3, (seed, rmse)
    finally:
        env.close()


def test_custom_urdf_has_no_rotor_inertia(tmp_path):
    path = tmp_path / "arm.urdf"
    path.write_text(Path(load_robot("ur5").urdf_path).read_text())
    assert not load_robot(str(path)).armature.any()
    with pytest.raises(ValueError, match="armature"):
        gym.make(ntsmc_gym.ENV_ID, robot=str(path), armature=True)
