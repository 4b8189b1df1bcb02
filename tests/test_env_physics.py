"""The environment against physics and its own specification, one component at a time.

Every test here checks a number against an independent reference: the statistics of each noise
component with the arm held still (gravity compensation at home, so the truth does not move),
the disturbance's magnitude and timing, the plant mismatch's effect on the acceleration
(computed here from the nominal model plus the configured change), the reward formula, the
action clipping, the ``non_finite`` termination and the continuity of the signals across the
environment's internal 1024-step block refill.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pinocchio as pin
import pytest
from scipy import stats

import ntsmc_gym
from ntsmc_gym.dynamics import NominalModel
from ntsmc_gym.envs.arm_tracking import ArmTrackingEnv
from ntsmc_gym.robots import load_robot
from ntsmc_gym.spec import task_spec

PUMA = load_robot("puma560")
HOME, TAU_MAX, N = PUMA.home, PUMA.torque_limits.astype(float), PUMA.n_joints
DT = 1.0 / 500


def _close(actual, desired, **kw):
    """``assert_allclose`` with ``desired`` broadcast to ``actual``'s shape."""
    actual = np.asarray(actual)
    np.testing.assert_allclose(actual, np.broadcast_to(desired, actual.shape), **kw)


def _rest_at_home(t):
    return HOME, np.zeros(N), np.zeros(N)


def _moving_through_home(v0):
    def ref(t):
        return HOME, v0, np.zeros(N)
    return ref


def _hold_still(steps: int, seed: int = 0, **knobs):
    """Hold the arm at home (gravity compensation, and feedback on the true state against
    disturbances) for ``steps`` control steps; returns the
    observations (steps + 1, d), the stacked infos and the env (closed)."""
    env = gym.make(ntsmc_gym.ENV_ID, scenario="nominal", trajectory=_rest_at_home,
                   episode_seconds=(steps + 1) * DT, **knobs)
    try:
        obs, info = env.reset(seed=seed)
        model = task_spec(env).nominal_model()
        obs_l, infos = [obs], [info]
        for _ in range(steps):  # = gravity(HOME) while still; stiff feedback on the truth
            ddq = 400.0 * (HOME - info["q"]) - 40.0 * info["dq"]
            action = model.inverse_dynamics(info["q"], info["dq"], ddq) / TAU_MAX
            obs, _, term, trunc, info = env.step(action)
            assert not (term or trunc)
            obs_l.append(obs)
            infos.append(info)
        stacked = {k: np.array([i[k] for i in infos]) for k in ("t", "q", "dq", "noise_std",
                                                                 "velocity_noise_std",
                                                                 "tau_dist")}
        return np.array(obs_l, dtype=float), stacked
    finally:
        env.close()


def _position_error(obs, info):
    e = obs[:, :N] - info["q"]
    assert np.max(np.abs(info["q"] - HOME)) < 1e-5  # the arm is still: the error is noise
    return e


# ------------------------------------------------------------------ measurement noise
def test_gaussian_position_noise_std_per_joint():
    obs, info = _hold_still(3000, noise_std=(1e-3, 3e-3))
    std = info["noise_std"]
    assert np.all(std == std[0])  # no drift: one level per joint for the whole episode
    assert np.all((std[0] >= 1e-3) & (std[0] <= 3e-3)) and np.ptp(std[0]) > 0
    e = _position_error(obs, info)
    ratio = e.std(axis=0) / std[0]  # 3000 samples per joint: std error 1.3 %
    _close(ratio, 1.0, atol=0.06)
    assert np.abs(e.mean(axis=0) / std[0]).max() < 0.08  # unbiased
    z = (e / std).ravel()
    assert stats.kurtosis(z) == pytest.approx(0.0, abs=0.35)  # Gaussian tails


