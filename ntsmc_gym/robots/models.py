"""Published parameter tables of the built-in arms.

PUMA 560: standard DH kinematics and the dynamic parameters of Armstrong, Khatib & Burdick,
"The explicit dynamic model and inertial parameters of the PUMA 560 arm", ICRA 1986, as
tabulated in P. Corke, "Robotics, Vision and Control" (``mdl_puma560``): link masses, centres of
mass and inertias in DH frame i, motor inertia Jm and gear ratio G (armature Jm·G²), joint
limits (qlim). Link 1's mass is not published (it does not affect the dynamics: its COM is on
the joint-1 axis); 1 kg is used so that PyBullet sees a proper body. Peak joint torques
[97.6, 186.4, 89.4, 24.2, 20.1, 21.3] N·m are the values commonly quoted for the PUMA 560
(e.g. Tarn et al.; Craig's textbook examples). With the rotor inertia on the diagonal the
model's mass matrix equals Corke's ``inertia(q)`` to 6.2e-4 of its largest entry (the residue is
the correction of link 3's non-physical tensor, see ``dh.physical_inertia``) and its gravity
torques equal ``gravload(q)`` to round-off (``tests/test_robots.py``).

UR5: DH parameters, link masses and centres of mass from Universal Robots' published
"DH parameters for calculations of kinematics and dynamics" table; joint torque limits
150/150/150/28/28/28 N·m (UR5 datasheet), joint range ±2π. UR does not publish link inertias:
each link is modelled as a solid cylinder of its mass whose length is the link's extent and
whose radius is the outer radius of its tube or joint housing (0.06 m shoulder/upper arm,
0.045 m forearm and wrists 1-2, 0.0375 m tool flange), a documented assumption; every
radius of gyration is below 0.13 m (no inflated cylinders). UR publishes no rotor inertia
either: :data:`UR5_ARMATURE` is assumed, see there.
"""

from __future__ import annotations

import numpy as np

from ntsmc_gym.robots.dh import DHLink, DHRobot

_DEG = np.pi / 180.0

_PUMA_JM = (200e-6, 200e-6, 200e-6, 33e-6, 33e-6, 33e-6)
_PUMA_G = (-62.6111, 107.815, -53.7063, 76.0364, 71.923, 76.686)
#: PUMA 560 reflected rotor inertia per joint, Jm·G² (kg·m²), Corke's Jm and G.
PUMA560_ARMATURE = tuple(jm * g * g for jm, g in zip(_PUMA_JM, _PUMA_G, strict=True))

#: UR5 reflected rotor inertia per joint (kg·m²), assumed: UR publishes none. 0.1 kg·m² on
#: every joint is the armature of MuJoCo Menagerie's UR5e model (``universal_robots_ur5e``,
#: whose README notes the values are not carefully tuned), and the order a harmonic drive
#: gives: ratio ~100 (UR joints use strain-wave gears) times a frameless-motor rotor of
#: ~1e-5 kg·m² is Jm·G² ~ 0.1 kg·m².
UR5_ARMATURE = (0.1,) * 6


