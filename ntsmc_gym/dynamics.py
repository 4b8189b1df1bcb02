"""The designer's rigid-body model of the arm (Pinocchio), batched along a leading axis.

This is what a control engineer has: the URDF's nominal kinematics and inertias and the
motors' reflected rotor inertia (``armature``, the robot's ``J_a``), no payload, no friction,
no disturbance. Controllers and observers get it from
``task_spec(env).nominal_model()``; they never see the plant's true parameters.

Every method accepts one vector of shape (n,) or a batch of shape (B, n) and returns arrays
of matching leading shape. Units: rad, rad/s, rad/s², N·m.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin


class NominalModel:
    """Rigid-body dynamics ``(M(q) + diag(J_a)) q̈ + C(q, q̇) q̇ + G(q) = τ`` of a fixed-base arm
    (``J_a`` the rotor inertia, ``armature``; ``mass_matrix`` returns ``M + diag(J_a)``).

    Args:
        urdf_path: URDF file (the same the plant loads, before scenario changes).
        integration_dt: the largest internal step of :meth:`step`, s. The environment passes
            the plant's physics period so that one nominal step reproduces one plant step.
        gravity: (3,) world gravity, m/s² (PyBullet's frame: z up).
        armature: (n,) reflected rotor inertia per joint, kg·m² (``model.armature``: a
            diagonal term added to the mass matrix), or ``None`` for none.
    """

    def __init__(
        self,
        urdf_path: str,
        integration_dt: float = 1e-3,
        gravity: tuple[float, float, float] = (0.0, 0.0, -9.81),
        armature: tuple[float, ...] | np.ndarray | None = None,
    ) -> None:
        if integration_dt <= 0 or not np.isfinite(integration_dt):
            raise ValueError(f"integration_dt must be positive, got {integration_dt!r}")
        self.urdf_path = str(urdf_path)
        self.model = pin.buildModelFromUrdf(self.urdf_path)
        self.model.gravity.linear = np.asarray(gravity, dtype=float)
        self.data = self.model.createData()
        self.n = int(self.model.nv)
        if self.model.nq != self.model.nv:
            raise ValueError(
                f"{self.urdf_path!r}: continuous joints (nq={self.model.nq} != nv={self.model.nv})"
                " are not supported by the nominal model"
            )
        self.integration_dt = float(integration_dt)
        if armature is not None:
            arm = np.asarray(armature, dtype=float)
            if arm.shape != (self.n,) or not np.all(np.isfinite(arm)) or np.any(arm < 0):
                raise ValueError(f"armature must be {self.n} finite values >= 0, got {armature!r}")
            self.model.armature = arm
            self.data = self.model.createData()
        self._zeros = np.zeros(self.n)
        # Batched forward dynamics: Pinocchio's C++ loop over configurations (column-major).
        self._pool = pin.ModelPool(self.model, 1)

    # ------------------------------------------------------------------ helpers
    def _as_batch(self, *arrays: np.ndarray) -> tuple[bool, list[np.ndarray]]:
        out = []
        single = None
        for a in arrays:
            a = np.asarray(a, dtype=float)
            if a.ndim not in (1, 2) or a.shape[-1] != self.n:
                raise ValueError(f"expected shape ({self.n},) or (B, {self.n}), got {a.shape}")
            is_single = a.ndim == 1
            if single is None:
                single = is_single
            elif single != is_single:
                raise ValueError("mixing single vectors and batches is not supported")
            out.append(np.atleast_2d(a))
        batch = out[0].shape[0]
        if any(a.shape[0] != batch for a in out):
            raise ValueError(f"batch sizes differ: {[a.shape[0] for a in out]}")
        return bool(single), out

    # ------------------------------------------------------------------ dynamics terms
    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """Joint-space inertia ``M(q)``: (n,) -> (n, n), (B, n) -> (B, n, n). kg·m²."""
        single, (qb,) = self._as_batch(q)
        out = np.empty((qb.shape[0], self.n, self.n))
        for k, qk in enumerate(qb):
            m = pin.crba(self.model, self.data, qk)
            out[k] = np.triu(m) + np.triu(m, 1).T
        return out[0] if single else out

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """Gravity torques ``G(q)``, N·m."""
        single, (qb,) = self._as_batch(q)
        out = np.array([pin.computeGeneralizedGravity(self.model, self.data, qk) for qk in qb])
        return out[0] if single else out

    def bias(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """Bias forces ``C(q, q̇) q̇ + G(q)``, N·m."""
        single, (qb, dqb) = self._as_batch(q, dq)
        m, d = self.model, self.data
        out = np.array([pin.nonLinearEffects(m, d, qk, vk) for qk, vk in zip(qb, dqb, strict=True)])
        return out[0] if single else out

    def inverse_dynamics(self, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> np.ndarray:
        """``τ = M q̈ + C q̇ + G`` (recursive Newton-Euler), N·m."""
        single, (qb, dqb, ab) = self._as_batch(q, dq, ddq)
        m, d = self.model, self.data
        out = np.array(
            [pin.rnea(m, d, qk, vk, ak) for qk, vk, ak in zip(qb, dqb, ab, strict=True)]
        )
        return out[0] if single else out

    def forward_dynamics(self, q: np.ndarray, dq: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Joint accelerations ``q̈ = M⁻¹(τ − C q̇ − G)`` (articulated-body algorithm), rad/s²."""
        single, (qb, dqb, tb) = self._as_batch(q, dq, tau)
        ddq = self._aba_batch(qb, dqb, tb)
        return ddq[0] if single else ddq

    def _aba_batch(self, qb: np.ndarray, dqb: np.ndarray, tb: np.ndarray) -> np.ndarray:
        if qb.shape[0] == 1:
            return pin.aba(self.model, self.data, qb[0], dqb[0], tb[0])[None, :].copy()
        res = np.empty((self.n, qb.shape[0]), order="F")
        pin.abaInParallel(
            1,
            self._pool,
            np.asfortranarray(qb.T),
            np.asfortranarray(dqb.T),
            np.asfortranarray(tb.T),
            res,
        )
        return res.T

    def step(
        self, q: np.ndarray, dq: np.ndarray, tau: np.ndarray, dt: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """Integrate over ``dt`` seconds with constant ``tau``: semi-implicit Euler in
        ``ceil(dt / integration_dt)`` equal substeps (PyBullet's integrator, so a nominal step
        equals a plant step when nothing is perturbed). Returns ``(q_next, dq_next)``."""
        if not dt > 0:
            raise ValueError(f"dt must be positive, got {dt!r}")
        single, (qb, dqb, tb) = self._as_batch(q, dq, tau)
        substeps = max(1, int(np.ceil(dt / self.integration_dt - 1e-9)))
        h = dt / substeps
        qb = qb.copy()
        dqb = dqb.copy()
        for _ in range(substeps):
            dqb = dqb + h * self._aba_batch(qb, dqb, tb)
            qb = qb + h * dqb
        if single:
            return qb[0], dqb[0]
        return qb, dqb


__all__ = ["NominalModel"]
