"""The published task contract of ``ntsmc_gym/ArmTracking-v0``: :class:`ArmTaskSpec`.

Wrappers and policies read *only* this contract and the Gymnasium spaces, never
``env.unwrapped``. The environment publishes it as the attribute ``task_spec``; a wrapper that
changes the observation publishes an updated copy (:meth:`ArmTaskSpec.with_layout`), so
:func:`task_spec` — ``env.get_wrapper_attr("task_spec")`` — always describes the observation
the caller receives, through any wrapper stack, and through an SB3 ``VecEnv``.

The one per-step quantity of the contract is the torque actually applied to the plant during
the last control period, ``info[APPLIED_TORQUE_KEY]`` (N·m, (n,)): estimators use it as the
process-model input instead of re-deriving it from the action they see, so action wrappers
(residual RL, action repeat) placed anywhere in the stack keep the estimator in sync. It is
the clipped command, known to any controller; every other ``info`` key is hidden truth.

>>> import gymnasium as gym, ntsmc_gym
>>> env = gym.make("ntsmc_gym/ArmTracking-v0")
>>> spec = task_spec(env)
>>> spec.n_joints, spec.control_dt, sorted(spec.obs_layout)
(6, 0.002, ['ddq_ref', 'dq_ref', 'q', 'q_ref'])
>>> env.close()
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from ntsmc_gym.dynamics import NominalModel

__all__ = ["APPLIED_TORQUE_KEY", "ArmTaskSpec", "NominalModelFactory", "task_spec"]

#: ``info`` key of the joint torque applied over the last control period (N·m, shape (n,)).
APPLIED_TORQUE_KEY = "tau"


@functools.lru_cache(maxsize=16)
def _cached_model(urdf_path: str, integration_dt: float,
                  armature: tuple[float, ...] | None) -> NominalModel:
    from ntsmc_gym.dynamics import NominalModel

    return NominalModel(urdf_path, integration_dt=integration_dt, armature=armature)


@dataclass(frozen=True)
class NominalModelFactory:
    """Builds the designer's model (picklable, so it crosses process boundaries intact).

    Attributes:
        urdf_path: URDF of the nominal robot (no scenario changes).
        integration_dt: largest internal integration step of ``NominalModel.step``, s (the
            plant's physics period, so one model step reproduces one plant step).
        armature: (n,) reflected rotor inertia per joint, kg·m², or ``None``.
    """

    urdf_path: str
    integration_dt: float
    armature: tuple[float, ...] | None = None

    def __call__(self) -> NominalModel:
        """The model; one instance per process and argument set (models are stateless)."""
        return _cached_model(self.urdf_path, float(self.integration_dt), self.armature)


def _frozen(a: Any, shape: tuple[int, ...], name: str) -> np.ndarray:
    arr = np.array(a, dtype=float)
    if arr.shape != shape:
        raise ValueError(f"ArmTaskSpec.{name} must have shape {shape}, got {arr.shape}")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class ArmTaskSpec:
    """What a controller or an estimator may know about the task (frozen).

    Attributes:
        robot: robot name (``"puma560"``, ``"ur5"`` or the URDF's stem).
        urdf_path: the nominal robot's URDF (relative paths are not used: it is an asset).
        n_joints: ``n``.
        obs_layout: observation name -> slice of the flat observation (read-only mapping);
            always ``q, q_ref, dq_ref, ddq_ref``, plus ``dq`` when velocities are available.
        obs_dim: length of the flat observation.
        control_dt: control period, s. physics_dt: plant integration step, s.
        max_steps: control steps of a full episode.
        torque_limits: (n,) N·m; an action ``a`` in [-1, 1] applies ``a · torque_limits``.
        joint_limits: (n, 2) rad, lower and upper.
        home: (n,) rad, a comfortable pose inside the limits (scales default gains).
        model_factory: ``model_factory()`` -> the nominal
            :class:`~ntsmc_gym.dynamics.NominalModel`.
    """

    robot: str
    urdf_path: str
    n_joints: int
    obs_layout: Mapping[str, slice]
    obs_dim: int
    control_dt: float
    physics_dt: float
    max_steps: int
    torque_limits: np.ndarray
    joint_limits: np.ndarray
    home: np.ndarray
    model_factory: NominalModelFactory

    def __post_init__(self) -> None:
        n = int(self.n_joints)
        if n < 1:
            raise ValueError(f"ArmTaskSpec.n_joints must be >= 1, got {self.n_joints!r}")
        object.__setattr__(self, "torque_limits", _frozen(self.torque_limits, (n,),
                                                          "torque_limits"))
        object.__setattr__(self, "joint_limits", _frozen(self.joint_limits, (n, 2),
                                                         "joint_limits"))
        object.__setattr__(self, "home", _frozen(self.home, (n,), "home"))
        layout = dict(self.obs_layout)
        missing = [k for k in ("q", "q_ref", "dq_ref", "ddq_ref") if k not in layout]
        if missing:
            raise ValueError(f"ArmTaskSpec.obs_layout lacks {missing}: got {sorted(layout)}")
        for key, sl in layout.items():
            if len(range(*sl.indices(self.obs_dim))) != n and key != "extra":
                raise ValueError(f"ArmTaskSpec.obs_layout[{key!r}] = {sl} is not {n} entries "
                                 f"of an observation of {self.obs_dim}")
        object.__setattr__(self, "obs_layout", MappingProxyType(layout))
        if not (self.control_dt > 0 and self.physics_dt > 0):
            raise ValueError(f"ArmTaskSpec periods must be > 0, got control_dt="
                             f"{self.control_dt!r}, physics_dt={self.physics_dt!r}")

    @property
    def measures_velocity(self) -> bool:
        """Whether the observation carries joint velocities (``"dq"`` in the layout)."""
        return "dq" in self.obs_layout

    def nominal_model(self) -> NominalModel:
        """The designer's model: Pinocchio from the URDF, without the scenario's changes."""
        return self.model_factory()

    def with_layout(self, obs_layout: Mapping[str, slice], obs_dim: int) -> ArmTaskSpec:
        """A copy describing another observation (what observation wrappers publish)."""
        return dataclasses.replace(self, obs_layout=dict(obs_layout), obs_dim=int(obs_dim))

    def __getstate__(self) -> dict[str, Any]:  # mappingproxy does not pickle
        state = dict(self.__dict__)
        state["obs_layout"] = dict(state["obs_layout"])
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        state = dict(state)
        state["obs_layout"] = MappingProxyType(dict(state["obs_layout"]))
        for k, v in state.items():
            object.__setattr__(self, k, v)


def _is_vec_env(env: Any) -> bool:
    """An SB3 ``VecEnv`` (it has ``env_method``; Gymnasium's vector envs do not)."""
    return hasattr(env, "num_envs") and hasattr(env, "get_attr") and hasattr(env, "env_method")


def _vector_spec(env: Any) -> Any:
    """The ``task_spec`` of a Gymnasium ``VectorEnv``: the outermost one published along the
    ``.env`` chain of vector wrappers (``ArmTrackingVectorEnv`` and observer wrappers publish
    their own); else sub-env 0's of a ``SyncVectorEnv`` / ``AsyncVectorEnv`` (``get_attr``)."""
    layer = env
    for _ in range(64):  # a wrapper chain is short; no cycle can hang here
        spec = layer.__dict__.get("task_spec") if hasattr(layer, "__dict__") else None
        if spec is None:
            spec = getattr(type(layer), "task_spec", None)
            spec = getattr(layer, "task_spec", None) if isinstance(spec, property) else None
        if isinstance(spec, ArmTaskSpec):
            return spec
        inner = getattr(layer, "env", None)
        if inner is None or inner is layer:
            break
        layer = inner
    if hasattr(layer, "get_attr"):
        specs = layer.get_attr("task_spec")
        return specs[0] if specs else None
    return None


def task_spec(env: Any) -> ArmTaskSpec:
    """The contract of ``env``: a Gymnasium env (any wrapper stack), an SB3 ``VecEnv`` or a
    Gymnasium ``VectorEnv`` (``ArmTrackingVectorEnv``, ``SyncVectorEnv``, ``AsyncVectorEnv``,
    any vector-wrapper stack).

    For a VecEnv or a Sync/Async VectorEnv the spec of sub-environment 0 is returned (all are
    assumed alike).

    Raises:
        ValueError: ``env`` is not built on ``ntsmc_gym/ArmTracking-v0``.
    """
    from gymnasium.vector import VectorEnv

    try:
        if _is_vec_env(env):
            spec = env.get_attr("task_spec", indices=[0])[0]
        elif isinstance(env, VectorEnv):
            spec = _vector_spec(env)
        else:
            spec = env.get_wrapper_attr("task_spec")
    except AttributeError:
        spec = None
    if not isinstance(spec, ArmTaskSpec):
        raise ValueError(f"{type(env).__name__} publishes no ArmTaskSpec (task_spec): expected "
                         "ntsmc_gym/ArmTracking-v0, possibly wrapped, or a VecEnv or "
                         "VectorEnv of it")
    return spec