def test_student_t_noise_has_the_stated_std_and_heavy_tails():
    obs, info = _hold_still(3000, noise_std=2e-3, noise_distribution="student_t",
                            noise_dof=5.0)
    z = (_position_error(obs, info) / info["noise_std"]).ravel()
    # scaled to the stated std (unscaled t_5 would have std sqrt(5/3) = 1.29)
    assert z.std() == pytest.approx(1.0, rel=0.06)
    # and shaped as a t_5 scaled by sqrt(3/5): the quartiles and the 3-sigma tail mass
    scale = math.sqrt(3.0 / 5.0)
    iqr = np.subtract(*np.percentile(z, [75, 25]))
    assert iqr == pytest.approx(2 * stats.t.ppf(0.75, 5) * scale, rel=0.06)
    tail = np.mean(np.abs(z) > 3.0)
    assert tail == pytest.approx(2 * stats.t.sf(3.0 / scale, 5), rel=0.3)
    assert tail > 3 * 2 * stats.norm.sf(3.0)  # far heavier than a Gaussian's 0.27 %


def test_outliers_rate_and_magnitude():
    p, scale = 0.01, 50.0
    obs, info = _hold_still(4000, noise_std=2e-3, outlier_prob=p, outlier_scale=scale)
    z = (_position_error(obs, info) / info["noise_std"]).ravel()  # 24006 samples
    thr = 8.0  # a Gaussian sample never gets here; an outlier N(0, 1 + 50²) almost always
    big = np.abs(z) > thr
    s_out = math.sqrt(1.0 + scale**2)
    expected_rate = p * 2 * stats.norm.sf(thr / s_out)
    assert big.mean() == pytest.approx(expected_rate, rel=0.2)  # ~210 hits: 7 % std error
    # magnitude: the median |z| of the hits is the conditional median of |N(0, s_out²)|
    med = s_out * stats.norm.isf(0.5 * stats.norm.sf(thr / s_out))
    assert np.median(np.abs(z[big])) == pytest.approx(med, rel=0.15)
    # the rest is the unit Gaussian
    assert z[~big].std() == pytest.approx(1.0, rel=0.05)


def test_noise_drift_is_the_stated_sinusoid_and_drives_the_samples():
    amp, period = 0.5, 1.0
    obs, info = _hold_still(3000, noise_std=2e-3, noise_drift=amp, noise_drift_period=period)
    t, std = info["t"], info["noise_std"]
    basis = np.stack([np.ones_like(t), np.sin(2 * np.pi * t / period),
                      np.cos(2 * np.pi * t / period)], axis=1)
    coef, *_ = np.linalg.lstsq(basis, std, rcond=None)
    _close(basis @ coef, std, atol=1e-12)  # exactly that sinusoid
    _close(coef[0], 2e-3, rtol=1e-9)
    _close(np.hypot(coef[1], coef[2]) / coef[0], amp, rtol=1e-9)
    e = _position_error(obs, info)
    assert (e / std).std() == pytest.approx(1.0, rel=0.05)  # the samples follow the level
    hi, lo = std > 2e-3 * 1.3, std < 2e-3 * 0.7
    assert e[hi].std() / e[lo].std() == pytest.approx(std[hi].mean() / std[lo].mean(),
                                                      rel=0.12)


def test_quantization_step():
    step = 1e-3
    obs, info = _hold_still(2000, noise_std=2e-3, quantization=step)
    q_meas = obs[:, :N]
    k = q_meas / step
    _close(k, np.rint(k), atol=1e-3)  # on the encoder's grid
    e = _position_error(obs, info)
    # rounding adds a uniform error of variance step²/12, without bias
    _close(e.std(axis=0), np.sqrt(info["noise_std"][0] ** 2
                                                      + step**2 / 12), rtol=0.07)
    assert np.abs(e.mean()) < 0.1 * step
    # without noise a still arm reads exactly its rounded position
    obs0, info0 = _hold_still(5, quantization=step)
    _close(obs0[:, :N], np.tile(np.rint(HOME / step) * step, (6, 1)),
                               atol=1e-6)


