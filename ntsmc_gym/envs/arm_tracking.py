"""``ntsmc_gym/ArmTracking-v0``: joint-space trajectory tracking by a torque-controlled arm.

The plant is PyBullet stepping the true robot (URDF plus the scenario's payload, mass scaling,
friction and disturbances). The controller sees noisy joint measurements only.
"""

from __future__ import annotations

import math
import os
from typing import Any

import gymnasium as gym
import numpy as np
import pybullet as pb
from gymnasium import spaces

from ntsmc_gym.dynamics import NominalModel
from ntsmc_gym.envs.disturbances import JointDisturbance
from ntsmc_gym.envs.noise import MeasurementNoise
from ntsmc_gym.envs.scenarios import ArmTrackingConfig
from ntsmc_gym.envs.trajectories import make_reference, sample_reference
from ntsmc_gym.robots import RobotSpec, load_robot
from ntsmc_gym.spec import APPLIED_TORQUE_KEY, ArmTaskSpec, NominalModelFactory


class ArmTrackingEnv(gym.Env):
    """Track a joint reference with a torque-controlled 6-DOF arm under hidden noise.

    ## Action space
    ``Box(-1, 1, (n,), float32)``: normalized joint torques; ``τ = clip(a, -1, 1) · τ_max``
    with ``τ_max = robot.torque_limits`` (N·m). Held constant over the control period
    (``physics_freq / control_freq`` physics steps).

    ## Observation space
    ``Box(low, high, (d,), float32)`` (generous bounds), laid out by ``obs_layout`` (name -> slice):
    ``q`` measured joint positions (rad, noisy, quantized); ``dq`` measured velocities (rad/s,
    only with ``measure_velocity=True``); ``q_ref``, ``dq_ref``, ``ddq_ref`` the reference at
    the current time (exact). d = 4n, or 5n with velocities.

    ## Reward
    ``exp(-||q - q_ref|| / reward_error_scale) - reward_effort_weight · mean(a²)``, from the
    true state. Bounded in (-w, 1], so surviving is never worse than terminating.

    ## Episode end
    Terminated when the state becomes non-finite or a joint leaves its limits; truncated after
    ``episode_seconds``.

    ## Info (truth, for analysis only: policies must not read it)
    ``t`` (s), ``q``, ``dq`` (true state), ``q_ref``, ``tau`` (applied N·m), ``tau_dist``
    (joint disturbance N·m, last physics step), ``noise_std`` (current position-noise std per
    joint, rad), ``velocity_noise_std``, ``payload_mass``, ``link_mass_scale``.

    ## Arguments
    ``scenario`` (``nominal``, ``noise``, ``disturbance``, ``mismatch``, ``full``) and any knob
    of :class:`~ntsmc_gym.envs.scenarios.ArmTrackingConfig` (its fields and its sections'
    fields, :data:`~ntsmc_gym.envs.scenarios.FLAT_KNOBS`) as a keyword, or ``config=`` a whole
    config; ``render_mode`` ``"rgb_array"`` (TinyRenderer, headless) or ``"human"`` (PyBullet
    GUI). Bad values raise ``ValueError`` naming the knob, here, never later. After
    :meth:`close`, ``reset``/``step``/``render`` raise ``RuntimeError``.
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 30}

    def __init__(
        self,
        scenario: str = "nominal",
        render_mode: str | None = None,
        config: ArmTrackingConfig | None = None,
        **options: Any,
    ) -> None:
        if config is None:
            config = ArmTrackingConfig.from_scenario(scenario, **options)
        elif options:
            raise ValueError(f"pass either config or keyword options, not both: {sorted(options)}")
        elif not isinstance(config, ArmTrackingConfig):
            raise ValueError(f"config must be an ArmTrackingConfig, got {config!r}")
        if render_mode not in (None, "rgb_array", "human"):
            raise ValueError(
                f"render_mode must be None, 'rgb_array' or 'human', got {render_mode!r}"
            )
        self.config = config
        self.render_mode = render_mode
        self.robot: RobotSpec = load_robot(config.robot, config.armature)
        n = self.robot.n_joints
        self.n_joints = n
        e0 = np.atleast_1d(np.asarray(config.reference.initial_error, dtype=float))
        if e0.shape not in ((1,), (n,)):
            raise ValueError(f"initial_error must be one number or {n} (one per joint), got "
                             f"{config.reference.initial_error!r}")
        self._initial_error = np.broadcast_to(e0, (n,)).copy()
        self.physics_freq = int(config.physics_freq)
        self.control_freq = int(config.control_freq)
        self.physics_dt = 1.0 / self.physics_freq
        self.control_dt = 1.0 / self.control_freq
        self.substeps = self.physics_freq // self.control_freq
        self.max_steps = int(round(config.episode_seconds * self.control_freq))

        self.action_space = spaces.Box(-1.0, 1.0, shape=(n,), dtype=np.float32)
        names = ["q"] + (["dq"] if config.measure_velocity else []) + ["q_ref", "dq_ref", "ddq_ref"]
        self.obs_layout = {name: slice(i * n, (i + 1) * n) for i, name in enumerate(names)}
        # Generous finite bounds (positions ±1 rad beyond the limits, velocities ±1e3 rad/s,
        # accelerations ±1e5 rad/s²): documentation for learners, never a clip.
        lo_q = self.robot.joint_limits[:, 0] - 1.0
        hi_q = self.robot.joint_limits[:, 1] + 1.0
        bounds = {"q": (lo_q, hi_q), "dq": (-1e3, 1e3), "q_ref": (lo_q, hi_q),
                  "dq_ref": (-1e3, 1e3), "ddq_ref": (-1e5, 1e5)}
        low = np.concatenate([np.broadcast_to(bounds[k][0], (n,)) for k in names])
        high = np.concatenate([np.broadcast_to(bounds[k][1], (n,)) for k in names])
        self.observation_space = spaces.Box(
            low.astype(np.float32), high.astype(np.float32), dtype=np.float32
        )

        self._noise_cfg = config.noise
        self._dist_cfg = config.disturbance
        self._traj_cfg = config.reference
        mismatch = config.mismatch
        self._payload_mass = mismatch.payload_mass
        self._reward_scale = config.reward.reward_error_scale
        self._effort_weight = config.reward.reward_effort_weight
        self._tau_max = self.robot.torque_limits.astype(float)
        self._lo = self.robot.joint_limits[:, 0]
        self._hi = self.robot.joint_limits[:, 1]
        self._viscous = mismatch.viscous_friction * self._tau_max
        self._has_viscous = bool(self._viscous.any())
        self._coulomb = mismatch.coulomb_friction * self._tau_max
        self._ee_force = np.asarray(self._dist_cfg.ee_force, dtype=float)
        self._ee_force_time = self._dist_cfg.ee_force_time
        self._has_ee_force = bool(np.any(self._ee_force != 0.0))
        self._zero = np.zeros(n)
        #: the published task contract (:mod:`ntsmc_gym.spec`); wrappers update its layout
        self.task_spec = ArmTaskSpec(
            robot=self.robot.name, urdf_path=self.robot.urdf_path, n_joints=n,
            obs_layout=self.obs_layout, obs_dim=int(self.observation_space.shape[0]),
            control_dt=self.control_dt, physics_dt=self.physics_dt, max_steps=self.max_steps,
            torque_limits=self._tau_max, joint_limits=self.robot.joint_limits,
            home=self.robot.home,
            model_factory=NominalModelFactory(self.robot.urdf_path, self.physics_dt),
        )

        self._client = -1
        if render_mode == "human" and os.name == "posix" and not os.environ.get("DISPLAY"):
            raise RuntimeError(
                "render_mode='human' opens the PyBullet GUI and needs a display (DISPLAY is "
                "unset); use render_mode='rgb_array' on a headless machine"
            )
        self._client = pb.connect(pb.GUI if render_mode == "human" else pb.DIRECT)
        if self._client < 0:
            raise RuntimeError("could not connect to PyBullet")
        self._body = -1
        self._joint_ids: list[int] = []
        self._tool_id = -1
        self._episode_ready = False
        self.np_random  # noqa: B018 - create the default generator

    # ------------------------------------------------------------------ public helpers
    def nominal_model(self) -> NominalModel:
        """The designer's model (``task_spec.nominal_model()``; a convenience for users)."""
        return self.task_spec.nominal_model()

    def action_to_torque(self, action: np.ndarray) -> np.ndarray:
        """Normalized action(s) (..., n) -> applied joint torques, N·m (clipped)."""
        return np.clip(np.asarray(action, dtype=float), -1.0, 1.0) * self._tau_max

    # ------------------------------------------------------------------ simulation set-up
    def _build_plant(self, rng: np.random.Generator) -> None:
        c = self._client
        pb.resetSimulation(physicsClientId=c)
        pb.setGravity(0.0, 0.0, -9.81, physicsClientId=c)
        pb.setTimeStep(self.physics_dt, physicsClientId=c)
        pb.setPhysicsEngineParameter(numSubSteps=0, deterministicOverlappingPairs=1,
                                     physicsClientId=c)
        self._body = pb.loadURDF(
            self.robot.urdf_path,
            useFixedBase=True,
            flags=pb.URDF_USE_INERTIA_FROM_FILE,
            physicsClientId=c,
        )
        by_name = {}
        for j in range(pb.getNumJoints(self._body, physicsClientId=c)):
            info = pb.getJointInfo(self._body, j, physicsClientId=c)
            by_name[info[1].decode()] = j
            if info[12].decode() == self.robot.tool_link:
                self._tool_id = j
        self._joint_ids = [by_name[name] for name in self.robot.joint_names]
        for link in range(-1, pb.getNumJoints(self._body, physicsClientId=c)):
            pb.changeDynamics(self._body, link, linearDamping=0.0, angularDamping=0.0,
                              jointDamping=0.0, physicsClientId=c)
        # Plant-only mismatch: mass scaling and payload, drawn per episode.
        self._mass_scale = float(rng.uniform(*self.config.mismatch.link_mass_scale))
        if self._mass_scale != 1.0:
            for link in self._joint_ids:
                mass, _, inertia = pb.getDynamicsInfo(self._body, link, physicsClientId=c)[:3]
                pb.changeDynamics(self._body, link, mass=mass * self._mass_scale,
                                  localInertiaDiagonal=[i * self._mass_scale for i in inertia],
                                  physicsClientId=c)
        if self._payload_mass > 0.0 and self._tool_id >= 0:
            m = self._payload_mass
            i_sphere = 0.4 * m * 0.04**2  # solid sphere of radius 4 cm
            pb.changeDynamics(self._body, self._tool_id, mass=m,
                              localInertiaDiagonal=[i_sphere] * 3, physicsClientId=c)
        # Default velocity motors off; Coulomb friction as a velocity motor with target 0 and
        # the friction torque as its force bound (stiction without a stiff explicit law).
        pb.setJointMotorControlArray(
            self._body, self._joint_ids, pb.VELOCITY_CONTROL,
            targetVelocities=[0.0] * self.n_joints, forces=self._coulomb.tolist(),
            physicsClientId=c,
        )

    # ------------------------------------------------------------------ precomputed signals
    # Reference, measurement noise and disturbances do not depend on the actions, so they are
    # drawn in blocks of ``_BLOCK`` steps (vectorized), which keeps ``step`` lean. Streams are
    # independent: changing the noise does not change the reference of a seed.
    _BLOCK = 1024

    def _fill_control_block(self, k0: int) -> None:
        times = (k0 + np.arange(self._BLOCK)) * self.control_dt
        self._ref = sample_reference(self._reference, times)
        self._zq_noise, self._zq_std = self._noise.position_block(times)
        if self.config.measure_velocity:
            self._zdq_noise, self._zdq_std = self._noise.velocity_block(times)
        self._cblock = k0

    def _fill_physics_block(self, j0: int) -> None:
        times = (j0 + np.arange(self._BLOCK * self.substeps)) * self.physics_dt
        self._dist = self._disturbance.block(times)
        self._pblock = j0

    # ------------------------------------------------------------------ gym API
    def _raise_if_closed(self) -> None:
        if self._client < 0:
            raise RuntimeError("environment is closed; make a new one")

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        self._raise_if_closed()
        super().reset(seed=seed)
        streams = self.np_random.integers(0, 2**63 - 1, size=4)
        rng_traj, rng_noise, rng_dist, rng_plant = (np.random.default_rng(int(s)) for s in streams)
        self._build_plant(rng_plant)
        self._reference = make_reference(self._traj_cfg, self.robot.home, self.robot.joint_limits,
                                         rng_traj)
        self._noise = MeasurementNoise(self._noise_cfg, self.n_joints, rng_noise)
        self._disturbance = JointDisturbance(self._dist_cfg, self._tau_max, self.physics_dt,
                                             rng_dist)
        self._fill_control_block(0)
        self._fill_physics_block(0)
        q_d, dq_d = self._ref[0][0], self._ref[1][0]
        signs = rng_traj.choice([-1.0, 1.0], size=self.n_joints)
        q0 = np.clip(q_d + signs * self._initial_error, self._lo + 1e-3, self._hi - 1e-3)
        for jid, qi, vi in zip(self._joint_ids, q0, dq_d, strict=True):
            pb.resetJointState(self._body, jid, float(qi), float(vi), physicsClientId=self._client)
        self._q = q0.astype(float)
        self._dq = np.array(dq_d, dtype=float)
        self._steps = 0
        self._pstep = 0
        self._tau = np.zeros(self.n_joints)
        self._tau_dist = np.zeros(self.n_joints)
        self._episode_ready = True
        return self._observe()

    def step(self, action):
        if not self._episode_ready:
            self._raise_if_closed()
            raise RuntimeError("call reset() before step()")
        a = np.asarray(action, dtype=float)
        if a.shape != (self.n_joints,):
            raise ValueError(f"action must have shape ({self.n_joints},), got {a.shape}")
        if not math.isfinite(float(a @ a)) and not np.isfinite(a).all():
            raise ValueError(f"action must be finite, got {a.tolist()}")
        a = np.minimum(np.maximum(a, -1.0), 1.0)
        tau_cmd = a * self._tau_max
        c, body, ids = self._client, self._body, self._joint_ids
        viscous = self._viscous if self._has_viscous else None
        ee_force = self._has_ee_force
        torque_mode = pb.TORQUE_CONTROL
        for _ in range(self.substeps):
            j = self._pstep - self._pblock
            if j >= self._dist.shape[0]:
                self._fill_physics_block(self._pstep)
                j = 0
            tau_d = self._dist[j]
            tau = tau_cmd + tau_d
            if viscous is not None:
                tau -= viscous * self._dq
            pb.setJointMotorControlArray(body, ids, torque_mode, forces=tau, physicsClientId=c)
            if ee_force and self._pstep * self.physics_dt >= self._ee_force_time:
                pos = pb.getLinkState(body, self._tool_id, physicsClientId=c)[0]
                pb.applyExternalForce(body, self._tool_id, self._ee_force, pos, pb.WORLD_FRAME,
                                      physicsClientId=c)
            pb.stepSimulation(physicsClientId=c)
            states = pb.getJointStates(body, ids, physicsClientId=c)
            self._q = np.array([s[0] for s in states])
            self._dq = np.array([s[1] for s in states])
            self._pstep += 1
        self._steps += 1
        self._tau = tau_cmd
        self._tau_dist = tau_d
        obs, info = self._observe()
        # NaN fails every comparison, so one test covers the limits and finiteness of q.
        inside = bool(((self._q >= self._lo) & (self._q <= self._hi)).all())
        finite = inside or bool(np.isfinite(self._q).all())
        finite = finite and math.isfinite(float(self._dq @ self._dq))
        if finite:
            out_of_limits = not inside
            e = self._q - info["q_ref"]
            reward = (math.exp(-math.sqrt(float(e @ e)) / self._reward_scale)
                      - self._effort_weight * float(a @ a) / self.n_joints)
        else:
            out_of_limits = False
            reward = -1.0
            obs = np.nan_to_num(obs, nan=0.0, posinf=0.0, neginf=0.0)
        terminated = (not finite) or out_of_limits
        truncated = (not terminated) and self._steps >= self.max_steps
        if terminated:
            info["termination"] = "non_finite" if not finite else "joint_limit"
        if terminated or truncated:
            self._episode_ready = False
        return obs, reward, terminated, truncated, info

    def _observe(self) -> tuple[np.ndarray, dict]:
        k = self._steps - self._cblock
        if k >= self._BLOCK:
            self._fill_control_block(self._steps)
            k = 0
        q_ref, dq_ref, ddq_ref = self._ref[0][k], self._ref[1][k], self._ref[2][k]
        n = self.n_joints
        obs = np.empty(self.observation_space.shape[0], dtype=np.float32)
        obs[:n] = self._noise.quantize(self._q + self._zq_noise[k])
        i = n
        if self.config.measure_velocity:
            obs[n:2 * n] = self._dq + self._zdq_noise[k]
            vstd = self._zdq_std[k]
            i = 2 * n
        else:
            vstd = np.zeros(n)
        obs[i:i + n] = q_ref
        obs[i + n:i + 2 * n] = dq_ref
        obs[i + 2 * n:] = ddq_ref
        info = {
            "t": self._steps * self.control_dt,
            "q": self._q,
            "dq": self._dq,
            "q_ref": q_ref,
            "dq_ref": dq_ref,
            APPLIED_TORQUE_KEY: self._tau,
            "tau_dist": self._tau_dist,
            "noise_std": self._zq_std[k],
            "velocity_noise_std": vstd,
            "payload_mass": self._payload_mass,
            "link_mass_scale": self._mass_scale,
        }
        return obs, info

    # ------------------------------------------------------------------ rendering / cleanup
    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without render_mode; pass render_mode='rgb_array'")
            return None
        self._raise_if_closed()
        if self.render_mode == "human":
            return None
        width, height = 320, 240
        view = pb.computeViewMatrixFromYawPitchRoll(
            cameraTargetPosition=[0.2, 0.0, -0.1], distance=1.5, yaw=50.0, pitch=-20.0, roll=0.0,
            upAxisIndex=2, physicsClientId=self._client,
        )
        proj = pb.computeProjectionMatrixFOV(fov=60.0, aspect=width / height, nearVal=0.05,
                                             farVal=10.0, physicsClientId=self._client)
        _, _, rgba, _, _ = pb.getCameraImage(width, height, view, proj,
                                             renderer=pb.ER_TINY_RENDERER,
                                             physicsClientId=self._client)
        img = np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)
        return np.ascontiguousarray(img[:, :, :3])

    def close(self) -> None:
        if self._client >= 0:
            try:
                pb.disconnect(physicsClientId=self._client)
            except pb.error:
                pass
            self._client = -1
        self._episode_ready = False

    def __del__(self) -> None:  # pragma: no cover - safety net
        try:
            self.close()
        except Exception:
            pass
