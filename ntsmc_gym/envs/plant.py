"""The plant: PyBullet stepping the true arm so that it integrates ``(M + J_a) q̈ + h = τ``.

PyBullet has no rotor model: its multibody integrates ``M(q) q̈ + h(q, q̇) = τ_pb`` with the
links' inertia only (semi-implicit Euler: ``q̇ ← q̇ + Δt q̈``, then ``q ← q + Δt q̇``). Each
physics step this module computes the acceleration of the true plant, rotors included,

    q̈* = (M(q) + J_a)⁻¹ (τ + f_c − h(q, q̇)),

and hands PyBullet ``τ_pb = τ + f_c − J_a q̈*`` instead of ``τ``: then ``M q̈ = τ_pb − h`` is
exactly ``q̈ = q̈*``. ``τ`` is the total joint torque (command + disturbance − viscous friction
``c_v q̇`` + end-effector force as ``Jᵀ f``), ``f_c`` the Coulomb friction torque. ``q̈*`` comes
from Pinocchio's articulated-body algorithm on a copy of the *true* plant (the URDF with this
episode's link-mass scaling and payload, built at reset, ``model.armature = J_a``), never
shared with the controllers; its ``M`` and ``h`` equal PyBullet's body to round-off
(``tests/test_robots.py`` checks both and the whole step).

Coulomb friction is a velocity-level constraint, as PyBullet's velocity motor is, but solved
here in the true inertia metric: the friction impulse ``p = Δt f_c`` with ``|p_i| ≤ Δt F_i``
minimizes the kinetic energy ``½ q̇⁺ᵀ (M + J_a) q̇⁺`` of the velocity after the step
``q̇⁺ = q̇_free + (M + J_a)⁻¹ p`` (maximal dissipation: a sliding joint gets ``−F_i sign q̇⁺_i``,
a stuck joint ``q̇⁺_i = 0`` with ``|f_i| ≤ F_i``). Each step first checks last step's
stick/slip pattern (all sliding: one ABA; all stuck: one RNEA), then pivots from it
(:meth:`ArmPlant._pivot`), and only then runs the active-set solver :func:`coulomb_impulse`;
all three give the same unique minimizer. (PyBullet's own velocity motor would solve it
with ``M`` alone: on the PUMA wrist, whose link inertia is 1/5000 of its rotor's, it would
freeze the joint.)
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
from scipy.linalg import lapack

from ntsmc_gym.envs._pybullet import pb
from ntsmc_gym.robots import RobotSpec

__all__ = ["ArmPlant", "coulomb_impulse", "true_plant_urdf"]

#: payload shape: a solid sphere of this radius (m) at the tool, I = 0.4 m r².
PAYLOAD_RADIUS = 0.04

# the calls of every physics step, looked up once
_aba = pin.aba
_frame_jacobian = pin.computeFrameJacobian
_LOCAL_WORLD_ALIGNED = pin.LOCAL_WORLD_ALIGNED
_set_motors = pb.setJointMotorControlArray
_step_simulation = pb.stepSimulation
_joint_states = pb.getJointStates
_TORQUE = pb.TORQUE_CONTROL
_dgesv = lapack.dgesv


def _solve(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.linalg.solve(a, b)`` for a small nonsingular ``a`` (k, k), ``b`` (k,): LAPACK
    ``dgesv`` called directly (the same LU with partial pivoting, without numpy's ~6 µs of
    argument handling); a singular ``a`` goes to numpy, which raises ``LinAlgError``."""
    x, info = _dgesv(a, b)[2:]
    return x if info == 0 else np.linalg.solve(a, b)


