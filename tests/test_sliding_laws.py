"""The NTSMC building blocks against the calculus they come from, and NN-NTSMC's weight
projection actually binding (planted-bug checks: each assertion fails if γ is dropped or
inverted in a law, or if the projection is removed)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import ntsmc_gym  # noqa: F401  (registers the env id)
from ntsmc_gym.policies import make_policy
from ntsmc_gym.policies.sliding import ntsmc_equivalent, ntsmc_gain, ntsmc_surface
from ntsmc_gym.rollout import rollout

GAMMA = 5.0 / 3.0
BETA = np.array([4.0, 25.0, 100.0])


@pytest.mark.parametrize("de", [np.array([0.3, -0.07, 1.9]), np.array([-2.5, 0.011, 0.4])])
def test_gain_is_the_derivative_of_the_surface_in_de(de: np.ndarray) -> None:
    # ds/dė of s = e + β⁻¹ sig^γ(ė), by central differences (the surface is smooth for ė ≠ 0)
    h = 1e-6
    numeric = (ntsmc_surface(0.0, de + h, BETA, GAMMA)
               - ntsmc_surface(0.0, de - h, BETA, GAMMA)) / (2 * h)
    np.testing.assert_allclose(ntsmc_gain(de, BETA, GAMMA), numeric, rtol=1e-6)
    # and the closed form, written out independently: (p/q) β⁻¹ |ė|^(p/q − 1)
    np.testing.assert_allclose(ntsmc_gain(de, BETA, GAMMA),
                               (5 / 3) / BETA * np.abs(de) ** (2 / 3), rtol=1e-12)


@pytest.mark.parametrize("de", [np.array([0.3, -0.07, 1.9]), np.array([-2.5, 0.011, 0.4])])
def test_equivalent_control_holds_the_surface(de: np.ndarray) -> None:
    # on a double integrator with q̈_d = 0, ë = −a_eq must give ṡ = ė + N(ė) ë = 0
    s_dot = de + ntsmc_gain(de, BETA, GAMMA) * -ntsmc_equivalent(de, BETA, GAMMA)
    np.testing.assert_allclose(s_dot, 0.0, atol=1e-12)
    np.testing.assert_allclose(ntsmc_equivalent(de, BETA, GAMMA),
                               BETA * 0.6 * np.sign(de) * np.abs(de) ** (1 / 3), rtol=1e-12)


def test_nn_weight_projection_binds_and_holds() -> None:
    # a tight bound (the default 500 rad/s² never binds in a short run): every joint's ‖Ŵ_i‖
    # must end at most w_max, and the bound must actually be reached
    w_max = 0.05
    env = gym.make("ntsmc_gym/ArmTracking-v0", measure_velocity=True, scenario="disturbance",
                   initial_error=0.02, episode_seconds=0.2)
    pol = make_policy("nn-ntsmc", env, w_max=w_max)
    rollout(env, pol, seed=0)
    env.close()
    norms = np.linalg.norm(pol.weights, axis=-1)
    assert norms.max() <= w_max * (1 + 1e-12), norms
    assert norms.max() >= 0.99 * w_max, norms  # it bound, so the test sees the projection
