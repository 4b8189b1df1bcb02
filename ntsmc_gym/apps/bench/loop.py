"""Benchmark: the closed loop (env + adaptive UKF + NN-NTSMC) against its irreducible parts.

``ntsmc-gym bench loop [--robot puma560] [--scenario full] [--policy nn-ntsmc]
[--steps 1000] [--repeats 3] [--no-augmented] [--json]``

Figure: the time of one control step of the closed loop in one process, ``predict`` of the
policy plus ``step`` of ``make_observer(gym.make(...), "adaptive")`` (the env with its
Gymnasium wrappers and the UKF wrapper), averaged over ``steps`` steps of one episode (the
reset is not timed); split into the env's own step, the observer (wrapper step less the env
step) and ``predict``. Baseline (measured in the same run): the parts no implementation of
this loop can skip, per control step —

* the raw PyBullet substeps: torques set once, ``physics_freq / control_freq`` calls of
  ``stepSimulation``, joint states read once, on the task's URDF (bare ``pybullet``);
* one batched nominal-model step of the filter's sigma points (``2L + 1`` of them, ``L = 2n``:
  25 for the PUMA 560), ``NominalModel.step`` over the control period;
* one RNEA, ``NominalModel.inverse_dynamics`` on one state (the controller's model term).

Ratio: figure / baseline (goal <= 2.0). Real-time factor: control period / figure. The same is
reported for the ``"augmented"`` observer (``L = 3n``: 18 states, 37 points). Best of
``repeats``, interleaved, so a busy machine slows all alike. Times are the process's CPU time
(``time.process_time``): on a shared 2-core machine the wall clock also counts other jobs and
the hypervisor's steal, which made the ratio wander by 20 %; CPU time repeats to a few per
cent. (The parts are timed warm, in tight loops; inside the loop the same calls run with
cold caches, which is part of what the ratio measures.)
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import gymnasium as gym
import numpy as np

from ntsmc_gym.apps.errors import user_errors

from .report import emit, summary

GOAL_RATIO = 2.0
_clock = time.process_time  # CPU time of this process (see the module doc)


class _Timed(gym.Wrapper):
    """Accumulates the wall time of the wrapped env's ``step`` (s)."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.elapsed = 0.0

    def step(self, action: Any):
        t0 = _clock()
        out = self.env.step(action)
        self.elapsed += _clock() - t0
        return out


def _stack(robot: str, scenario: str, observer: str, steps: int, control_freq: int
           ) -> tuple[gym.Env, _Timed]:
    import ntsmc_gym
    from ntsmc_gym.wrappers import make_observer

    base = gym.make(ntsmc_gym.ENV_ID, robot=robot, scenario=scenario,
                    control_freq=control_freq, episode_seconds=(steps + 1) / control_freq)
    timed = _Timed(base)
    return make_observer(timed, observer), timed


def _loop(robot: str, scenario: str, observer: str, policy: str, steps: int,
          control_freq: int) -> dict[str, float]:
    """Seconds per control step: total, env, observer, predict."""
    from ntsmc_gym.policies import make_policy

    env, timed = _stack(robot, scenario, observer, steps, control_freq)
    try:
        pol = make_policy(policy, env)
        obs, _ = env.reset(seed=0)
        t_pred = 0.0
        done = 0
        start = _clock()
        for _ in range(steps):
            t0 = _clock()
            action, _ = pol.predict(obs)
            t_pred += _clock() - t0
            obs, _, terminated, truncated, _ = env.step(action)
            done += 1
            if terminated or truncated:
                break
        total = _clock() - start
    finally:
        env.close()
    t_env = timed.elapsed
    return {"total": total / done, "env": t_env / done,
            "observer": (total - t_pred - t_env) / done, "predict": t_pred / done}