def coulomb_impulse(w: np.ndarray, v_free: np.ndarray, bound: np.ndarray,
                    p0: np.ndarray | None = None, max_iter: int = 60) -> np.ndarray:
    """Coulomb friction impulse (N·m·s) of one step: the minimizer of ``½ pᵀ W p + pᵀ v_free``
    over ``|p_i| <= bound_i``.

    ``W`` (n, n) is the inverse joint inertia ``(M + J_a)⁻¹`` (SPD, so the minimizer is
    unique), ``v_free`` (n,) the velocity after the step without friction (rad/s), ``bound``
    (n,) ``Δt F_i`` (0: no friction on that joint). The gradient ``v_free + W p`` is the
    velocity after the step: zero on joints strictly inside their bound (stuck), of the sign
    opposite to ``p_i`` on the others (sliding). Primal active-set method (finite; exact to
    round-off on its final active set), warm-started from a feasible ``p0``.
    """
    lo, hi = -bound, bound
    p = np.zeros_like(v_free) if p0 is None else np.minimum(np.maximum(p0, lo), hi)
    fixed = (bound <= 0.0) | (p <= lo) | (p >= hi)  # working set: at a bound (or no friction)
    rubs = bound > 0.0
    tol = 1e-13 * (max(abs(x) for x in v_free.tolist()) + 1e-12)
    for _ in range(max_iter):
        idx = np.flatnonzero(~fixed)
        if idx.size:
            # Newton step of the free impulses (their velocities to 0), cut at the first bound.
            rows = w[idx]
            g = v_free[idx] + rows @ p
            d = -g / rows[0, idx[0]] if idx.size == 1 else _solve(rows[:, idx], -g)
            edge = np.where(d > 0.0, hi[idx], lo[idx])
            over = (d > 0.0) & (p[idx] + d > edge) | (d < 0.0) & (p[idx] + d < edge)
            if over.any():  # a bound stops the step: the first one joins the working set
                k_over = np.flatnonzero(over)
                ratio = (edge[k_over] - p[idx[k_over]]) / d[k_over]
                k = k_over[int(np.argmin(ratio))]
                p[idx] += max(float(ratio.min()), 0.0) * d
                p[idx[k]] = edge[k]
                fixed[idx[k]] = True
                continue
            p[idx] += d
        # Multipliers of the working set: at the lower bound g >= 0, at the upper g <= 0.
        g = v_free + w @ p
        wrong = fixed & rubs & (((p <= lo) & (g < -tol)) | ((p >= hi) & (g > tol)))
        if not wrong.any():
            return p
        fixed[int(np.argmax(np.where(wrong, np.abs(g), -1.0)))] = False
    return p


def true_plant_urdf(urdf_text: str, joint_names: tuple[str, ...], tool_link: str,
                    mass_scale: float, payload_mass: float) -> str:
    """The URDF of this episode's true plant: every actuated link's mass and inertia times
    ``mass_scale``, then the tool link set to a ``payload_mass`` kg solid sphere of radius
    :data:`PAYLOAD_RADIUS` (if > 0) — the same changes the env makes to the PyBullet body."""
    root = ET.fromstring(urdf_text)
    child_of = {j.get("name"): j.find("child").get("link") for j in root.findall("joint")}
    links = {lk.get("name"): lk for lk in root.findall("link")}
    if mass_scale != 1.0:
        for name in joint_names:
            inertial = links[child_of[name]].find("inertial")
            if inertial is None:
                continue
            mass = inertial.find("mass")
            mass.set("value", repr(float(mass.get("value")) * mass_scale))
            inertia = inertial.find("inertia")
            for key in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz"):
                inertia.set(key, repr(float(inertia.get(key, "0")) * mass_scale))
    if payload_mass > 0.0:
        link = links[tool_link]
        inertial = link.find("inertial")
        if inertial is None:
            inertial = ET.SubElement(link, "inertial")
            ET.SubElement(inertial, "origin", xyz="0 0 0", rpy="0 0 0")
        mass = inertial.find("mass")
        if mass is None:
            mass = ET.SubElement(inertial, "mass")
        mass.set("value", repr(float(payload_mass)))
        inertia = inertial.find("inertia")
        if inertia is None:
            inertia = ET.SubElement(inertial, "inertia")
        i_sphere = repr(0.4 * payload_mass * PAYLOAD_RADIUS**2)
        for key in ("ixx", "iyy", "izz"):
            inertia.set(key, i_sphere)
        for key in ("ixy", "ixz", "iyz"):
            inertia.set(key, "0")
    return ET.tostring(root, encoding="unicode")


