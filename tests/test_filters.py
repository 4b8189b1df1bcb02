"""Tests for ntsmc_gym.filters: agreement with filterpy 2.0.0 and the exact KF, noise
estimation convergence, long-run robustness and input validation."""

from __future__ import annotations

import numpy as np
import pytest

from ntsmc_gym.filters import (
    FilterNumericalError,
    InnovationMatchingEstimator,
    MerweScaledSigmaPoints,
    SageHusaNoiseEstimator,
    UnscentedKalmanFilter,
    cholesky_jitter,
)

DT = 0.05


# ----------------------------------------------------------------- test problems
def pendulum_batch(X: np.ndarray, u: float | None) -> np.ndarray:
    """Damped pendulum, semi-implicit Euler over DT; X (N, 2) = [theta, omega]."""
    th, om = X[:, 0], X[:, 1]
    tau = 0.0 if u is None else u
    om_n = om + DT * (-9.81 * np.sin(th) - 0.3 * om + tau)
    th_n = th + DT * om_n
    return np.stack([th_n, om_n], axis=1)


def pendulum_h(X: np.ndarray) -> np.ndarray:
    """Measured through sin(theta) plus a weak velocity channel: (N, 2)."""
    return np.stack([np.sin(X[:, 0]), 0.5 * X[:, 1] + 0.1 * X[:, 0] ** 2], axis=1)


def simulate_pendulum(n: int, rng: np.random.Generator, R: np.ndarray):
    x = np.array([1.2, 0.0])
    xs, zs, us = [], [], []
    for k in range(n):
        u = 2.0 * np.sin(0.1 * k)
        x = pendulum_batch(x[None], u)[0] + rng.normal(0, [1e-3, 1e-2])
        z = pendulum_h(x[None])[0] + rng.multivariate_normal(np.zeros(2), R)
        xs.append(x)
        zs.append(z)
        us.append(u)
    return np.array(xs), np.array(zs), us


# --------------------------------------------------------------- sigma points
@pytest.mark.parametrize("n,alpha,beta,kappa", [(2, 0.6, 2.0, 0.0), (12, 0.1, 2.0, 0.0),
                                                 (5, 1.0, 0.0, 3.0 - 5), (3, 1e-3, 2.0, 1.0)])
def test_sigma_points_match_filterpy_and_moments(n, alpha, beta, kappa):
    from filterpy.kalman import MerweScaledSigmaPoints as FPPoints

    rng = np.random.default_rng(1)
    A = rng.normal(size=(n, n))
    P = A @ A.T + n * np.eye(n)
    x = rng.normal(size=n)
    ours = MerweScaledSigmaPoints(n, alpha, beta, kappa)
    ref = FPPoints(n, alpha, beta, kappa)
    Wm, Wc = ours.weights()
    np.testing.assert_allclose(Wm, ref.Wm, rtol=1e-13, atol=0)
    np.testing.assert_allclose(Wc, ref.Wc, rtol=1e-13, atol=0)
    X = ours.sigma_points(x, P)
    assert X.shape == (2 * n + 1, n)
    np.testing.assert_allclose(X, ref.sigma_points(x, P), rtol=1e-9, atol=1e-9)
    # the points reproduce mean and covariance exactly
    np.testing.assert_allclose(Wm @ X, x, atol=1e-9 * max(1.0, np.abs(Wm).max()))
    d = X - x
    np.testing.assert_allclose(d.T @ (Wc[:, None] * d), P, rtol=1e-9)


def test_fast_sigma_points_equal_the_deviation_form():
    """``_points`` (used by predict) builds the same points as ``x + D``; ``D`` is exactly
    ``[0, +c_k, -c_k]`` with ``c_k`` the rows of the factor of ``(n + lambda) P``."""
    rng = np.random.default_rng(3)
    pts = MerweScaledSigmaPoints(7, 0.6)
    a = rng.standard_normal((7, 7))
    P = a @ a.T + 0.1 * np.eye(7)
    x = rng.standard_normal(7)
    X, D = pts._points_and_deviations(x, P, "test")
    assert np.array_equal(pts._points(x, P, "test"), X)
    assert np.array_equal(X, x + D) and not D[0].any()
    np.testing.assert_allclose(D[1:8].T @ D[1:8], pts.scale * P, rtol=1e-12)
    assert np.array_equal(D[8:], -D[1:8]) and pts.last_jitter == 0.0


