"""The NN-NTSMC weight law step by step (σ-modification, noise-aware rate) against a hand
computation, and the optimizers' evaluation modes (serial = process pool, vectorized =
one point at a time) giving identical results for every method."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import ntsmc_gym
from ntsmc_gym.optim import minimize
from ntsmc_gym.optim.minimize import METHOD_NAMES
from ntsmc_gym.policies import make_policy


# ------------------------------------------------------------------ NN-NTSMC adaptation
def _obs_with_error(e: float, de: float):
    env = gym.make(ntsmc_gym.ENV_ID, measure_velocity=True, episode_seconds=0.1)
    obs, _ = env.reset(seed=0)
    lay = env.get_wrapper_attr("obs_layout")
    on = obs.copy()
    on[lay["q"]] = obs[lay["q_ref"]] + np.float32(e)
    on[lay["dq"]] = obs[lay["dq_ref"]] + np.float32(de)
    still = obs.copy()  # on the reference: e = ė = 0, so s = 0
    still[lay["q"]] = obs[lay["q_ref"]]
    still[lay["dq"]] = obs[lay["dq_ref"]]
    e_vec = (on[lay["q"]].astype(float) - on[lay["q_ref"]])
    de_vec = (on[lay["dq"]].astype(float) - on[lay["dq_ref"]])
    return env, on, still, e_vec, de_vec


def _by_hand(cfg: dict, dt: float, e: np.ndarray, de: np.ndarray):
    """s, N̄ and the 'error'-grid basis h (n, m²) of the config, written from the docs."""
    gamma = cfg["p"] / cfg["q"]
    beta = cfg["beta"]
    s = e + np.sign(de) * np.abs(de) ** gamma / beta
    n_bar = gamma / beta * np.maximum(np.abs(de), cfg["n_floor"]) ** (gamma - 1)
    grid = np.linspace(-1, 1, cfg["n_centres"])
    b = cfg["width"] * (grid[1] - grid[0])

    def g(x):
        return np.exp(-((x[:, None] - grid) ** 2) / (2 * b * b))

    h = (g(e / cfg["e_range"])[:, :, None] * g(de / cfg["de_range"])[:, None, :]).reshape(
        e.size, -1)
    return s, n_bar, h


CFG = dict(p=5, q=3, beta=25.0, n_floor=0.1, n_centres=5, width=1.0, e_range=0.05,
           de_range=0.5, gain=3.0e6, sigma=1.0e-5, noise_ref=5.0e-3, noise_tau=0.01)


def test_nn_ntsmc_weight_law_sigma_modification_and_noise_aware_rate():
    env, on, still, e, de = _obs_with_error(0.004, 0.03)
    try:
        pol = make_policy("nn-ntsmc", env, inputs="error", nn_band=None, w_max=1e9, **CFG)
    finally:
        env.close()
    dt = pol.dt
    assert dt == pytest.approx(1 / 500)
    rate0 = dt * CFG["gain"]  # Γ Δt ("error" inputs: the stated Γ is the applied one)
    ema = dt / CFG["noise_tau"]
    nref2 = CFG["noise_ref"] ** 2
    s1, n1, h1 = _by_hand(CFG, dt, e, de)
    # step 1 (episode start: no Δs yet, full rate), from Ŵ = 0
    pol.predict(on)
    w1 = rate0 * (n1 * s1)[:, None] * h1
    np.testing.assert_allclose(pol.weights[0], w1, rtol=1e-9, atol=1e-12 * np.abs(w1).max())
    assert np.abs(w1).max() > 1e-3
    # step 2 on the reference: s = 0, no learning term; σ-modification decays Ŵ at the
    # noise-reduced rate Γ_i = Γ / (1 + σ̂²/s_ref²), σ̂² = ema·(0 − s1)²
    pol.predict(still)
    ds2 = ema * s1**2
    rate2 = rate0 * nref2 / (ds2 + nref2)
    w2 = (1 - rate2 * CFG["sigma"])[:, None] * w1
    np.testing.assert_allclose(pol.weights[0], w2, rtol=1e-9)
    assert np.all(rate2 < 0.99 * rate0)  # the noise estimate did slow the learning
    # step 3 back off the surface: decay and the learning term at the new rate
    pol.predict(on)
    ds2 = ds2 + ema * (s1**2 - ds2)
    rate3 = rate0 * nref2 / (ds2 + nref2)
    w3 = (1 - rate3 * CFG["sigma"])[:, None] * w2 + rate3[:, None] * (n1 * s1)[:, None] * h1
    np.testing.assert_allclose(pol.weights[0], w3, rtol=1e-9)


def test_nn_ntsmc_without_sigma_or_noise_rate_is_the_plain_gradient_law():
    env, on, still, e, de = _obs_with_error(0.004, 0.03)
    try:
        pol = make_policy("nn-ntsmc", env, inputs="error", nn_band=None, w_max=1e9,
                          **{**CFG, "sigma": 0.0, "noise_ref": None})
    finally:
        env.close()
    s1, n1, h1 = _by_hand(CFG, pol.dt, e, de)
    w1 = pol.dt * CFG["gain"] * (n1 * s1)[:, None] * h1
    pol.predict(on)
    pol.predict(still)  # s = 0 and σ = 0: Ŵ unchanged
    np.testing.assert_allclose(pol.weights[0], w1, rtol=1e-9)
    pol.predict(on)  # the full rate again, whatever Δs was
    np.testing.assert_allclose(pol.weights[0], 2 * w1, rtol=1e-9)


# ------------------------------------------------------------------ optimizers
def shifted_sphere(x: np.ndarray) -> float:
    """Module level (picklable for the process pool)."""
    return float(np.sum((np.asarray(x) - 0.3) ** 2) + 0.1 * np.sin(5 * np.asarray(x)).sum())


def _vectorized(x: np.ndarray) -> np.ndarray:
    return np.array([shifted_sphere(xi) for xi in x])


@pytest.mark.parametrize("method", METHOD_NAMES)
def test_vectorized_equals_one_point_at_a_time(method: str) -> None:
    kw = dict(method=method, n_agents=6, max_iter=6, seed=7)
    scalar = minimize(shifted_sphere, [(-2, 2)] * 3, **kw)
    vector = minimize(_vectorized, [(-2, 2)] * 3, vectorized=True, **kw)
    assert scalar.history == vector.history and scalar.nfev == vector.nfev == 36
    np.testing.assert_array_equal(scalar.x, vector.x)
    assert scalar.fun == vector.fun == shifted_sphere(scalar.x)


@pytest.mark.parametrize("method", METHOD_NAMES)
def test_serial_equals_process_pool(method: str) -> None:
    kw = dict(method=method, n_agents=6, max_iter=4, seed=5)
    serial = minimize(shifted_sphere, [(-2, 2)] * 3, **kw)
    parallel = minimize(shifted_sphere, [(-2, 2)] * 3, workers=2, **kw)
    assert serial.history == parallel.history and serial.nfev == parallel.nfev
    np.testing.assert_array_equal(serial.x, parallel.x)
    assert serial.fun == parallel.fun
