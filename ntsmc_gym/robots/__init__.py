"""Robot descriptions: URDF assets and :class:`RobotSpec` (limits, home pose).

``load_robot("puma560")`` (default), ``load_robot("ur5")`` or ``load_robot("path/to/arm.urdf")``
for any fixed-base arm whose actuated joints are revolute (with limits; continuous joints are
refused: the nominal model's configuration would not be the joint angle); the number of joints
comes from the file.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ntsmc_gym.atomic import atomic_write_text
from ntsmc_gym.robots.dh import urdf_from_dh
from ntsmc_gym.robots.models import BUILTIN, HOME

ASSET_DIR = Path(__file__).resolve().parent / "assets"


@dataclass(frozen=True)
class RobotSpec:
    """What the environment and controllers need to know about an arm.

    Attributes:
        name: robot name.
        urdf_path: absolute path of the URDF the plant and the nominal model load.
        n_joints: number of actuated revolute joints ``n``.
        joint_names: names of those joints, base to tip.
        joint_limits: (n, 2) lower/upper position limits, rad.
        torque_limits: (n,) peak joint torques, N·m (actions are scaled by these).
        velocity_limits: (n,) rad/s.
        home: (n,) a comfortable configuration inside the limits, rad.
        tool_link: name of the end-effector link (payload and external forces act here).
    """

    name: str
    urdf_path: str
    n_joints: int
    joint_names: tuple[str, ...]
    joint_limits: np.ndarray
    torque_limits: np.ndarray
    velocity_limits: np.ndarray
    home: np.ndarray
    tool_link: str


def builtin_urdf_path(name: str, armature: bool) -> Path:
    """Path of a built-in robot's URDF asset (``<name>.urdf`` or ``<name>_armature.urdf``)."""
    return ASSET_DIR / (f"{name}_armature.urdf" if armature else f"{name}.urdf")


def write_builtin_assets(directory: Path = ASSET_DIR) -> list[Path]:
    """(Re)generate the built-in URDFs from the parameter tables; returns the written paths."""
    directory.mkdir(parents=True, exist_ok=True)
    written = []
    for name, factory in BUILTIN.items():
        variants = (False, True) if any(lk.armature > 0 for lk in factory().links) else (False,)
        for armature in variants:
            path = directory / builtin_urdf_path(name, armature).name
            atomic_write_text(path, urdf_from_dh(factory(), armature=armature))
            written.append(path)
    return written


def load_robot(robot: str = "puma560", armature: bool | None = None) -> RobotSpec:
    """Resolve ``robot`` (built-in name or URDF path) to a :class:`RobotSpec`.

    ``armature`` selects the PUMA 560 variant with reflected motor inertia (Jm·G², Corke);
    ``None`` means the robot's default (on for the PUMA 560, whose wrist is otherwise so light
    that any realistic disturbance dominates it; not available for the UR5, whose rotor
    inertias are unpublished).
    """
    if not isinstance(robot, str | os.PathLike):
        raise ValueError(f"robot must be a name or a URDF path, got {robot!r}")
    robot = str(robot)
    if robot in BUILTIN:
        has_armature = any(lk.armature > 0 for lk in BUILTIN[robot]().links)
        if armature is None:
            armature = has_armature
        if armature and not has_armature:
            raise ValueError(f"armature=True is not available for robot {robot!r}")
        path = builtin_urdf_path(robot, bool(armature))
        if not path.exists():
            write_builtin_assets()
        spec = _spec_from_urdf(path, name=robot)
        return RobotSpec(**{**spec.__dict__, "home": np.asarray(HOME[robot], dtype=float)})
    if robot.endswith(".urdf"):
        if armature:
            raise ValueError("armature applies to built-in robots only; put it in your URDF")
        path = Path(robot).expanduser().resolve()
        if not path.is_file():
            raise ValueError(f"robot URDF file not found: {robot!r}")
        return _spec_from_urdf(path, name=path.stem)
    raise ValueError(
        f"unknown robot {robot!r}: expected one of {sorted(BUILTIN)} or a path ending in .urdf"
    )


def _spec_from_urdf(path: Path, name: str) -> RobotSpec:
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise ValueError(f"cannot parse URDF {str(path)!r}: {exc}") from exc
    joints = root.findall("joint")
    names, limits, torques, velocities = [], [], [], []
    children = {}
    for joint in joints:
        children[joint.find("parent").get("link")] = joint.find("child").get("link")
        jtype = joint.get("type")
        if jtype in ("prismatic", "floating", "planar"):
            raise ValueError(
                f"URDF {str(path)!r}: joint {joint.get('name')!r} is {jtype}; only revolute arms"
            )
        if jtype == "continuous":  # Pinocchio: nq = 2 (cos, sin) != nv = 1
            raise ValueError(
                f"URDF {str(path)!r}: joint {joint.get('name')!r} is continuous; declare it "
                "revolute with <limit lower=... upper=...> (e.g. ±2π rad)"
            )
        if jtype != "revolute":
            continue
        lim = joint.find("limit")
        lower = float(lim.get("lower", -2 * np.pi)) if lim is not None else -2 * np.pi
        upper = float(lim.get("upper", 2 * np.pi)) if lim is not None else 2 * np.pi
        if lower >= upper:
            lower, upper = -2 * np.pi, 2 * np.pi
        effort = float(lim.get("effort", 0.0)) if lim is not None else 0.0
        if effort <= 0.0:
            raise ValueError(
                f"URDF {str(path)!r}: joint {joint.get('name')!r} needs a positive effort limit"
            )
        names.append(joint.get("name"))
        limits.append((lower, upper))
        torques.append(effort)
        velocities.append(float(lim.get("velocity", 10.0)) if lim is not None else 10.0)
    if not names:
        raise ValueError(f"URDF {str(path)!r} has no revolute joints")
    # Tool link: follow the kinematic chain to its last link.
    link_names = [lk.get("name") for lk in root.findall("link")]
    parents_of = set(children.values())
    roots = [ln for ln in link_names if ln not in parents_of]
    tip = roots[0] if roots else link_names[0]
    while tip in children:
        tip = children[tip]
    limits_arr = np.array(limits, dtype=float)
    home = np.clip(np.zeros(len(names)), limits_arr[:, 0], limits_arr[:, 1])
    inside = (home > limits_arr[:, 0]) & (home < limits_arr[:, 1])
    home = np.where(inside, home, limits_arr.mean(axis=1))
    return RobotSpec(
        name=name,
        urdf_path=str(path),
        n_joints=len(names),
        joint_names=tuple(names),
        joint_limits=limits_arr,
        torque_limits=np.array(torques, dtype=float),
        velocity_limits=np.array(velocities, dtype=float),
        home=home,
        tool_link=tip,
    )


__all__ = ["ASSET_DIR", "RobotSpec", "load_robot", "write_builtin_assets", "builtin_urdf_path"]
