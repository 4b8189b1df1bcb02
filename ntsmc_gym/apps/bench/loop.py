"""Benchmark: the closed loop (env + adaptive UKF + NN-NTSMC) against its irreducible parts.

``ntsmc-gym bench loop [--robot puma560] [--scenario full] [--policy nn-ntsmc]
[--batch 1,16] [--steps 2000] [--repeats 3] [--no-augmented] [--compare-seconds 0.5] [--json]``

Figure, per batch size B: the time of one *episode-step* of the closed loop in one process —
one control step of ``B`` episodes in lockstep, ``predict`` of the policy on the batch plus
``step`` of ``make_vector_observer(gym.make_vec(...), "adaptive")`` (the vector env and the
batched UKF), divided by ``B``; averaged over ``max(100, steps / B)`` control steps (the reset
is not timed); split into the env's own step, the observer (wrapper step less the env step)
and ``predict``. Baseline (measured in the same run): the parts no implementation of this
loop can skip, per episode-step (B = 1 runs the single env and observer, which is what a
batch of one runs on everywhere) —

* the raw PyBullet substeps of one arm: torques set once, ``physics_freq / control_freq``
  calls of ``stepSimulation``, joint states read once, on the task's URDF (bare
  ``pybullet``; each row has its own client, so this cost does not shrink with B);
* the batched nominal-model step of all ``B (2L + 1)`` sigma points (``L = 2n``: 25 per
  episode for the PUMA 560), ``NominalModel.step`` over the control period, divided by B;
* one RNEA per arm, ``NominalModel.inverse_dynamics`` on B states, divided by B.

Ratio: figure / baseline (goal <= 1.5 at B = 16). Real-time factor: control period / figure.
A last line gives the end-to-end throughput of ``compare``'s episode path
(:func:`~ntsmc_gym.apps.evaluation.episodes.run_tasks`, one worker, the policy on ``full``,
``DEFAULT_BATCH`` episodes of ``--compare-seconds``) at the default batch against
``batch = 1``, in episode-steps per second, measured in the same run. The same is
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
from gymnasium.vector import VectorWrapper

import ntsmc_gym
from ntsmc_gym.apps.commands._common import RATE, REPEATS, TIMED_STEPS
from ntsmc_gym.apps.errors import user_errors
from ntsmc_gym.apps.evaluation.episodes import DEFAULT_BATCH, EpisodeTask, EvalSettings, run_tasks
from ntsmc_gym.envs._pybullet import pb
from ntsmc_gym.policies import available_policies, make_policy
from ntsmc_gym.rollout import make_env
from ntsmc_gym.spec import task_spec
from ntsmc_gym.wrappers import make_observer, make_vector_observer

from .report import emit, summary

GOAL_RATIO = 1.5  # at B = 16 (the single-episode loop's floor was 2.0)
_clock = time.process_time  # CPU time of this process (see the module doc)


def _vector_stack(robot: str, scenario: str, observer: str, batch: int, steps: int,
                  control_freq: int) -> tuple[Any, Any, Any]:
    """``(observed vector env, timed inner vector env, raw vector env)``."""


    venv = gym.make_vec(ntsmc_gym.ENV_ID, num_envs=batch, vectorization_mode="vector_entry_point",
                        robot=robot, scenario=scenario, control_freq=control_freq,
                        episode_seconds=(steps + 1) / control_freq, autoreset_mode="Disabled")

    class Timed(VectorWrapper):
        def __init__(self, env: Any) -> None:
            super().__init__(env)
            self.task_spec = env.task_spec
            self.elapsed = 0.0

        def step(self, actions: Any):
            t0 = _clock()
            out = self.env.step(actions)
            self.elapsed += _clock() - t0
            return out

    timed = Timed(venv)
    return make_vector_observer(timed, observer), timed, venv


class _TimedSingle(gym.Wrapper):
    """Accumulates the time of the wrapped single env's ``step`` (s)."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.elapsed = 0.0

    def step(self, action: Any):
        t0 = _clock()
        out = self.env.step(action)
        self.elapsed += _clock() - t0
        return out


def _single_stack(robot: str, scenario: str, observer: str, steps: int, control_freq: int
                  ) -> tuple[Any, Any, Any]:
    """B = 1: the single env and observer (what a one-episode batch runs on)."""

    base = gym.make(ntsmc_gym.ENV_ID, robot=robot, scenario=scenario,
                    control_freq=control_freq, episode_seconds=(steps + 1) / control_freq)
    timed = _TimedSingle(base)
    return make_observer(timed, observer), timed, base


