"""Numerical contracts of the filter building blocks, checked against the math they implement
(closed-form weights, exact Kalman equations, hand-computed covariances), not against the
code's own output. Written to kill the mutants mutation testing left alive (docs/testing.md).
"""

from __future__ import annotations

import numpy as np
import pytest

from ntsmc_gym.filters import (
    FilterNumericalError,
    InnovationMatchingEstimator,
    MerweScaledSigmaPoints,
    SageHusaNoiseEstimator,
    UnscentedKalmanFilter,
    chol_solve,
    cholesky_jitter,
    floor_eigenvalues,
)
from ntsmc_gym.filters.linalg import (
    as_covariance,
    as_vector,
    chol_upper_jitter,
    is_positive_definite,
    symmetrize,
)

RNG = np.random.default_rng(1234)


def _spd(n: int, seed: int = 0) -> np.ndarray:
    a = np.random.default_rng(seed).standard_normal((n, n))
    return a @ a.T + n * np.eye(n)


# ---------------------------------------------------------------- sigma points
@pytest.mark.parametrize("n,alpha,beta,kappa", [(3, 0.6, 2.0, 0.0), (2, 0.5, 0.0, 1.0),
                                                (4, 1.0, 3.0, -1.0)])
def test_merwe_weights_follow_the_closed_form(n, alpha, beta, kappa):
    # Van der Merwe (2004): lambda = alpha^2 (n + kappa) - n
    lam = alpha**2 * (n + kappa) - n
    pts = MerweScaledSigmaPoints(n, alpha=alpha, beta=beta, kappa=kappa)
    Wm, Wc = pts.weights()
    assert Wm.shape == Wc.shape == (2 * n + 1,)
    assert pts.num_sigmas() == 2 * n + 1
    np.testing.assert_allclose(Wm[0], lam / (n + lam), rtol=1e-12)
    np.testing.assert_allclose(Wc[0], lam / (n + lam) + 1 - alpha**2 + beta, rtol=1e-12)
    np.testing.assert_allclose(Wm[1:], 1.0 / (2 * (n + lam)), rtol=1e-12)
    np.testing.assert_allclose(Wc[1:], 1.0 / (2 * (n + lam)), rtol=1e-12)
    np.testing.assert_allclose(Wm.sum(), 1.0, rtol=1e-12)
    assert pts.lambda_ == pytest.approx(lam, rel=1e-12, abs=1e-12)
    assert pts.scale == pytest.approx(n + lam, rel=1e-12)
    # weights() hands out copies: writing into them leaves the generator untouched
    Wm[:] = 0.0
    assert pts.weights()[0][0] == pytest.approx(lam / (n + lam), rel=1e-12, abs=1e-15)


def test_sigma_points_reproduce_mean_and_covariance_and_are_symmetric():
    n = 3
    pts = MerweScaledSigmaPoints(n, alpha=0.7)
    x, P = np.array([0.5, -1.0, 2.0]), _spd(n, 3)
    X = pts.sigma_points(x, P)
    assert X.shape == (2 * n + 1, n)
    np.testing.assert_array_equal(X[0], x)
    # x + c_k and x - c_k, c_k^T c_k summing to (n + lambda) P
    c = X[1 : n + 1] - x
    np.testing.assert_allclose(X[n + 1 :] - x, -c, atol=1e-12)
    np.testing.assert_allclose(c.T @ c, pts.scale * P, rtol=1e-10)
    Wm, Wc = pts.weights()
    mean = Wm @ X
    np.testing.assert_allclose(mean, x, atol=1e-12)
    dev = X - mean
    np.testing.assert_allclose(dev.T @ (Wc[:, None] * dev), P, rtol=1e-9)
    assert pts.last_jitter == 0.0
    # the deviation form gives the same points and exact deviations
    X2, D = pts._points_and_deviations(x, P, "t")
    np.testing.assert_allclose(X2, X, atol=1e-14)
    np.testing.assert_array_equal(D[0], np.zeros(n))
    np.testing.assert_allclose(D, X - x, atol=1e-14)


def test_indefinite_covariance_gets_the_smallest_sufficient_jitter():
    pts = MerweScaledSigmaPoints(2, alpha=1.0)  # scale = n + lambda = 2
    P = np.diag([1.0, -2e-12])  # plain Cholesky fails
    X = pts.sigma_points(np.zeros(2), P)
    a = pts.scale * P
    eps = pts.last_jitter
    # jitter starts at 1e-12 * mean|diag(a)| (~1) and grows by 10: 1e-12 < 4e-12 < 1e-11
    assert eps == pytest.approx(1e-11 * 0.5 * (2.0 + 4e-12), rel=1e-9)
    c = X[1:3]
    np.testing.assert_allclose(c.T @ c, a + eps * np.eye(2), atol=1e-14)
    # a PD matrix afterwards resets the recorded jitter to 0
    pts.sigma_points(np.zeros(2), np.eye(2))
    assert pts.last_jitter == 0.0


@pytest.mark.parametrize("kwargs,match", [
    ({"n": 0}, "n must be a positive integer, got 0"),
    ({"n": 2.5}, "n must be a positive integer, got 2.5"),
    ({"n": 2, "alpha": 0.0}, "alpha must be a positive finite number, got 0.0"),
    ({"n": 2, "alpha": np.inf}, "alpha must be a positive finite number"),
    ({"n": 2, "beta": np.nan}, "beta must be finite, got nan"),
    ({"n": 2, "kappa": -2.0}, r"n \+ kappa > 0, got kappa=-2.0"),
    ({"n": 2, "kappa": np.inf}, "kappa must be finite"),
])
def test_sigma_point_arguments_are_validated_by_name(kwargs, match):
    with pytest.raises(ValueError, match=match):
        MerweScaledSigmaPoints(**kwargs)