def test_velocity_noise_std_per_joint():
    obs, info = _hold_still(3000, measure_velocity=True, velocity_noise_std=(0.02, 0.05))
    vstd = info["velocity_noise_std"]
    assert np.all(vstd == vstd[0]) and np.all((vstd[0] >= 0.02) & (vstd[0] <= 0.05))
    e = obs[:, N:2 * N] - info["dq"]
    assert np.max(np.abs(info["dq"])) < 1e-5
    _close(e.std(axis=0) / vstd[0], 1.0, atol=0.06)
    _close(info["noise_std"], 0.0)  # the position channel stays clean
    _close(obs[:, :N], info["q"], atol=1e-6)


# ------------------------------------------------------------------ disturbances
def test_step_disturbance_timing_magnitude_and_effect_on_the_plant():
    t_step = 0.5
    obs, info = _hold_still(300, dist_step=0.02, dist_step_time=t_step)
    tau_d, t = info["tau_dist"], info["t"]
    before, after = t <= t_step + 1e-12, t > t_step + 1e-12
    np.testing.assert_array_equal(tau_d[before], 0.0)
    _close(np.abs(tau_d[after]), 0.02 * TAU_MAX, rtol=1e-12)
    assert np.all(tau_d[after] == tau_d[after][0])  # one sign per joint, held
    # the arm is still until the step, then accelerates by M⁻¹ τ_d
    k0 = int(np.flatnonzero(after)[0])
    assert np.max(np.abs(info["dq"][:k0])) < 1e-6
    model = NominalModel(PUMA.urdf_path, 1e-3, armature=PUMA.armature)
    acc = np.linalg.solve(model.mass_matrix(HOME), tau_d[k0])
    _close((info["dq"][k0] - info["dq"][k0 - 1]) / DT, acc, rtol=0.02,
                               atol=1e-3 * np.abs(acc).max())


def test_end_effector_force_timing_and_joint_torque():
    force, t_on = np.array([0.0, 0.0, -10.0]), 0.1
    env = gym.make(ntsmc_gym.ENV_ID, scenario="nominal", trajectory=_rest_at_home,
                   episode_seconds=0.2, ee_force=tuple(force), ee_force_time=t_on)
    try:
        _, info = env.reset(seed=0)
        action = task_spec(env).nominal_model().gravity(HOME) / TAU_MAX
        dq = [info["dq"]]
        for _ in range(round(t_on / DT) + 1):
            _, _, _, _, info = env.step(action)
            dq.append(info["dq"])
    finally:
        env.close()
    dq = np.array(dq)
    k_on = round(t_on / DT)  # the step from t_on on is the first one pushed
    assert np.max(np.abs(dq[:k_on + 1])) < 1e-6
    jac = _tool_jacobian(HOME)
    acc = np.linalg.solve(_nominal().mass_matrix(HOME), jac[:3].T @ force)  # τ = Jᵀ f
    big = np.abs(acc) > 1e-3 * np.abs(acc).max()
    _close((dq[k_on + 1] - dq[k_on])[big] / DT, acc[big], rtol=0.03)


def test_sine_and_ou_disturbance_rms_and_correlation():
    obs, info = _hold_still(2000, dist_sine=0.02, dist_sine_freq=(2.0, 2.0))
    rms = np.sqrt(np.mean(info["tau_dist"][1:] ** 2, axis=0))
    _close(rms, 0.02 * TAU_MAX / math.sqrt(2), rtol=0.02)
    tau_c = 0.01
    obs, info = _hold_still(4000, dist_ou=0.02, dist_ou_tau=tau_c)
    d = info["tau_dist"][1:] / (0.02 * TAU_MAX)  # unit stationary std
    assert d.std() == pytest.approx(1.0, rel=0.1)
    lag = round(tau_c / DT)  # autocorrelation e^-1 one correlation time later
    rho = np.mean(d[lag:] * d[:-lag]) / np.mean(d * d)
    assert rho == pytest.approx(math.exp(-1.0), abs=0.08)


