"""Benchmark: time per predict+update of this UKF vs filterpy 2.0.0 on the 12-state arm model.

``ntsmc-gym bench ukf [--steps 100] [--repeats 15] [--robot puma560] [--no-augmented]
[--json]``

Both filters run the same problem: state ``x = [q, dq]`` of the arm, process model the
nominal model's ``step(q, dq, tau, control_dt)`` (filterpy calls it once per sigma point,
ours once on the whole ``(25, 12)`` batch), measurement ``z = q``, the same Q, R, x0, P0,
sigma-point parameters and measurement sequence (a simulated trajectory with 2 mrad noise).
The model, torque limits, home pose and control period are the task's (``task_spec`` of
``make_env(robot, "nominal")`` at the given rates), the covariances ``arm_covariances``'.

Ours is timed as the arm's observers run it: the measurement is given as the linear map
``H = [I 0]`` (its unscented transform is exact, so the update reads ``P`` and needs no
redraw; the same filter to round-off). The generic path (``hx`` over a redrawn set of points,
filterpy's sequence of operations) is timed too. The augmented problem (``x = [q, dq, d]``,
18 states, 37 points; the trajectory simulated with a constant 1 % joint torque that the
filter must find) is run the same way against filterpy on the same 18-state model.

Reported: best-of-``repeats`` mean time per step for each (repeats interleaved, so a busy
machine slows all alike), their ratio, the cost of the process model alone (batched vs per
point, also best-of) and what is left (filter overhead), and the largest difference between
the filters' estimates (same equations: it must be at round-off level).
filterpy missing is a user error (exit 2, with the install command).
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np

from ntsmc_gym.apps.commands._common import RATE, REPEATS, TIMED_STEPS, Ranged
from ntsmc_gym.apps.errors import UserError, user_errors
from ntsmc_gym.filters import MerweScaledSigmaPoints, UnscentedKalmanFilter
from ntsmc_gym.rollout import make_env
from ntsmc_gym.spec import task_spec
from ntsmc_gym.wrappers.ukf_observation import arm_covariances

from .report import emit, summary


def _problem(robot: str, steps: int, seed: int, physics_freq: int, control_freq: int,
             augmented: bool = False) -> dict[str, Any]:
    env = make_env(robot, "nominal", "none", physics_freq=physics_freq,
                   control_freq=control_freq)
    try:
        spec = task_spec(env)
    finally:
        env.close()
    model = spec.nominal_model()
    dt = float(spec.control_dt)
    n = model.n
    tau_max = np.asarray(spec.torque_limits, dtype=float)
    Q, R = arm_covariances(model, tau_max, spec.home, dt)
    d_true = 0.01 * tau_max * np.where(np.arange(n) % 2, 1.0, -1.0) if augmented else 0.0
    rng = np.random.default_rng(seed)
    q = np.asarray(spec.home, dtype=float)
    dq = np.zeros(n)
    taus, zs = [], []
    for k in range(steps):
        # gravity compensation plus a slow excitation: the arm moves, stays bounded
        tau = model.gravity(q) + 0.05 * tau_max * np.sin(0.01 * k + np.arange(n))
        q, dq = model.step(q, dq, tau + d_true, dt)
        taus.append(tau)
        zs.append(q + rng.normal(0.0, 2e-3, n))
    x0 = np.concatenate([zs[0], np.zeros(n)])
    P0 = np.diag(np.concatenate([np.diag(R), np.ones(n)]))
    if augmented:  # the defaults of AugmentedUKFObservation
        L = 3 * n
        Qa = np.zeros((L, L))
        Qa[:2 * n, :2 * n] = 0.1 * Q
        Qa[2 * n:, 2 * n:] = np.diag((1e-3 * tau_max) ** 2)
        Pa = np.zeros((L, L))
        Pa[:2 * n, :2 * n] = P0
        Pa[2 * n:, 2 * n:] = np.diag((0.05 * tau_max) ** 2)
        Q, P0, x0 = Qa, Pa, np.concatenate([x0, np.zeros(n)])
    return {"model": model, "dt": dt, "n": n, "Q": Q, "R": R, "x0": x0, "P0": P0,
            "taus": taus, "zs": zs}


def _batched_fx(model: Any, dt: float, n: int, L: int) -> Any:
    """The process model on the batch ``X`` (2L+1, L), ``L = 2n`` or ``3n`` (``d`` adds to
    tau), as the observers build it: ``model.batch_stepper`` (``model.step`` with its
    arguments checked once), per-point torques in a reused buffer."""
    B = 2 * L + 1
    tb = np.empty((B, n))
    step = model.batch_stepper(B, dt)

    def fx(X: np.ndarray, tau: np.ndarray) -> np.ndarray:
        out = np.empty((B, L))
        if L == 3 * n:
            np.add(X[:, 2 * n:], tau, out=tb)
            step(X[:, :n], X[:, n:2 * n], tb, out[:, :n], out[:, n:2 * n])
            out[:, 2 * n:] = X[:, 2 * n:]
            return out
        tb[:] = tau
        step(X[:, :n], X[:, n:], tb, out[:, :n], out[:, n:])
        return out

    return fx


def _one(model: Any, dt: float, n: int, x: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """The process model on one state ``x`` (2n,) or (3n,) (filterpy's per-point call)."""
    if x.size == 3 * n:
        q, dq = model.step(x[:n], x[n:2 * n], tau + x[2 * n:], dt)
        return np.concatenate((q, dq, x[2 * n:]))
    q, dq = model.step(x[:n], x[n:], tau, dt)
    return np.concatenate((q, dq))


def _time_ours(p: dict[str, Any], alpha: float, linear: bool) -> tuple[float, np.ndarray]:
    model, dt, n = p["model"], p["dt"], p["n"]
    L = p["x0"].size
    fx = _batched_fx(model, dt, n, L)
    kw = {"H": np.eye(n, L)} if linear else {}
    ukf = UnscentedKalmanFilter(fx, None if linear else (lambda X: X[:, :n]),
                                MerweScaledSigmaPoints(L, alpha), p["Q"], p["R"], p["x0"],
                                p["P0"], **kw)
    xs = []
    t0 = time.perf_counter()
    for tau, z in zip(p["taus"], p["zs"], strict=True):
        ukf.predict(tau)
        ukf.update(z)
        xs.append(ukf.x.copy())
    return (time.perf_counter() - t0) / len(p["zs"]), np.array(xs)


def _time_filterpy(p: dict[str, Any], alpha: float) -> tuple[float, np.ndarray]:
    from filterpy.kalman import MerweScaledSigmaPoints as FPPoints
    from filterpy.kalman import UnscentedKalmanFilter as FPUKF

    model, dt, n = p["model"], p["dt"], p["n"]
    L = p["x0"].size

    def fx(x, dt_, tau):
        return _one(model, dt_, n, x, tau)

    ukf = FPUKF(dim_x=L, dim_z=n, dt=dt, hx=lambda x: x[:n], fx=fx,
                points=FPPoints(L, alpha, 2.0, 0.0))
    ukf.x, ukf.P, ukf.Q, ukf.R = p["x0"].copy(), p["P0"].copy(), p["Q"].copy(), p["R"].copy()
    xs = []
    t0 = time.perf_counter()
    for tau, z in zip(p["taus"], p["zs"], strict=True):
        ukf.predict(tau=tau)
        ukf.update(z)
        xs.append(ukf.x.copy())
    return (time.perf_counter() - t0) / len(p["zs"]), np.array(xs)


def _time_model(p: dict[str, Any], reps: int = 200) -> tuple[float, float]:
    model, dt, n = p["model"], p["dt"], p["n"]
    X = np.tile(p["x0"], (2 * p["x0"].size + 1, 1))
    tau = np.zeros(n)
    fx = _batched_fx(model, dt, n, p["x0"].size)
    t0 = time.perf_counter()
    for _ in range(reps):
        fx(X, tau)
    batched = (time.perf_counter() - t0) / reps
    t0 = time.perf_counter()
    for _ in range(reps):
        for x in X:
            _one(model, dt, n, x, tau)
    loop = (time.perf_counter() - t0) / reps
    return batched, loop


def _measure(p: dict[str, Any], alpha: float, repeats: int, reps: int) -> dict[str, Any]:
    """Best-of-``repeats`` times (s) of ours (linear H and generic), filterpy and the model."""
    t: dict[str, list[float]] = {"ours": [], "generic": [], "filterpy": [], "batched": [],
                                 "loop": []}
    for _ in range(repeats):  # interleaved, best of: load changes hit all alike
        dt_, x_ours = _time_ours(p, alpha, linear=True)
        t["ours"].append(dt_)
        dt_, x_gen = _time_ours(p, alpha, linear=False)
        t["generic"].append(dt_)
        dt_, x_fp = _time_filterpy(p, alpha)
        t["filterpy"].append(dt_)
        t_b, t_l = _time_model(p, reps)
        t["batched"].append(t_b)
        t["loop"].append(t_l)
    best = {k: min(v) for k, v in t.items()}
    best["diff"] = float(np.max(np.abs(x_ours - x_fp)))
    best["diff_generic"] = float(np.max(np.abs(x_gen - x_fp)))
    return best


#: Van der Merwe's sigma-point spread (the filters' own check: 0 < alpha <= 1)
SIGMA_ALPHA = Ranged(float, 0.0, 1.0, lo_open=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="ntsmc-gym bench ukf", description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=TIMED_STEPS, default=100,
                        help=f"filter steps per repeat, {TIMED_STEPS.text} (100)")
    parser.add_argument("--repeats", type=REPEATS, default=15,
                        help=f"best of this many repeats, {REPEATS.text} (15)")
    parser.add_argument("--robot", default="puma560")
    parser.add_argument("--alpha", type=SIGMA_ALPHA, default=0.6,
                        help=f"sigma-point alpha (both), {SIGMA_ALPHA.text} (0.6)")
    parser.add_argument("--physics-freq", type=RATE, default=1000,
                        help=f"nominal substep rate, {RATE.text} (1000)")
    parser.add_argument("--control-freq", type=RATE, default=500,
                        help=f"filter rate, {RATE.text} (500)")
    parser.add_argument("--no-augmented", action="store_true",
                        help="skip the 18-state augmented problem")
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
                        "'filterpy==2.0.0' (or the package's [bench] extra)") from None
    rates = (args.physics_freq, args.control_freq)
    prob = user_errors(_problem, args.robot, args.steps, 0, *rates)
    n = prob["n"]
    reps = max(10, args.steps // 3)
    b = _measure(prob, args.alpha, args.repeats, reps)
    out: dict[str, Any] = {
        "benchmark": "ukf",
        "robot": args.robot,
        "state_dim": 2 * n,
        "sigma_points": 4 * n + 1,
        "steps": args.steps,
        "repeats": args.repeats,
        "control_freq_hz": args.control_freq,
        "physics_freq_hz": args.physics_freq,
        "ours_us_per_step": round(b["ours"] * 1e6, 1),
        "filterpy_us_per_step": round(b["filterpy"] * 1e6, 1),
        "speedup_vs_filterpy": round(b["filterpy"] / b["ours"], 2),
        "ours_generic_hx_us_per_step": round(b["generic"] * 1e6, 1),
        "speedup_generic_hx_vs_filterpy": round(b["filterpy"] / b["generic"], 2),
        "process_model_batched_us": round(b["batched"] * 1e6, 1),
        "process_model_per_point_loop_us": round(b["loop"] * 1e6, 1),
        "process_model_speedup": round(b["loop"] / b["batched"], 2),
        "ours_overhead_us": round((b["ours"] - b["batched"]) * 1e6, 1),
        "filterpy_overhead_us": round((b["filterpy"] - b["loop"]) * 1e6, 1),
        "max_abs_estimate_difference": max(b["diff"], b["diff_generic"]),
    }
    lines = [
        f"process model alone: batched {b['batched'] * 1e6:.1f} µs, per-point loop "
        f"{b['loop'] * 1e6:.1f} µs ({b['loop'] / b['batched']:.2f}x)",
        f"generic path (hx over redrawn points): {b['generic'] * 1e6:.1f} µs per step "
        f"({b['filterpy'] / b['generic']:.2f}x filterpy)",
    ]
    if not args.no_augmented:
        pa = user_errors(_problem, args.robot, args.steps, 0, *rates, augmented=True)
        a = _measure(pa, args.alpha, args.repeats, reps)
        out["augmented"] = {
            "state_dim": 3 * n, "sigma_points": 6 * n + 1,
            "ours_us_per_step": round(a["ours"] * 1e6, 1),
            "ours_generic_hx_us_per_step": round(a["generic"] * 1e6, 1),
            "filterpy_us_per_step": round(a["filterpy"] * 1e6, 1),
            "speedup_vs_filterpy": round(a["filterpy"] / a["ours"], 2),
            "process_model_batched_us": round(a["batched"] * 1e6, 1),
            "max_abs_estimate_difference": max(a["diff"], a["diff_generic"]),
        }
        lines.append(
            f"augmented UKF ({3 * n} states, {6 * n + 1} points): ours {a['ours'] * 1e6:.1f} µs "
            f"(generic {a['generic'] * 1e6:.1f}), filterpy {a['filterpy'] * 1e6:.1f} µs per step"
            f" ({a['filterpy'] / a['ours']:.2f}x); process model batched "
            f"{a['batched'] * 1e6:.1f} µs; largest difference "
            f"{out['augmented']['max_abs_estimate_difference']:.3g}")
    lines += [
        f"largest difference between the estimates: {out['max_abs_estimate_difference']:.3g}",
        summary(f"this UKF, predict + update ({2 * n} states, {4 * n + 1} sigma points)",
                b["ours"] * 1e6, "filterpy 2.0.0, same problem", b["filterpy"] * 1e6,
                "µs per step", "filterpy / ours (speed-up)", b["filterpy"] / b["ours"],
                "(goal >= 5)"),
    ]
    emit(out, "\n".join(lines), args.json)
    return 0
