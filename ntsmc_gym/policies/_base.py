"""Common machinery of the controller policies: SB3's predictor protocol on top of a control law.

A controller policy maps observations of ``ntsmc_gym/ArmTracking-v0`` (raw with
``measure_velocity=True``, or wrapped by an estimator such as
:class:`~ntsmc_gym.wrappers.UKFObservation`) to normalized actions ``τ / τ_max`` clipped to
``[-1, 1]``. It reads only the observation: never ``info``, never the plant.

Memory (adaptive weights, filters) is kept per environment of a batch and reset where
``episode_start`` is true. ``state`` is not used (the policies are not recurrent in SB3's
sense); ``predict`` returns ``state`` unchanged (``None`` under ``evaluate_policy``).

Disturbance feed-forward: every config has ``disturbance_feedforward`` (``"auto"`` default,
``True`` or ``False``). When on, the law's torque gets ``-d̂`` added, ``d̂`` the observation's
``tau_dist_hat`` (N·m, the joint-torque disturbance estimated by the ``"augmented"`` observer),
so the plant sees ``τ + d - d̂ ≈ τ``. ``"auto"`` turns it on exactly when the layout has
``tau_dist_hat`` (an observer that does not estimate it leaves every law as before);
``True`` without it is a ``ValueError``. The resolved choice is
:attr:`ControllerPolicy.disturbance_feedforward` and appears in the policy's ``repr``.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, ClassVar

import numpy as np

from ntsmc_gym.spec import ArmTaskSpec, task_spec

__all__ = ["DISTURBANCE_KEY", "ControllerPolicy", "check_config_types", "per_joint",
           "resolve_feedforward", "sig"]

#: observation key of the estimated joint-torque disturbance (N·m, n entries)
DISTURBANCE_KEY = "tau_dist_hat"


def resolve_feedforward(value: Any, layout: Any) -> bool:
    """``disturbance_feedforward`` (``"auto"``, ``True``, ``False``) for an observation
    ``layout``: whether ``-tau_dist_hat`` is added to the torque. ValueError if invalid, or
    ``True`` while the layout has no ``tau_dist_hat``."""
    if not (isinstance(value, bool | np.bool_) or (isinstance(value, str) and value == "auto")):
        raise ValueError(f"disturbance_feedforward must be 'auto', True or False, got {value!r}")
    has = DISTURBANCE_KEY in layout
    if value == "auto":
        return has
    if value and not has:
        raise ValueError(
            f"disturbance_feedforward=True needs {DISTURBANCE_KEY!r} in the observation (layout "
            f"keys {sorted(layout)}): wrap the env with ntsmc_gym.wrappers.make_observer(env, "
            "'augmented')")
    return bool(value)


def sig(x: np.ndarray, a: float) -> np.ndarray:
    """Signed power ``sig^a(x) = |x|^a · sign(x)`` (elementwise; never a float power of x < 0)."""
    return np.sign(x) * np.abs(x) ** a


def _real(v: Any) -> bool:
    if isinstance(v, np.ndarray) and v.ndim == 0:
        v = v.item()
    return isinstance(v, int | float | np.integer | np.floating) and not isinstance(
        v, bool | np.bool_)


def check_config_types(config: Any) -> None:
    """Each numeric field of a policy config holds a number (or, for a per-joint gain, a
    sequence of numbers; ``None`` where the field allows it); ``ValueError`` naming the field
    otherwise. The laws check the values, and the integer, string and bool fields."""
    for f in dataclasses.fields(config):
        v, kind = getattr(config, f.name), str(f.type)
        if "float" not in kind or (v is None and "None" in kind) or _real(v):
            continue
        per_joint_ok = "tuple" in kind
        if per_joint_ok and isinstance(v, list | tuple | np.ndarray) and np.ndim(v) == 1 \
                and len(v) > 0 and all(_real(x) for x in v):
            continue
        need = "a number or one number per joint" if per_joint_ok else "a number"
        raise ValueError(f"{f.name} must be {need}{' or None' if 'None' in kind else ''}, "
                         f"got {v!r}")


def per_joint(name: str, value: Any, n: int, *, positive: bool = True,
              allow_zero: bool = False) -> np.ndarray:
    """Broadcast a scalar or per-joint gain to shape (n,), validating it (ValueError names it)."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise ValueError(f"{name} must be a number or {n} numbers (one per joint), got "
                         f"{value!r}") from None
    if arr.ndim > 1 or (arr.ndim == 1 and arr.shape != (n,)):
        raise ValueError(f"{name} must be a scalar or have shape ({n},), got shape {arr.shape}")
    arr = np.broadcast_to(arr, (n,)).astype(float)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if positive and (np.any(arr < 0) if allow_zero else np.any(arr <= 0)):
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name} must be {bound}, got {value!r}")
    return arr


