"""Tuned controller gains on disk (``ntsmc-gym tune-policy`` writes them) and the lookup of
the gains a controller runs with (:func:`resolve_gains`).

File format (strict JSON object, UTF-8; no ``NaN``/``Infinity``)::

    {
      "format": "ntsmc-gym-gains/1",
      "policy": "ctc",                      # a name of ntsmc_gym.policies.POLICIES
      "params": {"omega": 21.4, "zeta": 0.83},   # fields of the policy's config dataclass
      "cost": 0.0021,                       # mean tracking RMSE on the seeds, rad
      "seeds": [1000, 1001, 1002],          # training episode seeds (evaluate on others)
      "scenario": "full", "observer": "adaptive", "robot": "puma560",
      "budget": 60, "method": "mcss", "optimizer_seed": 0,
      ...                                   # optional keys of OPTIONAL_KEYS
    }

A parameter value is a number, a list of numbers (per joint) or ``null`` where the config
field allows ``None``; integer fields (``p``, ``q``, ``n_centres``) need integers. Fields the
registry fixes for a name (``switching`` of ``ntsmc``) are rejected. Loading never executes
code: it is ``json.loads`` and type checks. Build the policy with
``name, params = load_gains(path); make_policy(name, env, **params)``.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from ntsmc_gym.apps.outputs import atomic_write_json
from ntsmc_gym.apps.registry import CONTROLLERS, GAINS_DIR, kind_of
from ntsmc_gym.policies import POLICIES
from ntsmc_gym.robots import load_robot
from ntsmc_gym.spec import ArmTaskSpec, NominalModelFactory

__all__ = ["GAINS_FORMAT", "OPTIONAL_KEYS", "REQUIRED_KEYS", "check_gains_values", "gains_path",
           "load_gains", "read_gains", "resolve_gains", "save_gains", "validate_gains"]

#: value of the ``format`` key
GAINS_FORMAT = "ntsmc-gym-gains/1"

_NUMBER = "a finite number"
_INT = "an integer"
_STR = "a non-empty string"
_SEEDS = "a non-empty list of integers >= 0"
_OBJECT = "an object"
_BOOL = "a boolean"
_LIST = "a list"

#: key -> expected JSON type of the required keys
REQUIRED_KEYS: dict[str, str] = {
    "format": _STR, "policy": _STR, "params": _OBJECT, "cost": _NUMBER, "seeds": _SEEDS,
    "scenario": _STR, "observer": _STR, "robot": _STR, "budget": _INT, "method": _STR,
    "optimizer_seed": _INT,
}
#: key -> expected JSON type of the optional (provenance) keys
OPTIONAL_KEYS: dict[str, str] = {
    "episode_seconds": _NUMBER, "nfev": _INT, "n_agents": _INT, "default_cost": _NUMBER,
    "source": _STR, "search_space": _OBJECT, "env_overrides": _OBJECT, "history": _LIST,
    "improved": _BOOL, "chattering_weight": _NUMBER,
}


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _check_type(key: str, value: Any, kind: str, where: str) -> None:
    ok = {
        _NUMBER: _is_number(value),
        _INT: _is_int(value),
        _STR: isinstance(value, str) and bool(value),
        _SEEDS: isinstance(value, list) and bool(value)
        and all(_is_int(s) and s >= 0 for s in value),
        _OBJECT: isinstance(value, dict),
        _BOOL: isinstance(value, bool),
        _LIST: isinstance(value, list),
    }[kind]
    if not ok:
        raise ValueError(f"{where}: key {key!r} must be {kind}, got {value!r}")


def _check_param(policy: str, name: str, value: Any, annotation: str, where: str) -> Any:
    bad = f"{where}: params[{name!r}] of policy {policy!r}"
    if value is None:
        if "None" not in annotation:
            raise ValueError(f"{bad} must not be null")
        return None
    if annotation.strip() == "int":
        if not _is_int(value):
            raise ValueError(f"{bad} must be an integer, got {value!r}")
        return value
    if "float" not in annotation:
        raise ValueError(f"{bad}: a {annotation!r} field cannot be set from a gains file")
    if isinstance(value, list):
        if not value or not all(_is_number(v) for v in value):
            raise ValueError(f"{bad} must be a number or a non-empty list of finite numbers, "
                             f"got {value!r}")
        return [float(v) for v in value]
    if not _is_number(value):
        raise ValueError(f"{bad} must be a finite number, got {value!r}")
    return float(value) if not _is_int(value) else value


def validate_gains(data: Any, where: str = "gains") -> dict[str, Any]:
    """Check a parsed gains file; returns it with ``params`` normalized.

    Raises:
        ValueError: naming the missing, unknown or ill-typed key, or the bad parameter.
    """

    if not isinstance(data, dict):
        raise ValueError(f"{where}: expected a JSON object, got {type(data).__name__}")
    missing = [k for k in REQUIRED_KEYS if k not in data]
    if missing:
        raise ValueError(f"{where}: missing key(s) {missing}; required {list(REQUIRED_KEYS)}")
    unknown = sorted(set(data) - set(REQUIRED_KEYS) - set(OPTIONAL_KEYS))
    if unknown:
        raise ValueError(f"{where}: unknown key(s) {unknown}; allowed "
                         f"{sorted({*REQUIRED_KEYS, *OPTIONAL_KEYS})}")
    for key, value in data.items():
        _check_type(key, value, {**REQUIRED_KEYS, **OPTIONAL_KEYS}[key], where)
    if data["format"] != GAINS_FORMAT:
        raise ValueError(f"{where}: key 'format' is {data['format']!r}, expected "
                         f"{GAINS_FORMAT!r}")
    policy = data["policy"]
    if policy not in POLICIES:
        raise ValueError(f"{where}: key 'policy' is {policy!r}, expected one of "
                         f"{list(POLICIES)}")
    cls, fixed = POLICIES[policy]
    fields = {f.name: str(f.type) for f in dataclasses.fields(cls.config_class)}
    params = {}
    for name, value in data["params"].items():
        if name not in fields or name in fixed:
            valid = sorted(set(fields) - set(fixed))
            raise ValueError(f"{where}: params[{name!r}] is not a tunable field of "
                             f"{cls.config_class.__name__} for policy {policy!r}; valid: {valid}")
        params[name] = _check_param(policy, name, value, fields[name], where)
    return {**data, "params": params}


def _reject_constant(token: str) -> Any:
    raise ValueError(f"non-finite number {token} (strict JSON has no NaN/Infinity)")


def read_gains(path: str | os.PathLike) -> dict[str, Any]:
    """Read and validate a gains file; the whole (validated) object.

    Raises:
        FileNotFoundError: ``path`` does not exist (named).
        ValueError: not strict JSON, or a bad key or parameter (named).
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"gains file not found: {str(p)!r}")
    try:
        data = json.loads(p.read_text(encoding="utf-8"), parse_constant=_reject_constant)
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise ValueError(f"{p}: not a valid gains JSON file ({exc})") from None
    return validate_gains(data, str(p))


