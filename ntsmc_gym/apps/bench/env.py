"""Benchmark: the environment's ``step`` against raw PyBullet stepping of the same robot.

Raw = per physics step: set joint torques + ``stepSimulation`` + ``getJointStates``, the least
any PyBullet torque-controlled env must do. Env = ``ArmTrackingEnv.step`` with the ``full``
scenario (noise, disturbances, friction, payload, end-effector force) at
``control_freq == physics_freq``, so both count one physics step per call. Prints JSON with
both rates and their ratio (goal: env >= 70% of raw).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import pybullet as pb


def _raw_rate(urdf_path: str, joint_names: tuple[str, ...], dt: float, steps: int) -> float:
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
        tau = np.zeros(len(ids))
        start = time.perf_counter()
        for _ in range(steps):
            pb.setJointMotorControlArray(body, ids, pb.TORQUE_CONTROL, forces=tau,
                                         physicsClientId=client)
            pb.stepSimulation(physicsClientId=client)
            states = pb.getJointStates(body, ids, physicsClientId=client)
            tau = -0.1 * np.array([s[1] for s in states])
        return steps / (time.perf_counter() - start)
    finally:
        pb.disconnect(physicsClientId=client)


def _env_rate(robot: str, scenario: str, physics_freq: int, steps: int) -> float:
    """Steps per second of ``env.step`` alone (resets are not timed)."""
    import gymnasium as gym

    import ntsmc_gym  # noqa: F401 - registers the id

    env = gym.make("ntsmc_gym/ArmTracking-v0", robot=robot, scenario=scenario,
                   physics_freq=physics_freq, control_freq=physics_freq,
                   episode_seconds=steps / physics_freq + 1.0).unwrapped
    try:
        env.reset(seed=0)
        # Hold the arm near home with its nominal gravity torque (a constant action, so the
        # loop times the environment and nothing else).
        hold = env.nominal_model().gravity(env.robot.home) / env.robot.torque_limits
        action = hold.astype(np.float32)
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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="ntsmc-gym bench env", description=__doc__)
    parser.add_argument("--robot", default="puma560")
    parser.add_argument("--physics-freq", type=int, default=1000)
    parser.add_argument("--steps", type=int, default=5000)
    parser.add_argument("--repeats", type=int, default=3, help="best of N, interleaved")
    args = parser.parse_args(argv)
    from ntsmc_gym.robots import load_robot

    spec = load_robot(args.robot)
    raw, env, nominal = [], [], []
    for _ in range(args.repeats):  # interleave so that machine noise hits both alike
        raw.append(_raw_rate(spec.urdf_path, spec.joint_names, 1.0 / args.physics_freq,
                             args.steps))
        env.append(_env_rate(args.robot, "full", args.physics_freq, args.steps))
        nominal.append(_env_rate(args.robot, "nominal", args.physics_freq, args.steps))
    result = {
        "benchmark": "env",
        "robot": args.robot,
        "physics_freq": args.physics_freq,
        "control_freq": args.physics_freq,
        "steps": args.steps,
        "raw_pybullet_steps_per_s": round(max(raw), 1),
        "env_full_steps_per_s": round(max(env), 1),
        "ratio_env_over_raw": round(max(env) / max(raw), 3),
        "env_nominal_steps_per_s": round(max(nominal), 1),
        "ratio_env_nominal_over_raw": round(max(nominal) / max(raw), 3),
        "goal_ratio": 0.7,
    }
    print(json.dumps(result, indent=2))
    return 0
