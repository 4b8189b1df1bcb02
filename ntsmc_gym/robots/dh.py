"""Build a URDF from standard Denavit-Hartenberg kinematics and link dynamic parameters.

Convention (standard DH, as in Corke's Robotics Toolbox): joint ``i`` rotates about ``z_{i-1}``
and frame ``i`` is reached from frame ``i-1`` by ``Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i)``.
Each link's centre of mass ``r`` and inertia ``I`` (about the COM, axes of frame ``i``) are given
in DH frame ``i``, exactly as they are tabulated in the literature. The URDF carries the links
only: a joint's reflected rotor inertia (``DHLink.armature``) is a diagonal term of the joint
space mass matrix, not a property of any link, so it travels in the robot spec instead
(:class:`~ntsmc_gym.robots.RobotSpec` ``armature``; the plant and the nominal model add it).

In the URDF the child frame of joint ``i`` is frame ``i-1`` rotated by ``theta_i``; DH frame ``i``
is that frame followed by the fixed transform ``A_i = Tz(d_i) Tx(a_i) Rx(alpha_i)``. The
inertial origin of link ``i`` is therefore ``A_i r_i`` with inertia ``R_i I_i R_i^T`` and the
origin of joint ``i+1`` is ``A_i``. A joint vector thus means the same pose as in the DH table.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class DHLink:
    """One revolute link: standard DH parameters (m, rad) and rigid-body dynamics (SI units).

    ``com`` (3,) m and ``inertia`` (ixx, iyy, izz, ixy, ixz, iyz) kg·m² are expressed in DH frame
    ``i``; ``inertia`` is about the centre of mass. ``armature`` (kg·m²) is the reflected rotor
    inertia ``Jm·G²`` of joint ``i`` (not written to the URDF).
    """

    d: float
    a: float
    alpha: float
    mass: float
    com: tuple[float, float, float]
    inertia: tuple[float, float, float, float, float, float]  # ixx, iyy, izz, ixy, ixz, iyz
    q_lower: float
    q_upper: float
    torque_limit: float
    velocity_limit: float = 10.0
    armature: float = 0.0
    offset: float = 0.0


@dataclass(frozen=True)
class DHRobot:
    """A serial arm described link by link (base at the world origin, z up).

    ``tool_mass`` (kg) / ``tool_inertia`` (kg·m²) of the tool frame's link: 0 by default (a
    frame, not a body; the payload of the ``mismatch`` scenario is put there), so the dynamics
    are exactly the published links'.
    """

    name: str
    links: tuple[DHLink, ...]
    tool_mass: float = 0.0
    tool_inertia: float = 0.0
    base_mass: float = 10.0
    extras: dict = field(default_factory=dict)


def _fixed_transform(link: DHLink) -> np.ndarray:
    """``Tz(d) Tx(a) Rx(alpha)`` as a 4x4 homogeneous matrix."""
    ca, sa = np.cos(link.alpha), np.sin(link.alpha)
    return np.array(
        [
            [1.0, 0.0, 0.0, link.a],
            [0.0, ca, -sa, 0.0],
            [0.0, sa, ca, link.d],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def _inertia_matrix(values: tuple[float, ...]) -> np.ndarray:
    ixx, iyy, izz, ixy, ixz, iyz = values
    return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])


def physical_inertia(inertia: np.ndarray) -> np.ndarray:
    """Restore the triangle inequality ``I_a <= I_b + I_c`` of the principal moments.

    Some published tables violate it slightly (PUMA 560 link 3: 0.086 > 0.066 + 0.0125), and
    PyBullet then silently zeroes the whole tensor. The least change that fixes it (least in
    the Euclidean and in the max norm of the principal moments) moves each of the three by a
    third of the excess ``e = I_a − I_b − I_c``: ``I_a − e/3``, ``I_b + e/3``, ``I_c + e/3``
    (plus 1e-9 relative slack for rounding). PUMA link 3: (0.0685, 0.0835, 0.015).
    """
    evals, evecs = np.linalg.eigh(inertia)
    for a in range(3):
        b, c = (a + 1) % 3, (a + 2) % 3
        excess = evals[a] - evals[b] - evals[c]
        if excess > 0:
            third = excess * (1 + 1e-9) / 3.0 + 1e-15
            evals[a] -= third
            evals[b] += third
            evals[c] += third
    if np.allclose(evals, np.linalg.eigvalsh(inertia), rtol=0, atol=0):
        return inertia
    return evecs @ np.diag(evals) @ evecs.T


def _fmt(x: float) -> str:
    v = 0.0 if abs(x) < 1e-15 else float(x)
    return f"{v:.17g}"


def _inertial_xml(mass: float, com: np.ndarray, inertia: np.ndarray) -> str:
    ixx, iyy, izz = inertia[0, 0], inertia[1, 1], inertia[2, 2]
    ixy, ixz, iyz = inertia[0, 1], inertia[0, 2], inertia[1, 2]
    return (
        "    <inertial>\n"
        f'      <origin xyz="{_fmt(com[0])} {_fmt(com[1])} {_fmt(com[2])}" rpy="0 0 0"/>\n'
        f'      <mass value="{_fmt(mass)}"/>\n'
        f'      <inertia ixx="{_fmt(ixx)}" ixy="{_fmt(ixy)}" ixz="{_fmt(ixz)}" '
        f'iyy="{_fmt(iyy)}" iyz="{_fmt(iyz)}" izz="{_fmt(izz)}"/>\n'
        "    </inertial>\n"
    )


def _visual_xml(start: np.ndarray, end: np.ndarray, radius: float) -> str:
    """A cylinder between two points of the link frame, for rendering only (no collision)."""
    vec = end - start
    length = float(np.linalg.norm(vec))
    if length < 1e-6:
        return (
            "    <visual>\n"
            f'      <geometry><sphere radius="{_fmt(radius)}"/></geometry>\n'
            '      <material name="grey"><color rgba="0.6 0.6 0.65 1"/></material>\n'
            "    </visual>\n"
        )
    mid = 0.5 * (start + end)
    z = vec / length
    # Roll-pitch-yaw that maps the cylinder's z axis onto ``z``.
    pitch = np.arctan2(np.hypot(z[0], z[1]), z[2])
    yaw = np.arctan2(z[1], z[0])
    return (
        "    <visual>\n"
        f'      <origin xyz="{_fmt(mid[0])} {_fmt(mid[1])} {_fmt(mid[2])}" '
        f'rpy="0 {_fmt(pitch)} {_fmt(yaw)}"/>\n'
        f'      <geometry><cylinder radius="{_fmt(radius)}" length="{_fmt(length)}"/></geometry>\n'
        '      <material name="orange"><color rgba="0.9 0.55 0.2 1"/></material>\n'
        "    </visual>\n"
    )


def urdf_from_dh(robot: DHRobot) -> str:
    """Return the URDF text of ``robot``: its links only (no rotor inertia, see the module doc;
    each tensor made physical by :func:`physical_inertia`)."""
    parts = [f'<?xml version="1.0"?>\n<robot name="{robot.name}">\n']
    parts.append(
        '  <link name="base_link">\n'
        + _inertial_xml(robot.base_mass, np.zeros(3), np.eye(3) * 0.1)
        + _visual_xml(np.array([0, 0, -0.3]), np.zeros(3), 0.08)
        + "  </link>\n"
    )
    parent = "base_link"
    joint_origin = np.eye(4)
    for i, link in enumerate(robot.links, start=1):
        a_i = _fixed_transform(link)
        rot = a_i[:3, :3]
        com = a_i[:3, :3] @ np.asarray(link.com) + a_i[:3, 3]
        inertia = physical_inertia(rot @ _inertia_matrix(link.inertia) @ rot.T)
        name = f"link{i}"
        xyz = joint_origin[:3, 3]
        rpy = _rpy(joint_origin[:3, :3])
        parts.append(
            f'  <joint name="joint{i}" type="revolute">\n'
            f'    <parent link="{parent}"/>\n    <child link="{name}"/>\n'
            f'    <origin xyz="{_fmt(xyz[0])} {_fmt(xyz[1])} {_fmt(xyz[2])}" '
            f'rpy="{_fmt(rpy[0])} {_fmt(rpy[1])} {_fmt(rpy[2])}"/>\n'
            '    <axis xyz="0 0 1"/>\n'
            f'    <limit lower="{_fmt(link.q_lower)}" upper="{_fmt(link.q_upper)}" '
            f'effort="{_fmt(link.torque_limit)}" velocity="{_fmt(link.velocity_limit)}"/>\n'
            '    <dynamics damping="0" friction="0"/>\n'
            "  </joint>\n"
        )
        parts.append(
            f'  <link name="{name}">\n'
            + _inertial_xml(link.mass, com, inertia)
            + _visual_xml(np.zeros(3), a_i[:3, 3], 0.04 if i < 4 else 0.03)
            + "  </link>\n"
        )
        parent = name
        joint_origin = a_i
    xyz = joint_origin[:3, 3]
    rpy = _rpy(joint_origin[:3, :3])
    parts.append(
        '  <joint name="tool_joint" type="fixed">\n'
        f'    <parent link="{parent}"/>\n    <child link="tool"/>\n'
        f'    <origin xyz="{_fmt(xyz[0])} {_fmt(xyz[1])} {_fmt(xyz[2])}" '
        f'rpy="{_fmt(rpy[0])} {_fmt(rpy[1])} {_fmt(rpy[2])}"/>\n'
        "  </joint>\n"
        '  <link name="tool">\n'
        + _inertial_xml(robot.tool_mass, np.zeros(3), np.eye(3) * robot.tool_inertia)
        + "  </link>\n"
    )
    parts.append("</robot>\n")
    return "".join(parts)


def _rpy(rot: np.ndarray) -> np.ndarray:
    """URDF roll-pitch-yaw (fixed-axis x-y-z) of a rotation matrix."""
    pitch = np.arcsin(-np.clip(rot[2, 0], -1.0, 1.0))
    if abs(np.cos(pitch)) > 1e-9:
        roll = np.arctan2(rot[2, 1], rot[2, 2])
        yaw = np.arctan2(rot[1, 0], rot[0, 0])
    else:  # gimbal lock: put everything in yaw
        roll = 0.0
        yaw = np.arctan2(-rot[0, 1], rot[1, 1])
    return np.array([roll, pitch, yaw])
