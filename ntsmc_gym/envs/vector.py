"""``ArmTrackingVectorEnv``: B episodes of ``ArmTracking-v0`` stepped in lockstep in one process.

``gymnasium.make_vec("ntsmc_gym/ArmTracking-v0", num_envs=B,
vectorization_mode="vector_entry_point", **knobs)`` builds it. Row ``i`` is an
:class:`~ntsmc_gym.envs.arm_tracking.ArmTrackingEnv` of its own (own PyBullet client, seed
stream, randomized scenario parameters, reference, noise, disturbances and true-plant copy),
reset by that class's own ``reset``; this class replaces only its ``step`` by one batched step
of all rows, so the Python glue of a control step is paid once per batch (the physics of the
rows: :class:`~ntsmc_gym.envs.plant_batch.PlantBatch`). Each row equals the single env with
the same seed (``tests/test_vector_env.py``: bit for bit in the states).

Why B clients and not B bodies in one world: measured on the PUMA 560 (2 cores, 16 arms),
one shared world costs 74 µs per arm and physics step against 38 µs in 16 worlds of one arm
(the broad phase of 16 overlapping bodies, with their collisions filtered out), with the same
trajectories bit for bit; so each row keeps its own ``DIRECT`` client.

## Spaces
``single_action_space`` / ``single_observation_space`` are the single env's;
``action_space`` is ``Box(-1, 1, (B, n))``, ``observation_space`` ``Box(.., (B, d))``.

## Autoreset
``autoreset_mode`` ``"NextStep"`` (Gymnasium's default, :class:`gymnasium.vector.AutoresetMode`):
the ``step`` after a row's episode ended resets that row (its action is ignored; reward 0,
``terminated = truncated = False``) and returns its first observation. ``"Disabled"``: an
ended row idles (not simulated; its last observation is repeated, reward 0) until
``reset(options={"reset_mask": mask})`` restarts it; the batched rollouts use this mode to
start the next seed of a work list on a free row. ``reset_mask`` works in both modes.
``"SameStep"`` is not supported (``ValueError``).

## Sensor latency
With ``measurement_delay=k`` each row has its own delay line of the last k + 1 measurements
(the single env's, batched): a row's observation at its step t carries its measurement of step
t - k, the first one repeated for t < k; a row reset (by ``reset``, ``reset_mask`` or
autoreset) refills its own line only.

## Episode length
Rows truncate after ``episode_seconds`` as the single env does (its ``max_steps``);
``gymnasium.make_vec`` passes no ``max_episode_steps`` (the registry has none, see
:func:`~ntsmc_gym.envs.arm_tracking.make_arm_tracking_env`); one passed explicitly must equal
that length.

## Info (Gymnasium's vector convention: ``info[key]`` stacked over rows, ``info["_" + key]``
the rows that have it)
The single env's keys (``t``, ``q``, ``dq``, ``q_ref``, ``dq_ref``, ``tau``, ``tau_dist``,
``noise_std``, ``velocity_noise_std``, ``payload_mass``, ``link_mass_scale``; ``termination``
on the rows that ended), plus two (B,) bool arrays present in every info:
``episode_start`` (the row's observation is the first of an episode: reset in this call) and
``stepped`` (the row was simulated by this ``step``). Observers advance the ``stepped`` rows,
restart the ``episode_start`` ones and leave the others alone.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from ntsmc_gym.envs.arm_tracking import ArmTrackingEnv
from ntsmc_gym.envs.plant_batch import PlantBatch
from ntsmc_gym.envs.scenarios import ArmTrackingConfig
from ntsmc_gym.spec import APPLIED_TORQUE_KEY, ArmTaskSpec

__all__ = ["MAX_NUM_ENVS", "ArmTrackingVectorEnv"]

#: at most this many rows (each holds a PyBullet client and two Pinocchio models, ~30 MB)
MAX_NUM_ENVS = 1024

#: the single env's rendering arguments, which the vector env refuses
_RENDER_OPTIONS = frozenset({"render_width", "render_height", "camera", "reference_marker"})

#: info keys with one (n,) array per row, and those with one number per row
_ROW_ARRAYS = ("q", "dq", "q_ref", "dq_ref", APPLIED_TORQUE_KEY, "tau_dist", "noise_std",
               "velocity_noise_std")
_ROW_SCALARS = ("t", "payload_mass", "link_mass_scale")


def _dict_info(infos: list[dict | None], B: int, n: int) -> dict[str, Any]:
    """Gymnasium's vector info of per-row single-env info dicts (``None``: no info)."""
    have = np.array([d is not None for d in infos])
    out: dict[str, Any] = {}
    if not have.any():
        return out
    for key in _ROW_ARRAYS + _ROW_SCALARS:
        arr = np.zeros((B, n) if key in _ROW_ARRAYS else B)
        for i, d in enumerate(infos):
            if d is not None:
                arr[i] = d[key]
        out[key], out["_" + key] = arr, have.copy()
    return out