def load_gains(path: str | os.PathLike, robot: str | None = None
               ) -> tuple[str, dict[str, Any]]:
    """``(policy name, params)`` of a gains file, for ``make_policy(name, env, **params)``.

    With ``robot`` the values also pass the policy's own checks on that robot
    (:func:`check_gains_values`), so a bad gain names the file, not a later episode.
    """
    data = read_gains(path)
    if robot is not None:
        p = Path(path)
        stat = p.stat()
        _checked_values(str(p), stat.st_mtime_ns, stat.st_size, str(robot))
    return data["policy"], dict(data["params"])


def _probe_spec(robot: str) -> Any:
    """A task contract for ``robot`` with measured velocities (no simulator is built)."""


    r = load_robot(robot)
    n = r.n_joints
    names = ("q", "dq", "q_ref", "dq_ref", "ddq_ref")
    arm = np.zeros(n) if r.armature is None else np.asarray(r.armature, dtype=float)
    physics_dt = 1e-3
    return ArmTaskSpec(
        robot=r.name, urdf_path=r.urdf_path, n_joints=n,
        obs_layout={k: slice(i * n, (i + 1) * n) for i, k in enumerate(names)},
        obs_dim=len(names) * n, control_dt=2e-3, physics_dt=physics_dt, max_steps=1,
        torque_limits=r.torque_limits, joint_limits=r.joint_limits, home=r.home,
        model_factory=NominalModelFactory(
            r.urdf_path, physics_dt,
            armature=tuple(float(x) for x in arm) if np.any(arm > 0) else None))


