"""Benchmark: ``predict`` time of each controller policy against the 2 ms control period, and
a tracking table (RMSE / chattering) on the ``full`` scenario through the adaptive UKF.

``ntsmc-gym bench policies [--robot puma560] [--steps 500] [--repeats 3]
[--seeds 0 1 2] [--seconds 4] [--no-table] [--markdown]``

Timing: the observations of one UKF-wrapped ``full``-scenario episode (single env, driven by
computed torque) are replayed through each policy's ``predict`` (memory carried as in an
episode); best-of-``repeats`` mean time per call. Reported as µs, as a fraction of the control
period (goal for the NN-NTSMC: < 0.1), and as a ratio to a baseline measured in the same run:
the nominal-model term every model-based law here needs: one inverse-dynamics (RNEA) call
``M0(q) v + C0(q, q̇) q̇ + G0(q)``. The UKF wrapper's step time is given for context.

Table: each policy on the same seeds, true tracking error from ``info`` (analysis only),
metrics from :mod:`ntsmc_gym.apps.evaluation.metrics`; mean ± std over seeds. Prints JSON (and the
table as Markdown with ``--markdown``).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np


def _env(robot: str, seconds: float):
    import gymnasium as gym

    import ntsmc_gym  # noqa: F401
    from ntsmc_gym.wrappers import make_observer

    return make_observer(gym.make("ntsmc_gym/ArmTracking-v0", robot=robot, scenario="full",
                                  episode_seconds=seconds), "adaptive")


def _observations(robot: str, steps: int) -> tuple[np.ndarray, float, float]:
    from ntsmc_gym.policies import make_policy

    env = _env(robot, steps * 0.002 + 1.0)
    dt = float(env.unwrapped.control_dt)
    policy = make_policy("ctc", env)
    obs, _ = env.reset(seed=0)
    out, t_step = [obs], 0.0
    for _ in range(steps - 1):
        a, _ = policy.predict(obs)
        t0 = time.perf_counter()
        obs, _, term, trunc, _ = env.step(a)
        t_step += time.perf_counter() - t0
        out.append(obs)
        if term or trunc:
            break
    env.close()
    return np.array(out), dt, t_step / max(len(out) - 1, 1)


def _timing(robot: str, steps: int, repeats: int) -> dict:
    import gymnasium as gym

    import ntsmc_gym  # noqa: F401
    from ntsmc_gym.policies import available_policies, make_policy

    obs, dt, t_ukf_step = _observations(robot, steps)
    env = _env(robot, 1.0)
    lay = env.get_wrapper_attr("obs_layout")
    model = env.unwrapped.nominal_model()

    def best(fn) -> float:
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            fn()
            times.append((time.perf_counter() - t0) / len(obs))
        return min(times)

    def model_terms() -> None:
        for o in obs:
            q, dq = o[lay["q"]].astype(float), o[lay["dq"]].astype(float)
            model.inverse_dynamics(q[None], dq[None], o[None, lay["ddq_ref"]].astype(float))

    t_base = best(model_terms)
    result = {}
    for name in available_policies():
        policy = make_policy(name, env)

        def run(policy=policy) -> None:
            policy.reset()
            for o in obs:
                policy.predict(o)

        t = best(run)
        result[name] = {"us_per_predict": round(t * 1e6, 2),
                        "fraction_of_control_period": round(t / dt, 4),
                        "ratio_to_rnea": round(t / t_base, 2)}
    env.close()
    del gym
    return {"control_period_us": dt * 1e6, "baseline_rnea_us": round(t_base * 1e6, 2),
            "ukf_env_step_us": round(t_ukf_step * 1e6, 1), "calls": len(obs),
            "policies": result}


def tracking_table(robot: str = "puma560", seeds=(0, 1, 2), seconds: float = 4.0,
                   policies=None) -> dict:
    """RMSE (mrad), max |e| (mrad) and chattering (N·m/s) per policy on ``full`` through the
    adaptive UKF: ``{policy: {metric: [mean, std]}}``."""
    from ntsmc_gym.apps.evaluation import metrics as M
    from ntsmc_gym.policies import available_policies, make_policy

    names = list(policies) if policies else available_policies()
    table = {}
    for name in names:
        env = _env(robot, seconds)
        dt = float(env.unwrapped.control_dt)
        policy = make_policy(name, env)
        rows = []
        for seed in seeds:
            obs, info = env.reset(seed=int(seed))
            errs, taus, start, ended = [], [], True, False
            while True:
                a, _ = policy.predict(obs, episode_start=np.array([start]))
                start = False
                obs, _, term, trunc, info = env.step(a)
                errs.append(info["q"] - info["q_ref"])
                taus.append(info["tau"])
                if term or trunc:
                    ended = bool(term)
                    break
            e, tau = np.array(errs), np.array(taus)
            rows.append((M.rmse(e) * 1e3, M.max_abs_error(e) * 1e3, M.chattering(tau, dt),
                         ended))
        env.close()
        arr = np.array([r[:3] for r in rows])
        table[name] = {
            "rmse_mrad": [round(float(arr[:, 0].mean()), 3), round(float(arr[:, 0].std()), 3)],
            "max_err_mrad": [round(float(arr[:, 1].mean()), 2), round(float(arr[:, 1].std()), 2)],
            "chattering_Nm_per_s": [round(float(arr[:, 2].mean()), 0),
                                    round(float(arr[:, 2].std()), 0)],
            "terminated_episodes": int(sum(r[3] for r in rows)),
        }
    return table


def markdown(table: dict) -> str:
    lines = ["| policy | RMSE (mrad) | max abs error (mrad) | chattering (N·m/s) |",
             "|---|---|---|---|"]
    for name, m in table.items():
        r, x, c = m["rmse_mrad"], m["max_err_mrad"], m["chattering_Nm_per_s"]
        lines.append(f"| {name} | {r[0]:.2f} ± {r[1]:.2f} | {x[0]:.1f} ± {x[1]:.1f} | "
                     f"{c[0]:.0f} ± {c[1]:.0f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="ntsmc-gym bench policies", description=__doc__.split(
        "\n\n")[0])
    ap.add_argument("--robot", default="puma560")
    ap.add_argument("--steps", type=int, default=500, help="observations replayed for timing")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--seconds", type=float, default=4.0, help="episode length of the table")
    ap.add_argument("--no-table", action="store_true", help="timing only")
    ap.add_argument("--markdown", action="store_true", help="also print the table as Markdown")
    args = ap.parse_args(argv)
    if args.steps < 2 or args.repeats < 1:
        ap.error("--steps must be >= 2 and --repeats >= 1")
    out = {"benchmark": "policies", "robot": args.robot,
           "timing": _timing(args.robot, args.steps, args.repeats)}
    if not args.no_table:
        out["table_full_adaptive_ukf"] = {"seeds": args.seeds, "episode_seconds": args.seconds,
                                          "metrics": tracking_table(args.robot, args.seeds,
                                                                    args.seconds)}
    print(json.dumps(out, indent=2))
    if args.markdown and not args.no_table:
        print()
        print(markdown(out["table_full_adaptive_ukf"]["metrics"]))
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
