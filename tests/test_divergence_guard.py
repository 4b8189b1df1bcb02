"""The divergence guard of the Sage-Husa estimators (ntsmc_gym/filters/guard.py) and the
Sage-Husa Q-and-R estimator (SageHusaQRBank), on a one-joint linear problem where the
divergence is known in closed form, and on the arm observers.

The problem: a double integrator ``[q, dq]`` at 500 Hz, measured ``q`` (std 1 mrad), driven by
white acceleration of std ``sigma_a = 2 rad/s^2`` (the filter's Q) plus, from step 200, an
unmodelled constant acceleration ``a``. The guard's theory (module doc of filters.guard): the
innovation-form Sage-Husa R has no fixed point when ``a^2 >= sigma_a^2``; ``a = 6`` is far past
it (the unguarded R runs away by orders of magnitude and the estimate with it), ``a = 0`` is
the well-modelled case.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import ntsmc_gym
from ntsmc_gym.filters import DivergenceGuard, SageHusaBank, SageHusaQRBank, UKFBank
from ntsmc_gym.filters.guard import as_guard
from ntsmc_gym.policies import make_policy
from ntsmc_gym.rollout import make_env, make_vector_env, rollout
from ntsmc_gym.wrappers import chi2_quantile, make_observer, make_vector_observer

DT, SIG_A, SIG_V = 0.002, 2.0, 1e-3


def _fx(X: np.ndarray, u: object) -> np.ndarray:
    out = np.empty_like(X)
    out[:, 0] = X[:, 0] + DT * X[:, 1]
    out[:, 1] = X[:, 1]
    return out


def _Q(sig_a: float = SIG_A) -> np.ndarray:
    g = np.array([0.5 * DT**2, DT])
    return sig_a**2 * np.outer(g, g)


def _simulate(steps: int, a: list[float], seed: int = 0, onset: int = 200):
    """True states (steps, B, 2) and measurements (steps, B, 1), row b with acceleration a[b]."""
    a = np.asarray(a, dtype=float)
    rng = np.random.default_rng(seed)
    x, xs, zs = np.zeros((a.size, 2)), [], []
    for k in range(steps):
        acc = SIG_A * rng.standard_normal(a.size) + (a if k >= onset else 0.0)
        x = np.stack([x[:, 0] + DT * x[:, 1] + 0.5 * DT**2 * acc, x[:, 1] + DT * acc], axis=1)
        xs.append(x)
        zs.append(x[:, :1] + SIG_V * rng.standard_normal((a.size, 1)))
    return np.array(xs), np.array(zs)


def _estimator(guard, cls=SageHusaBank, **kw):
    return cls(0.99, prior_count=20, nis_clip=chi2_quantile(1), guard=guard, **kw)


def _run(zs: np.ndarray, est, R0: float = SIG_V**2, Q: np.ndarray | None = None):
    """Filter every row of ``zs``: estimates (steps, B, 2), R (steps, B), the bank."""
    steps, B, _ = zs.shape
    bank = UKFBank(_fx, B, _Q() if Q is None else Q, np.array([[R0]]), np.zeros(2),
                   np.diag([R0, 1.0]), noise_estimator=est)
    xh, rh = [], []
    for z in zs:
        assert not bank.predict(None).any() and not bank.update(z).any()
        xh.append(bank.x.copy())
        rh.append(bank.R[:, 0, 0].copy())
    return np.array(xh), np.array(rh), bank


@pytest.fixture(scope="module")
def three_rows():
    """Rows 0 and 2 well modelled, row 1 with the unmodelled acceleration (4000 steps)."""
    xs, zs = _simulate(4000, [0.0, 6.0, 0.0])
    return xs, zs, _run(zs, _estimator(None)), _run(zs, _estimator(True))


def test_the_guard_trips_on_an_unmodelled_torque_and_keeps_the_estimate_bounded(three_rows):
    xs, _, (x_off, r_off, _), (x_on, r_on, bank) = three_rows
    err_off = np.abs(x_off[1000:, 1, 0] - xs[1000:, 1, 0])
    err_on = np.abs(x_on[1000:, 1, 0] - xs[1000:, 1, 0])
    # unguarded: R runs away (the theory: no fixed point for a^2 = 9 sigma_a^2) and q drifts
    assert r_off[-1, 1] > 1e4 * SIG_V**2 and err_off.max() > 1.0
    # guarded: it tripped, R stayed within 30x of the truth and q within 10 mrad
    guard = bank.noise_estimator.guard
    assert guard.n_trips[1] >= 1
    assert r_on[:, 1].max() < 30 * SIG_V**2 and err_on.max() < 0.01
    assert guard.q_scale[1, 0] >= 9.0  # Q took the blame: sigma_a grew by >= 3


def test_the_guard_never_trips_on_a_well_modelled_filter_and_changes_nothing(three_rows):
    _, _, (x_off, r_off, _), (x_on, r_on, bank) = three_rows
    assert bank.noise_estimator.guard.n_trips[[0, 2]].tolist() == [0, 0]
    for row in (0, 2):  # bit for bit: the guard only reads these rows
        np.testing.assert_array_equal(x_on[:, row], x_off[:, row])
        np.testing.assert_array_equal(r_on[:, row], r_off[:, row])
    np.testing.assert_array_equal(bank.Q[[0, 2]], np.stack([_Q(), _Q()]))


def test_a_row_of_a_guarded_bank_equals_a_guarded_bank_of_one(three_rows):
    _, zs, _, (x_on, r_on, bank) = three_rows
    for row in range(3):
        x1, r1, b1 = _run(zs[:, row : row + 1], _estimator(True))
        np.testing.assert_array_equal(x1[:, 0], x_on[:, row])
        np.testing.assert_array_equal(r1[:, 0], r_on[:, row])
        np.testing.assert_array_equal(b1.Q[0], bank.Q[row])
        assert b1.noise_estimator.guard.n_trips[0] == bank.noise_estimator.guard.n_trips[row]


def test_the_r_range_bound_and_the_reset():
    _, zs = _simulate(3000, [6.0])
    # a range of 2x R(reset) is left early: tripped, R never above the bound after a trip
    guard = DivergenceGuard(max_r_ratio=2.0, growth=1e6)  # only the range can trip
    _, rh, bank = _run(zs, _estimator(guard))
    est = bank.noise_estimator
    assert est.guard.n_trips[0] >= 1 and rh.max() <= 2.0 * SIG_V**2 * (1 + 1e-12)
    bank.reset(None, np.zeros(2), np.eye(2))  # the reset restarts the guard's statistics
    assert est.guard.n_trips[0] == 0 and est.guard.q_scale[0, 0] == 1.0
    assert est.guard.lag1[0, 0] == 0.0


def test_guard_options_and_validation():
    assert as_guard(True) == DivergenceGuard() and as_guard(False) is None
    assert as_guard(DivergenceGuard(enabled=False)) is None and as_guard(None) is None
    assert SageHusaBank(0.99).guard is None
    assert SageHusaBank(0.99, guard=DivergenceGuard(q_gain=8.0)).guard.params.q_gain == 8.0
    for kw, match in [({"growth": 0.5}, "growth must be"), ({"boundary": 0.0}, "boundary"),
                      ({"q_gain": float("nan")}, "q_gain"), ({"enabled": 1}, "enabled"),
                      ({"clip_quantile": 1.0}, "clip_quantile"), ({"memory": 1.0}, "memory"),
                      ({"max_r_ratio": True}, "max_r_ratio")]:
        with pytest.raises(ValueError, match=match):
            DivergenceGuard(**kw)
    with pytest.raises(ValueError, match="guard must be True, False or a DivergenceGuard"):
        SageHusaBank(0.99, guard="on")
    with pytest.raises(ValueError, match="means must be one of"):
        SageHusaQRBank(0.99, means="x")
    with pytest.raises(ValueError, match="q_form must be"):
        SageHusaQRBank(0.99, q_form="diag")


# ------------------------------------------------------------------ Sage-Husa Q and R
@pytest.mark.parametrize(("q_form", "factor"), [("scaled", 1.3), ("full", 3.0)])
def test_sage_husa_qr_estimates_r_on_a_stationary_case(q_form, factor):
    """No unmodelled torque; R started 4x too large and 4x too small, Q right: R converges
    to within ``factor`` (within 30 % with the arm's scaled Q; the original full-matrix form
    wanders more: Q's position entries are free). R carries ~1 - alpha of the innovation
    variance, so it is identified; Q is not (the Sage-Husa Q and R updates are driven by the
    same residual, docs/estimation.md), it stays positive semi-definite and bounded."""
    _, zs = _simulate(8000, [0.0, 0.0], seed=1)
    est = _estimator(None, SageHusaQRBank, means="none", q_form=q_form)
    bank = UKFBank(_fx, 2, _Q(), np.stack([[[4 * SIG_V**2]], [[0.25 * SIG_V**2]]]),
                   np.zeros(2), np.diag([SIG_V**2, 1.0]), noise_estimator=est)
    rh = []
    for z in zs:
        bank.predict(None)
        bank.update(z)
        rh.append(bank.R[:, 0, 0].copy())
        assert np.all(np.linalg.eigvalsh(bank.Q) > -1e-18)
    ratio = np.mean(rh[4000:], axis=0) / SIG_V**2
    assert np.all(ratio < factor) and np.all(ratio > 1.0 / factor), ratio
    assert np.all(np.isfinite(bank.Q)) and bank.q_mean is None and bank.r_mean is None
    if q_form == "scaled":  # Q keeps the designer's shape, its level within the bounds
        scale = bank.Q[:, 1, 1] / _Q()[1, 1]
        np.testing.assert_allclose(bank.Q, scale[:, None, None] * _Q()[None], rtol=1e-12)
        assert np.all(scale >= 0.1) and np.all(scale <= 100.0)


def test_sage_husa_qr_process_mean_learns_an_unmodelled_acceleration():
    """a = 6 rad/s^2: the process-noise mean (means="q") converges to the velocity change
    a dt per step, Q grows instead of R, and the estimate stays within a few mrad."""
    xs, zs = _simulate(6000, [6.0], seed=2)
    x, rh, bank = _run(zs, _estimator(None, SageHusaQRBank, means="q", q_form="scaled"))
    assert bank.q_mean[0, 1] == pytest.approx(6.0 * DT, rel=0.2)
    assert 0.5 < rh[-1, 0] / SIG_V**2 < 2.0 and bank.Q[0, 1, 1] > 10 * _Q()[1, 1]
    assert np.abs(x[1000:, 0, 0] - xs[1000:, 0, 0]).max() < 0.005
    # the means wait out the start (mean_delay = 1 / (1 - b) steps) and restart at a reset
    bank.reset(None, np.zeros(2), np.eye(2))
    assert np.all(bank.q_mean == 0.0)


def test_sage_husa_qr_with_the_measurement_mean_calls_the_torque_a_sensor_offset():
    """means="r" (the other half of Sage and Husa's form): the innovation's mean goes into
    r_hat, the estimate is left biased by the lag instead (why the arm uses means="q")."""
    xs, zs = _simulate(6000, [6.0], seed=2)
    xq, _, _ = _run(zs, _estimator(None, SageHusaQRBank, means="q", q_form="scaled"))
    xr, _, bank = _run(zs, _estimator(None, SageHusaQRBank, means="r", q_form="scaled"))
    assert bank.r_mean is not None and bank.q_mean is None
    bias_q = abs(np.mean(xq[3000:, 0, 0] - xs[3000:, 0, 0]))
    bias_r = abs(np.mean(xr[3000:, 0, 0] - xs[3000:, 0, 0]))
    assert bias_r > 3 * bias_q


# ------------------------------------------------------------------ the arm observers
X3 = {"dist_sine": 0.06, "dist_step": 0.06, "dist_ou": 0.06, "ee_force": (0.0, 0.0, -30.0)}


def test_the_arm_adaptive_ukf_survives_tripled_disturbances():
    """PUMA ``full`` with every disturbance x3, CTC, 2.5 s: the unguarded Sage-Husa R runs
    away (estimate off by several cm), the guarded one trips and stays within 3x the oracle."""
    def qhat_rmse(observer, **options):
        venv = make_vector_env("puma560", "full", "none", num_envs=2, episode_seconds=2.5,
                               **X3)
        env = make_vector_observer(venv, observer, **options)
        try:
            traces = rollout(env, make_policy("ctc", env), seed=[1, 2])
            return np.mean([np.sqrt(np.mean((t.q_hat - t.q) ** 2)) for t in traces])
        finally:
            env.close()

    oracle, off, on = (qhat_rmse("oracle"), qhat_rmse("adaptive"),
                       qhat_rmse("adaptive", guard=True))
    assert off > 10 * oracle and on < 3 * oracle


def test_the_arm_record_carries_the_guard_and_adaptive_qr_is_registered():
    env = make_observer(gym.make(ntsmc_gym.ENV_ID, scenario="full", episode_seconds=0.02),
                        "adaptive", guard=True)
    obs, info = env.reset(seed=0)
    obs, *_, info = env.step(np.zeros(6))
    ukf = info["ukf"]
    assert not ukf["guard_tripped"] and ukf["guard_trips"] == 0
    assert ukf["guard_q_scale"].shape == (6,)
    env.close()
    env = make_env("puma560", "full", "adaptive-qr", episode_seconds=0.02)
    core = env.get_wrapper_attr("core")
    assert isinstance(core.bank.noise_estimator, SageHusaQRBank)
    assert core.bank.noise_estimator.q_form == "scaled" and core.guard is not None
    env.close()
    base = gym.make(ntsmc_gym.ENV_ID)
    env = make_observer(base, "adaptive")  # off by default (the committed study's filter)
    _, info = env.reset(seed=0)
    assert "guard_trips" not in info["ukf"] and env.get_wrapper_attr("core").guard is None
    with pytest.raises(ValueError, match="noise_means='q' needs adapt='QR'"):
        make_observer(base, "adaptive", noise_means="q")
    with pytest.raises(ValueError, match="adapt='QR' needs covariances='adaptive'"):
        make_observer(base, "fixed", adapt="QR")
    env.close()
