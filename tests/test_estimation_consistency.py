"""Estimator consistency against known truth: NEES/NIS of the UKF on the arm with the true
(oracle) covariances. (The tuning's NIS cost, recomputed from the filter's innovations, is
checked in ``test_tuning.py``.)"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from scipy import stats

import ntsmc_gym
from ntsmc_gym.robots import load_robot
from ntsmc_gym.spec import task_spec
from ntsmc_gym.wrappers import OracleUKFObservation

PUMA = load_robot("puma560")
HOME, TAU_MAX, N = PUMA.home, PUMA.torque_limits.astype(float), PUMA.n_joints
DT = 1.0 / 500


def _rest_at_home(t):
    return HOME, np.zeros(N), np.zeros(N)


def _chi2_band(dof_per_sample: int, n_samples: float, p: float = 0.999) -> tuple[float, float]:
    """Two-sided ``p`` band of the mean of ``n_samples`` independent χ²(dof) values."""
    a = (1 - p) / 2
    k = dof_per_sample * n_samples
    return stats.chi2.ppf(a, k) / n_samples, stats.chi2.ppf(1 - a, k) / n_samples


def test_oracle_ukf_on_the_arm_has_chi2_consistent_nees_and_nis():
    """The process noise is made white and known: an OU joint torque with a correlation time
    far below the step (independent per step, std ``frac·τ_max``), one physics step per control
    step, so over a step ``Δq̇ = h M⁻¹ d`` and ``Δq = h Δq̇`` (semi-implicit Euler) and
    ``Q = [[h⁴A, h³A], [h³A, h²A]]``, ``A = M⁻¹ diag(σ²) M⁻¹`` at the (still) home pose. R is
    the true noise variance (oracle). Then NIS ~ χ²(6) (white: the band of the mean of
    independent samples) and NEES ~ χ²(12) (correlated over ~15 steps: the band for 1/15 as
    many independent samples)."""
    frac, h = 0.01, DT
    env = gym.make(ntsmc_gym.ENV_ID, scenario="nominal", trajectory=_rest_at_home,
                   physics_freq=500, control_freq=500, episode_seconds=3.0, noise_std=1e-3,
                   dist_ou=frac, dist_ou_tau=1e-6)
    model = task_spec(env).nominal_model()
    m_inv = np.linalg.inv(model.mass_matrix(HOME))
    a = m_inv @ np.diag((frac * TAU_MAX) ** 2) @ m_inv
    Q = np.block([[h**4 * a, h**3 * a], [h**3 * a, h**2 * a]])
    est = OracleUKFObservation(env, Q=Q)
    try:
        _, info = est.reset(seed=0)
        nees, nis, nis_direct = [], [], []
        for _ in range(1300):
            ddq = 400.0 * (HOME - info["q"]) - 40.0 * info["dq"]  # keeps the arm near home
            _, _, term, _, info = est.step(model.inverse_dynamics(info["q"], info["dq"], ddq)
                                           / TAU_MAX)
            assert not term
            f = est.ukf
            e = f.x - np.concatenate([info["q"], info["dq"]])
            nees.append(e @ np.linalg.solve(f.P, e))
            nis.append(f.nis)
            nis_direct.append(f.y @ np.linalg.solve(f.S, f.y))
            np.testing.assert_allclose(np.diag(f.R), info["noise_std"] ** 2, rtol=1e-12)
        assert np.max(np.abs(info["q"] - HOME)) < 2e-3  # M(q) stayed the home one
    finally:
        est.close()
    burn = 300  # P0 (velocity std 1 rad/s against a true 0) is forgotten by then
    nees, nis = np.array(nees[burn:]), np.array(nis[burn:])
    np.testing.assert_allclose(nis, nis_direct[burn:], rtol=1e-9)
    lo, hi = _chi2_band(N, nis.size)
    assert lo < nis.mean() < hi, (nis.mean(), lo, hi)
    lo, hi = _chi2_band(2 * N, nees.size / 15)
    assert lo < nees.mean() < hi, (nees.mean(), lo, hi)