def _loop(robot: str, scenario: str, observer: str, policy: str, batch: int, steps: int,
          control_freq: int) -> dict[str, float]:
    """Seconds per episode-step: total, env, observer, predict (B = 1: the single env)."""

    if batch == 1:
        env, timed, raw = _single_stack(robot, scenario, observer, steps, control_freq)
    else:
        env, timed, raw = _vector_stack(robot, scenario, observer, batch, steps, control_freq)
    try:
        pol = make_policy(policy, env)
        obs, _ = env.reset(seed=list(range(batch)) if batch > 1 else 0)
        start_rows = np.ones(batch, dtype=bool)
        t_pred = 0.0
        done = 0
        start = _clock()
        for _ in range(steps):
            t0 = _clock()
            action, _ = pol.predict(obs, episode_start=start_rows)
            t_pred += _clock() - t0
            start_rows = np.zeros(batch, dtype=bool)
            obs, _, terminated, truncated, _ = env.step(action)
            done += batch
            if np.any(terminated) or np.any(truncated):
                break
        total = _clock() - start
    finally:
        raw.close()
    t_env = timed.elapsed
    return {"total": total / done, "env": t_env / done,
            "observer": (total - t_pred - t_env) / done, "predict": t_pred / done}


def _task(robot: str, control_freq: int) -> dict[str, Any]:
    """URDF, joint names, rates, limits and the nominal model, from one env made and closed."""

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


def _rnea(task: dict[str, Any], reps: int, batch: int = 1) -> float:
    """Seconds of one RNEA call on ``batch`` states, as the controllers make it."""
    model, home = task["model"], task["home"]
    q = np.tile(home, (batch, 1))
    dq, ddq = np.full((batch, home.size), 0.1), np.full((batch, home.size), 0.5)
    start = _clock()
    for _ in range(reps):
        model.inverse_dynamics(q, dq, ddq)
    return (_clock() - start) / reps


def _us(x: float) -> float:
    return round(x * 1e6, 1)


def _compare_path(policy: str, seconds: float, batch: int) -> float:
    """Episode-steps per second of ``run_tasks`` (one worker) at ``batch``."""

    settings = EvalSettings(episode_seconds=seconds, gains="default")
    tasks = [EpisodeTask(policy, "full", s, settings) for s in range(DEFAULT_BATCH)]
    t0 = time.perf_counter()
    res = run_tasks(tasks, 1, batch=batch)
    wall = time.perf_counter() - t0
    return sum(m["steps"] for m, _ in res) / wall