def _task(robot: str, control_freq: int) -> dict[str, Any]:
    """URDF, joint names, rates, limits and the nominal model, from one env made and closed."""
    from ntsmc_gym.rollout import make_env
    from ntsmc_gym.spec import task_spec

    env = make_env(robot, "nominal", "none", control_freq=control_freq)
    try:
        spec = task_spec(env)
        joints = tuple(env.get_wrapper_attr("robot").joint_names)
    finally:
        env.close()
    model = spec.nominal_model()
    return {"urdf": spec.urdf_path, "joints": joints, "physics_dt": float(spec.physics_dt),
            "control_dt": float(spec.control_dt),
            "substeps": int(round(spec.control_dt / spec.physics_dt)),
            "model": model, "home": np.asarray(spec.home, dtype=float),
            "hold": model.gravity(np.asarray(spec.home, dtype=float))}


def _raw_pybullet(task: dict[str, Any], steps: int) -> float:
    """Seconds per control step of bare PyBullet torque control (substeps per step)."""
    import pybullet as pb

    client = pb.connect(pb.DIRECT)
    try:
        pb.setGravity(0, 0, -9.81, physicsClientId=client)
        pb.setTimeStep(task["physics_dt"], physicsClientId=client)
        body = pb.loadURDF(task["urdf"], useFixedBase=True,
                           flags=pb.URDF_USE_INERTIA_FROM_FILE, physicsClientId=client)
        by_name = {pb.getJointInfo(body, j, physicsClientId=client)[1].decode(): j
                   for j in range(pb.getNumJoints(body, physicsClientId=client))}
        ids = [by_name[n] for n in task["joints"]]
        for jid, qi in zip(ids, task["home"], strict=True):
            pb.resetJointState(body, jid, float(qi), 0.0, physicsClientId=client)
        pb.setJointMotorControlArray(body, ids, pb.VELOCITY_CONTROL, forces=[0.0] * len(ids),
                                     physicsClientId=client)
        tau = task["hold"]
        start = _clock()
        for _ in range(steps):
            pb.setJointMotorControlArray(body, ids, pb.TORQUE_CONTROL, forces=tau,
                                         physicsClientId=client)
            for _ in range(task["substeps"]):
                pb.stepSimulation(physicsClientId=client)
            states = pb.getJointStates(body, ids, physicsClientId=client)
            tau = task["hold"] - 0.1 * np.array([s[1] for s in states])
        return (_clock() - start) / steps
    finally:
        pb.disconnect(physicsClientId=client)


def _model_step(task: dict[str, Any], points: int, reps: int) -> float:
    """Seconds of one batched nominal step of ``points`` states over the control period."""
    model, dt, home = task["model"], task["control_dt"], task["home"]
    rng = np.random.default_rng(0)
    q = home + 0.01 * rng.standard_normal((points, home.size))
    dq = 0.1 * rng.standard_normal((points, home.size))
    tau = np.tile(task["hold"], (points, 1))
    start = _clock()
    for _ in range(reps):
        model.step(q, dq, tau, dt)
    return (_clock() - start) / reps


def _rnea(task: dict[str, Any], reps: int) -> float:
    """Seconds of one RNEA call on one state, as the controllers make it."""
    model, home = task["model"], task["home"]
    q, dq, ddq = home[None], np.full((1, home.size), 0.1), np.full((1, home.size), 0.5)
    start = _clock()
    for _ in range(reps):
        model.inverse_dynamics(q, dq, ddq)
    return (_clock() - start) / reps