def test_sigma_points_accept_limits_and_reject_wrong_shapes():
    MerweScaledSigmaPoints(1)  # n = 1 is allowed
    MerweScaledSigmaPoints(2, kappa=-1.9)  # n + kappa slightly above 0
    pts = MerweScaledSigmaPoints(2)
    with pytest.raises(ValueError, match=r"x must have shape \(2,\), got \(3,\)"):
        pts.sigma_points(np.zeros(3), np.eye(2))
    with pytest.raises(ValueError, match=r"P must have shape \(2, 2\), got \(3, 3\)"):
        pts.sigma_points(np.zeros(2), np.eye(3))
    assert repr(pts) == "MerweScaledSigmaPoints(n=2, alpha=0.6, beta=2.0, kappa=0.0)"


def test_sigma_points_name_the_step_of_an_indefinite_covariance():
    pts = MerweScaledSigmaPoints(2)
    with pytest.raises(FilterNumericalError, match="my_step: P is not positive definite") as ei:
        pts.sigma_points(np.zeros(2), -np.eye(2), step="my_step")
    assert ei.value.step == "my_step" and ei.value.quantity == "P"


# ---------------------------------------------------------------- linalg
def test_filter_numerical_error_message_and_fields():
    err = FilterNumericalError("predict", "P", "is bad")
    assert str(err) == "predict: P is bad"
    assert (err.step, err.quantity) == ("predict", "P")
    assert isinstance(err, FloatingPointError)
    assert str(FilterNumericalError("update", "S")) == "update: S"  # no trailing blank


def test_symmetrize_is_the_mean_with_the_transpose():
    a = np.array([[1.0, 2.0], [4.0, 3.0]])
    np.testing.assert_array_equal(symmetrize(a), [[1.0, 3.0], [3.0, 3.0]])


def test_chol_upper_jitter_on_a_pd_matrix_is_the_exact_factor():
    a = _spd(4, 1)
    u, eps = chol_upper_jitter(a, step="s", quantity="a")
    assert eps == 0.0
    np.testing.assert_allclose(u.T @ u, a, rtol=1e-12)
    np.testing.assert_array_equal(np.tril(u, -1), 0.0)  # upper triangular
    low, eps2 = cholesky_jitter(a, step="s", quantity="a")
    assert eps2 == 0.0
    np.testing.assert_allclose(low @ low.T, a, rtol=1e-12)
    np.testing.assert_array_equal(np.triu(low, 1), 0.0)  # lower triangular
    assert low.flags.c_contiguous


@pytest.mark.parametrize("scale", [1.0, 1e4])
def test_jitter_is_relative_to_the_mean_diagonal_and_grows_by_ten(scale):
    # eigenvalues {2, 0, ...}: singular; rel_eps * s is the first jitter tried
    a = scale * np.array([[1.0, 1.0], [1.0, 1.0]])
    s = scale  # mean |diag|
    u, eps = chol_upper_jitter(a, step="s", quantity="a", rel_eps=1e-8)
    assert eps == pytest.approx(1e-8 * s, rel=1e-9)
    np.testing.assert_allclose(u.T @ u, a + eps * np.eye(2), rtol=1e-10, atol=1e-12 * s)
    # a matrix with eigenvalue -1e-6 s needs a jitter of 1e-5 s (1e-6 is not enough)
    w = np.array([-1e-6, 1.0]) * s
    b = np.diag(w)
    _, eps_b = cholesky_jitter(b, step="s", quantity="b", rel_eps=1e-9, max_rel_eps=1e-3)
    assert eps_b / (0.5 * np.sum(np.abs(w))) == pytest.approx(1e-5, rel=1e-6)


def test_jitter_limit_is_inclusive_and_exceeding_it_names_step_and_eigenvalue():
    b = np.diag([-1e-6, 1.0])  # needs eps > 1e-6 * 0.5000005 ...
    s = 0.5 * (1.0 + 1e-6)
    # ... which 1e-5 * s achieves: max_rel_eps = 1e-5 (equal to the last step) must succeed
    _, eps = chol_upper_jitter(b, step="s", quantity="b", rel_eps=1e-9, max_rel_eps=1e-5)
    assert eps == pytest.approx(1e-5 * s, rel=1e-9)
    with pytest.raises(FilterNumericalError) as ei:
        chol_upper_jitter(b, step="stepname", quantity="Qty", rel_eps=1e-9, max_rel_eps=1e-6)
    msg = str(ei.value)
    assert msg.startswith("stepname: Qty is not positive definite")
    assert "jitter up to 1e-06*0.5" in msg and "min eigenvalue -1e-06" in msg
    # a zero matrix has no scale: jitter relative to 1
    _, eps0 = chol_upper_jitter(np.zeros((2, 2)), step="s", quantity="z", rel_eps=1e-8)
    assert eps0 == pytest.approx(1e-8)


def test_non_finite_input_is_reported_not_factored():
    a = np.eye(2)
    a[0, 1] = a[1, 0] = np.nan
    with pytest.raises(FilterNumericalError, match="st: A contains non-finite values"):
        chol_upper_jitter(a, step="st", quantity="A")
    b = np.diag([np.inf, -1.0])
    with pytest.raises(FilterNumericalError, match="st: B contains non-finite values"):
        chol_upper_jitter(b, step="st", quantity="B", check_finite=False)
    with pytest.raises(FilterNumericalError, match="contains non-finite values"):
        cholesky_jitter(a, step="st", quantity="A")


def test_cholesky_jitter_forwards_its_tolerances():
    a = np.array([[1.0, 1.0], [1.0, 1.0]])
    _, eps = cholesky_jitter(a, step="s", quantity="a", rel_eps=1e-6, max_rel_eps=1e-6)
    assert eps == pytest.approx(1e-6)
    with pytest.raises(FilterNumericalError):
        cholesky_jitter(-np.eye(2), step="s", quantity="a", rel_eps=1e-6, max_rel_eps=1e-3)