class ArmPlant:
    """The PyBullet body of one episode and its exact physics step (see the module doc).

    Args:
        client: PyBullet client id (owned by the environment).
        robot: the robot (URDF, joints, tool link, rotor inertia ``armature`` kg·m²).
        physics_dt: integration step, s.
        viscous: (n,) viscous friction, N·m per rad/s. coulomb: (n,) Coulomb friction, N·m.
        ee_force: (3,) world-frame force at the tool origin, N, from ``ee_force_time`` s on.
    """

    def __init__(self, client: int, robot: RobotSpec, physics_dt: float, viscous: np.ndarray,
                 coulomb: np.ndarray, ee_force: np.ndarray, ee_force_time: float) -> None:
        self.client = client
        self.robot = robot
        self.dt = float(physics_dt)
        n = robot.n_joints
        self.armature = np.asarray(robot.armature, dtype=float)
        self._viscous = np.asarray(viscous, dtype=float) if np.any(viscous) else None
        self._coulomb = np.asarray(coulomb, dtype=float)
        self._friction = bool(np.any(self._coulomb > 0.0))
        self._bound = self._coulomb * self.dt
        self._slides = self._coulomb > 0.0
        self._all_rub = bool(self._slides.all())
        self._lower = np.tril_indices(n, -1)
        self._ee_force = np.asarray(ee_force, dtype=float)
        self._ee_time = float(ee_force_time)
        self._has_ee = bool(np.any(self._ee_force != 0.0))
        self._rotor = bool(np.any(self.armature > 0.0))
        #: whether the step needs the true model (otherwise PyBullet's own step is exact)
        self.exact = self._rotor or self._friction or self._has_ee
        with open(robot.urdf_path, encoding="utf-8") as fh:
            self._urdf_text = fh.read()
        self.body = -1
        self.joint_ids: list[int] = []
        self._pb_args: tuple[int, list[int], int] = (-1, [], client)
        self.tool_id = -1
        self.model: pin.Model | None = None
        self._data: pin.Data | None = None
        self._tool_frame = -1
        self._f: np.ndarray | tuple[np.ndarray, np.ndarray] = np.zeros(n)
        self._pattern = "slide"
        self._patterns: dict[bytes, tuple] = {}
        self.q = np.zeros(n)
        self.dq = np.zeros(n)

    # ------------------------------------------------------------------ episode set-up
    def build(self, mass_scale: float, payload_mass: float) -> None:
        """Load the body (after ``resetSimulation``) with this episode's link-mass scaling and
        payload, and build the Pinocchio copy of the same true plant."""
        c, robot = self.client, self.robot
        self.tool_id = -1
        self.body = pb.loadURDF(robot.urdf_path, useFixedBase=True,
                                flags=pb.URDF_USE_INERTIA_FROM_FILE, physicsClientId=c)
        by_name = {}
        for j in range(pb.getNumJoints(self.body, physicsClientId=c)):
            info = pb.getJointInfo(self.body, j, physicsClientId=c)
            by_name[info[1].decode()] = j
            if info[12].decode() == robot.tool_link:
                self.tool_id = j
        self.joint_ids = [by_name[name] for name in robot.joint_names]
        self._pb_args = (self.body, self.joint_ids, c)  # body, joints, client of each step
        for link in range(-1, pb.getNumJoints(self.body, physicsClientId=c)):
            pb.changeDynamics(self.body, link, linearDamping=0.0, angularDamping=0.0,
                              jointDamping=0.0, physicsClientId=c)
        if mass_scale != 1.0:
            for link in self.joint_ids:
                mass, _, inertia = pb.getDynamicsInfo(self.body, link, physicsClientId=c)[:3]
                pb.changeDynamics(self.body, link, mass=mass * mass_scale,
                                  localInertiaDiagonal=[i * mass_scale for i in inertia],
                                  physicsClientId=c)
        if payload_mass > 0.0 and self.tool_id >= 0:
            i_sphere = 0.4 * payload_mass * PAYLOAD_RADIUS**2
            pb.changeDynamics(self.body, self.tool_id, mass=payload_mass,
                              localInertiaDiagonal=[i_sphere] * 3, physicsClientId=c)
        # PyBullet's default velocity motors off: friction is applied by this module.
        pb.setJointMotorControlArray(self.body, self.joint_ids, pb.VELOCITY_CONTROL,
                                     forces=[0.0] * robot.n_joints, physicsClientId=c)
        self.model = self._data = None
        if self.exact:
            xml = true_plant_urdf(self._urdf_text, robot.joint_names, robot.tool_link,
                                  mass_scale, payload_mass if self.tool_id >= 0 else 0.0)
            model = pin.buildModelFromXML(xml)
            model.gravity.linear = np.array([0.0, 0.0, -9.81])
            model.armature = self.armature.copy()
            self.model, self._data = model, model.createData()
            self._tool_frame = model.getFrameId(robot.tool_link)
        self._f = np.zeros(robot.n_joints)  # last friction torque (warm start), N·m
        self._pattern = "slide"  # last step's friction: all sliding, all stuck or mixed
        self._patterns: dict[bytes, tuple] = {}  # index arrays per stuck set (_pivot)

    def reset_state(self, q: np.ndarray, dq: np.ndarray) -> None:
        """Set the joint state (rad, rad/s)."""
        for jid, qi, vi in zip(self.joint_ids, q, dq, strict=True):
            pb.resetJointState(self.body, jid, float(qi), float(vi), physicsClientId=self.client)
        self.q = np.array(q, dtype=float)
        self.dq = np.array(dq, dtype=float)

    # ------------------------------------------------------------------ dynamics
    def joint_torque(self, tau: np.ndarray, t: float) -> np.ndarray:
        """``τ`` of the module doc: ``tau`` (command + disturbance, N·m) − viscous friction +
        the end-effector force as ``Jᵀ f`` (from ``ee_force_time`` on), at time ``t`` s."""
        if self._viscous is not None:
            tau = tau - self._viscous * self.dq
        if self._has_ee and t >= self._ee_time:
            jac = _frame_jacobian(self.model, self._data, self.q, self._tool_frame,
                                  _LOCAL_WORLD_ALIGNED)
            tau = tau + self._ee_force @ jac[:3]
        return tau

    def acceleration(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(q̈*, τ + f_c)`` of the true plant under the joint torque ``tau`` (N·m): rad/s², and
        the torque with the Coulomb friction ``f_c`` added, N·m (``friction`` holds ``f_c``)."""
        model, data, q, v = self.model, self._data, self.q, self.dq
        if not self._friction:
            return _aba(model, data, q, v, tau), tau
        # Try last step's stick/slip pattern first (one Pinocchio call in the two common
        # cases), then pivot from it, then solve the general problem.
        if self._pattern == "slide":
            # Every rubbing joint keeps sliding the way it moves? One ABA checks it: that
            # sliding solution is the minimizer iff no rubbing joint stops or reverses.
            total = tau - np.copysign(self._coulomb, v)
            acc = _aba(model, data, q, v, total)
            keep = v * (v + self.dt * acc)
            if min((keep if self._all_rub else keep[self._slides]).tolist()) > 0.0:
                self._f = (total, tau)  # f_c = total − tau, formed only if needed
                return acc, total
        elif self._pattern == "stuck":
            # Every joint stays at rest? The friction torque that stops them all is the inverse
            # dynamics of q̈ = −q̇/Δt minus the applied torque: valid iff inside every bound.
            acc = v * (-1.0 / self.dt)
            total = pin.rnea(model, data, q, v, acc)
            f = total - tau
            if max((np.abs(f) - self._coulomb).tolist()) < 0.0:
                self._f = f
                return acc, total
        found = self._pivot(tau)
        if found is not None:
            return found
        acc_free = pin.aba(model, data, q, v, tau)
        w = pin.computeMinverse(model, data, q).copy()
        w[self._lower] = w.T[self._lower]  # Pinocchio fills the upper triangle
        p = coulomb_impulse(w, v + self.dt * acc_free, self._bound, self.friction * self.dt)
        self._f = p / self.dt
        stuck = np.abs(p) < self._bound
        self._pattern = ("stuck" if stuck[self._slides].all() and self._all_rub
                         else "mixed" if stuck.any() else "slide")
        return acc_free + (w @ p) / self.dt, tau + self._f

    @property
    def friction(self) -> np.ndarray:
        """The Coulomb friction torque of the last physics step, N·m."""
        if isinstance(self._f, tuple):
            total, tau = self._f
            self._f = total - tau
        return self._f

    def _pivot(self, tau: np.ndarray, max_iter: int = 4) -> tuple[np.ndarray, np.ndarray] | None:
        """``acceleration``'s result by pivoting from last step's stick/slip pattern, or
        ``None`` (then the active-set solver decides). For a pattern (stuck joints ``S`` at
        ``q̇⁺ = 0``, sliding ones ``L`` with ``|p_L| = Δt F_L``), with ``A = M + J_a`` and
        ``r = A q̇ + Δt (τ − h)``: ``q̇⁺_L = A_LL⁻¹ (r_L + p_L)``, ``p_S = A_SL q̇⁺_L − r_S``.
        It is the solution iff ``|p_S| < Δt F_S`` and no sliding joint moves with its friction
        (the KKT conditions of :func:`coulomb_impulse`); otherwise the stuck joints beyond
        their bound break away and the sliding ones that reversed stick, and it tries again."""
        model, data, q, v, dt, bound = self.model, self._data, self.q, self.dq, self.dt, self._bound
        a = pin.crba(model, data, q).copy()
        a[self._lower] = a.T[self._lower]  # Pinocchio fills the upper triangle
        r = a @ v + dt * (tau - pin.nonLinearEffects(model, data, q, v))
        p = self.friction * dt
        stuck = np.abs(p) < bound
        for _ in range(max_iter):
            key = stuck.tobytes()
            cached = self._patterns.get(key)
            if cached is None:
                s_idx, l_idx = np.flatnonzero(stuck), np.flatnonzero(~stuck)
                cached = (s_idx, l_idx, np.ix_(l_idx, l_idx), np.ix_(s_idx, l_idx))
                self._patterns[key] = cached
            s_idx, l_idx, ll, sl = cached
            v_new = np.zeros_like(v)
            if l_idx.size:
                v_l = _solve(a[ll], r[l_idx] + p[l_idx])
                v_new[l_idx] = v_l
                p_s = a[sl] @ v_l - r[s_idx]
            else:
                p_s = -r
            p[s_idx] = p_s
            breaks = s_idx[np.abs(p_s) >= bound[s_idx]]
            sticks = l_idx[(v_new * p)[l_idx] > 0.0]  # moving with its friction: reversed
            if not (breaks.size or sticks.size):
                self._f = p / dt
                self._pattern = ("slide" if not s_idx.size else
                                 "stuck" if self._all_rub and not l_idx.size else "mixed")
                return (v_new - v) / dt, tau + self._f
            p[breaks] = np.copysign(bound[breaks], p[breaks])
            stuck[breaks] = False
            stuck[sticks] = True
        return None

    def step(self, tau: np.ndarray, t: float) -> None:
        """One physics step from time ``t`` (s) with ``tau`` = command + disturbance (N·m)."""
        if self.exact:
            tau = self.joint_torque(tau, t)
            if self._friction:
                acc, tau = self.acceleration(tau)
                if self._rotor:
                    tau = tau - self.armature * acc
            elif self._rotor:  # acceleration() without friction: one ABA
                tau = tau - self.armature * _aba(self.model, self._data, self.q, self.dq, tau)
        elif self._viscous is not None:
            tau = tau - self._viscous * self.dq
        body, ids, c = self._pb_args
        _set_motors(body, ids, _TORQUE, forces=tau.tolist(), physicsClientId=c)
        _step_simulation(physicsClientId=c)
        q, dq, _, _ = zip(*_joint_states(body, ids, physicsClientId=c), strict=True)
        self.q = np.array(q)
        self.dq = np.array(dq)
