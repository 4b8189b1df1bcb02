"""The sliding-mode laws (SMC, NTSMC, NN-NTSMC) against their published equations.

Every law ends in ``tau = M0(q) v + C0(q, q̇) q̇ + G0(q)`` (the nominal model's inverse
dynamics, linear in ``v``), so each test writes the commanded acceleration ``v`` out from the
paper's formula (Slotine & Li; Feng, Yu & Man 2002; Mohammadi Asl et al. 2017 as documented in
the class docstrings) and compares torques. The reaching-time bound is checked against the
integral of the sliding-surface dynamics. Written to kill the mutants mutation testing left
alive in ``policies/sliding.py`` and ``policies/nn_ntsmc.py`` (docs/testing.md).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from scipy.integrate import quad

import ntsmc_gym  # noqa: F401  (registers the env id)
from ntsmc_gym.policies import make_policy
from ntsmc_gym.policies.sliding import (
    check_exponents,
    ntsmc_equivalent,
    ntsmc_gain,
    ntsmc_surface,
    reaching_time_bound,
)


@pytest.fixture(scope="module")
def env():
    e = gym.make("ntsmc_gym/ArmTracking-v0", measure_velocity=True, episode_seconds=0.1)
    yield e
    e.close()


def _state(n: int, seed: int, scale: float = 1.0, B: int = 2):
    rng = np.random.default_rng(seed)
    q = rng.uniform(-0.5, 0.5, (B, n))
    q_d = q - scale * rng.uniform(-0.01, 0.01, (B, n))
    dq = rng.uniform(-0.5, 0.5, (B, n))
    dq_d = dq - scale * rng.uniform(-0.2, 0.2, (B, n))
    ddq_d = rng.uniform(-1.0, 1.0, (B, n))
    return q, dq, q_d, dq_d, ddq_d


def _ready(pol, B: int):
    pol._allocate(B)
    pol._reset_envs(np.ones(B, dtype=bool))
    return pol


def _signed_pow(x, a):
    return np.sign(x) * np.abs(x) ** a


# ---------------------------------------------------------------- building blocks
def test_surface_and_equivalent_control_closed_forms():
    e = np.array([0.01, -0.02, 0.0])
    de = np.array([0.3, -0.5, 2.0])
    beta = np.array([4.0, 10.0, 25.0])
    g = 7.0 / 5.0
    np.testing.assert_allclose(ntsmc_surface(e, de, beta, g),
                               e + np.sign(de) * np.abs(de) ** 1.4 / beta, rtol=1e-12)
    np.testing.assert_allclose(ntsmc_equivalent(de, beta, g),
                               (5 / 7) * beta * np.sign(de) * np.abs(de) ** 0.6, rtol=1e-12)
    np.testing.assert_allclose(ntsmc_gain(de, beta, g), 1.4 / beta * np.abs(de) ** 0.4,
                               rtol=1e-12)


@pytest.mark.parametrize("p,q", [(5, 3), (7, 5), (9, 7)])
@pytest.mark.parametrize("e_r", [0.05, 0.3])
def test_reaching_time_bound_is_the_time_to_zero_on_the_surface(p, q, e_r):
    # on s = 0: sig^(p/q)(ė) = −β e, so ė = −(β e)^(q/p) for e > 0; the time from e_r to 0
    # is the integral of de / (β e)^(q/p)
    beta = 12.0
    t, _ = quad(lambda e: 1.0 / (beta * e) ** (q / p), 0.0, e_r, limit=200)
    np.testing.assert_allclose(reaching_time_bound(np.array([e_r, -e_r]), beta, p, q), [t, t],
                               rtol=1e-7)


def test_reaching_time_bound_takes_per_joint_gains():
    out = reaching_time_bound(np.array([0.1, 0.1]), [4.0, 16.0], 5, 3)
    # t_s ∝ β^(−q/p): a 4x larger β is 4^(−3/5) times the time
    assert out[1] / out[0] == pytest.approx(4.0 ** -0.6, rel=1e-12)
    assert out[0] == pytest.approx(2.5 * 4.0 ** -0.6 * 0.1 ** 0.4, rel=1e-12)


@pytest.mark.parametrize("p,q", [(5, 3), (7, 5), (3, 2 + 1), (np.int64(5), np.int64(3))])
def test_valid_exponents(p, q):
    if p == q:
        with pytest.raises(ValueError, match=r"1 < p/q < 2, got p=3, q=3 \(p/q=1\)"):
            check_exponents(p, q)
    else:
        r = check_exponents(p, q)
        assert r == pytest.approx(p / q) and isinstance(r, float)


@pytest.mark.parametrize("p,q,match", [
    (4, 3, r"p must be a positive odd integer, got p=4 \(p=4, q=3\)"),
    (5, 2, r"q must be a positive odd integer, got q=2 \(p=5, q=2\)"),
    (-5, 3, "p must be a positive odd integer, got p=-5"),
    (5, -3, "q must be a positive odd integer, got q=-3"),
    (5.0, 3, "p must be a positive odd integer, got p=5.0"),
    (True, 3, "p must be a positive odd integer, got p=True"),
    (5, True, "q must be a positive odd integer, got q=True"),
    (7, 3, r"NTSMC exponents need 1 < p/q < 2, got p=7, q=3 \(p/q=2.333\)"),
    (3, 5, r"got p=3, q=5 \(p/q=0.6\)"),
    (9, 3, r"\(p/q=3\)"),
    (3, 1, r"\(p/q=3\)"),
])
def test_bad_exponents_are_named(p, q, match):
    with pytest.raises(ValueError, match=match):
        check_exponents(p, q)


# ---------------------------------------------------------------- SMC
def test_smc_law_inside_and_outside_the_boundary_layer(env):
    lam, k, phi = (10.0, 15.0, 20.0, 5.0, 8.0, 12.0), 30.0, 0.3
    pol = _ready(make_policy("smc", env, lam=lam, k=k, phi=phi), 2)
    n = pol.n
    q, dq, q_d, dq_d, ddq_d = _state(n, 1, scale=4.0)
    e, de = q - q_d, dq - dq_d
    lam_a = np.asarray(lam)
    s = de + lam_a * e
    assert np.any(np.abs(s / phi) > 1) and np.any(np.abs(s / phi) < 1)  # both regimes
    v = ddq_d - lam_a * de - k * np.clip(s / phi, -1.0, 1.0)
    tau = pol._control(q, dq, q_d, dq_d, ddq_d)
    np.testing.assert_allclose(tau, pol.model.inverse_dynamics(q, dq, v), rtol=1e-10,
                               atol=1e-10)
    np.testing.assert_allclose(pol._sliding, s, rtol=1e-12)


def test_smc_default_gains(env):
    pol = make_policy("smc", env)
    np.testing.assert_array_equal(pol.lam, 15.0)
    np.testing.assert_array_equal(pol.k, 40.0)
    np.testing.assert_array_equal(pol.phi, 0.3)
    assert make_policy("smc", env, k=0.0).k.max() == 0.0  # a zero switching gain is allowed


# ---------------------------------------------------------------- NTSMC
@pytest.mark.parametrize("switching", ["sign", "sat"])
@pytest.mark.parametrize("p,q", [(5, 3), (7, 5)])
def test_ntsmc_law(env, switching, p, q):
    beta, k, phi = (8.0, 10.0, 12.0, 14.0, 16.0, 18.0), 25.0, 0.005
    name = "ntsmc" if switching == "sign" else "ntsmc-sat"
    pol = _ready(make_policy(name, env, p=p, q=q, beta=beta, k=k, phi=phi), 2)
    n = pol.n
    qq, dq, q_d, dq_d, ddq_d = _state(n, 2)
    e, de = qq - q_d, dq - dq_d
    b = np.asarray(beta)
    g = p / q
    s = e + _signed_pow(de, g) / b
    u_s = k * (np.sign(s) if switching == "sign" else np.clip(s / phi, -1.0, 1.0))
    if switching == "sat":
        assert np.any(np.abs(s) < phi) and np.any(np.abs(s) > phi)
    v = ddq_d - (q / p) * b * _signed_pow(de, 2.0 - g) - u_s
    tau = pol._control(qq, dq, q_d, dq_d, ddq_d)
    np.testing.assert_allclose(tau, pol.model.inverse_dynamics(qq, dq, v), rtol=1e-10,
                               atol=1e-10)
    np.testing.assert_allclose(pol._sliding, s, rtol=1e-12)


def test_ntsmc_defaults_and_validation(env):
    pol = make_policy("ntsmc", env)
    assert pol.gamma == pytest.approx(5 / 3)
    np.testing.assert_array_equal(pol.beta, 10.0)
    np.testing.assert_array_equal(pol.k, 40.0)
    np.testing.assert_array_equal(pol.phi, 0.02)
    assert pol.config.switching == "sign"
    from ntsmc_gym.policies.sliding import NTSMCConfig, NTSMCPolicy
    from ntsmc_gym.spec import task_spec
    with pytest.raises(ValueError, match="switching must be 'sign' or 'sat', got 'tanh'"):
        NTSMCPolicy(task_spec(env), NTSMCConfig(switching="tanh"))
    with pytest.raises(ValueError, match="p must be a positive odd integer"):
        make_policy("ntsmc", env, p=4)


# ---------------------------------------------------------------- NN-NTSMC
def _nn(env, **kw):
    base = dict(k_s=(50.0, 60.0, 70.0, 80.0, 90.0, 100.0), k_r=(1.0, 2.0, 3.0, 4.0, 5.0, 6.0),
                phi=0.01, beta=(20.0, 22.0, 24.0, 26.0, 28.0, 30.0))
    base.update(kw)
    return make_policy("nn-ntsmc", env, **base)


def _nn_v(pol, q, dq, q_d, dq_d, ddq_d, u_nn=0.0, eq_limit=None):
    """The documented law: v = q̈_d − a_eq − (u_nn + K_s s + k_r tanh(s/φ))."""
    e, de = q - q_d, dq - dq_d
    g = pol.gamma
    b = np.asarray(pol.beta)
    s = e + _signed_pow(de, g) / b
    a_eq = (1.0 / g) * b * np.abs(de) ** (2.0 - g)
    if eq_limit is not None:
        a_eq = np.minimum(a_eq, eq_limit * np.abs(de) / pol.dt)
    a_eq = a_eq * np.sign(de)
    u_s = u_nn + pol.k_s * s + pol.k_r * np.tanh(s / pol.phi)
    return ddq_d - a_eq - u_s, s


@pytest.mark.parametrize("eq_limit", [None, 0.5, 0.02])
def test_nn_ntsmc_without_learning_is_ntsmc_with_a_smooth_robust_term(env, eq_limit):
    pol = _ready(_nn(env, learn=False, eq_limit=eq_limit), 2)
    args = _state(pol.n, 3)
    v, s = _nn_v(pol, *args, eq_limit=eq_limit)
    tau = pol._control(*args)
    q, dq = args[0], args[1]
    np.testing.assert_allclose(tau, pol.model.inverse_dynamics(q, dq, v), rtol=1e-10,
                               atol=1e-10)
    np.testing.assert_allclose(pol._sliding, s, rtol=1e-12)
    assert not np.any(pol.weights)  # no learning


def test_nn_ntsmc_eq_limit_binds_near_zero_velocity_error(env):
    # |ė| tiny: (1/γ) β |ė|^(2−γ) ≫ κ |ė| / Δt, the clip must act
    pol = _ready(_nn(env, learn=False, eq_limit=0.5), 1)
    n = pol.n
    q = np.zeros((1, n))
    dq = np.full((1, n), 1e-6)
    zeros = np.zeros((1, n))
    v_clip, _ = _nn_v(pol, q, dq, zeros, zeros, zeros, eq_limit=0.5)
    v_free, _ = _nn_v(pol, q, dq, zeros, zeros, zeros)
    assert np.all(np.abs(v_clip - v_free) > 1e-3)
    tau = pol._control(q, dq, zeros, zeros, zeros)
    np.testing.assert_allclose(tau, pol.model.inverse_dynamics(q, dq, v_clip), rtol=1e-9,
                               atol=1e-9)


def test_nn_ntsmc_first_step_torque_has_no_network_term(env):
    # Ŵ(0) = 0: the first torque of an episode is the learning-free law's
    pol = _ready(_nn(env), 2)
    off = _ready(_nn(env, learn=False), 2)
    args = _state(pol.n, 4)
    np.testing.assert_allclose(pol._control(*args), off._control(*args), rtol=1e-12, atol=1e-12)
    assert np.any(pol.weights)  # ... and the network learned from it


def test_error_grid_basis_is_the_separable_gaussian_product(env):
    pol = _nn(env, inputs="error", n_centres=3, e_range=0.1, de_range=0.4, width=1.5)
    grid = np.array([-1.0, 0.0, 1.0])
    b = 1.5 * 1.0  # width x spacing
    e = np.array([[0.05, -0.02, 0.0, 0.1, 0.3, -0.1]])
    de = np.array([[0.2, 0.1, -0.4, 0.0, 1.0, 0.3]])
    h = pol.basis(e, de)
    assert h.shape == (1, 6, 9)
    for i in range(6):
        ge = np.exp(-((e[0, i] / 0.1 - grid) ** 2) / (2 * b * b))
        gd = np.exp(-((de[0, i] / 0.4 - grid) ** 2) / (2 * b * b))
        np.testing.assert_allclose(h[0, i], np.outer(ge, gd).ravel(), rtol=1e-12)
    assert pol.n_basis == 9 and pol.n_shared == 0
    with pytest.raises(ValueError, match="inputs='error' has no shared basis"):
        pol.shared_basis(np.zeros((1, 18)))


def test_far_inputs_are_capped_not_underflowed(env):
    pol = _nn(env, inputs="error", n_centres=3)
    h = pol.basis(np.full((1, 6), 1e3), np.zeros((1, 6)))
    # exponent capped at -80: exp(-80) = 1.8e-35 times the velocity factor
    assert np.all(h > 0)
    assert h.max() == pytest.approx(np.exp(-80.0), rel=1e-12)


@pytest.mark.parametrize("inputs", ["reference", "state"])
def test_shared_basis_normalises_by_limits_and_ranges(env, inputs):
    pol = _nn(env, inputs=inputs, z_centres=4, dq_range=2.0, ddq_range=5.0, width=1.0)
    n = pol.n
    lim = np.asarray(pol.specs.joint_limits, dtype=float)
    mid, half = lim.mean(axis=1), 0.5 * (lim[:, 1] - lim[:, 0])
    grid = np.linspace(-1, 1, 4)
    b = 2.0 / 3.0
    rng = np.random.default_rng(5)
    q = mid + half * rng.uniform(-1, 1, n)
    dq = rng.uniform(-2, 2, n)
    ddq = rng.uniform(-5, 5, n)
    if inputs == "reference":
        x, z = np.concatenate([q, dq, ddq]), np.concatenate([(q - mid) / half, dq / 2.0,
                                                              ddq / 5.0])
    else:
        x, z = np.concatenate([q, dq]), np.concatenate([(q - mid) / half, dq / 2.0])
    h = pol.shared_basis(x[None])
    D = z.size
    assert h.shape == (1, 1 + 4 * D) and pol.n_shared == 1 + 4 * D == pol.n_basis
    expect = np.exp(-((z[:, None] - grid) ** 2) / (2 * b * b)).ravel()
    np.testing.assert_allclose(h[0, :-1], expect, rtol=1e-12, atol=1e-300)
    assert h[0, -1] == 1.0
    # the feature buffer of the control loop holds the same numbers
    _ready(pol, 1)
    zeros = np.zeros((1, n))
    if inputs == "reference":
        feat = pol._shared_features(zeros, zeros, q[None], dq[None], ddq[None])
    else:
        feat = pol._shared_features(q[None], dq[None], zeros, zeros, zeros)
    np.testing.assert_allclose(feat, h, rtol=1e-12, atol=1e-300)


def test_error_plus_reference_concatenates_both_bases(env):
    pol = _nn(env, inputs="error+reference", n_centres=3, z_centres=3)
    n = pol.n
    assert pol.n_basis == 9 + 1 + 3 * n * 3


def _first_step_weights(pol, args):
    """Ŵ after the first step from Ŵ = 0 (no decay term, Δs = 0 so Γ_i = Γ):
    Ŵ_i = Δt Γ rate_scale · m_i γ β_i⁻¹ max(|ė_i|, ν)^(γ−1) s_i h_i."""
    c = pol.config
    q, dq, q_d, dq_d, ddq_d = args
    e, de = q - q_d, dq - dq_d
    g = pol.gamma
    b = np.asarray(pol.beta)
    s = e + _signed_pow(de, g) / b
    n_bar = g / b * np.maximum(np.abs(de), c.n_floor) ** (g - 1.0)
    if c.nn_band is not None:
        n_bar = n_bar * np.exp(-s * s / (2 * c.nn_band**2))
    if c.inputs == "error":
        h = pol.basis(e, de)
    else:
        h = np.broadcast_to(pol.shared_basis(np.concatenate([q_d, dq_d, ddq_d], axis=1))[:, None],
                            (*s.shape, pol.n_basis))
    return pol.dt * c.gain * pol.rate_scale * (n_bar * s)[:, :, None] * h


@pytest.mark.parametrize("inputs", ["error", "reference"])
@pytest.mark.parametrize("nn_band", [None, 0.005])
def test_first_weight_update_follows_the_lyapunov_law(env, inputs, nn_band):
    pol = _ready(_nn(env, inputs=inputs, nn_band=nn_band, gain=1e3, n_floor=0.2), 2)
    args = _state(pol.n, 6, scale=0.5)
    pol._control(*args)
    np.testing.assert_allclose(pol.weights, _first_step_weights(pol, args), rtol=1e-10,
                               atol=1e-300)


def test_rate_scale_equalises_the_adaptive_loop_gain(env):
    # Γ is stated for the "error" grid: rate_scale = ‖h_err(0)‖² / ‖h(0)‖² (h at the centre)
    err = _nn(env, inputs="error")
    assert err.rate_scale == pytest.approx(1.0)
    ref = _nn(env, inputs="reference")
    n = ref.n
    lim = np.asarray(ref.specs.joint_limits, dtype=float)
    centre = np.concatenate([lim.mean(axis=1), np.zeros(2 * n)])[None]
    h0 = ref.shared_basis(centre)
    he = err.basis(np.zeros((1, n)), np.zeros((1, n)))[0, 0]
    assert ref.rate_scale == pytest.approx(np.sum(he**2) / np.sum(h0**2), rel=1e-12)
    both = _nn(env, inputs="error+reference")
    assert both.rate_scale == pytest.approx(
        np.sum(he**2) / (np.sum(he**2) + np.sum(h0**2)), rel=1e-12)


def test_second_step_uses_sigma_decay_and_the_noise_aware_rate(env):
    # two steps with the same state: Δs = 0 at step 2 too, so Γ_i = Γ, and the
    # σ-modification multiplies the old weights by (1 − Δt Γ σ)
    sigma = 0.05
    pol = _ready(_nn(env, inputs="error", nn_band=None, gain=1e3, sigma=sigma), 1)
    args = _state(pol.n, 7, B=1)
    pol._control(*args)
    w1 = pol.weights
    pol._control(*args)
    rate = pol.dt * pol.config.gain * pol.rate_scale
    np.testing.assert_allclose(pol.weights, (1 - rate * sigma) * w1 + w1, rtol=1e-10)
    # a changed s lowers the rate by 1 / (1 + σ̂²/noise_ref²), σ̂² an EMA of Δs²
    pol2 = _ready(_nn(env, inputs="error", nn_band=None, gain=1e3, sigma=0.0,
                      noise_ref=1e-3, noise_tau=0.1), 1)
    pol2._control(*args)
    s1 = pol2._sliding.copy()
    w1 = pol2.weights
    q, dq, q_d, dq_d, ddq_d = args
    args2 = (q + 0.003, dq, q_d, dq_d, ddq_d)
    pol2._control(*args2)
    ds2 = min(1.0, pol2.dt / 0.1) * (pol2._sliding - s1) ** 2
    factor = 1.0 / (1.0 + ds2 / 1e-3**2)
    step = _first_step_weights(pol2, args2)
    np.testing.assert_allclose(pol2.weights, w1 + factor[:, :, None] * step, rtol=1e-9)


def test_no_noise_ref_means_a_constant_rate(env):
    pol = _ready(_nn(env, inputs="error", nn_band=None, gain=1e3, sigma=0.0, noise_ref=None), 1)
    args = _state(pol.n, 8, B=1)
    pol._control(*args)
    w1 = pol.weights
    q, dq, q_d, dq_d, ddq_d = args
    args2 = (q + 0.003, dq, q_d, dq_d, ddq_d)
    pol._control(*args2)
    np.testing.assert_allclose(pol.weights, w1 + _first_step_weights(pol, args2), rtol=1e-9)


def test_episode_reset_clears_the_weights_of_that_env_only(env):
    pol = _ready(_nn(env, inputs="error", gain=1e3), 2)
    args = _state(pol.n, 9)
    pol._control(*args)
    w = pol.weights
    assert np.all(np.any(w != 0, axis=(1, 2)))
    pol._reset_envs(np.array([True, False]))
    np.testing.assert_array_equal(pol.weights[0], 0.0)
    np.testing.assert_array_equal(pol.weights[1], w[1])


def test_weight_projection_is_row_wise(env):
    pol = _ready(_nn(env, inputs="error", gain=1e9, w_max=1e-3, nn_band=None), 1)
    args = _state(pol.n, 10, B=1)
    pol._control(*args)
    norms = np.linalg.norm(pol.weights, axis=-1)[0]
    unprojected = np.linalg.norm(_first_step_weights(pol, args), axis=-1)[0]
    # rows above the bound end on it, rows below keep their length
    big = unprojected > 1e-3
    assert big.any()
    np.testing.assert_allclose(norms[big], 1e-3, rtol=1e-9)
    np.testing.assert_allclose(norms[~big], unprojected[~big], rtol=1e-9)


def test_k_r_fraction_raises_the_robust_gain_to_the_torque_bound(env):
    pol = _nn(env, k_r=0.0, k_r_fraction=0.1)
    m = np.diag(pol.model.mass_matrix(pol.specs.home))
    np.testing.assert_allclose(pol.k_r, 0.1 * pol.torque_limits / m, rtol=1e-12)
    big = _nn(env, k_r=1e9, k_r_fraction=0.1)
    np.testing.assert_array_equal(big.k_r, 1e9)  # the larger of the two per joint


def test_nn_ntsmc_defaults(env):
    pol = make_policy("nn-ntsmc", env)
    c = pol.config
    assert (c.p, c.q, c.inputs, c.n_centres, c.z_centres) == (5, 3, "reference", 5, 5)
    assert (c.e_range, c.de_range, c.dq_range, c.ddq_range, c.width) == (0.05, 0.5, 2.0, 5.0, 1.0)
    assert (c.gain, c.sigma, c.w_max, c.n_floor) == (3.0e6, 1.0e-6, 500.0, 0.1)
    assert (c.k_r_fraction, c.nn_band, c.eq_limit, c.noise_ref, c.noise_tau, c.learn) == (
        None, 0.02, 0.5, 5.0e-3, 0.1, True)
    np.testing.assert_array_equal(pol.beta, 25.0)
    np.testing.assert_array_equal(pol.k_s, 2000.0)
    np.testing.assert_array_equal(pol.k_r, 2.0)
    np.testing.assert_array_equal(pol.phi, 0.02)


@pytest.mark.parametrize("kwargs,match", [
    ({"k_r_fraction": 0.0}, "k_r_fraction must be None or > 0, got 0.0"),
    ({"k_r_fraction": np.inf}, "k_r_fraction must be None or > 0, got inf"),
    ({"learn": 1}, "learn must be True or False, got 1"),
    ({"inputs": "errors"}, r"inputs must be one of \('error', 'reference', 'state', "
                           r"'error\+reference'\), got 'errors'"),
    ({"inputs": 3}, "inputs must be one of"),
    ({"n_centres": 1}, "n_centres must be an integer >= 2, got 1"),
    ({"z_centres": 2.0}, "z_centres must be an integer >= 2, got 2.0"),
    ({"n_centres": True}, "n_centres must be an integer >= 2, got True"),
    ({"noise_ref": 0.0}, "noise_ref must be None or > 0, got 0.0"),
    ({"noise_ref": np.nan}, "noise_ref must be None or > 0, got nan"),
    ({"e_range": 0.0}, "e_range must be a positive finite number, got 0.0"),
    ({"de_range": -1.0}, "de_range must be a positive finite number, got -1.0"),
    ({"dq_range": np.inf}, "dq_range must be a positive finite number, got inf"),
    ({"ddq_range": 0.0}, "ddq_range must be a positive finite number"),
    ({"width": 0.0}, "width must be a positive finite number"),
    ({"gain": -1.0}, "gain must be a positive finite number"),
    ({"w_max": 0.0}, "w_max must be a positive finite number"),
    ({"noise_tau": 0.0}, "noise_tau must be a positive finite number"),
    ({"nn_band": 0.0}, "nn_band must be None or > 0, got 0.0"),
    ({"nn_band": np.inf}, "nn_band must be None or > 0, got inf"),
    ({"eq_limit": 0.0}, r"eq_limit must be None or in \(0, 1\], got 0.0"),
    ({"eq_limit": 1.5}, r"eq_limit must be None or in \(0, 1\], got 1.5"),
    ({"eq_limit": np.nan}, r"eq_limit must be None or in \(0, 1\], got nan"),
    ({"sigma": -1e-9}, "sigma must be a finite number >= 0, got -1e-09"),
    ({"n_floor": np.inf}, "n_floor must be a finite number >= 0, got inf"),
    ({"p": 4}, "p must be a positive odd integer"),
    ({"k_s": -1.0}, "k_s must be .*, got -1.0"),
    ({"k_r": -1.0}, "k_r must be .*, got -1.0"),
    ({"beta": 0.0}, "beta must be .*, got 0.0"),
    ({"phi": 0.0}, "phi must be .*, got 0.0"),
])
def test_nn_ntsmc_validation_names_the_bad_value(env, kwargs, match):
    with pytest.raises(ValueError, match=match):
        make_policy("nn-ntsmc", env, **kwargs)


def test_nn_ntsmc_accepts_the_limits(env):
    make_policy("nn-ntsmc", env, eq_limit=1.0, sigma=0.0, n_floor=0.0, n_centres=2,
                z_centres=2, learn=np.bool_(False), k_r_fraction=1e-3, noise_ref=None,
                nn_band=None)


def test_smc_gains_are_validated_by_name(env):
    for name in ("lam", "k", "phi"):
        with pytest.raises(ValueError, match=f"^{name} must be .*, got -1.0$"):
            make_policy("smc", env, **{name: -1.0})
