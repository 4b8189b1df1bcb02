"""Policies by name, for the CLI and the evaluation runner."""

from __future__ import annotations

from typing import Any

from ._base import ControllerPolicy
from .classical import ComputedTorquePolicy, PDGravityPolicy, PIDGravityPolicy, ZeroTorquePolicy
from .nn_ntsmc import NNNTSMCPolicy
from .sliding import NTSMCPolicy, SMCPolicy
from .supertwisting import SuperTwistingPolicy

__all__ = ["POLICIES", "available_policies", "make_policy"]

#: name -> (class, fixed parameters)
POLICIES: dict[str, tuple[type[ControllerPolicy], dict[str, Any]]] = {
    "pd": (PDGravityPolicy, {}),
    "ctc": (ComputedTorquePolicy, {}),
    "smc": (SMCPolicy, {}),
    "ntsmc": (NTSMCPolicy, {"switching": "sign"}),
    "ntsmc-sat": (NTSMCPolicy, {"switching": "sat"}),
    "nn-ntsmc": (NNNTSMCPolicy, {}),
    "pid": (PIDGravityPolicy, {}),
    "sta": (SuperTwistingPolicy, {}),
    "zero": (ZeroTorquePolicy, {}),
    "nn-off": (NNNTSMCPolicy, {"learn": False}),
}


def available_policies() -> list[str]:
    """Names accepted by :func:`make_policy`."""
    return list(POLICIES)


def make_policy(name: str, env: Any, **params: Any) -> ControllerPolicy:
    """Build the named policy from ``env`` (Gymnasium env, wrapped or not, or a VecEnv);
    ``params`` are fields of its config dataclass (e.g. ``beta=5.0``)."""
    if name not in POLICIES:
        raise ValueError(f"unknown policy {name!r}: expected one of {available_policies()}")
    cls, fixed = POLICIES[name]
    clash = sorted(set(fixed) & set(params))
    if clash:
        raise ValueError(f"policy {name!r} fixes {clash}; use another name to change them")
    return cls.from_env(env, **{**fixed, **params})
