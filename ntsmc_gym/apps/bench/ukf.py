"""Benchmark: time per predict+update of this UKF vs filterpy 2.0.0 on the 12-state arm model.

``ntsmc-gym bench ukf [--steps 100] [--repeats 15] [--robot puma560] [--json]``

Both filters run the same problem: state ``x = [q, dq]`` of the arm, process model the
nominal model's ``step(q, dq, tau, control_dt)`` (filterpy calls it once per sigma point,
ours once on the whole ``(25, 12)`` batch), measurement ``z = q``, the same Q, R, x0, P0,
sigma-point parameters and measurement sequence (a simulated trajectory with 2 mrad noise).
The model, torque limits, home pose and control period are the task's (``task_spec`` of
``make_env(robot, "nominal")`` at the given rates), the covariances ``arm_covariances``'.
Reported: best-of-``repeats`` mean time per step for each (repeats interleaved, so a busy
machine slows all alike), their ratio, the cost of the process model alone (batched vs per
point, also best-of) and what is left (filter overhead), and the largest difference between
the two filters' estimates (same equations: it must be at round-off level).
filterpy missing is a user error (exit 2, with the install command).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from ntsmc_gym.apps.errors import UserError, user_errors

from .report import emit, summary


def _problem(robot: str, steps: int, seed: int, physics_freq: int, control_freq: int):
    from ntsmc_gym.rollout import make_env
    from ntsmc_gym.spec import task_spec
    from ntsmc_gym.wrappers.ukf_observation import arm_covariances

    env = make_env(robot, "nominal", "none", physics_freq=physics_freq,
                   control_freq=control_freq)
    try:
        spec = task_spec(env)
    finally:
        env.close()
    model = spec.nominal_model()
    dt = float(spec.control_dt)
    n = model.n
    Q, R = arm_covariances(model, spec.torque_limits, spec.home, dt)
    rng = np.random.default_rng(seed)
    q = np.asarray(spec.home, dtype=float)
    dq = np.zeros(n)
    taus, zs = [], []
    for k in range(steps):
        # gravity compensation plus a slow excitation: the arm moves, stays bounded
        tau = model.gravity(q) + 0.05 * spec.torque_limits * np.sin(0.01 * k + np.arange(n))
        q, dq = model.step(q, dq, tau, dt)
        taus.append(tau)
        zs.append(q + rng.normal(0.0, 2e-3, n))
    x0 = np.concatenate([zs[0], np.zeros(n)])
    P0 = np.diag(np.concatenate([np.diag(R), np.ones(n)]))
    return model, dt, n, Q, R, x0, P0, taus, zs


def _time_ours(model, dt, n, Q, R, x0, P0, taus, zs, alpha):
    from ntsmc_gym.filters import MerweScaledSigmaPoints, UnscentedKalmanFilter

    def fx(X, tau):
        q, dq = model.step(X[:, :n], X[:, n:], np.broadcast_to(tau, (X.shape[0], n)), dt)
        return np.concatenate([q, dq], axis=1)

    ukf = UnscentedKalmanFilter(fx, lambda X: X[:, :n], MerweScaledSigmaPoints(2 * n, alpha),
                                Q, R, x0, P0)
    xs = []
    t0 = time.perf_counter()
    for tau, z in zip(taus, zs, strict=True):
        ukf.predict(tau)
        ukf.update(z)
        xs.append(ukf.x.copy())
    return (time.perf_counter() - t0) / len(zs), np.array(xs)


def _time_filterpy(model, dt, n, Q, R, x0, P0, taus, zs, alpha):
    from filterpy.kalman import MerweScaledSigmaPoints as FPPoints
    from filterpy.kalman import UnscentedKalmanFilter as FPUKF

    def fx(x, dt_, tau):
        q, dq = model.step(x[:n], x[n:], tau, dt_)
        return np.concatenate([q, dq])

    ukf = FPUKF(dim_x=2 * n, dim_z=n, dt=dt, hx=lambda x: x[:n], fx=fx,
                points=FPPoints(2 * n, alpha, 2.0, 0.0))
    ukf.x, ukf.P, ukf.Q, ukf.R = x0.copy(), P0.copy(), Q.copy(), R.copy()
    xs = []
    t0 = time.perf_counter()
    for tau, z in zip(taus, zs, strict=True):
        ukf.predict(tau=tau)
        ukf.update(z)
        xs.append(ukf.x.copy())
    return (time.perf_counter() - t0) / len(zs), np.array(xs)


def _time_model(model, dt, n, x0, reps=200):
    X = np.tile(x0, (4 * n + 1, 1))
    tau = np.zeros((X.shape[0], n))
    t0 = time.perf_counter()
    for _ in range(reps):
        model.step(X[:, :n], X[:, n:], tau, dt)
    batched = (time.perf_counter() - t0) / reps
    t0 = time.perf_counter()
    for _ in range(reps):
        for x in X:
            model.step(x[:n], x[n:], tau[0], dt)
    loop = (time.perf_counter() - t0) / reps
    return batched, loop


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="ntsmc-gym bench ukf", description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=100, help="filter steps per repeat")
    parser.add_argument("--repeats", type=int, default=15, help="best of this many repeats")
    parser.add_argument("--robot", default="puma560")
    parser.add_argument("--alpha", type=float, default=0.6, help="sigma-point alpha (both)")
    parser.add_argument("--physics-freq", type=int, default=1000, help="nominal substep rate, Hz")
    parser.add_argument("--control-freq", type=int, default=500, help="filter rate, Hz")
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    args = parser.parse_args(argv)
    if args.steps < 1 or args.repeats < 1:
        parser.error("--steps and --repeats must be >= 1")
    if args.physics_freq < 1 or args.control_freq < 1:
        parser.error("--physics-freq and --control-freq must be >= 1")
    try:
        import filterpy  # noqa: F401
        from filterpy.kalman import UnscentedKalmanFilter  # noqa: F401
    except ImportError:
        raise UserError("bench ukf needs filterpy==2.0.0 as the baseline: pip install "
                        "'filterpy==2.0.0' (or the package's [test] extra)") from None
    prob = user_errors(_problem, args.robot, args.steps, 0, args.physics_freq,
                       args.control_freq)
    model, dt, n, Q, R, x0, P0, taus, zs = prob
    ours, theirs, batched, loop = [], [], [], []
    for _ in range(args.repeats):  # interleaved, best of: load changes hit all alike
        t, x_ours = _time_ours(*prob, args.alpha)
        ours.append(t)
        t, x_fp = _time_filterpy(*prob, args.alpha)
        theirs.append(t)
        t_b, t_l = _time_model(model, dt, n, x0, reps=max(10, args.steps // 3))
        batched.append(t_b)
        loop.append(t_l)
    t_ours, t_fp = min(ours), min(theirs)
    m_batched, m_loop = min(batched), min(loop)
    out = {
        "benchmark": "ukf",
        "robot": args.robot,
        "state_dim": 2 * n,
        "sigma_points": 4 * n + 1,
        "steps": args.steps,
        "repeats": args.repeats,
        "control_freq_hz": args.control_freq,
        "physics_freq_hz": args.physics_freq,
        "ours_us_per_step": round(t_ours * 1e6, 1),
        "filterpy_us_per_step": round(t_fp * 1e6, 1),
        "speedup_vs_filterpy": round(t_fp / t_ours, 2),
        "process_model_batched_us": round(m_batched * 1e6, 1),
        "process_model_per_point_loop_us": round(m_loop * 1e6, 1),
        "process_model_speedup": round(m_loop / m_batched, 2),
        "ours_overhead_us": round((t_ours - m_batched) * 1e6, 1),
        "filterpy_overhead_us": round((t_fp - m_loop) * 1e6, 1),
        "max_abs_estimate_difference": float(np.max(np.abs(x_ours - x_fp))),
    }
    text = "\n".join([
        f"process model alone: batched {m_batched * 1e6:.1f} µs, per-point loop "
        f"{m_loop * 1e6:.1f} µs ({m_loop / m_batched:.2f}x)",
        f"largest difference between the two estimates: {out['max_abs_estimate_difference']:.3g}",
        summary(f"this UKF, predict + update ({2 * n} states, {4 * n + 1} sigma points)",
                t_ours * 1e6, "filterpy 2.0.0, same problem", t_fp * 1e6, "µs per step",
                "filterpy / ours (speed-up)", t_fp / t_ours),
    ])
    emit(out, text, args.json)
    return 0