def test_disturbance_reaches_the_plant_as_reported():
    """The reported ``tau_dist`` added to the action reproduces the disturbed trajectory on an
    undisturbed plant (one physics step per control step, so the disturbance is constant over
    each control step)."""
    kw = dict(scenario="nominal", trajectory=_rest_at_home, physics_freq=500, control_freq=500,
              episode_seconds=0.5)
    env_d = gym.make(ntsmc_gym.ENV_ID, dist_ou=0.02, dist_sine=0.02, **kw)
    env_n = gym.make(ntsmc_gym.ENV_ID, **kw)
    try:
        action = task_spec(env_d).nominal_model().gravity(HOME) / TAU_MAX
        env_d.reset(seed=1)
        env_n.reset(seed=1)
        for _ in range(200):
            _, _, _, _, info_d = env_d.step(action)
            _, _, _, _, info_n = env_n.step(action + info_d["tau_dist"] / TAU_MAX)
            assert np.any(info_d["tau_dist"] != 0)
        _close(info_n["q"], info_d["q"], rtol=0, atol=1e-9)
        assert np.max(np.abs(info_d["q"] - HOME)) > 1e-4  # it did move the arm
    finally:
        env_d.close()
        env_n.close()


# ------------------------------------------------------------------ model mismatch
def _first_step(v0=None, seed=0, **knobs):
    """q, dq after one control step from home under nominal gravity compensation."""
    ref = _rest_at_home if v0 is None else _moving_through_home(v0)
    env = gym.make(ntsmc_gym.ENV_ID, scenario="nominal", trajectory=ref, episode_seconds=0.1,
                   **knobs)
    try:
        _, info0 = env.reset(seed=seed)
        action = task_spec(env).nominal_model().gravity(HOME) / TAU_MAX
        _, _, _, _, info = env.step(action)
        return info0, info
    finally:
        env.close()


def _nominal():
    return NominalModel(PUMA.urdf_path, 1e-3, armature=PUMA.armature)


def _tool_jacobian(q):
    model = pin.buildModelFromUrdf(PUMA.urdf_path)
    data = model.createData()
    fid = model.getFrameId(PUMA.tool_link)
    return pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL_WORLD_ALIGNED)


def test_payload_adds_its_weight_and_inertia_at_the_tool():
    m, g, r = 1.0, 9.81, 0.04
    _, info = _first_step(payload_mass=m)
    assert info["payload_mass"] == m
    jac = _tool_jacobian(HOME)
    g_extra = m * g * jac[2]  # gravity torque of a point mass at the tool
    m_true = (_nominal().mass_matrix(HOME) + m * jac[:3].T @ jac[:3]
              + 0.4 * m * r**2 * jac[3:].T @ jac[3:])
    acc = -np.linalg.solve(m_true, g_extra)  # held for the nominal arm: sags by the payload
    measured = info["dq"] / DT
    big = np.abs(acc) > 1e-3 * np.abs(acc).max()
    _close(measured[big], acc[big], rtol=0.03)
    assert np.all(np.abs(measured[~big]) < 1e-2 * np.abs(acc).max())
    _, nominal = _first_step()
    assert np.max(np.abs(nominal["dq"])) < 1e-6


def test_link_mass_scale_scales_gravity_and_link_inertia():
    s = 1.2
    _, info = _first_step(link_mass_scale=(s, s))
    assert info["link_mass_scale"] == s
    nom = _nominal()
    m_links = nom.mass_matrix(HOME) - np.diag(PUMA.armature)
    m_true = s * m_links + np.diag(PUMA.armature)
    acc = -np.linalg.solve(m_true, (s - 1.0) * nom.gravity(HOME))
    big = np.abs(acc) > 1e-3 * np.abs(acc).max()
    _close(info["dq"][big] / DT, acc[big], rtol=0.03)
    lo, hi = 1.0, 1.3
    scales = [_first_step(seed=k, link_mass_scale=(lo, hi))[1]["link_mass_scale"]
              for k in range(4)]
    assert all(lo <= x <= hi for x in scales) and len(set(scales)) == 4