def puma560() -> DHRobot:
    """PUMA 560 (Armstrong et al. 1986 via Corke)."""
    arm = PUMA560_ARMATURE
    links = (
        DHLink(0.0, 0.0, np.pi / 2, 1.0, (0.0, 0.0, 0.0), (0.2, 0.35, 0.2, 0, 0, 0),
               -160 * _DEG, 160 * _DEG, 97.6, 8.0, arm[0]),
        DHLink(0.0, 0.4318, 0.0, 17.4, (-0.3638, 0.006, 0.2275), (0.13, 0.524, 0.539, 0, 0, 0),
               -45 * _DEG, 225 * _DEG, 186.4, 8.0, arm[1]),
        DHLink(0.15005, 0.0203, -np.pi / 2, 4.8, (-0.0203, -0.0141, 0.070),
               (0.066, 0.086, 0.0125, 0, 0, 0), -225 * _DEG, 45 * _DEG, 89.4, 8.0, arm[2]),
        DHLink(0.4318, 0.0, np.pi / 2, 0.82, (0.0, 0.019, 0.0), (1.8e-3, 1.3e-3, 1.8e-3, 0, 0, 0),
               -110 * _DEG, 170 * _DEG, 24.2, 10.0, arm[3]),
        DHLink(0.0, 0.0, -np.pi / 2, 0.34, (0.0, 0.0, 0.0), (0.3e-3, 0.4e-3, 0.3e-3, 0, 0, 0),
               -100 * _DEG, 100 * _DEG, 20.1, 10.0, arm[4]),
        DHLink(0.0, 0.0, 0.0, 0.09, (0.0, 0.0, 0.032), (0.15e-3, 0.15e-3, 0.04e-3, 0, 0, 0),
               -266 * _DEG, 266 * _DEG, 21.3, 10.0, arm[5]),
    )
    return DHRobot("puma560", links)


def _cylinder(mass: float, radius: float, length: float, axis: int) -> tuple[float, ...]:
    """Solid-cylinder inertia about its COM, cylinder along ``axis`` (0=x, 1=y, 2=z)."""
    axial = 0.5 * mass * radius**2
    transverse = mass * (3 * radius**2 + length**2) / 12.0
    diag = [transverse, transverse, transverse]
    diag[axis] = axial
    return (*diag, 0.0, 0.0, 0.0)


def ur5() -> DHRobot:
    """UR5 (Universal Robots' published DH and mass table; cylinder inertias and rotor inertia
    assumed, see the module doc and :data:`UR5_ARMATURE`)."""
    two_pi = 2 * np.pi
    arm = UR5_ARMATURE
    links = (
        DHLink(0.089159, 0.0, np.pi / 2, 3.7, (0.0, -0.02561, 0.00193),
               _cylinder(3.7, 0.06, 0.15, 1), -two_pi, two_pi, 150.0, 3.15, arm[0]),
        DHLink(0.0, -0.425, 0.0, 8.393, (0.2125, 0.0, 0.11336),
               _cylinder(8.393, 0.06, 0.425, 0), -two_pi, two_pi, 150.0, 3.15, arm[1]),
        DHLink(0.0, -0.39225, 0.0, 2.275, (0.15, 0.0, 0.0265),
               _cylinder(2.275, 0.045, 0.39225, 0), -two_pi, two_pi, 150.0, 3.15, arm[2]),
        DHLink(0.10915, 0.0, np.pi / 2, 1.219, (0.0, -0.0018, 0.01634),
               _cylinder(1.219, 0.045, 0.12, 1), -two_pi, two_pi, 28.0, 3.2, arm[3]),
        DHLink(0.09465, 0.0, -np.pi / 2, 1.219, (0.0, 0.0018, 0.01634),
               _cylinder(1.219, 0.045, 0.12, 1), -two_pi, two_pi, 28.0, 3.2, arm[4]),
        DHLink(0.0823, 0.0, 0.0, 0.1879, (0.0, 0.0, -0.001159),
               _cylinder(0.1879, 0.0375, 0.025, 2), -two_pi, two_pi, 28.0, 3.2, arm[5]),
    )
    return DHRobot("ur5", links)


BUILTIN = {"puma560": puma560, "ur5": ur5}

# Home poses (rad): PUMA "qn" of Corke (arm bent, wrist tilted; joint 3 written as -pi, the
# same pose as +pi, so that it lies inside qlim) and UR5's usual upright-elbow pose.
HOME = {
    "puma560": (0.0, np.pi / 4, -np.pi, 0.0, np.pi / 4, 0.0),
    "ur5": (0.0, -np.pi / 2, np.pi / 2, -np.pi / 2, -np.pi / 2, 0.0),
}