def _autoreset_mode(value: Any) -> AutoresetMode:
    try:
        mode = AutoresetMode(value)
    except ValueError:
        raise ValueError(f"autoreset_mode must be one of {[m.value for m in AutoresetMode]}, "
                         f"got {value!r}") from None
    if mode is AutoresetMode.SAME_STEP:
        raise ValueError("autoreset_mode 'SameStep' is not supported by ArmTrackingVectorEnv: "
                         "use 'NextStep' (default) or 'Disabled' with reset(options="
                         "{'reset_mask': ...})")
    return mode


class ArmTrackingVectorEnv(VectorEnv):
    """B arm-tracking episodes stepped in lockstep (see the module doc).

    Args:
        num_envs: B, 1 <= B <= :data:`MAX_NUM_ENVS`.
        scenario, config, **options: as :class:`~ntsmc_gym.envs.arm_tracking.ArmTrackingEnv`
            (every row gets the same configuration; randomized parameters are drawn per row
            and episode from the row's seed).
        autoreset_mode: ``"NextStep"`` (default) or ``"Disabled"`` (or the enum).
        render_mode: only ``None`` (render a single env instead); likewise the single env's
            rendering arguments (``render_width``, ``render_height``, ``camera``,
            ``reference_marker``) are refused.
        max_episode_steps: ``None`` or the episode's own length (rows end after
            ``episode_seconds``).

    Raises:
        ValueError: a bad ``num_envs``, ``autoreset_mode``, ``render_mode``,
            ``max_episode_steps`` or knob (named).
    """

    def __init__(self, num_envs: int = 1, scenario: str = "nominal",
                 config: ArmTrackingConfig | None = None, *,
                 autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
                 render_mode: str | None = None, max_episode_steps: int | None = None,
                 **options: Any) -> None:
        if (isinstance(num_envs, bool) or not isinstance(num_envs, int | np.integer)
                or not 1 <= num_envs <= MAX_NUM_ENVS):
            raise ValueError(f"num_envs must be an integer in [1, {MAX_NUM_ENVS}], got "
                             f"{num_envs!r}")
        if render_mode is not None:
            raise ValueError(f"ArmTrackingVectorEnv does not render (render_mode={render_mode!r}"
                             "): render a single env (gym.make) instead")
        rendering = sorted(set(options) & _RENDER_OPTIONS)
        if rendering:
            raise ValueError(f"ArmTrackingVectorEnv does not render ({rendering} given): render "
                             "a single env (gym.make) instead")
        self._mode = _autoreset_mode(autoreset_mode)
        if config is None:
            config = ArmTrackingConfig.from_scenario(scenario, **options)
        elif options:
            raise ValueError(f"pass either config or keyword options, not both: {sorted(options)}")
        if max_episode_steps is not None:
            steps = round(config.episode_seconds * config.control_freq)
            if isinstance(max_episode_steps, bool) or max_episode_steps != steps:
                raise ValueError(
                    f"max_episode_steps={max_episode_steps!r} differs from the episode length of "
                    f"ArmTracking-v0, episode_seconds * control_freq = {steps} steps: change "
                    "episode_seconds instead")
        self.config = config
        self.num_envs = int(num_envs)
        self.render_mode = None
        self.metadata = {"autoreset_mode": self._mode, "render_modes": []}
        self.rows: list[ArmTrackingEnv] = []
        try:
            for _ in range(self.num_envs):
                self.rows.append(ArmTrackingEnv(config=config))
        except BaseException:
            self.close()
            raise
        first = self.rows[0]
        #: the published task contract (the single env's)
        self.task_spec: ArmTaskSpec = first.task_spec
        self.n_joints = n = first.n_joints
        self.single_action_space = first.action_space
        self.single_observation_space = first.observation_space
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.obs_layout = first.obs_layout
        self._obs_dim = int(first.observation_space.shape[0])
        self._tau_max = first._tau_max
        self._lo, self._hi = first._lo, first._hi
        self._substeps = first.substeps
        self._dt = first.physics_dt
        self._measure_velocity = first._measure_velocity
        self._dist_active = first._dist_active
        self._reward_scale = first._reward_scale
        self._effort_weight = first._effort_weight
        self._quantization = float(config.noise.quantization)
        self._plants = [r.plant for r in self.rows]  # each row's plant object, built once
        self._physics = PlantBatch(first.plant)  # the batched physics step
        B, blk, m = self.num_envs, ArmTrackingEnv._BLOCK, self._substeps
        d_ref = 3 * n
        self._obs = np.zeros((B, self._obs_dim), dtype=np.float32)
        self._ready = np.zeros(B, dtype=bool)  # row in an episode (steppable)
        self._pending = np.zeros(B, dtype=bool)  # ended: NextStep resets it at the next step
        self._q = np.zeros((B, n))
        self._dq = np.zeros((B, n))
        self._steps = np.zeros(B, dtype=np.int64)  # control steps done in the episode
        self._pstep = np.zeros(B, dtype=np.int64)  # physics steps done
        self._max_steps = first.max_steps
        # each row's precomputed signal blocks, stacked (the single env's, copied at reset
        # and refill): reference, its observation part, noise and its std, disturbances
        self._cblock = np.zeros(B, dtype=np.int64)
        self._pblock = np.zeros(B, dtype=np.int64)
        self._b_qref = np.zeros((B, blk, n))
        self._b_dqref = np.zeros((B, blk, n))
        self._b_ref = np.zeros((B, blk, d_ref), dtype=np.float32)
        self._b_zq = np.zeros((B, blk, n))
        self._b_zq_std = np.zeros((B, blk, n))
        if self._measure_velocity:
            self._b_zdq = np.zeros((B, blk, n))
            self._b_zdq_std = np.zeros((B, blk, n))
        self._b_dist = np.zeros((B, blk * m, n)) if self._dist_active else None
        # each row's delay line (the single env's ``_delay_line``, stacked); None without delay
        self._delay = first.measurement_delay
        self._lines = (np.zeros((B, *first._delay_line.shape), dtype=np.float32)
                       if self._delay else None)
        self._payload = np.full(B, float(config.mismatch.payload_mass))
        self._mass_scale = np.ones(B)
        self._slide_tau: tuple[np.ndarray, np.ndarray] | None = None  # last batched slide
        self._closed = False

    # ------------------------------------------------------------------ reset
    def _seeds(self, seed: int | Sequence[int | None] | None) -> list[int | None]:
        B = self.num_envs
        if seed is None:
            return [None] * B
        if isinstance(seed, int | np.integer) and not isinstance(seed, bool):
            if seed < 0:
                raise ValueError(f"seed must be >= 0, got {seed!r}")
            return [int(seed) + i for i in range(B)]
        seeds = list(seed)
        if len(seeds) != B:
            raise ValueError(f"seed must be None, an int or {B} seeds (one per row), got "
                             f"{len(seeds)}")
        for s in seeds:
            if s is not None and (isinstance(s, bool) or not isinstance(s, int | np.integer)
                                  or s < 0):
                raise ValueError(f"each seed must be None or an integer >= 0, got {s!r}")
        return [None if s is None else int(s) for s in seeds]

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError("environment is closed; make a new one")

    def _copy_control_block(self, i: int) -> None:
        r = self.rows[i]
        self._cblock[i] = r._cblock
        self._b_qref[i], self._b_dqref[i], self._b_ref[i] = r._q_ref, r._dq_ref, r._obs_ref
        self._b_zq[i], self._b_zq_std[i] = r._zq_noise, r._zq_std
        if self._measure_velocity:
            self._b_zdq[i], self._b_zdq_std[i] = r._zdq_noise, r._zdq_std

    def _copy_physics_block(self, i: int) -> None:
        r = self.rows[i]
        self._pblock[i] = r._pblock
        self._b_dist[i] = r._dist

    def _reset_row(self, i: int, seed: int | None, infos: list[dict | None]) -> None:
        r = self.rows[i]
        obs, info = r.reset(seed=seed)
        self._obs[i] = obs
        self._q[i] = info["q"]
        self._dq[i] = info["dq"]
        self._steps[i] = 0
        self._pstep[i] = 0
        self._mass_scale[i] = r._mass_scale
        if self._lines is not None:  # this row's line only: its first measurement repeated
            self._lines[i] = r._delay_line
        self._copy_control_block(i)
        if self._dist_active:
            self._copy_physics_block(i)
        self._ready[i] = True
        self._pending[i] = False
        infos[i] = info

    def reset(self, *, seed: int | Sequence[int | None] | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every row, or the rows of ``options["reset_mask"]`` ((B,) bool); ``seed``:
        ``None``, an int (row ``i`` gets ``seed + i``) or one seed (or ``None``) per row."""
        self._check_open()
        B = self.num_envs
        seeds = self._seeds(seed)
        mask = np.ones(B, dtype=bool)
        if options:
            unknown = sorted(set(options) - {"reset_mask"})
            if unknown:
                raise ValueError(f"unknown reset option(s) {unknown}; valid: ['reset_mask']")
            if "reset_mask" in options:
                mask = np.asarray(options["reset_mask"])
                if mask.shape != (B,) or mask.dtype != np.bool_:
                    raise ValueError(f"reset_mask must be a ({B},) bool array, got "
                                     f"{mask.dtype} {mask.shape}")
        infos: list[dict | None] = [None] * B
        for i in np.flatnonzero(mask):
            self._reset_row(int(i), seeds[i], infos)
        info = _dict_info(infos, B, self.n_joints)
        info["episode_start"] = mask.copy()
        info["stepped"] = np.zeros(B, dtype=bool)
        return self._obs.copy(), info

    # ------------------------------------------------------------------ step
    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                          dict[str, Any]]:
        """One control step of every row in an episode (see the module doc for the rest)."""
        self._check_open()
        B, n = self.num_envs, self.n_joints
        a = np.asarray(actions, dtype=float)
        if a.shape != (B, n):
            raise ValueError(f"actions must have shape ({B}, {n}), got {a.shape}")
        infos: list[dict | None] = [None] * B
        starting = np.zeros(B, dtype=bool)
        if self._mode is AutoresetMode.NEXT_STEP and self._pending.any():
            for i in np.flatnonzero(self._pending):
                self._reset_row(int(i), None, infos)
                starting[i] = True
        active = self._ready & ~starting
        rewards = np.zeros(B)
        terminated = np.zeros(B, dtype=bool)
        truncated = np.zeros(B, dtype=bool)
        idx = np.flatnonzero(active)
        info = _dict_info(infos, B, n) if starting.any() else {}
        if idx.size:
            self._step_rows(idx, a[idx], rewards, terminated, truncated, info)
        info["episode_start"] = starting
        info["stepped"] = active
        return self._obs.copy(), rewards, terminated, truncated, info

    def _step_rows(self, idx: np.ndarray, a: np.ndarray, rewards: np.ndarray,
                   terminated: np.ndarray, truncated: np.ndarray, info: dict[str, Any]) -> None:
        """One control step of rows ``idx`` with actions ``a`` (k, n): the single env's
        ``step`` (same arithmetic, so the same states bit for bit), batched over the rows."""
        bad = ~np.isfinite(a).all(axis=1)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(f"action of row {int(idx[i])} must be finite, got {a[i].tolist()}")
        a = np.minimum(np.maximum(a, -1.0), 1.0)  # |a_i| <= 1 already: unchanged
        tau_cmd = a * self._tau_max
        m, dt = self._substeps, self._dt
        p0 = self._pstep[idx]
        if self._dist_active:
            j = p0 - self._pblock[idx]
            for k in np.flatnonzero(j + m > self._b_dist.shape[1]):  # whole periods per block
                i = int(idx[k])
                self.rows[i]._fill_physics_block(int(p0[k]))
                self._copy_physics_block(i)
                j[k] = 0
            dist = self._b_dist[idx[:, None], j[:, None] + np.arange(m)]  # (k, m, n)
            tau_dist = dist[:, -1]
        else:
            dist = None
            tau_dist = np.zeros_like(tau_cmd)
        q, dq = self._q[idx], self._dq[idx]
        plants = self._plants if idx.size == self.num_envs else [self._plants[i] for i in idx]
        for s in range(m):
            tau = tau_cmd + dist[:, s] if dist is not None else tau_cmd
            q, dq = self._physics.step(plants, tau, (p0 + s) * dt, q, dq)
        self._q[idx], self._dq[idx] = q, dq
        self._pstep[idx] = p0 + m
        self._observe_rows(idx, q, dq, a, tau_cmd, tau_dist, rewards, terminated, truncated,
                           info)

    def _observe_rows(self, idx: np.ndarray, q: np.ndarray, dq: np.ndarray, a: np.ndarray,
                      tau_cmd: np.ndarray, tau_dist: np.ndarray, rewards: np.ndarray,
                      terminated: np.ndarray, truncated: np.ndarray,
                      info: dict[str, Any]) -> None:
        """The single env's ``_observe`` and episode-end rules for rows ``idx``."""
        n, blk = self.n_joints, ArmTrackingEnv._BLOCK
        steps = self._steps[idx] + 1
        self._steps[idx] = steps
        kk = steps - self._cblock[idx]
        for k in np.flatnonzero(kk >= blk):
            i = int(idx[k])
            self.rows[i]._fill_control_block(int(steps[k]))
            self._copy_control_block(i)
            kk[k] = 0
        q_ref, dq_ref = self._b_qref[idx, kk], self._b_dqref[idx, kk]
        z = q + self._b_zq[idx, kk]
        qz = self._quantization
        obs = self._obs
        lines = self._lines
        if lines is None:
            obs[idx, :n] = np.rint(z / qz) * qz if qz > 0.0 else z
            if self._measure_velocity:
                obs[idx, n:2 * n] = dq + self._b_zdq[idx, kk]
        else:  # the single env's delay line, per row: step t's measurement in, t - k's out
            size = lines.shape[1]
            slot = steps % size
            lines[idx, slot, :n] = np.rint(z / qz) * qz if qz > 0.0 else z
            if self._measure_velocity:
                lines[idx, slot, n:] = dq + self._b_zdq[idx, kk]
            obs[idx, :lines.shape[2]] = lines[idx, (steps - self._delay) % size]
        if self._measure_velocity:
            obs[idx, 2 * n:] = self._b_ref[idx, kk]
            vstd = self._b_zdq_std[idx, kk]
        else:
            obs[idx, n:] = self._b_ref[idx, kk]
            vstd = np.zeros_like(q)
        # the single env's tests: inside the limits (NaN fails), finite q and finite dq·dq
        inside = ((self._lo <= q) & (q <= self._hi)).all(axis=1)
        finite = inside | np.isfinite(q).all(axis=1)
        finite &= np.isfinite(np.einsum("ij,ij->i", dq, dq))
        e = q - q_ref
        with np.errstate(invalid="ignore", over="ignore"):
            r = (np.exp(-np.sqrt(np.einsum("ij,ij->i", e, e)) / self._reward_scale)
                 - self._effort_weight * np.einsum("ij,ij->i", a, a) / n)
        rewards[idx] = np.where(finite, r, -1.0)
        if not finite.all():
            bad = idx[~finite]
            obs[bad] = np.nan_to_num(obs[bad], nan=0.0, posinf=0.0, neginf=0.0)
        term = ~finite | ~inside
        trunc = ~term & (steps >= self._max_steps)
        terminated[idx], truncated[idx] = term, trunc
        ended = idx[term | trunc]
        if ended.size:
            self._ready[ended] = False
            self._pending[ended] = True
        B = self.num_envs
        have = np.zeros(B, dtype=bool)
        have[idx] = True
        values = {"t": steps * self.task_spec.control_dt, "q": q, "dq": dq, "q_ref": q_ref,
                  "dq_ref": dq_ref, APPLIED_TORQUE_KEY: tau_cmd, "tau_dist": tau_dist,
                  "noise_std": self._b_zq_std[idx, kk], "velocity_noise_std": vstd,
                  "payload_mass": self._payload[idx], "link_mass_scale": self._mass_scale[idx]}
        for key, value in values.items():
            if key in info:  # rows reset by autoreset in this step already fill it
                info[key][idx] = value
                info["_" + key] = info["_" + key] | have
            else:
                arr = np.zeros((B, *np.shape(value)[1:]))
                arr[idx] = value
                info[key], info["_" + key] = arr, have
        if term.any():
            reasons = np.full(B, None, dtype=object)
            reasons[idx[term]] = np.where(finite[term], "joint_limit", "non_finite")
            mask = np.zeros(B, dtype=bool)
            mask[idx[term]] = True
            info["termination"], info["_termination"] = reasons, mask

    # ------------------------------------------------------------------ cleanup
    def close_extras(self, **kwargs: Any) -> None:
        """Disconnect every row's PyBullet client (idempotent)."""
        for r in getattr(self, "rows", ()):
            r.close()
        self._closed = True

    def __repr__(self) -> str:
        return (f"ArmTrackingVectorEnv(num_envs={self.num_envs}, robot="
                f"{self.task_spec.robot!r}, autoreset_mode={self._mode.value!r})")