def test_viscous_and_coulomb_friction_decelerate_by_the_configured_torque():
    v0 = np.array([0.5, -0.4, 0.6, -0.8, 0.7, -0.9])
    m_inv = np.linalg.inv(_nominal().mass_matrix(HOME))
    _, free = _first_step(v0)
    _, visc = _first_step(v0, viscous_friction=0.01)
    want = -DT * m_inv @ (0.01 * TAU_MAX * v0)  # one control step of -c_v v0
    _close(visc["dq"] - free["dq"], want, rtol=0.03,
                               atol=0.01 * np.abs(want).max())
    _, coul = _first_step(v0, coulomb_friction=0.01)
    want = -DT * m_inv @ (0.01 * TAU_MAX * np.sign(v0))
    _close(coul["dq"] - free["dq"], want, rtol=0.03,
                               atol=0.01 * np.abs(want).max())


def test_coulomb_friction_holds_an_arm_pushed_below_stiction():
    kw = dict(scenario="nominal", trajectory=_rest_at_home, episode_seconds=0.2)
    out = {}
    for name, fric in (("stuck", 0.01), ("free", 0.0)):
        env = gym.make(ntsmc_gym.ENV_ID, coulomb_friction=fric, **kw)
        try:
            env.reset(seed=0)
            a = task_spec(env).nominal_model().gravity(HOME) / TAU_MAX + 0.005  # half of F
            for _ in range(50):
                _, _, _, _, info = env.step(a)
            out[name] = info
        finally:
            env.close()
    assert np.max(np.abs(out["stuck"]["dq"])) < 1e-9
    assert np.max(np.abs(out["stuck"]["q"] - HOME)) < 1e-9
    assert np.min(np.abs(out["free"]["dq"])) > 1e-3  # the same push moves a frictionless arm


# ------------------------------------------------------------------ reward, actions, end
def test_reward_is_the_documented_formula_and_bounded():
    w, scale = 0.1, 0.2
    env = gym.make(ntsmc_gym.ENV_ID, scenario="noise", reward_error_scale=scale,
                   reward_effort_weight=w, episode_seconds=0.5)
    rng = np.random.default_rng(0)
    try:
        env.reset(seed=0)
        for k in range(200):
            a = rng.uniform(-1.5, 1.5, N) if k % 2 else rng.uniform(-0.3, 0.3, N)
            _, reward, term, trunc, info = env.step(a)
            e = info["q"] - info["q_ref"]  # the truth, not the noisy measurement
            ac = np.clip(a, -1, 1)
            want = math.exp(-np.linalg.norm(e) / scale) - w * np.mean(ac**2)
            assert reward == pytest.approx(want, rel=1e-12, abs=1e-15)
            assert -w <= reward <= 1.0
            if term or trunc:
                env.reset(seed=k)
    finally:
        env.close()


def test_actions_beyond_one_are_clipped_and_reported_in_info_tau():
    big = np.array([3.0, -5.0, 0.5, -1.0, 1e6, -0.2])
    env_a = gym.make(ntsmc_gym.ENV_ID, scenario="full", episode_seconds=0.2)
    env_b = gym.make(ntsmc_gym.ENV_ID, scenario="full", episode_seconds=0.2)
    try:
        env_a.reset(seed=2)
        env_b.reset(seed=2)
        for _ in range(20):
            oa, ra, *_, ia = env_a.step(big)
            ob, rb, *_, ib = env_b.step(np.clip(big, -1, 1))
        np.testing.assert_array_equal(ia["tau"], np.clip(big, -1, 1) * TAU_MAX)
        np.testing.assert_array_equal(ia["q"], ib["q"])
        np.testing.assert_array_equal(oa, ob)
        assert ra == rb
        _, _, _, _, info = env_a.step(np.full(N, 0.3))
        _close(info["tau"], 0.3 * TAU_MAX, rtol=1e-15)
    finally:
        env_a.close()
        env_b.close()


