"""The episode metrics on signals whose values are known in closed form (sinusoids of known
power, ramps, hand-summed torque variations), plus their input validation. Written to kill the
mutants mutation testing left alive in ``apps/evaluation/metrics.py`` (docs/testing.md)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ntsmc_gym.apps.evaluation.metrics import (
    HF_CUTOFF_HZ,
    SETTLING_DELTA,
    TRANSIENT_SECONDS,
    chattering,
    chattering_normalized,
    control_effort,
    estimation_bias,
    hf_power_share,
    max_abs_error,
    rmse,
    rmse_per_joint,
    settling_time,
    window_rmse,
)


def test_published_constants():
    assert SETTLING_DELTA == 0.01
    assert TRANSIENT_SECONDS == 1.0
    assert HF_CUTOFF_HZ == 20.0


def test_rmse_of_sinusoids_is_amplitude_over_sqrt2():
    # whole periods: mean(sin^2) = 1/2 exactly (up to round-off)
    t = np.arange(1000) / 1000.0
    e = np.column_stack([0.2 * np.sin(2 * np.pi * 5 * t), 0.05 * np.cos(2 * np.pi * 3 * t)])
    np.testing.assert_allclose(rmse_per_joint(e), [0.2 / math.sqrt(2), 0.05 / math.sqrt(2)],
                               rtol=1e-12)
    assert rmse(e) == pytest.approx(math.sqrt((0.2**2 + 0.05**2) / 4), rel=1e-12)
    assert max_abs_error(-3.0 * np.abs(e)) == pytest.approx(0.6, rel=1e-12)


def test_a_1d_error_is_one_joint():
    e = np.array([3.0, -4.0])
    np.testing.assert_allclose(rmse_per_joint(e), [math.sqrt(12.5)])
    assert rmse(e) == pytest.approx(math.sqrt(12.5))
    assert max_abs_error(e) == 4.0


def test_settling_time_of_a_decaying_error():
    dt = 0.01
    # |e| = 0.1 exp(-t): inside 0.01 for t > ln 10 = 2.3026 s -> first sample 2.31 s
    t = np.arange(500) * dt
    e = np.column_stack([0.1 * np.exp(-t), 0.001 * np.ones_like(t)])
    assert settling_time(e, dt) == pytest.approx(2.31, abs=1e-9)
    # exactly on the band counts as inside (<= delta)
    f = np.array([[0.5], [0.02], [0.01], [0.0]])
    assert settling_time(f, 1.0, delta=0.01) == 2.0
    # inside from the start
    assert settling_time(np.zeros((5, 2)), 0.1) == 0.0
    # last sample outside: the duration (T-1) dt, or inf
    g = np.array([[0.0], [0.0], [1.0]])
    assert settling_time(g, 0.5) == 1.0
    assert settling_time(g, 0.5, cap=False) == math.inf
    # the default band is SETTLING_DELTA
    h = np.array([[0.0105], [0.0095], [0.0]])
    assert settling_time(h, 1.0) == 1.0
    assert settling_time(h, 1.0, delta=0.011) == 0.0


@pytest.mark.parametrize("delta", [0.0, -1.0, np.nan, np.inf])
def test_settling_band_must_be_positive_and_finite(delta):
    with pytest.raises(ValueError, match=f"delta must be positive \\(rad\\), got {delta!r}"):
        settling_time(np.zeros((3, 1)), 0.1, delta=delta)


def test_effort_is_the_integral_of_squared_torque():
    tau = np.array([[1.0, 2.0], [3.0, -1.0]])
    assert control_effort(tau, 0.5) == pytest.approx((1 + 4 + 9 + 1) * 0.5)


def test_chattering_is_the_total_variation_per_second():
    tau = np.array([[0.0, 1.0], [2.0, 1.0], [1.0, 4.0]])  # |dtau| = 2 + 1 + 0 + 3 = 6
    assert chattering(tau, 0.1) == pytest.approx(6 / (3 * 0.1))
    assert chattering(np.ones((1, 3)), 0.1) == 0.0  # a single sample has no variation
    assert chattering(np.array([[0.0], [3.0]]), 0.5) == pytest.approx(3.0 / (2 * 0.5))
    lim = np.array([2.0, 3.0])
    # per joint: (2 + 1) / (2 * 3 * 0.1) = 5, (0 + 3) / (3 * 3 * 0.1) = 10/3; mean
    assert chattering_normalized(tau, 0.1, lim) == pytest.approx((5 + 10 / 3) / 2)
    assert chattering_normalized(np.ones((1, 2)), 0.1, lim) == 0.0


def test_chattering_of_a_square_wave():
    # +-A toggling every step: |dtau| = 2A per step, K steps -> 2A (K - 1) / (K dt)
    K, A, dt = 100, 3.0, 0.002
    tau = (A * (-1.0) ** np.arange(K))[:, None]
    assert chattering(tau, dt) == pytest.approx(2 * A * (K - 1) / (K * dt))
    assert chattering_normalized(tau, dt, [A]) == pytest.approx(2 * (K - 1) / (K * dt))


def test_hf_share_of_two_tones_is_their_power_ratio():
    dt, K = 0.002, 1000  # 2 s at 500 Hz: both tones fall on FFT bins
    t = np.arange(K) * dt
    low = 3.0 * np.sin(2 * np.pi * 2.0 * t)   # 2 Hz, power 9/2
    high = 1.0 * np.sin(2 * np.pi * 50.0 * t)  # 50 Hz, power 1/2
    tau = np.column_stack([low + high + 7.0, np.zeros(K)])  # a mean is removed first
    share = hf_power_share(tau, dt, [10.0, 5.0])
    assert share == pytest.approx(0.5 / (0.5 + 4.5), rel=1e-9)
    # the cutoff decides: above 50 Hz nothing is high-frequency, below 2 Hz everything
    assert hf_power_share(tau, dt, [10.0, 5.0], cutoff_hz=60.0) == pytest.approx(0.0, abs=1e-12)
    assert hf_power_share(tau, dt, [10.0, 5.0], cutoff_hz=1.0) == pytest.approx(1.0, rel=1e-9)
    # a tone exactly at the cutoff is not above it
    assert hf_power_share(tau, dt, [10.0, 5.0], cutoff_hz=50.0) == pytest.approx(0.0, abs=1e-12)


def test_hf_share_pools_joints_after_normalising_by_the_limit():
    dt, K = 0.002, 1000
    t = np.arange(K) * dt
    # joint 0: low tone of amplitude 10 on a limit of 10; joint 1: high tone 1 on limit 1
    tau = np.column_stack([10.0 * np.sin(2 * np.pi * 2 * t), np.sin(2 * np.pi * 50 * t)])
    assert hf_power_share(tau, dt, [10.0, 1.0]) == pytest.approx(0.5, rel=1e-9)
    assert hf_power_share(tau, dt, [1.0, 1.0]) == pytest.approx(1 / 101, rel=1e-9)


def test_hf_share_degenerate_inputs_are_zero():
    assert hf_power_share(np.ones((50, 2)) * 4.0, 0.01, [1.0, 1.0]) == 0.0  # constant
    tau3 = np.array([[0.0], [1.0], [-1.0]])
    assert hf_power_share(tau3, 0.001, [1.0]) == 0.0  # fewer than 4 samples
    tau4 = np.array([[1.0], [-1.0], [1.0], [-1.0]])  # Nyquist tone, 4 samples
    assert hf_power_share(tau4, 0.001, [1.0]) == pytest.approx(1.0)


@pytest.mark.parametrize("cutoff", [0.0, -5.0, np.nan])
def test_hf_cutoff_is_validated(cutoff):
    with pytest.raises(ValueError, match=f"cutoff_hz must be positive, got {cutoff!r}"):
        hf_power_share(np.zeros((8, 1)), 0.01, [1.0], cutoff_hz=cutoff)


@pytest.mark.parametrize("lim", [[1.0], [1.0, 0.0], [1.0, -2.0], [1.0, np.inf], [[1.0, 2.0, 3.0]]])
def test_torque_limits_are_validated(lim):
    with pytest.raises(ValueError, match=r"tau_max must be 2 positive torque limits \(N·m\), got"):
        chattering_normalized(np.zeros((3, 2)), 0.1, lim)
    with pytest.raises(ValueError, match="tau_max must be 2 positive torque limits"):
        hf_power_share(np.zeros((8, 2)), 0.1, lim)


def test_torque_limits_may_be_given_as_a_column():
    tau = np.array([[0.0, 1.0], [2.0, 1.0], [1.0, 4.0]])
    assert chattering_normalized(tau, 0.1, np.array([[2.0], [3.0]])) == pytest.approx(
        chattering_normalized(tau, 0.1, [2.0, 3.0]))


def test_window_rmse_selects_the_half_open_window():
    dt = 0.5
    e = np.array([[1.0], [2.0], [3.0], [4.0]])  # t = 0, 0.5, 1.0, 1.5
    assert window_rmse(e, dt, 0.0, 1.0) == pytest.approx(math.sqrt((1 + 4) / 2))
    assert window_rmse(e, dt, 1.0) == pytest.approx(math.sqrt((9 + 16) / 2))
    assert window_rmse(e, dt, 0.5, 1.5) == pytest.approx(math.sqrt((4 + 9) / 2))
    assert math.isnan(window_rmse(e, dt, 5.0))
    assert math.isnan(window_rmse(e, dt, 0.2, 0.4))
    # sample times k*dt with rounding (0.1 * 3 = 0.30000000000000004) still belong to [0.3, .)
    f = np.arange(1.0, 6.0)[:, None]
    assert window_rmse(f, 0.1, 0.3) == pytest.approx(math.sqrt((16 + 25) / 2))
    assert window_rmse(f, 0.1, 0.0, 0.3) == pytest.approx(math.sqrt((1 + 4 + 9) / 3))


def test_estimation_bias_is_the_largest_mean_error():
    x = np.full((4, 2), 10.0)
    # errors x_hat - x: means 0.5 and -2 per joint
    x_hat = x + np.array([[1.0, -3.0], [1.0, -1.0], [-1.0, -2.0], [1.0, -2.0]])
    assert estimation_bias(x_hat, x) == pytest.approx(2.0)
    assert estimation_bias(x, x_hat) == pytest.approx(2.0)
    with pytest.raises(ValueError, match=r"x_hat - x must have shape \(T, n\)"):
        estimation_bias(np.zeros((2, 2, 2)), np.zeros((2, 2, 2)))
    assert estimation_bias(x_hat[:, :1], x[:, :1]) == pytest.approx(0.5)
    assert estimation_bias(np.array([[np.nan, 0.0]]), np.zeros((1, 2))) == math.inf
    assert estimation_bias(np.array([[np.inf, 0.0]]), np.zeros((1, 2))) == math.inf


@pytest.mark.parametrize("dt", [0.0, -0.01, np.nan, np.inf])
def test_time_step_is_validated_by_every_metric_that_uses_it(dt):
    msg = f"dt must be a positive time step \\(s\\), got {dt!r}"
    e = np.zeros((5, 2))
    for call in (lambda: settling_time(e, dt), lambda: control_effort(e, dt),
                 lambda: chattering(e, dt), lambda: chattering_normalized(e, dt, [1, 1]),
                 lambda: hf_power_share(e, dt, [1, 1]), lambda: window_rmse(e, dt, 0.0)):
        with pytest.raises(ValueError, match=msg):
            call()


@pytest.mark.parametrize("bad,what", [(np.zeros((0, 2)), "shape"), (np.zeros((2, 2, 2)), "shape"),
                                      (np.array([[0.0, np.nan]]), "nonfinite"),
                                      (np.array([[np.inf]]), "nonfinite")])
def test_arrays_are_validated_by_name(bad, what):
    if what == "shape":
        msg = r"must have shape \(T, n\) with T >= 1, got " + re_shape(bad.shape)
    else:
        msg = "contains non-finite values"
    with pytest.raises(ValueError, match="e " + msg):
        rmse(bad)
    with pytest.raises(ValueError, match="e " + msg):
        rmse_per_joint(bad)
    with pytest.raises(ValueError, match="e " + msg):
        max_abs_error(bad)
    with pytest.raises(ValueError, match="tau " + msg):
        control_effort(bad, 0.1)
    with pytest.raises(ValueError, match="tau " + msg):
        chattering(bad, 0.1)


def re_shape(shape: tuple) -> str:
    return str(shape).replace("(", r"\(").replace(")", r"\)")
