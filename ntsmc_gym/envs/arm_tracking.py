"""``ntsmc_gym/ArmTracking-v0``: joint-space trajectory tracking by a torque-controlled arm.

The plant is PyBullet stepping the true robot (URDF plus the scenario's payload, mass scaling,
friction and disturbances), made to integrate the rotor inertia exactly
(:mod:`ntsmc_gym.envs.plant`). The controller sees noisy, possibly delayed joint measurements
only.

The registered entry point is :func:`make_arm_tracking_env`, which puts Gymnasium's
``TimeLimit`` of the configured episode length on the env (see "Episode end" below).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.wrappers import TimeLimit

from ntsmc_gym.dynamics import NominalModel
from ntsmc_gym.envs._pybullet import pb
from ntsmc_gym.envs.disturbances import JointDisturbance
from ntsmc_gym.envs.noise import MeasurementNoise
from ntsmc_gym.envs.plant import ArmPlant
from ntsmc_gym.envs.rendering import Camera, SceneRenderer, check_render_size, display_available
from ntsmc_gym.envs.scenarios import ArmTrackingConfig
from ntsmc_gym.envs.trajectories import make_reference, sample_reference
from ntsmc_gym.robots import RobotSpec, load_robot
from ntsmc_gym.spec import APPLIED_TORQUE_KEY, ArmTaskSpec, NominalModelFactory

__all__ = ["ArmTrackingEnv", "make_arm_tracking_env"]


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

    With ``measurement_delay=k`` (control steps; or ``measurement_delay_s`` in seconds, a whole
    number of control periods) the ``q`` and ``dq`` of the observation at step ``t`` are the
    measurements of step ``t - k``, each with the noise of its own time (noise first, then the
    delay, as in a real sensor); the reference part is not delayed. Until ``k`` measurements
    exist after ``reset``, i.e. for ``t < k``, the observation repeats the first measurement
    (that of ``reset``). ``k = 0`` (the default of every scenario) is no delay.

    ## Reward
    ``exp(-||q - q_ref|| / reward_error_scale) - reward_effort_weight · mean(a²)``, from the
    true state. Bounded in (-w, 1], so surviving is never worse than terminating.

    ## Episode end
    Terminated when the state becomes non-finite or a joint leaves its limits; truncated after
    ``episode_seconds``, i.e. ``max_steps = round(episode_seconds · control_freq)`` control
    steps (``step`` calls).

    The length depends on knobs, so a fixed ``max_episode_steps`` in the registry would be
    wrong for every other setting (Gymnasium's ``make`` applies the registry's value after the
    env is built, and overwrites ``env.spec``; an env cannot correct either). The registered
    entry point is therefore :func:`make_arm_tracking_env`: it builds this env and wraps it in
    Gymnasium's ``TimeLimit(env, env.max_steps)``, so that with plain
    ``gym.make("ntsmc_gym/ArmTracking-v0", episode_seconds=X, ...)`` ``env.spec.max_episode_steps``
    is this episode's length and ``TimeAwareObservation`` and other wrappers that read it work.
    The env keeps its own truncation at the same step (so ``ArmTrackingEnv(...)`` built directly,
    and the vector env, truncate as before): with both, nothing changes but the spec. Rules:

    * ``gym.make(..., max_episode_steps=m)`` adds a ``TimeLimit(m)`` on top: it can shorten
      episodes, never lengthen them (change ``episode_seconds`` for that); ``-1`` removes only
      that outer wrapper.
    * On the last step, a termination comes with ``truncated=True`` from ``TimeLimit`` (its
      rule); the env itself, and the vector env, set ``truncated`` only when not terminated.
      Read ``terminated`` first.
    * ``gym.make(env.spec)`` rebuilds the env with a second ``TimeLimit`` of the same length
      (harmless: both end the episode at the same step).
    * The registry's own spec has ``max_episode_steps=None`` (it depends on the knobs); the made
      env's ``spec`` has the value.

    ## Info (truth, for analysis only: policies must not read it)
    ``t`` (s), ``q``, ``dq`` (true state), ``q_ref``, ``dq_ref``, ``tau`` (applied command
    N·m), ``tau_dist`` (joint disturbance N·m, last physics step), ``noise_std`` (current
    position-noise std per joint, rad), ``velocity_noise_std``, ``payload_mass``,
    ``link_mass_scale``. None of it is delayed (``noise_std`` is the std at the current step,
    not at the delayed sample's). The plant itself (:class:`~ntsmc_gym.envs.plant.ArmPlant`:
    the PyBullet body and the Pinocchio copy of the true arm) is the attribute ``plant``, truth
    as well.

    ## Dynamics
    ``(M(q) + diag(J_a)) q̈ + C(q, q̇) q̇ + G(q) = τ`` with the rotor inertia ``J_a``
    (``robot.armature``), integrated exactly by PyBullet (:mod:`ntsmc_gym.envs.plant`); the
    nominal model (``task_spec.nominal_model()``) has the same ``J_a``.

    ## Rendering
    ``render_mode`` ``None`` (default), ``"rgb_array"`` (TinyRenderer, headless: ``render()``
    returns a ``(render_height, render_width, 3)`` uint8 frame) or ``"human"`` (PyBullet GUI,
    needs a display; ``render()`` returns ``None``). ``render_width`` / ``render_height``
    (pixels, integers in [1, 4096], default 320 × 240), ``camera`` (a
    :class:`~ntsmc_gym.envs.rendering.Camera` or a dict of its fields: ``distance`` m, ``yaw``,
    ``pitch``, ``fov`` deg, ``target`` m) and ``reference_marker`` (default ``True``: a green
    sphere, visual only, at the forward kinematics of the reference ``q_ref``, the desired tool
    position). Rendering never changes the simulation: trajectories are the same bit for bit
    with it on or off.

    ``metadata`` is per instance: ``render_fps`` is ``control_freq`` (one frame per ``step``, so
    a video recorded by ``RecordVideo`` plays in real time; an action-repeat wrapper that calls
    ``step`` r times per decision should divide it by r), and ``render_modes`` lists ``"human"``
    only where a display exists (on a headless machine Gymnasium's ``check_env`` then checks
    ``"rgb_array"`` alone instead of failing to open a window; asking for ``"human"`` there
    still raises ``RuntimeError`` naming the problem).

    ## Arguments
    ``scenario`` (``nominal``, ``noise``, ``disturbance``, ``mismatch``, ``full``, ``reaching``)
    and any knob of :class:`~ntsmc_gym.envs.scenarios.ArmTrackingConfig` (its fields and its
    sections' fields, :data:`~ntsmc_gym.envs.scenarios.FLAT_KNOBS`, plus
    ``measurement_delay_s``) as a keyword, or ``config=`` a whole config; the rendering
    arguments above. Bad values raise ``ValueError`` naming the knob, here, never later. After
    :meth:`close`, ``reset``/``step``/``render`` raise ``RuntimeError``.

    ## Version History
    * v0: the 6-DOF arm (PUMA 560, UR5 or a URDF) tracking a joint reference under hidden
      measurement noise, disturbances and model mismatch (the scenarios), PyBullet plant with
      exact rotor inertia and Coulomb friction, 500 Hz control, 4 s episodes by default,
      ``TimeLimit`` from ``episode_seconds``, ``render_fps`` = control rate. Later additions
      with defaults that leave every v0 trajectory unchanged bit for bit: ``measurement_delay``
      (default 0), ``render_width`` / ``render_height`` / ``camera`` / ``reference_marker``
      (rendering only).
    """

    #: the class's metadata (every mode this env implements, at the default 500 Hz control
    #: rate); each instance has its own, see "Rendering"
    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 500}

    def __init__(
        self,
        scenario: str = "nominal",
        render_mode: str | None = None,
        config: ArmTrackingConfig | None = None,
        *,
        render_width: int = 320,
        render_height: int = 240,
        camera: Camera | Mapping[str, Any] | None = None,
        reference_marker: bool = True,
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
        width = check_render_size("render_width", render_width)
        height = check_render_size("render_height", render_height)
        camera = Camera.from_value(camera)
        if not isinstance(reference_marker, bool):
            raise ValueError(f"reference_marker must be True or False, got {reference_marker!r}")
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
        #: this instance's metadata: ``render_fps`` = control rate, ``"human"`` only with a display
        self.metadata = {
            "render_modes": ["rgb_array", "human"] if display_available() else ["rgb_array"],
            "render_fps": self.control_freq,
        }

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
        self._limits = (self._lo.tolist(), self._hi.tolist())  # the same, as Python floats
        arm = self.robot.armature
        #: the published task contract (:mod:`ntsmc_gym.spec`); wrappers update its layout
        self.task_spec = ArmTaskSpec(
            robot=self.robot.name, urdf_path=self.robot.urdf_path, n_joints=n,
            obs_layout=self.obs_layout, obs_dim=int(self.observation_space.shape[0]),
            control_dt=self.control_dt, physics_dt=self.physics_dt, max_steps=self.max_steps,
            torque_limits=self._tau_max, joint_limits=self.robot.joint_limits,
            home=self.robot.home,
            model_factory=NominalModelFactory(
                self.robot.urdf_path, self.physics_dt,
                armature=tuple(float(x) for x in arm) if np.any(arm > 0) else None),
        )

        self._client = -1
        if render_mode == "human" and not display_available():
            raise RuntimeError(
                "render_mode='human' opens the PyBullet GUI and needs a display (DISPLAY is "
                "unset); use render_mode='rgb_array' on a headless machine"
            )
        self._client = pb.connect(pb.GUI if render_mode == "human" else pb.DIRECT)
        if self._client < 0:
            raise RuntimeError("could not connect to PyBullet")
        self._human = render_mode == "human"
        self._renderer = SceneRenderer(self._client, self.robot, width, height, camera,
                                       reference_marker)
        if self._human:
            self._renderer.aim_gui()
        #: the PyBullet body and its exact step (truth: for analysis and tests only)
        self.plant = ArmPlant(
            self._client, self.robot, self.physics_dt,
            viscous=mismatch.viscous_friction * self._tau_max,
            coulomb=mismatch.coulomb_friction * self._tau_max,
            ee_force=np.asarray(self._dist_cfg.ee_force, dtype=float),
            ee_force_time=self._dist_cfg.ee_force_time)
        self._dist_active = self._dist_cfg.active
        self._obs_dim = int(self.observation_space.shape[0])
        self._measure_velocity = bool(config.measure_velocity)
        #: sensor latency, control steps (``measurement_delay``)
        self.measurement_delay = int(config.noise.measurement_delay)
        # the delay line: the last k + 1 measured (q[, dq]) as the observation stores them
        # (float32), slot t % (k + 1) holding step t's; None without delay (k = 0)
        n_meas = 2 * n if self._measure_velocity else n
        self._delay_line = (np.zeros((self.measurement_delay + 1, n_meas), dtype=np.float32)
                            if self.measurement_delay else None)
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
        self._renderer.world_reset()
        pb.setGravity(0.0, 0.0, -9.81, physicsClientId=c)
        pb.setTimeStep(self.physics_dt, physicsClientId=c)
        pb.setPhysicsEngineParameter(numSubSteps=0, deterministicOverlappingPairs=1,
                                     physicsClientId=c)
        # Plant-only mismatch: mass scaling and payload, drawn per episode.
        self._mass_scale = float(rng.uniform(*self.config.mismatch.link_mass_scale))
        self.plant.build(self._mass_scale, self._payload_mass)

    # ------------------------------------------------------------------ precomputed signals
    # Reference, measurement noise and disturbances do not depend on the actions, so they are
    # drawn in blocks of ``_BLOCK`` steps (vectorized), which keeps ``step`` lean. Streams are
    # independent: changing the noise does not change the reference of a seed.
    _BLOCK = 1024

    def _fill_control_block(self, k0: int) -> None:
        times = (k0 + np.arange(self._BLOCK)) * self.control_dt
        self._ref = sample_reference(self._reference, times, self.n_joints)
        self._q_ref, self._dq_ref = self._ref[0], self._ref[1]
        # The observation's reference part, (BLOCK, 3n) float32, copied in one assignment.
        self._obs_ref = np.concatenate(self._ref, axis=1).astype(np.float32)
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
        self.plant.reset_state(q0, dq_d)
        self._q = self.plant.q
        self._dq = self.plant.dq
        self._steps = 0
        self._pstep = 0
        self._tau = np.zeros(self.n_joints)
        self._tau_dist = np.zeros(self.n_joints)
        self._episode_ready = True
        obs, info = self._observe()
        if self._human:
            self._renderer.place_marker(info["q_ref"])
        return obs, info

    def step(self, action):
        if not self._episode_ready:
            self._raise_if_closed()
            raise RuntimeError("call reset() before step()")
        a = np.asarray(action, dtype=float)
        if a.shape != (self.n_joints,):
            raise ValueError(f"action must have shape ({self.n_joints},), got {a.shape}")
        aa = float(a @ a)
        if not math.isfinite(aa) and not np.isfinite(a).all():
            raise ValueError(f"action must be finite, got {a.tolist()}")
        if aa > 1.0:  # a·a <= 1 implies |a_i| <= 1: nothing to clip
            a = np.minimum(np.maximum(a, -1.0), 1.0)
            aa = float(a @ a)
        tau_cmd = a * self._tau_max
        plant, dt, p0, m = self.plant, self.physics_dt, self._pstep, self.substeps
        if self._dist_active:
            j = p0 - self._pblock
            if j + m > self._dist.shape[0]:  # blocks hold whole control periods
                self._fill_physics_block(p0)
                j = 0
            dist = self._dist[j : j + m]
            taus = tau_cmd + dist  # (substeps, n): command + disturbance of each substep
            self._tau_dist = dist[-1]
        else:
            taus = (tau_cmd,) * m
            self._tau_dist = np.zeros(self.n_joints)  # new per step: infos share nothing
        for i in range(m):
            plant.step(taus[i], (p0 + i) * dt)
        self._pstep = p0 + m
        q = self._q = plant.q
        dq = self._dq = plant.dq
        self._steps += 1
        self._tau = tau_cmd
        obs, info = self._observe()
        # NaN fails every comparison, so one test covers the limits and finiteness of q
        # (Python floats: the same IEEE comparisons as numpy's, without its per-call cost)
        inside = all(lo <= v <= hi for v, lo, hi in zip(q.tolist(), *self._limits, strict=True))
        finite = inside or bool(np.isfinite(q).all())
        finite = finite and math.isfinite(float(dq @ dq))
        if finite:
            out_of_limits = not inside
            e = q - info["q_ref"]
            reward = (math.exp(-math.sqrt(float(e @ e)) / self._reward_scale)
                      - self._effort_weight * aa / self.n_joints)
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
        if self._human:
            self._renderer.place_marker(info["q_ref"])
        return obs, reward, terminated, truncated, info

    def _observe(self) -> tuple[np.ndarray, dict]:
        k = self._steps - self._cblock
        if k >= self._BLOCK:
            self._fill_control_block(self._steps)
            k = 0
        q_ref, dq_ref = self._q_ref[k], self._dq_ref[k]
        n = self.n_joints
        obs = np.empty(self._obs_dim, dtype=np.float32)
        line = self._delay_line
        if line is None:
            obs[:n] = self._noise.quantize(self._q + self._zq_noise[k])
            if self._measure_velocity:
                obs[n:2 * n] = self._dq + self._zdq_noise[k]
        else:
            # this step's measurement (noise included) into the line, step t - k's out
            t, size = self._steps, line.shape[0]
            slot = line[t % size]
            slot[:n] = self._noise.quantize(self._q + self._zq_noise[k])
            if self._measure_velocity:
                slot[n:] = self._dq + self._zdq_noise[k]
            if t == 0:  # reset: until k measurements exist, the first one is repeated
                line[1:] = slot
            obs[:line.shape[1]] = line[(t - self.measurement_delay) % size]
        if self._measure_velocity:
            vstd = self._zdq_std[k]
            obs[2 * n:] = self._obs_ref[k]
        else:
            vstd = np.zeros(n)
            obs[n:] = self._obs_ref[k]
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
        """The current frame (``"rgb_array"``: ``(render_height, render_width, 3)`` uint8, with
        the reference marker); ``None`` in ``"human"`` mode (the GUI shows the world) and,
        with a warning, without a render mode."""
        if self.render_mode is None:
            gym.logger.warn("render() called without render_mode; pass render_mode='rgb_array'")
            return None
        self._raise_if_closed()
        if self.render_mode == "human":
            return None
        if hasattr(self, "_q_ref"):  # an episode exists: mark its current reference
            self._renderer.place_marker(self._q_ref[self._steps - self._cblock])
        return self._renderer.frame()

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


def make_arm_tracking_env(**kwargs: Any) -> gym.Env:
    """The registered entry point of ``ntsmc_gym/ArmTracking-v0``:
    ``TimeLimit(ArmTrackingEnv(**kwargs), max_steps)`` with the episode length of these knobs,
    so that the made env's ``spec.max_episode_steps`` is right for any ``episode_seconds`` and
    ``control_freq`` (why, and the rules: :class:`ArmTrackingEnv`, "Episode end")."""
    env = ArmTrackingEnv(**kwargs)
    return TimeLimit(env, env.max_steps)


#: what ``gym.make`` reads of an entry point before calling it (the render modes it implements)
make_arm_tracking_env.metadata = ArmTrackingEnv.metadata