def test_non_finite_state_terminates_with_a_finite_observation():
    env = gym.make(ntsmc_gym.ENV_ID, scenario="noise", episode_seconds=0.2)
    try:
        env.reset(seed=0)
        env.step(np.zeros(N))
        plant = env.unwrapped.plant
        real_step = plant.step

        def blow_up(tau, t):
            real_step(tau, t)
            plant.q = plant.q.copy()
            plant.q[2] = np.nan
            plant.dq = np.full(N, np.inf)

        plant.step = blow_up
        obs, reward, term, trunc, info = env.step(np.zeros(N))
        assert term and not trunc and info["termination"] == "non_finite"
        assert reward == -1.0
        assert np.all(np.isfinite(obs)) and obs[2] == 0.0
        with pytest.raises(RuntimeError, match="reset"):
            env.step(np.zeros(N))
    finally:
        env.close()


# ------------------------------------------------------------------ block refill
def test_signals_are_continuous_across_the_block_refill():
    block = ArmTrackingEnv._BLOCK
    assert block == 1024
    steps = block + 200
    env = gym.make(ntsmc_gym.ENV_ID, scenario="nominal", episode_seconds=(steps + 1) * DT,
                   trajectory="sine", noise_std=2e-3, noise_drift=0.5, noise_drift_period=1.0,
                   dist_ou=0.02, dist_ou_tau=1.0)  # a slow OU: smooth unless restarted
    try:
        obs0, info = env.reset(seed=4)
        ref = env.unwrapped._reference
        model = task_spec(env).nominal_model()
        q_ref, std, tau_d, t = [], [], [], []
        noise = [(obs0[:N] - info["q"]) / info["noise_std"]]  # index = step count
        for _ in range(steps):  # computed torque on the truth keeps the arm on the reference
            ddq = (ref(info["t"])[2] + 400 * (info["q_ref"] - info["q"])
                   + 40 * (info["dq_ref"] - info["dq"]))
            a = np.clip(model.inverse_dynamics(info["q"], info["dq"], ddq) / TAU_MAX, -1, 1)
            obs, _, term, trunc, info = env.step(a)
            assert not term
            q_ref.append(info["q_ref"])
            std.append(info["noise_std"])
            tau_d.append(info["tau_dist"])
            t.append(info["t"])
            noise.append((obs[:N] - info["q"]) / info["noise_std"])
    finally:
        env.close()
    t, q_ref, std, tau_d = map(np.array, (t, q_ref, std, tau_d))
    # the reference is the function of time on both sides of the boundary
    want = np.array([ref(float(x))[0] for x in t])
    _close(q_ref, want, rtol=0, atol=1e-12)
    # the drifting level is the same smooth sinusoid: no jump at the boundary
    d_std = np.abs(np.diff(std, axis=0))
    assert d_std.max() <= 2 * np.pi / 1.0 * 0.5 * 2e-3 * DT * 1.01  # max slope of the sine
    # the OU disturbance continues (no restart): the step across the boundary is typical
    inc = np.abs(np.diff(tau_d, axis=0)) / (0.02 * TAU_MAX)
    k = block - 1  # between the last step of block 1 and the first of block 2
    assert np.all(inc[k] < 6 * np.sqrt(np.mean(inc**2, axis=0)))
    # the noise of the second block (steps 1024...) is new noise, not the first block again
    noise = np.array(noise)
    a, b = noise[:150].ravel(), noise[block : block + 150].ravel()
    assert abs(np.corrcoef(a, b)[0, 1]) < 0.15
    assert noise[block:].std() == pytest.approx(1.0, rel=0.15)