def _us(x: float) -> float:
    return round(x * 1e6, 1)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="ntsmc-gym bench loop", description=__doc__.split("\n")[0])
    ap.add_argument("--robot", default="puma560", help="puma560 (default), ur5 or a URDF")
    ap.add_argument("--scenario", default="full", help="scenario of the closed loop (full)")
    ap.add_argument("--policy", default="nn-ntsmc", help="controller (nn-ntsmc)")
    ap.add_argument("--control-freq", type=int, default=500, help="Hz (500)")
    ap.add_argument("--steps", type=int, default=1000, help="timed control steps per repeat")
    ap.add_argument("--repeats", type=int, default=3, help="best of N, interleaved")
    ap.add_argument("--no-augmented", action="store_true", help="skip the augmented observer")
    ap.add_argument("--json", action="store_true", help="print the results as JSON")
    args = ap.parse_args(argv)
    if args.steps < 1 or args.repeats < 1 or args.control_freq < 1:
        ap.error("--steps, --repeats and --control-freq must be >= 1")
    task = user_errors(_task, args.robot, args.control_freq)
    user_errors(lambda: _stack(args.robot, args.scenario, "adaptive", 1,
                               args.control_freq)[0].close())  # bad scenario: a user error
    n = task["home"].size
    observers = {"adaptive": 2 * n} if args.no_augmented else {"adaptive": 2 * n,
                                                                 "augmented": 3 * n}
    loops: dict[str, list[dict[str, float]]] = {o: [] for o in observers}
    models: dict[str, list[float]] = {o: [] for o in observers}
    raw, rnea = [], []
    reps = max(20, args.steps // 10)
    for _ in range(args.repeats):  # interleaved: machine noise hits all alike
        raw.append(_raw_pybullet(task, args.steps))
        rnea.append(_rnea(task, reps))
        for obs, dim in observers.items():
            models[obs].append(_model_step(task, 2 * dim + 1, reps))
            loops[obs].append(_loop(args.robot, args.scenario, obs, args.policy, args.steps,
                                    args.control_freq))
    dt = task["control_dt"]
    t_raw, t_rnea = min(raw), min(rnea)
    result: dict[str, Any] = {
        "benchmark": "loop", "robot": args.robot, "scenario": args.scenario,
        "policy": args.policy, "control_freq_hz": args.control_freq,
        "substeps": task["substeps"], "steps": args.steps, "repeats": args.repeats,
        "raw_pybullet_substeps_us": _us(t_raw), "rnea_us": _us(t_rnea), "goal_ratio": GOAL_RATIO,
        "observers": {},
    }
    lines = []
    for obs, dim in observers.items():
        best = min(loops[obs], key=lambda r: r["total"])
        t_model = min(models[obs])
        base = t_raw + t_model + t_rnea
        result["observers"][obs] = {
            "state_dim": dim, "sigma_points": 2 * dim + 1,
            "loop_us_per_step": _us(best["total"]), "env_step_us": _us(best["env"]),
            "observer_us": _us(best["observer"]), "predict_us": _us(best["predict"]),
            "model_step_us": _us(t_model), "irreducible_us": _us(base),
            "ratio_loop_over_irreducible": round(best["total"] / base, 3),
            "real_time_factor": round(dt / best["total"], 2),
        }
        lines.append(
            f"{obs} UKF ({dim} states, {2 * dim + 1} points): loop {best['total'] * 1e6:.0f} µs"
            f" per step (env {best['env'] * 1e6:.0f}, observer {best['observer'] * 1e6:.0f}, "
            f"predict {best['predict'] * 1e6:.0f}); irreducible {base * 1e6:.0f} µs (PyBullet "
            f"{t_raw * 1e6:.0f} + {2 * dim + 1}-point model step {t_model * 1e6:.0f} + RNEA "
            f"{t_rnea * 1e6:.0f}); ratio {best['total'] / base:.3g}, real-time factor "
            f"{dt / best['total']:.3g}")
    head = result["observers"]["adaptive"]
    lines.append(summary(
        f"closed loop env + adaptive UKF + {args.policy} ({args.robot}, {args.scenario}, "
        f"{args.control_freq} Hz)", head["loop_us_per_step"],
        f"irreducible parts (raw PyBullet x{task['substeps']} + {head['sigma_points']}-point "
        "nominal step + RNEA)", head["irreducible_us"], "µs per control step",
        "loop / irreducible", head["ratio_loop_over_irreducible"],
        f"(real-time factor {head['real_time_factor']:.3g}; goal <= {GOAL_RATIO})"))
    emit(result, "\n".join(lines), args.json)
    return 0