def _batches(text: str) -> list[int]:
    try:
        values = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        values = []
    if not values or any(v < 1 or v > 256 for v in values) or len(set(values)) != len(values):
        raise argparse.ArgumentTypeError(f"expected distinct batch sizes in 1..256, got {text!r}")
    return values


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="ntsmc-gym bench loop", description=__doc__.split("\n")[0])
    ap.add_argument("--robot", default="puma560", help="puma560 (default), ur5 or a URDF")
    ap.add_argument("--scenario", default="full", help="scenario of the closed loop (full)")
    ap.add_argument("--policy", default="nn-ntsmc", help="controller (nn-ntsmc)")
    ap.add_argument("--control-freq", type=RATE, default=500, help=f"{RATE.text} (500)")
    ap.add_argument("--batch", type=_batches, default=[1, DEFAULT_BATCH],
                    help=f"batch sizes B, comma-separated, 1..256 (1,{DEFAULT_BATCH})")
    ap.add_argument("--steps", type=TIMED_STEPS, default=2000,
                    help="timed episode-steps per batch size and repeat (2000; at least 100 "
                         "control steps)")
    ap.add_argument("--repeats", type=REPEATS, default=3,
                    help=f"best of N, interleaved, {REPEATS.text} (3)")
    ap.add_argument("--no-augmented", action="store_true", help="skip the augmented observer")
    ap.add_argument("--compare-seconds", type=float, default=0.5,
                    help="episode length of the compare-path line, s (0.5; 0 skips it)")
    ap.add_argument("--json", action="store_true", help="print the results as JSON")
    args = ap.parse_args(argv)
    if args.steps < 1 or args.repeats < 1 or args.control_freq < 1:
        ap.error("--steps, --repeats and --control-freq must be >= 1")
    if not (0 <= args.compare_seconds <= 60):
        ap.error(f"--compare-seconds must be in [0, 60], got {args.compare_seconds}")
    task = user_errors(_task, args.robot, args.control_freq)
    user_errors(lambda: _vector_stack(args.robot, args.scenario, "adaptive", 1, 1,
                                      args.control_freq)[2].close())  # bad scenario

    if args.policy not in available_policies():
        ap.error(f"--policy {args.policy!r}: expected one of {available_policies()}")
    n = task["home"].size
    observers = {"adaptive": 2 * n} if args.no_augmented else {"adaptive": 2 * n,
                                                                 "augmented": 3 * n}
    keys = [(obs, b) for obs in observers for b in args.batch]
    loops: dict[tuple[str, int], list[dict[str, float]]] = {k: [] for k in keys}
    models: dict[tuple[str, int], list[float]] = {k: [] for k in keys}
    rnea: dict[int, list[float]] = {b: [] for b in args.batch}
    raw: list[float] = []
    reps = 20
    for _ in range(args.repeats):  # interleaved: machine noise hits all alike
        raw.append(_raw_pybullet(task, 500))
        for b in args.batch:
            rnea[b].append(_rnea(task, reps, b) / b)
        for obs, dim in observers.items():
            for b in args.batch:
                models[obs, b].append(_model_step(task, b * (2 * dim + 1), reps) / b)
                control_steps = max(100, -(-args.steps // b))
                loops[obs, b].append(_loop(args.robot, args.scenario, obs, args.policy, b,
                                           control_steps, args.control_freq))
    compare = {}
    if args.compare_seconds > 0:
        for b in (DEFAULT_BATCH, 1):
            compare[b] = user_errors(_compare_path, args.policy, args.compare_seconds, b)
    dt = task["control_dt"]
    t_raw = min(raw)
    result: dict[str, Any] = {
        "benchmark": "loop", "robot": args.robot, "scenario": args.scenario,
        "policy": args.policy, "control_freq_hz": args.control_freq,
        "substeps": task["substeps"], "steps": args.steps, "repeats": args.repeats,
        "raw_pybullet_substeps_us": _us(t_raw), "goal_ratio": GOAL_RATIO,
        "observers": {},
    }
    lines = []
    for obs, dim in observers.items():
        result["observers"][obs] = {"state_dim": dim, "sigma_points": 2 * dim + 1,
                                    "batches": {}}
        for b in args.batch:
            best = min(loops[obs, b], key=lambda r: r["total"])
            t_model, t_rnea = min(models[obs, b]), min(rnea[b])
            base = t_raw + t_model + t_rnea
            result["observers"][obs]["batches"][str(b)] = {
                "loop_us_per_episode_step": _us(best["total"]),
                "env_step_us": _us(best["env"]), "observer_us": _us(best["observer"]),
                "predict_us": _us(best["predict"]), "model_step_us": _us(t_model),
                "rnea_us": _us(t_rnea), "irreducible_us": _us(base),
                "ratio_loop_over_irreducible": round(best["total"] / base, 3),
                "real_time_factor_per_episode": round(dt / best["total"], 2),
            }
            lines.append(
                f"{obs} UKF ({dim} states, {2 * dim + 1} points/episode), B = {b}: loop "
                f"{best['total'] * 1e6:.0f} µs per episode-step (env {best['env'] * 1e6:.0f}, "
                f"observer {best['observer'] * 1e6:.0f}, predict {best['predict'] * 1e6:.0f}); "
                f"irreducible {base * 1e6:.0f} µs (PyBullet {t_raw * 1e6:.0f} + model step "
                f"{t_model * 1e6:.0f} + RNEA {t_rnea * 1e6:.0f}); ratio {best['total'] / base:.3g}")
    head_b = DEFAULT_BATCH if DEFAULT_BATCH in args.batch else args.batch[-1]
    head = result["observers"]["adaptive"]["batches"][str(head_b)]
    lines.append(summary(
        f"closed loop vector env + adaptive UKF bank + {args.policy} ({args.robot}, "
        f"{args.scenario}, {args.control_freq} Hz, B = {head_b})",
        head["loop_us_per_episode_step"],
        f"irreducible parts (raw PyBullet x{task['substeps']} per arm + "
        f"{head_b}x{result['observers']['adaptive']['sigma_points']}-point nominal step / B "
        "+ RNEA per arm)", head["irreducible_us"], "µs per episode-step",
        "loop / irreducible", head["ratio_loop_over_irreducible"],
        f"(goal <= {GOAL_RATIO} at B = 16)"))
    if compare:
        fast, slow = compare[DEFAULT_BATCH], compare[1]
        result["compare_path_steps_per_s"] = {str(DEFAULT_BATCH): round(fast, 1),
                                              "1": round(slow, 1)}
        lines.append(summary(
            f"compare's episode path, batch {DEFAULT_BATCH} (one worker, {args.policy} on "
            f"full, {DEFAULT_BATCH} episodes of {args.compare_seconds:g} s)", round(fast, 1),
            "the same with batch 1", round(slow, 1), "episode-steps per s",
            "batched / serial", round(fast / slow, 2), "(goal >= 3)"))
    emit(result, "\n".join(lines), args.json)
    return 0