def test_chol_solve_solves_with_either_factor_and_any_right_hand_side():
    a = _spd(3, 2)
    b = np.array([1.0, -2.0, 0.5])
    B = np.column_stack([b, 2 * b + 1])
    low = np.linalg.cholesky(a)
    x = chol_solve(low, b)
    assert x.shape == (3,)
    np.testing.assert_allclose(a @ x, b, rtol=1e-10)
    X = chol_solve(low, B)
    assert X.shape == (3, 2)
    np.testing.assert_allclose(a @ X, B, rtol=1e-10)
    np.testing.assert_allclose(chol_solve(low.T.copy(), b, lower=False), x, rtol=1e-10)
    np.testing.assert_allclose(chol_solve(low, [1, -2, 0.5]), x, rtol=1e-12)  # list input


def test_is_positive_definite():
    assert is_positive_definite(np.eye(2))
    assert not is_positive_definite(np.diag([1.0, 0.0]))
    assert not is_positive_definite(np.diag([1.0, -1e-3]))
    assert not is_positive_definite(np.diag([1.0, np.nan]))
    assert is_positive_definite([[2, 0], [0, 3]])  # integer lists


def test_floor_eigenvalues_clips_only_the_small_eigenvalues():
    v = np.array([[np.cos(0.3), -np.sin(0.3)], [np.sin(0.3), np.cos(0.3)]])
    a = v @ np.diag([-2.0, 5.0]) @ v.T
    out = floor_eigenvalues(a, 0.5)
    np.testing.assert_allclose(out, v @ np.diag([0.5, 5.0]) @ v.T, atol=1e-12)
    np.testing.assert_array_equal(out, out.T)
    out2 = floor_eigenvalues(a, np.array([1.0, 6.0]))  # per-eigenvalue floor
    np.testing.assert_allclose(out2, v @ np.diag([1.0, 6.0]) @ v.T, atol=1e-12)


def test_as_vector_validates_by_name():
    np.testing.assert_array_equal(as_vector("x", [1, 2]), [1.0, 2.0])
    assert as_vector("x", [1, 2], 2).dtype == float
    with pytest.raises(ValueError, match=r"myvec must have shape \(3,\), got \(2,\)"):
        as_vector("myvec", [1, 2], 3)
    with pytest.raises(ValueError, match=r"myvec must have shape 1-D, got \(2, 1\)"):
        as_vector("myvec", [[1], [2]])
    with pytest.raises(ValueError, match="myvec contains non-finite values"):
        as_vector("myvec", [1, np.nan])
    src = np.array([1.0, 2.0])
    out = as_vector("x", src)
    out[0] = 9.0
    assert src[0] == 1.0  # a copy


def test_as_covariance_validates_by_name():
    np.testing.assert_array_equal(as_covariance("C", np.eye(2), 2), np.eye(2))
    with pytest.raises(ValueError, match=r"Cov must have shape \(2, 2\), got \(3, 3\)"):
        as_covariance("Cov", np.eye(3), 2)
    with pytest.raises(ValueError, match="Cov contains non-finite values"):
        as_covariance("Cov", np.diag([1.0, np.inf]), 2)
    asym = np.array([[1.0, 0.1], [0.0, 1.0]])
    with pytest.raises(ValueError, match="Cov must be symmetric"):
        as_covariance("Cov", asym, 2)
    # asymmetry within rtol of the largest entry is symmetrized away
    tiny = np.array([[1e6, 1e-3], [0.0, 1e6]])
    out = as_covariance("Cov", tiny, 2)
    np.testing.assert_array_equal(out, out.T)
    assert out[0, 1] == pytest.approx(5e-4)
    with pytest.raises(ValueError, match="Cov must be symmetric"):
        as_covariance("Cov", tiny, 2, rtol=1e-10)
    with pytest.raises(ValueError,
                       match=r"Cov must be positive definite \(smallest eigenvalue -1\)"):
        as_covariance("Cov", np.diag([1.0, -1.0]), 2)
    singular = np.diag([1.0, 0.0])
    with pytest.raises(ValueError, match=r"Cov must be positive definite \(smallest"):
        as_covariance("Cov", singular, 2)
    np.testing.assert_array_equal(as_covariance("Q", singular, 2, semidefinite=True), singular)
    with pytest.raises(ValueError, match="positive definite or positive semi-definite"):
        as_covariance("Q", np.diag([1.0, -1e-3]), 2, semidefinite=True)
    with pytest.raises(ValueError, match="positive semi-definite"):
        as_covariance("Q", np.zeros((2, 2)), 2, semidefinite=True)
    # a negative eigenvalue at the round-off level of the largest one counts as zero
    near = np.diag([1.0, -1e-12])
    as_covariance("Q", near, 2, semidefinite=True)


# ---------------------------------------------------------------- UKF on a scalar linear model
def _scalar_ukf(q=0.1, r=0.5, x0=0.0, p0=2.0, a=0.9, estimator=None, H=None, alpha=1.0):
    def fx(X, u):
        return a * X + (0.0 if u is None else u)

    hx = None if H is not None else (lambda X: 2.0 * X)
    return UnscentedKalmanFilter(fx, hx, MerweScaledSigmaPoints(1, alpha=alpha),
                                 np.array([[q]]), np.array([[r]]), np.array([x0]),
                                 np.array([[p0]]), noise_estimator=estimator, H=H)


