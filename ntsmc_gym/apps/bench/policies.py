"""Benchmark: ``predict`` time of each controller against the control period and against one
inverse-dynamics call, and a tracking table on the ``full`` scenario through the adaptive UKF.

``ntsmc-gym bench policies [--robot puma560] [--steps 500] [--repeats 3] [--seeds 0 1 2]
[--seconds 4] [--no-table] [--json]``

Timing: the observations of one UKF-wrapped ``full``-scenario episode (``rollout`` of the
computed-torque controller) are replayed through each policy's ``predict`` (memory carried as
in an episode); best-of-``repeats`` mean time per call. Reported as µs, as a fraction of the
control period (goal for the NN-NTSMC: < 0.1), and as a ratio to the baseline, measured in the
same run: the nominal-model term every model-based law here needs, one inverse-dynamics
(RNEA) call ``M0(q) v + C0(q, q̇) q̇ + G0(q)`` per observation. The UKF-wrapped env step time
(that episode's wall time less ``predict``) is given for context.

Table: each policy on the same seeds, one ``rollout`` per seed, metrics from
:func:`ntsmc_gym.apps.evaluation.episode_metrics` (true tracking error from ``info``, for
analysis only); mean ± std over seeds.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from ntsmc_gym.apps.commands._common import EPISODE_SECONDS, REPEATS, SEED, TIMED_STEPS, UniqueList
from ntsmc_gym.apps.errors import user_errors
from ntsmc_gym.apps.evaluation import episode_metrics
from ntsmc_gym.policies import available_policies, make_policy
from ntsmc_gym.rollout import make_env, rollout
from ntsmc_gym.spec import task_spec

from .report import emit, summary

HEADLINE = "nn-ntsmc"


def _env(robot: str, seconds: float | None) -> Any:
    kw = {} if seconds is None else {"episode_seconds": seconds}
    return make_env(robot, "full", "adaptive", **kw)


def _observations(robot: str, steps: int) -> tuple[np.ndarray, float, float]:
    """``steps`` observations of a computed-torque episode, the control period (s) and the
    mean env step time (s)."""

    probe = _env(robot, None)
    dt = float(task_spec(probe).control_dt)
    probe.close()
    env = _env(robot, (steps - 1) * dt)
    try:
        t0 = time.perf_counter()
        trace = rollout(env, make_policy("ctc", env), seed=0, policy="ctc", scenario="full")
        wall = time.perf_counter() - t0
    finally:
        env.close()
    t_step = (wall - float(np.sum(trace.step_us)) * 1e-6) / max(trace.n_steps, 1)
    return trace.obs[:steps], dt, t_step


def _best(fn: Callable[[], None], repeats: int, calls: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) / calls)
    return min(times)


def timing(robot: str, steps: int, repeats: int) -> dict[str, Any]:
    """Per-policy ``predict`` time (s-based figures in µs) and the RNEA baseline."""

    obs, dt, t_env_step = _observations(robot, steps)
    env = _env(robot, 1.0)
    try:
        spec = task_spec(env)
        lay, model = spec.obs_layout, spec.nominal_model()

        def model_terms() -> None:
            for o in obs:
                model.inverse_dynamics(o[None, lay["q"]].astype(float),
                                       o[None, lay["dq"]].astype(float),
                                       o[None, lay["ddq_ref"]].astype(float))

        policies = {name: make_policy(name, env) for name in available_policies()}
    finally:
        env.close()
    result: dict[str, Any] = {}
    base_samples, policy_samples = [], {name: [] for name in policies}
    for _ in range(repeats):  # interleaved: machine noise hits all alike
        base_samples.append(_best(model_terms, 1, len(obs)))
        for name, policy in policies.items():
            def run(policy: Any = policy) -> None:
                policy.reset()
                for o in obs:
                    policy.predict(o)

            policy_samples[name].append(_best(run, 1, len(obs)))
    t_base = min(base_samples)
    for name, samples in policy_samples.items():
        t = min(samples)
        result[name] = {"us_per_predict": round(t * 1e6, 2),
                        "fraction_of_control_period": round(t / dt, 4),
                        "ratio_to_rnea": round(t / t_base, 2)}
    return {"control_period_us": dt * 1e6, "baseline_rnea_us": round(t_base * 1e6, 2),
            "ukf_env_step_us": round(t_env_step * 1e6, 1), "calls": len(obs),
            "repeats": repeats, "policies": result}


def tracking_table(robot: str = "puma560", seeds: Sequence[int] = (0, 1, 2),
                   seconds: float = 4.0, policies: Sequence[str] | None = None) -> dict:
    """RMSE (mrad), max |e| (mrad) and chattering (N·m/s) per policy on ``full`` through the
    adaptive UKF: ``{policy: {metric: [mean, std], "terminated_episodes": k}}``."""

    names = list(policies) if policies else available_policies()
    table = {}
    for name in names:
        env = _env(robot, seconds)
        try:
            policy = make_policy(name, env)
            rows = [episode_metrics(rollout(env, policy, int(seed), policy=name,
                                            scenario="full")) for seed in seeds]
        finally:
            env.close()
        arr = np.array([[m["rmse"] * 1e3, m["max_abs_error"] * 1e3, m["chattering"]]
                        for m in rows])
        table[name] = {
            "rmse_mrad": [round(float(arr[:, 0].mean()), 3), round(float(arr[:, 0].std()), 3)],
            "max_err_mrad": [round(float(arr[:, 1].mean()), 2), round(float(arr[:, 1].std()), 2)],
            "chattering_Nm_per_s": [round(float(arr[:, 2].mean()), 0),
                                    round(float(arr[:, 2].std()), 0)],
            "terminated_episodes": int(sum(m["terminated"] for m in rows)),
        }
    return table


def markdown(table: dict) -> str:
    """The tracking table as Markdown."""
    lines = ["| policy | RMSE (mrad) | max abs error (mrad) | chattering (N·m/s) |",
             "|---|---|---|---|"]
    for name, m in table.items():
        r, x, c = m["rmse_mrad"], m["max_err_mrad"], m["chattering_Nm_per_s"]
        lines.append(f"| {name} | {r[0]:.2f} ± {r[1]:.2f} | {x[0]:.1f} ± {x[1]:.1f} | "
                     f"{c[0]:.0f} ± {c[1]:.0f} |")
    return "\n".join(lines)


def _timing_markdown(t: dict[str, Any]) -> str:
    lines = [f"predict() time over {t['calls']} observations, best of {t['repeats']} "
             f"(control period {t['control_period_us']:.0f} µs, UKF env step "
             f"{t['ukf_env_step_us']:.0f} µs):", "",
             "| policy | µs per predict | fraction of control period | ratio to RNEA |",
             "|---|---|---|---|"]
    for name, m in t["policies"].items():
        lines.append(f"| {name} | {m['us_per_predict']:.1f} | "
                     f"{m['fraction_of_control_period']:.4f} | {m['ratio_to_rnea']:.2f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="ntsmc-gym bench policies",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--robot", default="puma560", help="puma560 (default), ur5 or a URDF")
    ap.add_argument("--steps", type=TIMED_STEPS, default=500,
                    help=f"observations replayed for timing, >= 2, {TIMED_STEPS.text} (500)")
    ap.add_argument("--repeats", type=REPEATS, default=3,
                    help=f"best of N, interleaved, {REPEATS.text} (3)")
    ap.add_argument("--seeds", type=SEED, nargs="+", default=[0, 1, 2], action=UniqueList,
                    help=f"episode seeds of the table, each {SEED.text}, distinct (0 1 2)")
    ap.add_argument("--seconds", type=EPISODE_SECONDS, default=4.0,
                    help=f"episode length of the table, {EPISODE_SECONDS.text} (4)")
    ap.add_argument("--no-table", action="store_true", help="timing only")
    ap.add_argument("--markdown", action="store_true",
                    help="(kept for older scripts: the text output is Markdown already)")
    ap.add_argument("--json", action="store_true", help="print the results as JSON")
    args = ap.parse_args(argv)
    if args.steps < 2 or args.repeats < 1:
        ap.error("--steps must be >= 2 and --repeats >= 1")
    if not args.seconds > 0 or any(s < 0 for s in args.seeds):
        ap.error("--seconds must be > 0 and --seeds >= 0")
    user_errors(lambda: _env(args.robot, args.seconds).close())  # the robot, before any work
    t = timing(args.robot, args.steps, args.repeats)
    out: dict[str, Any] = {"benchmark": "policies", "robot": args.robot, "timing": t}
    parts = [_timing_markdown(t)]
    if not args.no_table:
        metrics = tracking_table(args.robot, args.seeds, args.seconds)
        out["table_full_adaptive_ukf"] = {"seeds": args.seeds, "episode_seconds": args.seconds,
                                          "metrics": metrics}
        parts += ["", f"Tracking on full through the adaptive UKF, seeds {args.seeds}, "
                  f"{args.seconds:g} s episodes:", "", markdown(metrics)]
    head = t["policies"][HEADLINE]
    parts += ["", summary(f"{HEADLINE} predict()", head["us_per_predict"],
                          "one RNEA call (nominal model)", t["baseline_rnea_us"], "µs",
                          f"{HEADLINE} / RNEA", head["us_per_predict"] / t["baseline_rnea_us"],
                          f"({head['fraction_of_control_period']:.3f} of the control period; "
                          "goal < 0.1)")]
    emit(out, "\n".join(parts), args.json)
    return 0