class ControllerPolicy:
    """Base class: SB3 predictor protocol, batching, per-environment memory.

    Subclasses set ``config_class`` (a dataclass of gains), implement :meth:`_setup` (derive
    arrays from the config), :meth:`_control` (the law, batched) and, if they keep memory,
    :meth:`_allocate` / :meth:`_reset_envs`.

    Args:
        specs: the task contract, :class:`~ntsmc_gym.spec.ArmTaskSpec` (use :meth:`from_env`);
            the policy reads nothing else of the environment.
        config: the subclass's config dataclass instance (defaults if ``None``).
    """

    config_class: ClassVar[type] = object
    name: ClassVar[str] = "controller"
    needs_velocity: ClassVar[bool] = True

    def __init__(self, specs: ArmTaskSpec, config: Any = None) -> None:
        if not isinstance(specs, ArmTaskSpec):
            raise ValueError(f"specs must be an ArmTaskSpec, got {type(specs).__name__}")
        self.specs = specs
        self.config = self.config_class() if config is None else config
        if not isinstance(self.config, self.config_class):
            raise ValueError(f"config must be a {self.config_class.__name__}, "
                             f"got {type(self.config).__name__}")
        lay = specs.obs_layout
        missing = [k for k in ("q", "q_ref", "dq_ref", "ddq_ref") if k not in lay]
        if missing:
            raise ValueError(f"observation layout lacks {missing}: got keys {sorted(lay)}")
        if self.needs_velocity and "dq" not in lay:
            raise ValueError(
                f"{type(self).__name__} needs joint velocities but the observation has no 'dq' "
                f"(layout keys {sorted(lay)}): create the env with measure_velocity=True or wrap "
                "it with a state observer, e.g. ntsmc_gym.wrappers.make_observer(env, 'adaptive')"
            )
        self.model = specs.nominal_model()
        self.n = int(specs.n_joints)
        self.dt = float(specs.control_dt)
        self.torque_limits = per_joint("torque_limits", specs.torque_limits, self.n)
        self._slices = {k: lay[k] for k in ("q", "dq", "q_ref", "dq_ref", "ddq_ref") if k in lay}
        #: whether ``-tau_dist_hat`` is added to the torque (the resolved config option)
        self.disturbance_feedforward = resolve_feedforward(
            getattr(self.config, "disturbance_feedforward", False), lay)
        self._dist_slice = lay[DISTURBANCE_KEY] if self.disturbance_feedforward else None
        self._obs_dim = int(specs.obs_dim)
        self._n_envs: int | None = None
        self._sliding: np.ndarray | None = None
        self._checked_shape: tuple[int, ...] | None = None
        sl = self._slices
        self._slice_tuple = (sl["q"], sl.get("dq"), sl["q_ref"], sl["dq_ref"], sl["ddq_ref"])
        check_config_types(self.config)
        self._setup()

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_env(cls, env: Any, config: Any = None, **params: Any) -> ControllerPolicy:
        """Build from an env (Gymnasium, possibly wrapped, or a VecEnv) through its task
        contract (:func:`ntsmc_gym.spec.task_spec`). ``params`` are fields of the config
        dataclass."""
        if config is not None and params:
            raise ValueError(f"pass either config or keyword gains, not both: {sorted(params)}")
        if config is None:
            names = {f.name for f in dataclasses.fields(cls.config_class)}
            unknown = sorted(set(params) - names)
            if unknown:
                raise ValueError(f"unknown {cls.__name__} parameter(s) {unknown}; "
                                 f"valid: {sorted(names)}")
            config = cls.config_class(**params)
        return cls(task_spec(env), config)

    # ------------------------------------------------------------------ subclass hooks
    def _setup(self) -> None:
        """Validate the config and derive gain arrays."""

    def _allocate(self, n_envs: int) -> None:
        """Create per-environment memory for ``n_envs`` environments."""

    def _reset_envs(self, mask: np.ndarray) -> None:
        """Reset the memory of the environments where ``mask`` (n_envs,) is true."""

    def _control(self, q: np.ndarray, dq: np.ndarray | None, q_d: np.ndarray,
                 dq_d: np.ndarray, ddq_d: np.ndarray) -> np.ndarray:
        """Joint torques (B, n), N·m, from batched (B, n) inputs (views into the observation:
        do not modify them). Return a new array (``predict`` scales it in place)."""
        raise NotImplementedError

    # ------------------------------------------------------------------ protocol
    @property
    def n_envs(self) -> int | None:
        """Number of environments whose memory is held (``None`` before the first call)."""
        return self._n_envs

    @property
    def sliding_variable(self) -> np.ndarray | None:
        """Last sliding variable ``s`` per env, (n_envs, n); ``None`` for laws without one."""
        return None if self._sliding is None else self._sliding.copy()

    def reset(self) -> None:
        """Forget all memory; the next ``predict`` call starts new episodes."""
        self._n_envs = None
        self._sliding = None

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        """Action(s) for observation (obs_dim,) -> (n,) or (n_envs, obs_dim) -> (n_envs, n).

        ``episode_start`` (n_envs,) bool: reset the memory of those envs. Without it, the
        first call (or a call with a different batch size) starts every env; later calls
        continue. ``deterministic`` is accepted for SB3 compatibility (the laws are
        deterministic). Returns ``(action float32 in [-1, 1], state)``.
        """
        obs = observation
        if obs.__class__ is not np.ndarray or obs.dtype != np.float64:
            obs = np.asarray(obs, dtype=float)
        if obs.shape != self._checked_shape:  # validated once per shape, not per call
            self._check_shape(obs)
        if not math.isfinite(np.add.reduce(obs, axis=None)):  # before any memory changes
            raise ValueError("observation contains non-finite values")
        single = obs.ndim == 1
        if single:
            obs = obs.reshape(1, -1)
        b = obs.shape[0]
        if self._n_envs != b:
            self._n_envs = b
            self._allocate(b)
            self._reset_envs(np.ones(b, dtype=bool))
            self._sliding = None
        elif episode_start is not None:
            mask = episode_start
            if mask.__class__ is not np.ndarray or mask.dtype != np.bool_ or mask.ndim != 1:
                mask = np.asarray(mask, dtype=bool).reshape(-1)
            if mask.shape[0] != b:
                raise ValueError(f"episode_start must have shape ({b},), got {mask.shape}")
            if mask.any():
                self._reset_envs(mask)
        sq, sdq, sqr, sdqr, sddqr = self._slice_tuple
        tau = self._control(obs[:, sq], None if sdq is None else obs[:, sdq], obs[:, sqr],
                            obs[:, sdqr], obs[:, sddqr])
        if self._dist_slice is not None:
            tau = tau - obs[:, self._dist_slice]
        if not math.isfinite(np.add.reduce(tau, axis=None)):
            raise FloatingPointError(f"{type(self).__name__} produced non-finite torques "
                                     f"{tau.tolist()}")
        action = np.divide(tau, self.torque_limits, out=tau if tau.flags.writeable else None)
        np.maximum(action, -1.0, out=action)
        np.minimum(action, 1.0, out=action)
        action = action.astype(np.float32)
        return (action[0] if single else action), state

    def _check_shape(self, obs: np.ndarray) -> None:
        """Validate an observation's shape (once per new shape; ValueError if wrong)."""
        if obs.ndim not in (1, 2):
            raise ValueError(f"observation must have shape (obs_dim,) or (n_envs, obs_dim), "
                             f"got {obs.shape}")
        if obs.shape[-1] != self._obs_dim:
            raise ValueError(f"observation has {obs.shape[-1]} entries, the env's layout has "
                             f"{self._obs_dim}")
        self._checked_shape = obs.shape

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        return self.predict(observation)[0]

    def __repr__(self) -> str:
        ff = "on" if self.disturbance_feedforward else "off"
        return f"{type(self).__name__}({self.config}, disturbance feed-forward {ff})"
