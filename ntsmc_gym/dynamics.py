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

_ndarray, _float64 = np.ndarray, np.dtype(np.float64)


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
        if (q.__class__ is _ndarray and dq.__class__ is _ndarray and ddq.__class__ is _ndarray
                and q.ndim == 2 and q.shape == dq.shape == ddq.shape and q.shape[1] == self.n
                and q.dtype == dq.dtype == ddq.dtype == _float64):
            # a (B, n) float batch (the controllers' call, B = 1): nothing to convert or check
            # (the same numbers as the general path)
            if q.shape[0] == 1:
                return pin.rnea(self.model, self.data, q[0], dq[0], ddq[0])[None]
            single, qb, dqb, ab = False, q, dq, ddq
        else:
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

    def batch_stepper(self, batch: int, dt: float) -> BatchStepper:
        """A :meth:`step` of ``batch`` states over ``dt`` s, validated once (see
        :class:`BatchStepper`): the same arithmetic, none of the per-call checks."""
        return BatchStepper(self, batch, dt)


class BatchStepper:
    """:meth:`NominalModel.step` of a fixed batch of ``B`` states over a fixed ``dt`` (s),
    with the arguments checked here, once, instead of at every call (the sigma-point
    propagation of the observers: one call per control step, ``B = 2L + 1``).

    Call it with ``q``, ``dq`` and ``tau`` of shape ``(B, n)``, float64, each row's ``n``
    entries contiguous (C-order arrays or column slices of one, e.g. ``X[:, :n]`` of a
    C-order ``X``); ``out_q``, ``out_dq`` (same shape and layout) receive ``q_next``,
    ``dq_next``. Nothing is checked. The result equals ``model.step(q, dq, tau, dt)`` bit for
    bit (the same semi-implicit Euler substeps and the same batched ABA). ``out_*`` may not
    overlap the inputs; ``q``, ``dq``, ``tau`` are only read.

    Raises (at construction):
        ValueError: ``batch`` not a positive integer, ``dt`` not a positive finite number.
    """

    def __init__(self, model: NominalModel, batch: int, dt: float) -> None:
        if isinstance(batch, bool) or int(batch) != batch or batch < 1:
            raise ValueError(f"batch must be a positive integer, got {batch!r}")
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be positive, got {dt!r}")
        self.batch, self.n, self.dt = int(batch), model.n, float(dt)
        self.substeps = max(1, int(np.ceil(self.dt / model.integration_dt - 1e-9)))
        self._h = self.dt / self.substeps
        self._pool = model._pool if self.batch > 1 else None
        self._model, self._data = model.model, model.data
        acc = np.empty((self.n, self.batch), order="F")  # ABA's (n, B) column-major result
        self._acc, self._acc_rows = acc, acc.T  # (B, n) view of it
        self._tmp = np.empty((self.batch, self.n))

    def __call__(self, q: np.ndarray, dq: np.ndarray, tau: np.ndarray,
                 out_q: np.ndarray, out_dq: np.ndarray) -> None:
        h, acc, rows, tmp, pool = self._h, self._acc, self._acc_rows, self._tmp, self._pool
        tau_t = tau.T
        for _ in range(self.substeps):
            if pool is None:  # one state: Pinocchio's serial ABA, as step() calls it
                rows[0] = pin.aba(self._model, self._data, q[0], dq[0], tau[0])
            else:
                pin.abaInParallel(1, pool, q.T, dq.T, tau_t, acc)
            np.multiply(h, rows, out=tmp)  # dq + h q̈, then q + h dq (as in step)
            np.add(dq, tmp, out=out_dq)
            np.multiply(h, out_dq, out=tmp)
            np.add(q, tmp, out=out_q)
            q, dq = out_q, out_dq


__all__ = ["BatchStepper", "NominalModel"]