def test_default_alpha_gives_positive_center_covariance_weight():
    pts = MerweScaledSigmaPoints(12)
    Wm, Wc = pts.weights()
    assert 0.1 <= pts.alpha <= 1.0
    assert Wc[0] > 0 and Wm[0] > -5
    assert np.isclose(Wm.sum(), 1.0)


# ------------------------------------------------------- agreement with filterpy
@pytest.mark.parametrize("alpha", [0.6, 0.3, 1.0])
def test_agrees_with_filterpy_200_on_nonlinear_pendulum(alpha):
    from filterpy.kalman import MerweScaledSigmaPoints as FPPoints
    from filterpy.kalman import UnscentedKalmanFilter as FPUKF

    rng = np.random.default_rng(7)
    Q = np.diag([1e-6, 1e-4]) + 1e-7
    R = np.array([[0.01, 0.002], [0.002, 0.02]])
    x0 = np.array([0.8, 0.3])
    P0 = np.diag([0.3, 0.5])
    _, zs, us = simulate_pendulum(100, rng, R)

    ours = UnscentedKalmanFilter(pendulum_batch, pendulum_h,
                                 MerweScaledSigmaPoints(2, alpha, 2.0, 0.0), Q, R, x0, P0)
    ref = FPUKF(dim_x=2, dim_z=2, dt=DT, points=FPPoints(2, alpha, 2.0, 0.0),
                fx=lambda x, dt, u: pendulum_batch(x[None], u)[0],
                hx=lambda x: pendulum_h(x[None])[0])
    ref.x, ref.P, ref.Q, ref.R = x0.copy(), P0.copy(), Q.copy(), R.copy()
    for z, u in zip(zs, us, strict=True):
        ours.predict(u)
        ref.predict(u=u)
        np.testing.assert_allclose(ours.x_prior, ref.x_prior, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(ours.P_prior, ref.P_prior, rtol=1e-10, atol=1e-12)
        ours.update(z)
        ref.update(z)
        np.testing.assert_allclose(ours.x, ref.x, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(ours.P, ref.P, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(ours.y, ref.y, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(ours.S, ref.S, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(ours.K, ref.K, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(ours.nis, ref.mahalanobis**2, rtol=1e-9)
    assert ours.n_repairs == 0


# -------------------------------------------------------- linear-Gaussian = KF
def test_linear_gaussian_equals_exact_kalman_filter():
    rng = np.random.default_rng(3)
    F = np.array([[1, 0, DT, 0], [0, 1, 0, DT], [0, 0, 1, 0], [0, 0, 0, 1.0]])
    Bu = np.array([0, 0, DT, -DT])
    H = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0], [0.2, 0, 0, 0.5]])
    Q = 1e-3 * np.diag([0.1, 0.1, 1, 2]) + 1e-5
    R = np.diag([0.05, 0.08, 0.02])
    x0, P0 = np.array([1.0, -1, 0.5, 0]), np.diag([1.0, 2, 3, 4])

    ukf = UnscentedKalmanFilter(lambda X, u: X @ F.T + u * Bu, lambda X: X @ H.T,
                                MerweScaledSigmaPoints(4, 0.5, 2.0, 0.0), Q, R, x0, P0)
    x, P = x0.copy(), P0.copy()
    truth = x0.copy()
    for k in range(60):
        u = np.cos(0.2 * k)
        truth = F @ truth + u * Bu + rng.multivariate_normal(np.zeros(4), Q)
        z = H @ truth + rng.multivariate_normal(np.zeros(3), R)
        # exact Kalman filter
        x = F @ x + u * Bu
        P = F @ P @ F.T + Q
        S = H @ P @ H.T + R
        K = P @ H.T @ np.linalg.inv(S)
        nu = z - H @ x
        nis = nu @ np.linalg.solve(S, nu)
        x = x + K @ nu
        P = (np.eye(4) - K @ H) @ P
        P = 0.5 * (P + P.T)
        ukf.predict(u)
        ukf.update(z)
        np.testing.assert_allclose(ukf.x, x, rtol=1e-9, atol=1e-10)
        np.testing.assert_allclose(ukf.P, P, rtol=1e-9, atol=1e-12)
        assert ukf.nis == pytest.approx(nis, rel=1e-8)


# ----------------------------------------------------------- noise estimation
def _scalar_system(n, rng, r_true, noise="gauss", outlier_rate=0.0):
    """x_{k+1} = 0.8 x_k + 0.1 sin(x_k) + w, w ~ N(0, 0.1^2); z = [x, 0.5 x] + v.

    Returns ``(xs (n,), zs (n, 2))``; ``noise="t"`` draws Student-t(3) scaled by sqrt(r_true).
    """
    w = rng.normal(0, 0.1, size=n)
    xs = np.empty(n)
    x = 0.0
    for k in range(n):
        x = 0.8 * x + 0.1 * np.sin(x) + w[k]
        xs[k] = x
    sd = np.sqrt(r_true)
    v = sd * (rng.normal(size=(n, 2)) if noise == "gauss" else rng.standard_t(3, size=(n, 2)))
    if outlier_rate:
        hit = rng.random(n) < outlier_rate
        v[hit] += rng.choice([-1.0, 1.0], size=(int(hit.sum()), 2)) * 200 * sd
    zs = np.stack([xs, 0.5 * xs], axis=1) + v
    return xs, zs


def _scalar_ukf(R0, est):
    fx = lambda X, u: 0.8 * X + 0.1 * np.sin(X)  # noqa: E731
    hx = lambda X: np.concatenate([X, 0.5 * X], axis=1)  # noqa: E731
    return UnscentedKalmanFilter(fx, hx, MerweScaledSigmaPoints(1, 0.6), np.array([[0.01]]),
                                 R0, np.zeros(1), np.eye(1), noise_estimator=est)


@pytest.mark.parametrize(
    "est",
    [SageHusaNoiseEstimator(b=0.995, method="residual"),
     SageHusaNoiseEstimator(b=0.995, method="innovation"),
     SageHusaNoiseEstimator(b=0.995, method="innovation", diagonal=True, safeguard="skip"),
     InnovationMatchingEstimator(window=400)],
    ids=["sagehusa-residual", "sagehusa-innovation", "sagehusa-diag-skip", "matching"],
)
@pytest.mark.slow
def test_recursive_R_estimate_converges(est):
    rng = np.random.default_rng(11)
    r_true = np.array([0.04, 0.25])
    _, zs = _scalar_system(6000, rng, r_true)
    ukf = _scalar_ukf(np.diag([1.0, 0.005]), est)  # 25x too high / 50x too low
    hist = []
    for z in zs:
        ukf.predict()
        ukf.update(z)
        hist.append(np.diag(ukf.R).copy())
    hist = np.array(hist)
    np.testing.assert_allclose(hist[-3000:].mean(axis=0), r_true, rtol=0.08)
    np.testing.assert_allclose(hist[-1], r_true, rtol=0.3)
    assert abs(ukf.R[0, 1]) < 0.3 * np.sqrt(r_true.prod())
    # the fixed-R filter with the wrong R is not what we measured: the estimate moved
    assert hist[0][0] > 0 and np.all(np.linalg.eigvalsh(ukf.R) > 0)


def test_sage_husa_weight_sequence():
    est = SageHusaNoiseEstimator(b=0.98)
    assert est.weight(0) == pytest.approx(1.0)
    assert est.weight(10_000) == pytest.approx(0.02)
    assert SageHusaNoiseEstimator(b=0.98, prior_count=50).weight(0) < 0.1


@pytest.mark.parametrize("adapt", ["RQ", "alternate"])
def test_joint_QR_adaptation_stays_positive_definite(adapt):
    rng = np.random.default_rng(5)
    r_true = np.array([0.04, 0.25])
    xs, zs = _scalar_system(3000, rng, r_true)
    ukf = _scalar_ukf(np.diag([0.1, 0.1]), SageHusaNoiseEstimator(b=0.98, adapt=adapt,
                                                                   alternate_period=100))
    ukf.Q = np.array([[0.1]])  # 10x too large
    ukf.reset(np.zeros(1), np.eye(1))
    err = []
    for x, z in zip(xs, zs, strict=True):
        ukf.predict()
        ukf.update(z)
        assert np.linalg.eigvalsh(ukf.Q)[0] > 0 and np.linalg.eigvalsh(ukf.R)[0] > 0
        err.append(ukf.x[0] - x)
    # Joint Q/R estimation is poorly identifiable (module doc of filters.noise): we only
    # require it to stay positive definite, finite and better than ignoring the data.
    assert np.all(np.isfinite(err))
    assert np.sqrt(np.mean(np.square(err[500:]))) < np.std(xs)
    assert ukf.Q[0, 0] < 0.1  # moved away from the 10x-too-large start


@pytest.mark.slow
def test_R_adaptive_with_true_Q_is_near_optimal():
    rng = np.random.default_rng(8)
    r_true = np.array([0.04, 0.25])
    xs, zs = _scalar_system(4000, rng, r_true)
    ref, _, _ = _run(_scalar_ukf(np.diag(r_true), None), zs)  # true Q and R, fixed
    ada, _, _ = _run(_scalar_ukf(np.diag([1.0, 1.0]), SageHusaNoiseEstimator(b=0.99)), zs)
    wrong, _, _ = _run(_scalar_ukf(np.diag([1.0, 1.0]), None), zs)
    rmse = [np.sqrt(np.mean((e - xs)[500:] ** 2)) for e in (ref, ada, wrong)]
    assert rmse[1] < 1.05 * rmse[0]
    assert rmse[2] > 1.15 * rmse[0]  # the problem is sensitive to R at all


def _run(ukf, zs):
    xh = np.empty(len(zs))
    pmin = rmin = np.inf
    for k, z in enumerate(zs):
        ukf.predict()
        ukf.update(z)
        xh[k] = ukf.x[0]
        pmin = min(pmin, ukf.P[0, 0])
        rmin = min(rmin, np.linalg.eigvalsh(ukf.R)[0])
    return xh, pmin, rmin


@pytest.mark.slow
def test_100k_steps_outliers_student_t_no_nan_pd_bounded():
    rng = np.random.default_rng(2024)
    r_true = np.array([0.01, 0.02])
    xs, zs = _scalar_system(100_000, rng, r_true, noise="t", outlier_rate=0.01)
    est = SageHusaNoiseEstimator(b=0.98, method="innovation", nis_clip=13.8)
    ukf = _scalar_ukf(np.diag(r_true), est)
    xh, pmin, rmin = _run(ukf, zs)
    assert np.all(np.isfinite(xh))
    assert pmin > 0 and rmin > 0
    assert np.all(np.isfinite(ukf.R)) and np.all(np.isfinite(ukf.P))
    # bounded: a 200-sd outlier moves the estimate by K*outlier, it is never amplified
    err = np.abs(xh - xs)
    assert np.max(err) < np.max(np.abs(zs - np.stack([xs, 0.5 * xs], axis=1)))
    # still informative at the end: typical error well below guessing x = 0
    assert np.median(err[-10_000:]) < 0.6 * np.median(np.abs(xs[-10_000:]))
    assert 0 < est.n_clipped < 0.1 * len(zs)


@pytest.mark.slow
def test_nis_clip_protects_sage_husa_R_from_outliers():
    rng = np.random.default_rng(99)
    r_true = np.array([0.01, 0.02])
    xs, zs = _scalar_system(10_000, rng, r_true, outlier_rate=0.01)
    r_mean = {}
    for clip in (None, 13.8):
        ukf = _scalar_ukf(np.diag(r_true), SageHusaNoiseEstimator(b=0.98, nis_clip=clip))
        hist = []
        for z in zs:
            ukf.predict()
            ukf.update(z)
            hist.append(np.diag(ukf.R))
        assert np.all(np.isfinite(ukf.x)) and np.linalg.eigvalsh(ukf.P)[0] > 0
        r_mean[clip] = np.mean(hist[1000:], axis=0)
    # 1 % outliers at 200 sd: the classical estimate is inflated ~100x, the clipped one
    # stays within a small factor (outliers still leak in through the state update)
    assert np.all(r_mean[None] > 50 * r_true)
    assert np.all(r_mean[13.8] < 8 * r_true)


# ------------------------------------------------------------------ numerics
def test_cholesky_jitter_recovers_tiny_indefiniteness_and_names_step():
    A = np.array([[1.0, 1.0], [1.0, 1.0 - 1e-13]])
    low, eps = cholesky_jitter(A, step="predict", quantity="P")
    assert eps > 0 and np.allclose(low @ low.T, A + eps * np.eye(2))
    with pytest.raises(FilterNumericalError, match="predict: P .*not positive definite"):
        cholesky_jitter(np.diag([1.0, -1.0]), step="predict", quantity="P")
    assert issubclass(FilterNumericalError, FloatingPointError)


def test_slightly_indefinite_P_is_repaired_and_counted():
    ukf = UnscentedKalmanFilter(**_ok())
    ukf.P = np.array([[1.0, 1.0], [1.0, 1.0 - 1e-13]])  # plain attribute: not validated
    ukf.predict()
    assert ukf.n_repairs == 1 and np.all(np.linalg.eigvalsh(ukf.P) > 0)
    ukf.P = -np.eye(2)  # grossly indefinite: a clear error, not NaNs
    with pytest.raises(FilterNumericalError, match="predict: P is not positive definite"):
        ukf.predict()


def test_nonfinite_process_output_raises_and_leaves_state():
    ukf = UnscentedKalmanFilter(lambda X, u: X * np.nan, lambda X: X, MerweScaledSigmaPoints(2),
                                np.eye(2), np.eye(2), np.ones(2), np.eye(2))
    with pytest.raises(FilterNumericalError, match="predict: fx"):
        ukf.predict()
    np.testing.assert_array_equal(ukf.x, np.ones(2))
    np.testing.assert_array_equal(ukf.P, np.eye(2))


# ----------------------------------------------------------------- bad inputs
def _ok():
    return dict(fx=lambda X, u: X, hx=lambda X: X[:, :1], points=MerweScaledSigmaPoints(2),
                Q=np.eye(2), R=np.eye(1), x0=np.zeros(2), P0=np.eye(2))


@pytest.mark.parametrize(
    "key,value,match",
    [("x0", np.zeros((2, 1)), "x0"), ("x0", [0.0, np.nan], "x0"), ("P0", np.eye(3), "P0"),
     ("Q", np.diag([1.0, -1.0]), "Q must be positive definite"),
     ("Q", [[1.0, 0.5], [0.0, 1.0]], "Q must be symmetric"), ("Q", np.eye(3), "Q"),
     ("R", np.zeros((1, 1)), "R must be positive definite"), ("R", np.ones(3), "R"),
     ("points", MerweScaledSigmaPoints(3), "points.n"), ("fx", 3, "fx")],
)
def test_bad_constructor_inputs_raise_value_error(key, value, match):
    kw = _ok()
    kw[key] = value
    with pytest.raises(ValueError, match=match):
        UnscentedKalmanFilter(**kw)


def test_bad_step_inputs_raise_value_error():
    ukf = UnscentedKalmanFilter(**_ok())
    ukf.predict()
    with pytest.raises(ValueError, match="z must have shape"):
        ukf.update(np.zeros(2))
    with pytest.raises(ValueError, match="z contains non-finite"):
        ukf.update(np.array([np.inf]))
    with pytest.raises(ValueError, match="R must be positive definite"):
        ukf.R = -np.eye(1)
    bad = UnscentedKalmanFilter(**{**_ok(), "fx": lambda X, u: X[:, :1]})
    with pytest.raises(ValueError, match=r"fx\(X, u\) must return shape"):
        bad.predict()
    with pytest.raises(ValueError, match="alpha"):
        MerweScaledSigmaPoints(2, alpha=0.0)
    with pytest.raises(ValueError, match="b must be"):
        SageHusaNoiseEstimator(b=1.5)
    with pytest.raises(ValueError, match="adapt"):
        SageHusaNoiseEstimator(adapt="X")
    with pytest.raises(ValueError, match="window"):
        InnovationMatchingEstimator(window=1)


# ------------------------------------------------------ linear measurement, LAPACK
def test_linear_H_path_equals_generic_path_and_filterpy():
    from filterpy.kalman import MerweScaledSigmaPoints as FPPoints
    from filterpy.kalman import UnscentedKalmanFilter as FPUKF

    rng = np.random.default_rng(12)
    Hm = np.array([[1.0, 0.0], [0.3, 0.5]])
    Q = np.diag([1e-6, 1e-4]) + 1e-7
    R = np.array([[0.01, 0.002], [0.002, 0.02]])
    x0, P0 = np.array([0.8, 0.3]), np.diag([0.3, 0.5])
    pts = MerweScaledSigmaPoints(2, 0.6, 2.0, 0.0)
    lin = UnscentedKalmanFilter(pendulum_batch, None, pts, Q, R, x0, P0, H=Hm)
    gen = UnscentedKalmanFilter(pendulum_batch, lambda X: X @ Hm.T, pts, Q, R, x0, P0)
    ref = FPUKF(dim_x=2, dim_z=2, dt=DT, points=FPPoints(2, 0.6, 2.0, 0.0),
                fx=lambda x, dt, u: pendulum_batch(x[None], u)[0], hx=lambda x: Hm @ x)
    ref.x, ref.P, ref.Q, ref.R = x0.copy(), P0.copy(), Q.copy(), R.copy()
    for k in range(100):
        u = 2.0 * np.sin(0.1 * k)
        z = Hm @ np.array([np.sin(0.05 * k), 0.1 * k % 1.0]) + rng.normal(0, 0.1, 2)
        for f in (lin, gen):
            f.predict(u)
            f.update(z)
        ref.predict(u=u)
        ref.update(z)
        for f in (lin, gen):
            np.testing.assert_allclose(f.x, ref.x, rtol=1e-10, atol=1e-10)
            np.testing.assert_allclose(f.P, ref.P, rtol=1e-10, atol=1e-12)
            np.testing.assert_allclose(f.K, ref.K, rtol=1e-10, atol=1e-10)
            np.testing.assert_allclose(f.S, ref.S, rtol=1e-10, atol=1e-12)
            assert f.nis == pytest.approx(ref.mahalanobis**2, rel=1e-9)
    zm, pzz = lin.unscented_measurement(lin.x, lin.P)
    zg, pzg = gen.unscented_measurement(gen.x, gen.P)
    np.testing.assert_allclose(zm, zg, rtol=1e-10)
    np.testing.assert_allclose(pzz, pzg, rtol=1e-10)
    # leading-state selection (the arm's z = q) is a slice of P
    sel = UnscentedKalmanFilter(pendulum_batch, None, pts, Q, R[:1, :1], x0, P0,
                                H=np.array([[1.0, 0.0]]))
    sel.predict(0.0)
    P_prior = sel.P.copy()
    sel.update(np.array([0.7]))
    np.testing.assert_allclose(sel.Pzz, P_prior[:1, :1])
    np.testing.assert_allclose(sel.K[:, 0], P_prior[:, 0] / (P_prior[0, 0] + R[0, 0]))


def test_lapack_helpers():
    from ntsmc_gym.filters import chol_solve
    from ntsmc_gym.filters.linalg import chol_upper_jitter

    rng = np.random.default_rng(0)
    A = rng.normal(size=(5, 5))
    S = A @ A.T + np.eye(5)
    U, eps = chol_upper_jitter(S, step="update", quantity="S")
    assert eps == 0.0 and np.allclose(U.T @ U, S) and np.allclose(np.tril(U, -1), 0.0)
    low, _ = cholesky_jitter(S, step="update", quantity="S")
    np.testing.assert_allclose(low, U.T)
    b, B = rng.normal(size=5), rng.normal(size=(5, 3))
    np.testing.assert_allclose(chol_solve(low, b), np.linalg.solve(S, b))
    np.testing.assert_allclose(chol_solve(U, B, lower=False), np.linalg.solve(S, B))
    bad = S.copy()
    bad[0, 0] = np.nan
    with pytest.raises(FilterNumericalError, match="update: S contains non-finite"):
        chol_upper_jitter(bad, step="update", quantity="S")
    # inside the filter the factorizations skip that check; a bad R still stops the update
    ukf = UnscentedKalmanFilter(**_ok())
    ukf.set_noise("R", np.array([[np.nan]]), validate=False)
    ukf.predict()
    x_before = ukf.x.copy()
    with pytest.raises(FilterNumericalError, match="update"):
        ukf.update(np.array([0.1]))
    np.testing.assert_array_equal(ukf.x, x_before)


def test_positive_semidefinite_Q_is_accepted_indefinite_is_not():
    dt = 0.01
    wna = np.array([[dt**4 / 4, dt**3 / 2], [dt**3 / 2, dt**2]])  # rank 1
    kw = _ok()
    kw["Q"] = wna
    ukf = UnscentedKalmanFilter(**kw)
    for _ in range(50):
        ukf.predict()
        ukf.update(np.array([0.1]))
    assert np.linalg.eigvalsh(ukf.P)[0] > 0 and ukf.n_repairs == 0
    with pytest.raises(ValueError, match="Q must be positive definite or positive semi-def"):
        ukf.Q = np.diag([1.0, -1e-3])
    with pytest.raises(ValueError, match="R must be positive definite"):
        UnscentedKalmanFilter(**{**_ok(), "R": np.zeros((1, 1))})
    with pytest.raises(ValueError, match=r"H must be a finite \(1, 2\) matrix"):
        UnscentedKalmanFilter(**{**_ok(), "hx": None, "H": np.eye(2)})
    with pytest.raises(ValueError, match="hx must be callable"):
        UnscentedKalmanFilter(**{**_ok(), "hx": None})


def test_sage_husa_Q_estimate_converges_to_the_true_process_noise():
    # R known and fixed, Q started 10x too small: the recursive Q estimate
    # (1-d) Q + d (K y yᵀ Kᵀ + P⁺ − (P⁻ − Q)) is unbiased in steady state, so its time
    # average over the second half sits near the true 0.01. Dropping the "+ Q" or using
    # y yᵀ in place of K y yᵀ Kᵀ breaks it (the first drives Q to its floor, the second
    # has the wrong shape).
    rng = np.random.default_rng(3)
    r_true = np.array([0.04, 0.25])
    _, zs = _scalar_system(6000, rng, r_true)
    ukf = _scalar_ukf(np.diag(r_true), SageHusaNoiseEstimator(b=0.995, adapt="Q"))
    ukf.Q = np.array([[0.001]])
    ukf.reset(np.zeros(1), np.eye(1))
    hist = []
    for z in zs:
        ukf.predict()
        ukf.update(z)
        hist.append(ukf.Q[0, 0])
    assert np.mean(hist[3000:]) == pytest.approx(0.01, rel=0.25)
    np.testing.assert_allclose(np.diag(ukf.R), r_true)  # R was not touched