def check_gains_values(policy: str, params: dict[str, Any], robot: str,
                       where: str = "gains") -> None:
    """Build ``policy`` with ``params`` for ``robot``: the same checks as ``make_policy``
    (signs, ranges, per-joint lengths); ``ValueError`` naming ``where`` and the parameter."""

    cls, fixed = POLICIES[policy]
    try:
        cls(_probe_spec(robot), cls.config_class(**{**fixed, **params}))
    except (ValueError, TypeError) as exc:
        raise ValueError(f"{where}: key 'params' of policy {policy!r}: {exc}") from None


@functools.lru_cache(maxsize=64)
def _checked_values(path: str, mtime_ns: int, size: int, robot: str) -> None:
    """:func:`check_gains_values` once per file version and robot (every episode loads the
    file)."""
    data = read_gains(path)
    check_gains_values(data["policy"], dict(data["params"]), robot, path)


def save_gains(path: str | os.PathLike, data: dict[str, Any]) -> dict[str, Any]:
    """Validate ``data`` (``format`` is added) and write it atomically; returns what was
    written."""
    checked = validate_gains({"format": GAINS_FORMAT, **data}, str(path))
    atomic_write_json(path, checked)
    return checked


# ------------------------------------------------------------------ lookup
def gains_path(policy: str, robot: str, scenario: str,
               directory: str | os.PathLike = GAINS_DIR) -> Path:
    """Where the tuned gains of ``policy`` for ``robot`` × ``scenario`` live (may not exist;
    :meth:`~ntsmc_gym.apps.registry.ControllerEntry.gains_path`)."""
    return CONTROLLERS[policy].gains_path(robot, scenario, directory)


def resolve_gains(policy: str, robot: str, scenario: str, gains: str = "tuned"
                  ) -> tuple[dict[str, Any], str]:
    """The gains a controller runs with, and where they came from.

    Args:
        gains: ``"default"`` (the config dataclass defaults), ``"tuned"`` (the shipped file of
            :func:`gains_path` where it exists, else the defaults) or a directory holding
            such files (a missing file is an error there).

    Returns:
        ``(params, source)``: keyword gains for ``make_policy`` and ``"default"`` or the
        file's name. RL checkpoints always give ``({}, "checkpoint")``.

    Raises:
        ValueError: an unusable file (named), or a missing one in a given directory.
    """
    if kind_of(policy) != "controller":
        return {}, "checkpoint"
    if gains == "default":
        return {}, "default"
    directory = GAINS_DIR if gains == "tuned" else Path(gains)
    if gains != "tuned" and not directory.is_dir():
        raise ValueError(f"gains must be 'default', 'tuned' or a directory of gains files, "
                         f"got {gains!r}")
    path = gains_path(policy, robot, scenario, directory)
    if not path.is_file():
        if gains == "tuned":
            return {}, "default"
        raise ValueError(f"no gains file for {policy!r} on {robot!r}/{scenario!r}: expected "
                         f"{str(path)!r}")
    name, params = load_gains(path, robot=robot)
    if name != policy:
        raise ValueError(f"{str(path)!r} holds gains of {name!r}, not {policy!r}")
    return dict(params), path.name
