"""Benchmark: the environment's ``step`` against raw PyBullet stepping of the same robot.

``ntsmc-gym bench env [--robot puma560] [--physics-freq 1000] [--steps 5000] [--repeats 3]
[--json]``

Raw (the baseline) = the least a PyBullet loop must do per physics step to integrate the
arm *with its rotor inertia* ``(M + J_a) q̈ + h = τ`` (PyBullet has none): ``getJointStates``,
``calculateMassMatrix`` + ``calculateInverseDynamics`` (``M``, ``h``) of the body, a 6×6
solve for ``q̈* = (M + J_a)⁻¹(τ − h)``, ``setJointMotorControlArray(τ − J_a q̈*)`` and
``stepSimulation``, on the task's URDF with the robot's ``J_a`` and a damping torque
``τ = −0.1 q̇``. Env (the figure) = ``env.step`` of ``make_env(robot, "full")`` (noise,
disturbances, viscous and Coulomb friction, payload, end-effector force, rotor inertia; the
Gymnasium wrappers users step through) at ``control_freq == physics_freq``, so both count one
physics step per call; the ``nominal`` scenario is measured too. The action holds the arm near
home with the nominal gravity torque (task spec: ``nominal_model().gravity(home) /
torque_limits``), so the loop times the env and nothing else. Best of ``repeats``,
interleaved. Goal: env >= 60 % of raw. Beside it: the vector env (``--batch`` rows of
``full``, same action per row), in arm-steps per second.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import ntsmc_gym
from ntsmc_gym.apps.commands._common import BATCH, RATE, REPEATS, TIMED_STEPS
from ntsmc_gym.apps.errors import user_errors
from ntsmc_gym.envs._pybullet import pb
from ntsmc_gym.rollout import make_env
from ntsmc_gym.spec import task_spec

from .report import emit, summary

GOAL_RATIO = 0.6


def _make(robot: str, scenario: str, physics_freq: int, steps: int):
    return make_env(robot, scenario, "none", physics_freq=physics_freq,
                    control_freq=physics_freq, episode_seconds=(steps + 1) / physics_freq)


def _raw_rate(urdf_path: str, joint_names: tuple[str, ...], armature: np.ndarray, dt: float,
              steps: int) -> float:
    """Physics steps per second of a bare PyBullet loop integrating ``(M + J_a) q̈ + h = τ``."""

    client = pb.connect(pb.DIRECT)
    try:
        pb.setGravity(0, 0, -9.81, physicsClientId=client)
        pb.setTimeStep(dt, physicsClientId=client)
        body = pb.loadURDF(urdf_path, useFixedBase=True, flags=pb.URDF_USE_INERTIA_FROM_FILE,
                           physicsClientId=client)
        by_name = {pb.getJointInfo(body, j, physicsClientId=client)[1].decode(): j
                   for j in range(pb.getNumJoints(body, physicsClientId=client))}
        ids = [by_name[n] for n in joint_names]
        pb.setJointMotorControlArray(body, ids, pb.VELOCITY_CONTROL, forces=[0.0] * len(ids),
                                     physicsClientId=client)
        arm = np.diag(armature)
        zeros = [0.0] * len(ids)
        states = pb.getJointStates(body, ids, physicsClientId=client)
        start = time.perf_counter()
        for _ in range(steps):
            q = [s[0] for s in states]
            dq = [s[1] for s in states]
            m = np.array(pb.calculateMassMatrix(body, q, physicsClientId=client))
            h = np.array(pb.calculateInverseDynamics(body, q, dq, zeros, physicsClientId=client))
            tau = -0.1 * np.array(dq)
            acc = np.linalg.solve(m + arm, tau - h)
            pb.setJointMotorControlArray(body, ids, pb.TORQUE_CONTROL,
                                         forces=(tau - armature * acc).tolist(),
                                         physicsClientId=client)
            pb.stepSimulation(physicsClientId=client)
            states = pb.getJointStates(body, ids, physicsClientId=client)
        return steps / (time.perf_counter() - start)
    finally:
        pb.disconnect(physicsClientId=client)


def _env_rate(robot: str, scenario: str, physics_freq: int, steps: int) -> float:
    """Steps per second of ``env.step`` alone (the reset is not timed)."""

    env = _make(robot, scenario, physics_freq, steps)
    try:
        spec = task_spec(env)
        hold = spec.nominal_model().gravity(spec.home) / spec.torque_limits
        action = np.clip(hold, -1.0, 1.0).astype(np.float32)
        env.reset(seed=0)
        elapsed = 0.0
        for _ in range(steps):
            start = time.perf_counter()
            _, _, terminated, truncated, _ = env.step(action)
            elapsed += time.perf_counter() - start
            if terminated or truncated:
                env.reset()
        return steps / elapsed
    finally:
        env.close()


def _vector_rate(robot: str, scenario: str, physics_freq: int, steps: int, batch: int) -> float:
    """Arm-steps per second of ``ArmTrackingVectorEnv.step`` with ``batch`` rows (the reset
    is not timed): ``steps`` arm-steps in all, ``steps / batch`` batched steps."""


    calls = max(1, steps // batch)
    venv = gym.make_vec(ntsmc_gym.ENV_ID, num_envs=batch,
                        vectorization_mode="vector_entry_point", robot=robot, scenario=scenario,
                        physics_freq=physics_freq, control_freq=physics_freq,
                        episode_seconds=(calls + 1) / physics_freq)
    try:
        spec = task_spec(venv)
        hold = spec.nominal_model().gravity(spec.home) / spec.torque_limits
        action = np.tile(np.clip(hold, -1.0, 1.0).astype(np.float32), (batch, 1))
        venv.reset(seed=0)
        elapsed = 0.0
        for _ in range(calls):
            start = time.perf_counter()
            venv.step(action)
            elapsed += time.perf_counter() - start
        return calls * batch / elapsed
    finally:
        venv.close()


def _robot_files(robot: str, physics_freq: int) -> tuple[str, tuple[str, ...], np.ndarray]:
    """The task's URDF (spec), the names of its actuated joints and their rotor inertia (the
    env's public ``robot`` description), from one env built and closed."""

    env = _make(robot, "full", physics_freq, 1)
    try:
        spec = task_spec(env)
        described = env.get_wrapper_attr("robot")
        joints = tuple(described.joint_names)
        if len(joints) != spec.n_joints:  # pragma: no cover - guards the baseline's meaning
            raise RuntimeError(f"{len(joints)} joint names for {spec.n_joints} joints")
        return spec.urdf_path, joints, np.asarray(described.armature, dtype=float)
    finally:
        env.close()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="ntsmc-gym bench env",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--robot", default="puma560", help="puma560 (default), ur5 or a URDF")
    parser.add_argument("--physics-freq", type=RATE, default=1000, help=f"{RATE.text} (1000)")
    parser.add_argument("--steps", type=TIMED_STEPS, default=5000,
                        help=f"timed steps per repeat, {TIMED_STEPS.text} (5000)")
    parser.add_argument("--repeats", type=REPEATS, default=3,
                        help=f"best of N, interleaved, {REPEATS.text} (3)")
    parser.add_argument("--batch", type=BATCH, default=16,
                        help=f"rows of the vector env measured beside the single env, "
                             f"{BATCH.text} (16)")
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    args = parser.parse_args(argv)
    if args.steps < 1 or args.repeats < 1 or args.physics_freq < 1:
        parser.error("--steps, --repeats and --physics-freq must be >= 1")
    urdf, joints, armature = user_errors(_robot_files, args.robot, args.physics_freq)
    raw, full, nominal, vector = [], [], [], []
    for _ in range(args.repeats):  # interleaved: machine noise hits all alike
        raw.append(_raw_rate(urdf, joints, armature, 1.0 / args.physics_freq, args.steps))
        full.append(_env_rate(args.robot, "full", args.physics_freq, args.steps))
        nominal.append(_env_rate(args.robot, "nominal", args.physics_freq, args.steps))
        vector.append(_vector_rate(args.robot, "full", args.physics_freq, args.steps,
                                   args.batch))
    r_raw, r_full, r_nom, r_vec = max(raw), max(full), max(nominal), max(vector)
    result = {
        "benchmark": "env", "robot": args.robot, "physics_freq": args.physics_freq,
        "control_freq": args.physics_freq, "steps": args.steps, "repeats": args.repeats,
        "raw_pybullet_rotor_steps_per_s": round(r_raw, 1),
        "env_full_steps_per_s": round(r_full, 1),
        "ratio_env_over_raw": round(r_full / r_raw, 3),
        "env_nominal_steps_per_s": round(r_nom, 1),
        "ratio_env_nominal_over_raw": round(r_nom / r_raw, 3),
        "vector_batch": args.batch,
        "vector_full_arm_steps_per_s": round(r_vec, 1),
        "ratio_vector_over_raw": round(r_vec / r_raw, 3),
        "goal_ratio": GOAL_RATIO,
    }
    text = "\n".join([
        f"env.step, nominal scenario = {r_nom:.1f} steps/s "
        f"({r_nom / r_raw:.3f} of raw)",
        f"vector env, full scenario, B = {args.batch} = {r_vec:.1f} arm-steps/s "
        f"({r_vec / r_raw:.3f} of raw, {r_vec / r_full:.2f}x the single env)",
        summary(f"env.step, full scenario ({args.robot}, {args.physics_freq} Hz)", r_full,
                "raw PyBullet step with rotor terms (M, h, solve), same URDF", r_raw,
                "steps/s",
                "env / raw", r_full / r_raw, f"(goal >= {GOAL_RATIO})"),
    ])
    emit(result, text, args.json)
    return 0