@pytest.mark.parametrize("use_H", [False, True])
def test_scalar_linear_ukf_is_the_kalman_filter(use_H):
    # x' = 0.9 x + u + w, z = 2 x + v (H = 2): the unscented transform of a linear map is exact
    a, c, q, r = 0.9, 2.0, 0.1, 0.5
    ukf = _scalar_ukf(q, r, H=np.array([[c]]) if use_H else None)
    x, P = 0.0, 2.0
    for k, (u, z) in enumerate([(0.5, 1.3), (-0.2, 0.4), (0.0, -0.7), (1.0, 2.2)]):
        ukf.predict(u)
        x, P = a * x + u, a * a * P + q
        np.testing.assert_allclose(ukf.x_prior, [x], rtol=1e-12)
        np.testing.assert_allclose(ukf.P_prior, [[P]], rtol=1e-12)
        ukf.update(np.array([z]))
        S = c * c * P + r
        K = P * c / S
        y = z - c * x
        x, P = x + K * y, P - K * S * K
        np.testing.assert_allclose(ukf.x, [x], rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(ukf.P, [[P]], rtol=1e-12)
        np.testing.assert_allclose(ukf.x_post, [x], rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(ukf.P_post, [[P]], rtol=1e-12)
        np.testing.assert_allclose(ukf.S, [[S]], rtol=1e-12)
        np.testing.assert_allclose(ukf.Pzz, [[S - r]], rtol=1e-12)
        np.testing.assert_allclose(ukf.K, [[K]], rtol=1e-12)
        np.testing.assert_allclose(ukf.y, [y], rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(ukf.z_pred, [z - y], rtol=1e-12, atol=1e-14)
        assert ukf.nis == pytest.approx(y * y / S, rel=1e-12)
        np.testing.assert_array_equal(ukf.z, [z])
        assert ukf.n_steps == k + 1
    assert ukf.n_repairs == 0


def test_update_without_predict_draws_from_the_current_state():
    ukf = _scalar_ukf()
    ukf.update(np.array([1.0]))  # prior = (0, 2)
    S = 4 * 2.0 + 0.5
    np.testing.assert_allclose(ukf.x, [2 * 2.0 / S * 1.0], rtol=1e-12)
    x1, P1 = ukf.x.copy(), ukf.P.copy()
    ukf.update(np.array([1.0]))  # a second update conditions on the first posterior
    S2 = 4 * P1[0, 0] + 0.5
    np.testing.assert_allclose(ukf.x, x1 + 2 * P1[0, 0] / S2 * (1.0 - 2 * x1), rtol=1e-12)
    assert ukf.sigmas_h.shape == (3, 1) and ukf.sigmas_f.shape == (3, 1)


def test_step_is_predict_then_update_and_returns_a_copy():
    a, b = _scalar_ukf(), _scalar_ukf()
    out = a.step(np.array([0.3]), 0.1)
    b.predict(0.1)
    b.update(np.array([0.3]))
    np.testing.assert_array_equal(out, b.x)
    out[0] = 99.0
    assert a.x[0] != 99.0


def test_reset_restores_the_initial_state():
    ukf = _scalar_ukf()
    ukf.step(np.array([0.3]))
    ukf.reset(np.array([1.0]), np.array([[3.0]]))
    np.testing.assert_array_equal(ukf.x, [1.0])
    np.testing.assert_array_equal(ukf.P, [[3.0]])
    np.testing.assert_array_equal(ukf.x_post, [1.0])
    np.testing.assert_array_equal(ukf.P_prior, [[3.0]])
    assert ukf.n_steps == 0 and ukf.n_repairs == 0 and np.isnan(ukf.nis)
    assert np.all(np.isnan(ukf.z)) and not np.any(ukf.K) and not np.any(ukf.y)
    assert ukf.S.shape == (1, 1) and ukf.sigmas_f.shape == (3, 1)


def test_unscented_measurement_is_exact_for_linear_maps():
    P = _spd(3, 4)
    x = np.array([0.1, -0.4, 2.0])
    Hm = np.array([[1.0, 2.0, 0.0], [0.0, -1.0, 3.0]])
    lead = np.eye(2, 3)
    for H, hx in ((Hm, lambda X: X @ Hm.T), (lead, lambda X: X[:, :2])):
        for use_H in (False, True):
            ukf = UnscentedKalmanFilter(lambda X, u: X, None if use_H else hx,
                                        MerweScaledSigmaPoints(3), np.eye(3) * 0.01,
                                        np.eye(2), np.zeros(3), np.eye(3),
                                        H=H if use_H else None)
            zm, Pzz = ukf.unscented_measurement(x, P)
            np.testing.assert_allclose(zm, H @ x, rtol=1e-10, atol=1e-12)
            np.testing.assert_allclose(Pzz, H @ P @ H.T, rtol=1e-9)
            np.testing.assert_array_equal(Pzz, Pzz.T)


def test_noise_setters_validate_and_name_the_matrix():
    ukf = _scalar_ukf()
    ukf.Q = np.array([[0.25]])
    np.testing.assert_array_equal(ukf.Q, [[0.25]])
    with pytest.raises(ValueError, match="Q must be positive definite or positive semi"):
        ukf.Q = np.array([[-1.0]])
    with pytest.raises(ValueError, match=r"R must be positive definite \(smallest eigenvalue 0\)"):
        ukf.R = np.array([[0.0]])
    ukf.set_noise("R", np.array([[2.0]]))
    np.testing.assert_array_equal(ukf.R, [[2.0]])
    with pytest.raises(ValueError, match="R must be positive definite"):
        ukf.set_noise("R", np.array([[-2.0]]))
    ukf.set_noise("R", np.array([[-2.0]]), validate=False)  # trusted caller
    np.testing.assert_array_equal(ukf.R, [[-2.0]])
    ukf.set_noise("Q", np.array([[0.3]]), validate=False)
    np.testing.assert_array_equal(ukf.Q, [[0.3]])
    with pytest.raises(ValueError, match="name must be 'Q' or 'R', got 'P'"):
        ukf.set_noise("P", np.eye(1))


def test_constructor_messages_name_the_bad_argument():
    pts = MerweScaledSigmaPoints(2)

    def fx(X, u):
        return X

    def hx(X):
        return X[:, :1]

    good = dict(Q=np.eye(2), R=np.eye(1), x0=np.zeros(2), P0=np.eye(2))
    with pytest.raises(ValueError, match="fx must be callable, got 3"):
        UnscentedKalmanFilter(3, hx, pts, **good)
    with pytest.raises(ValueError, match=r"hx must be callable \(or None with a linear H\)"):
        UnscentedKalmanFilter(fx, None, pts, **good)
    with pytest.raises(ValueError, match=r"points.n \(3\) must equal len\(x0\) \(2\)"):
        UnscentedKalmanFilter(fx, hx, MerweScaledSigmaPoints(3), **good)
    with pytest.raises(ValueError, match=r"R must be a square \(m, m\) matrix, got shape \(1, 2\)"):
        UnscentedKalmanFilter(fx, hx, pts, **{**good, "R": np.ones((1, 2))})
    with pytest.raises(ValueError, match=r"R must be a square .*got shape \(0, 0\)"):
        UnscentedKalmanFilter(fx, hx, pts, **{**good, "R": np.ones((0, 0))})
    with pytest.raises(ValueError, match=r"H must be a finite \(1, 2\) matrix, got shape \(2, 2\)"):
        UnscentedKalmanFilter(fx, None, pts, **good, H=np.eye(2))
    with pytest.raises(ValueError, match=r"H must be a finite \(1, 2\) matrix"):
        UnscentedKalmanFilter(fx, None, pts, **good, H=np.array([[np.nan, 0.0]]))
    with pytest.raises(ValueError, match="P0 must be positive definite"):
        UnscentedKalmanFilter(fx, hx, pts, **{**good, "P0": np.zeros((2, 2))})
    ukf = UnscentedKalmanFilter(fx, hx, pts, **good)
    assert repr(ukf) == ("UnscentedKalmanFilter(dim_x=2, dim_z=1, points=" + repr(pts)
                         + ", noise_estimator=None)")
    assert (ukf.dim_x, ukf.dim_z) == (2, 1)


def test_step_messages_and_state_left_untouched_on_error():
    ukf = _scalar_ukf()
    ukf.step(np.array([0.5]))
    x, P, n = ukf.x.copy(), ukf.P.copy(), ukf.n_steps
    with pytest.raises(ValueError, match=r"z must have shape \(1,\), got \(2,\)"):
        ukf.update(np.zeros(2))
    with pytest.raises(ValueError, match="z contains non-finite values"):
        ukf.update(np.array([np.nan]))
    bad = _scalar_ukf()
    bad.fx = lambda X, u: np.zeros((X.shape[0], 2))
    with pytest.raises(ValueError, match=r"fx\(X, u\) must return shape \(3, 1\), got \(3, 2\)"):
        bad.predict()
    bad.fx = lambda X, u: X * np.nan
    with pytest.raises(FilterNumericalError, match=r"predict: fx\(X, u\) returned non-finite"):
        bad.predict()
    bad = _scalar_ukf()
    bad.hx = lambda X: np.zeros((X.shape[0], 3))
    with pytest.raises(ValueError, match=r"hx\(X\) must return shape \(3, 1\), got \(3, 3\)"):
        bad.update(np.array([0.0]))
    bad.hx = lambda X: np.full_like(X, np.inf)
    with pytest.raises(FilterNumericalError, match=r"update: hx\(X\) returned non-finite"):
        bad.update(np.array([0.0]))
    np.testing.assert_array_equal(ukf.x, x)
    np.testing.assert_array_equal(ukf.P, P)
    assert ukf.n_steps == n
    # check=False trusts the caller
    ukf.update(np.array([0.5]), check=False)
    assert ukf.n_steps == n + 1


def test_fx_output_as_a_list_is_accepted():
    ukf = _scalar_ukf()
    ref = _scalar_ukf()
    ukf.fx = lambda X, u: (0.9 * X).tolist()
    ukf.predict()
    ref.predict()
    np.testing.assert_allclose(ukf.x, ref.x, rtol=1e-15)


def test_predict_repairs_an_indefinite_covariance_and_counts_it():
    ukf = UnscentedKalmanFilter(lambda X, u: X, lambda X: X[:, :1], MerweScaledSigmaPoints(2),
                                np.diag([0.1, 0.2]), np.eye(1), np.zeros(2), np.eye(2))
    ukf.P = np.diag([1.0, -1e-14])  # slightly indefinite (set directly, no validation)
    ukf.predict()
    assert ukf.n_repairs == 1
    # the jitter that made the points is folded into P: P' = P + eps/scale I + Q
    np.testing.assert_allclose(np.diag(ukf.P), [1.1, 0.2], rtol=1e-6)
    ukf.update(np.array([0.0]))
    assert ukf.n_repairs == 1


# ---------------------------------------------------------------- noise estimators
@pytest.mark.parametrize("b,prior", [(0.95, 0.0), (0.9, 5.0)])
def test_sage_husa_weight_is_the_fading_memory_normaliser(b, prior):
    est = SageHusaNoiseEstimator(b=b, prior_count=prior)
    for k in range(5):
        assert est.weight(k) == pytest.approx((1 - b) / (1 - b ** (k + 1 + prior)), rel=1e-12)
    # the weights of the samples so far sum to one (prior = 0: d_0 = 1, the first replaces)
    if prior == 0.0:
        assert est.weight(0) == pytest.approx(1.0)
    est.k = 3
    assert est.weight() == est.weight(3)


@pytest.mark.parametrize("diagonal", [False, True])
def test_sage_husa_innovation_R_update_by_hand(diagonal):
    est = SageHusaNoiseEstimator(b=0.95, method="innovation", prior_count=10, diagonal=diagonal)
    ukf = _scalar_ukf(estimator=est)
    R = 0.5
    for k, z in enumerate([1.3, 0.4, -0.7, 2.2, 0.1]):
        ukf.predict(0.1)
        d = (1 - 0.95) / (1 - 0.95 ** (k + 11))
        ukf.update(np.array([z]))
        y, pzz = ukf.y[0], ukf.Pzz[0, 0]
        R = max((1 - d) * R + d * (y * y - pzz), est._floor["R"])
        np.testing.assert_allclose(ukf.R, [[R]], rtol=1e-10)
    assert est.k == 5


@pytest.mark.parametrize("diagonal", [False, True])
def test_sage_husa_residual_R_update_by_hand(diagonal):
    est = SageHusaNoiseEstimator(b=0.9, method="residual", prior_count=3, diagonal=diagonal)
    ukf = _scalar_ukf(estimator=est)
    R = 0.5
    for k, z in enumerate([1.3, 0.4, -0.7, 2.2]):
        ukf.predict()
        d = (1 - 0.9) / (1 - 0.9 ** (k + 4))
        ukf.update(np.array([z]))
        e = z - 2.0 * ukf.x_post[0]
        R = (1 - d) * R + d * (e * e + 4.0 * ukf.P_post[0, 0])
        np.testing.assert_allclose(ukf.R, [[R]], rtol=1e-10)


@pytest.mark.parametrize("diagonal", [False, True])
def test_sage_husa_Q_update_by_hand(diagonal):
    est = SageHusaNoiseEstimator(b=0.9, adapt="Q", prior_count=2, diagonal=diagonal)
    ukf = _scalar_ukf(estimator=est)
    Q = 0.1
    for k, z in enumerate([1.3, 0.4, -0.7]):
        ukf.predict()
        p_prior = ukf.P_prior[0, 0]
        d = (1 - 0.9) / (1 - 0.9 ** (k + 3))
        ukf.update(np.array([z]))
        Ky = ukf.K[0, 0] * ukf.y[0]
        Q = (1 - d) * Q + d * (Ky * Ky + ukf.P_post[0, 0] - (p_prior - Q))
        Q = max(Q, est._floor["Q"])
        np.testing.assert_allclose(ukf.Q, [[Q]], rtol=1e-10)
        np.testing.assert_allclose(ukf.R, [[0.5]])  # R fixed


def test_alternate_schedule_adapts_R_then_Q_in_blocks():
    est = SageHusaNoiseEstimator(adapt="alternate", alternate_period=2)
    assert [est._adapts("R", k, 2) for k in range(6)] == [True, True, False, False, True, True]
    assert [est._adapts("Q", k, 2) for k in range(6)] == [False, False, True, True, False, False]
    both = SageHusaNoiseEstimator(adapt="RQ")
    assert both._adapts("R", 7, 200) and both._adapts("Q", 7, 200)
    r_only = SageHusaNoiseEstimator()
    assert r_only._adapts("R", 0, 200) and not r_only._adapts("Q", 0, 200)


def test_nis_clip_scales_the_outer_products():
    est = SageHusaNoiseEstimator(b=0.9, method="innovation", nis_clip=0.5, prior_count=4)
    ukf = _scalar_ukf(r=20.0, estimator=est)
    ukf.predict()
    ukf.update(np.array([5.0]))  # NIS far above 0.5
    nis, y, pzz = ukf.nis, ukf.y[0], ukf.Pzz[0, 0]
    assert nis > 0.5 and est.n_clipped == 1
    d = (1 - 0.9) / (1 - 0.9**5)
    np.testing.assert_allclose(ukf.R, [[(1 - d) * 20.0 + d * (0.5 / nis * y * y - pzz)]],
                               rtol=1e-10)
    # below the threshold the weight is 1
    assert SageHusaNoiseEstimator(nis_clip=1e9)._clip_factor(ukf) == 1.0
    assert SageHusaNoiseEstimator()._clip_factor(ukf) == 1.0


def test_floors_and_safeguards():
    ukf = _scalar_ukf(q=0.2, r=0.04)
    est = SageHusaNoiseEstimator(rel_floor=0.5, abs_floor=1e-3)
    est.reset(ukf)
    assert est._floor == {"Q": pytest.approx(0.1), "R": pytest.approx(0.02)}
    est2 = SageHusaNoiseEstimator(rel_floor=1e-6, abs_floor=1e-3)
    est2.reset(ukf)
    assert est2._floor == {"Q": 1e-3, "R": 1e-3}  # never below abs_floor
    prev = np.array([[0.7]])
    # floor: an eigenvalue below the floor is lifted to it
    np.testing.assert_allclose(est._safe("R", np.array([[-1.0]]), prev), [[0.02]])
    np.testing.assert_allclose(est._safe("R", np.array([[0.3]]), prev), [[0.3]])
    # a non-finite candidate keeps the previous matrix and is counted
    assert est._safe("R", np.array([[np.nan]]), prev) is prev and est.n_skipped == 1
    skip = SageHusaNoiseEstimator(safeguard="skip", rel_floor=0.5)
    skip.reset(ukf)
    assert skip._safe("R", np.array([[0.001]]), prev) is prev and skip.n_skipped == 1
    assert skip._safe("R", np.array([[0.03]]), prev)[0, 0] == pytest.approx(0.03)
    # diagonal mode
    dg = SageHusaNoiseEstimator(diagonal=True, rel_floor=0.5)
    dg.reset(ukf)
    np.testing.assert_allclose(dg._safe("R", np.array([[-1.0]]), prev), [[0.02]])
    dgs = SageHusaNoiseEstimator(diagonal=True, safeguard="skip", rel_floor=0.5)
    dgs.reset(ukf)
    assert dgs._safe_diagonal("R", np.array([0.001]), prev) is prev and dgs.n_skipped == 1
    assert dgs._safe_diagonal("R", np.array([np.nan]), prev) is prev and dgs.n_skipped == 2
    np.testing.assert_allclose(dgs._safe_diagonal("R", np.array([0.5]), prev), [[0.5]])
    # a 2x2 diagonal result keeps its off-diagonal zeros
    ukf2 = UnscentedKalmanFilter(lambda X, u: X, lambda X: X, MerweScaledSigmaPoints(2),
                                 np.eye(2), np.diag([1.0, 2.0]), np.zeros(2), np.eye(2))
    dg.reset(ukf2)
    np.testing.assert_array_equal(dg._safe_diagonal("R", np.array([3.0, 0.0]), np.eye(2)),
                                  [[3.0, 0.0], [0.0, 0.5]])
    # reset clears the counters
    est.reset(ukf)
    assert est.n_skipped == 0 and est.n_clipped == 0


def test_full_matrix_floor_lifts_only_the_small_eigenvalue():
    ukf = UnscentedKalmanFilter(lambda X, u: X, lambda X: X, MerweScaledSigmaPoints(2),
                                np.eye(2), np.eye(2), np.zeros(2), np.eye(2))
    est = SageHusaNoiseEstimator(rel_floor=0.1)
    est.reset(ukf)
    v = np.array([[1.0, 1.0], [1.0, -1.0]]) / np.sqrt(2)
    cand = v @ np.diag([-0.5, 2.0]) @ v.T
    np.testing.assert_allclose(est._safe("R", cand, np.eye(2)), v @ np.diag([0.1, 2.0]) @ v.T,
                               atol=1e-12)


def test_innovation_matching_window_by_hand():
    est = InnovationMatchingEstimator(window=3, min_samples=2, adapt="RQ", rel_floor=1e-6)
    ukf = _scalar_ukf(estimator=est)
    ys, pzzs = [], []
    for k, z in enumerate([1.3, 0.4, -0.7, 2.2]):
        R_before, Q_before = ukf.R.copy(), ukf.Q.copy()
        ukf.predict()
        ukf.update(np.array([z]))
        ys.append(ukf.y[0])
        pzzs.append(ukf.Pzz[0, 0])
        if k == 0:  # fewer than min_samples: nothing changes
            np.testing.assert_array_equal(ukf.R, R_before)
            np.testing.assert_array_equal(ukf.Q, Q_before)
            continue
        C = np.mean(np.square(ys[-3:]))
        np.testing.assert_allclose(ukf.R, [[max(C - np.mean(pzzs[-3:]), est._floor["R"])]],
                                   rtol=1e-10)
        np.testing.assert_allclose(ukf.Q, [[max(ukf.K[0, 0] ** 2 * C, est._floor["Q"])]],
                                   rtol=1e-10)


@pytest.mark.parametrize("cls,kwargs,match", [
    (SageHusaNoiseEstimator, {"adapt": "P"}, r"adapt must be one of \('R', 'Q', 'RQ', "
                                             r"'alternate'\), got 'P'"),
    (SageHusaNoiseEstimator, {"safeguard": "clip"}, "safeguard must be 'floor' or 'skip', got"),
    (SageHusaNoiseEstimator, {"rel_floor": 0.0}, r"rel_floor must be in \(0, 1\], got 0.0"),
    (SageHusaNoiseEstimator, {"rel_floor": 1.5}, r"rel_floor must be in \(0, 1\], got 1.5"),
    (SageHusaNoiseEstimator, {"abs_floor": 0.0}, "abs_floor must be > 0, got 0.0"),
    (SageHusaNoiseEstimator, {"abs_floor": np.inf}, "abs_floor must be > 0, got inf"),
    (SageHusaNoiseEstimator, {"nis_clip": 0.0}, "nis_clip must be None or > 0, got 0.0"),
    (SageHusaNoiseEstimator, {"nis_clip": np.nan}, "nis_clip must be None or > 0, got nan"),
    (SageHusaNoiseEstimator, {"b": 0.89}, r"b must be in \[0.9, 1\), got 0.89"),
    (SageHusaNoiseEstimator, {"b": 1.0}, r"b must be in \[0.9, 1\), got 1.0"),
    (SageHusaNoiseEstimator, {"method": "x"}, "method must be 'residual' or 'innovation', got"),
    (SageHusaNoiseEstimator, {"prior_count": -1.0}, "prior_count must be >= 0, got -1.0"),
    (SageHusaNoiseEstimator, {"prior_count": np.inf}, "prior_count must be >= 0, got inf"),
    (SageHusaNoiseEstimator, {"alternate_period": 0}, "alternate_period must be a positive int"),
    (SageHusaNoiseEstimator, {"alternate_period": 2.5}, "alternate_period must be a positive "
                                                        "int, got 2.5"),
    (InnovationMatchingEstimator, {"adapt": "alternate"}, "^adapt='alternate' is only supported "
                                                         "by SageHusaNoiseEstimator$"),
    (InnovationMatchingEstimator, {"window": 1}, "window must be an int >= 2, got 1"),
    (InnovationMatchingEstimator, {"window": 2.5}, "window must be an int >= 2, got 2.5"),
    (InnovationMatchingEstimator, {"min_samples": 0}, r"min_samples must be an int in \[1, "
                                                      r"window\], got 0"),
    (InnovationMatchingEstimator, {"window": 5, "min_samples": 6}, "min_samples must be an int"),
    (InnovationMatchingEstimator, {"min_samples": 1.5}, "min_samples must be an int"),
])
def test_estimator_arguments_are_named(cls, kwargs, match):
    with pytest.raises(ValueError, match=match):
        cls(**kwargs)


def test_estimator_defaults_and_limits():
    est = SageHusaNoiseEstimator()
    assert (est.b, est.adapt, est.method, est.diagonal, est.safeguard) == (
        0.98, "R", "residual", False, "floor")
    assert (est.rel_floor, est.abs_floor, est.nis_clip, est.prior_count,
            est.alternate_period) == (1e-3, 1e-14, None, 0.0, 200)
    SageHusaNoiseEstimator(b=0.9, rel_floor=1.0, alternate_period=1)  # limits allowed
    im = InnovationMatchingEstimator()
    assert (im.window, im.min_samples) == (100, 20)
    InnovationMatchingEstimator(window=2, min_samples=2)
    InnovationMatchingEstimator(window=2, min_samples=1)


# ---------------------------------------------------------------- second round (survivors)
def test_semidefinite_tolerance_is_relative_to_the_largest_eigenvalue():
    # -5e-9 is round-off next to 100 (>= -1e-10 * 100) but not next to 1
    as_covariance("Q", np.diag([100.0, -5e-9]), 2, semidefinite=True)
    with pytest.raises(ValueError, match="positive semi-definite"):
        as_covariance("Q", np.diag([1.0, -5e-9]), 2, semidefinite=True)


def test_skip_safeguard_keeps_the_previous_full_R():
    est = SageHusaNoiseEstimator(b=0.9, method="innovation", safeguard="skip", rel_floor=0.5)
    ukf = _scalar_ukf(r=0.5, p0=50.0, estimator=est)  # huge P_zz: y^2 - P_zz < 0
    ukf.predict()
    ukf.update(np.array([0.0]))
    np.testing.assert_array_equal(ukf.R, [[0.5]])
    assert est.n_skipped == 1


def test_a_new_sigma_point_generator_reports_no_jitter():
    assert MerweScaledSigmaPoints(3).last_jitter == 0.0


class _PlainPoints:
    """A sigma-point generator with only the public protocol (no fast private paths)."""

    def __init__(self, n):
        self._p = MerweScaledSigmaPoints(n, alpha=0.8)
        self.n, self.scale = n, self._p.scale
        self.last_jitter = 0.0

    def weights(self):
        return self._p.weights()

    def num_sigmas(self):
        return self._p.num_sigmas()

    def sigma_points(self, x, P):
        X = self._p.sigma_points(x, P)
        self.last_jitter = self._p.last_jitter
        return X


def test_public_points_protocol_gives_the_same_filter():
    def fx(X, u):
        return np.column_stack([X[:, 0] + 0.1 * np.sin(X[:, 1]), 0.9 * X[:, 1]])

    def hx(X):
        return X[:, :1] ** 2 + X[:, 1:]

    Q, R, P0 = np.diag([0.01, 0.02]), np.array([[0.1]]), np.diag([0.5, 0.3])
    fast = UnscentedKalmanFilter(fx, hx, MerweScaledSigmaPoints(2, alpha=0.8), Q, R,
                                 np.array([0.2, -0.1]), P0)
    plain = UnscentedKalmanFilter(fx, hx, _PlainPoints(2), Q, R, np.array([0.2, -0.1]), P0)
    for z in (0.3, -0.2, 0.5):
        fast.step(np.array([z]))
        plain.step(np.array([z]))
        np.testing.assert_allclose(plain.x, fast.x, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(plain.P, fast.P, rtol=1e-10, atol=1e-12)
    with pytest.raises(ValueError, match=r"points.n \(None\) must equal len\(x0\) \(2\)"):
        UnscentedKalmanFilter(fx, hx, object(), Q, R, np.zeros(2), P0)


def test_jitter_of_the_draw_is_folded_into_the_covariance():
    # P singular in x1: the draw needs jitter eps on (n + lambda) P, the filter adds eps/scale
    # to P; x1 is not measured, so its posterior variance is exactly that (and positive)
    pts = MerweScaledSigmaPoints(2)
    ukf = UnscentedKalmanFilter(lambda X, u: X, lambda X: X[:, :1], pts, np.eye(2) * 0.1,
                                np.eye(1), np.zeros(2), np.eye(2))
    ukf.P = np.diag([1.0, 0.0])
    ukf.update(np.array([0.5]))
    assert ukf.n_repairs == 1
    eps = 1e-12 * 0.5 * pts.scale  # first jitter tried: 1e-12 x mean |diag((n + lambda) P)|
    assert ukf.P[1, 1] == pytest.approx(eps / pts.scale, rel=1e-6, abs=0.0)


# ---------------------------------------------------------------- update: failure paths
def test_indefinite_innovation_covariance_names_update_and_S_and_leaves_the_state():
    ukf = _scalar_ukf()
    ukf.predict()
    x0, P0 = ukf.x.copy(), ukf.P.copy()
    ukf.set_noise("R", np.array([[-100.0]]), validate=False)  # S = 4 P - 100 < 0
    with pytest.raises(FilterNumericalError) as exc:
        ukf.update(np.array([0.3]))
    assert (exc.value.step, exc.value.quantity) == ("update", "S")
    assert str(exc.value).startswith("update: S ")
    assert ukf.n_repairs == 0 and ukf.n_steps == 0
    np.testing.assert_array_equal(ukf.x, x0)
    np.testing.assert_array_equal(ukf.P, P0)


def test_singular_innovation_covariance_is_jittered_to_the_noise_free_update():
    # two noise-free measurements of the same state component: S = P00 [[1, 1], [1, 1]] is
    # singular, the factorization needs jitter, and the update must measure x0 exactly
    P = np.array([[0.5, 0.1], [0.1, 0.3]])
    ukf = UnscentedKalmanFilter(lambda X, u: X, lambda X: X[:, [0, 0]],
                                MerweScaledSigmaPoints(2), np.eye(2) * 1e-3, np.eye(2),
                                np.zeros(2), P)
    ukf.set_noise("R", np.zeros((2, 2)), validate=False)
    ukf.update(np.array([0.2, 0.2]))
    assert ukf.x[0] == pytest.approx(0.2, abs=1e-6)
    assert ukf.x[1] == pytest.approx(0.1 / 0.5 * 0.2, abs=1e-6)  # P10 / P00 * innovation
    assert abs(ukf.P[0, 0]) < 1e-6 * P[0, 0]
    assert ukf.P[1, 1] == pytest.approx(0.3 - 0.1**2 / 0.5, abs=1e-6)


def test_non_finite_measurement_without_checks_raises_on_the_posterior():
    ukf = _scalar_ukf()
    ukf.predict()
    x0 = ukf.x.copy()
    with pytest.raises(FilterNumericalError) as exc:
        ukf.update(np.array([np.inf]), check=False)
    assert str(exc.value) == "update: posterior is non-finite"
    assert (exc.value.step, exc.value.quantity) == ("update", "posterior")
    assert ukf.n_repairs == 0 and ukf.n_steps == 0
    np.testing.assert_array_equal(ukf.x, x0)
