"""Robot descriptions: URDF assets and :class:`RobotSpec` (limits, home pose, rotor inertia).

``load_robot("puma560")`` (default), ``load_robot("ur5")`` or ``load_robot("path/to/arm.urdf")``
for any fixed-base arm whose actuated joints are revolute (with limits; continuous joints are
refused: the nominal model's configuration would not be the joint angle); the number of joints
comes from the file.

A URDF describes links; the reflected rotor inertia of each joint (``armature``, kg·m²) is a
diagonal term of the joint-space mass matrix, ``(M(q) + diag(J_a)) q̈ + h(q, q̇) = τ``, and is
carried by :class:`RobotSpec`: the plant (:mod:`ntsmc_gym.envs.plant`) and the nominal model
(Pinocchio ``model.armature``) both add it.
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
        armature: (n,) reflected rotor inertia per joint, kg·m² (zeros: none); ``None`` at
            construction means zeros.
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
    armature: np.ndarray | None = None

    def __post_init__(self) -> None:
        arm = np.zeros(self.n_joints) if self.armature is None else np.array(
            self.armature, dtype=float)
        if arm.shape != (self.n_joints,) or not np.all(np.isfinite(arm)) or np.any(arm < 0):
            raise ValueError(f"armature must be {self.n_joints} finite values >= 0, got "
                             f"{self.armature!r}")
        object.__setattr__(self, "armature", arm)


def builtin_urdf_path(name: str) -> Path:
    """Path of a built-in robot's URDF asset, ``assets/<name>.urdf``."""
    return ASSET_DIR / f"{name}.urdf"


def write_builtin_assets(directory: Path = ASSET_DIR) -> list[Path]:
    """(Re)generate the built-in URDFs from the parameter tables; returns the written paths."""
    directory.mkdir(parents=True, exist_ok=True)
    written = []
    for name, factory in BUILTIN.items():
        path = directory / builtin_urdf_path(name).name
        atomic_write_text(path, urdf_from_dh(factory()))
        written.append(path)
    return written


def builtin_armature(name: str) -> np.ndarray:
    """(n,) reflected rotor inertia of a built-in robot's joints, kg·m² (``DHLink.armature``)."""
    return np.array([lk.armature for lk in BUILTIN[name]().links], dtype=float)


def load_robot(robot: str = "puma560", armature: bool | None = None) -> RobotSpec:
    """Resolve ``robot`` (built-in name or URDF path) to a :class:`RobotSpec`.

    ``armature`` (built-in robots): ``True`` or ``None`` (the default) gives the spec the
    robot's reflected rotor inertia (PUMA 560: Jm·G² of Corke's table; UR5: 0.1 kg·m² per
    joint, assumed, see :data:`~ntsmc_gym.robots.models.UR5_ARMATURE`); ``False`` none. A URDF
    given by path has none (``armature=True`` is refused: a URDF cannot carry it).
    """
    if not isinstance(robot, str | os.PathLike):
        raise ValueError(f"robot must be a name or a URDF path, got {robot!r}")
    robot = str(robot)
    if robot in BUILTIN:
        path = builtin_urdf_path(robot)
        if not path.exists():
            write_builtin_assets()
        spec = _spec_from_urdf(path, name=robot)
        arm = builtin_armature(robot) if armature is None or armature else None
        return RobotSpec(**{**spec.__dict__, "home": np.asarray(HOME[robot], dtype=float),
                            "armature": arm})
    if robot.endswith(".urdf"):
        if armature:
            raise ValueError("armature applies to built-in robots only; a URDF given by path "
                             "has no rotor inertia")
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


__all__ = ["ASSET_DIR", "RobotSpec", "builtin_armature", "builtin_urdf_path", "load_robot",
           "write_builtin_assets"]
