"""The physics step of B plants at once: :meth:`ArmPlant.step <ntsmc_gym.envs.plant.ArmPlant.step>`
of every row of the vector env, with the same arithmetic (so the same states bit for bit).

The torque correction (viscous friction, the tool force as ``Jᵀ f``, the rotor term
``J_a q̈*`` and the all-sliding Coulomb pattern) is batched where it is elementwise; Pinocchio
and PyBullet are called per row. :class:`PlantBatch` holds what all rows share (one config);
each row's own state (its Pinocchio data, its stick/slip pattern) stays in its plant.
"""

from __future__ import annotations

import numpy as np

from ntsmc_gym.envs.plant import (  # the calls of every physics step, looked up once
    _LOCAL_WORLD_ALIGNED,
    _TORQUE,
    ArmPlant,
    _aba,
    _frame_jacobian,
    _joint_states,
    _set_motors,
    _step_simulation,
)

__all__ = ["PlantBatch"]


class PlantBatch:
    """The shared constants of B plants built from one config (``plant``: any of them)."""

    def __init__(self, plant: ArmPlant) -> None:
        self.n_joints = plant.robot.n_joints
        self._dt = plant.dt
        self._exact = plant.exact
        self._rotor = plant._rotor
        self._friction = plant._friction
        self._has_ee = plant._has_ee
        self._ee_time = plant._ee_time
        self._ee_force = plant._ee_force
        self._viscous = plant._viscous
        self._coulomb = plant._coulomb
        self._slides = plant._slides
        self._all_rub = plant._all_rub
        self._armature = plant.armature

    def step(self, plants: list, tau: np.ndarray, t: np.ndarray, q: np.ndarray,
             dq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`ArmPlant.step <ntsmc_gym.envs.plant.ArmPlant.step>` of every row: the
        torque correction batched where it is elementwise, Pinocchio and PyBullet per row."""
        if self._exact:
            if self._viscous is not None:
                tau = tau - self._viscous * dq
            if self._has_ee:
                on = np.flatnonzero(t >= self._ee_time)
                if on.size:
                    jac = np.empty((on.size, 3, self.n_joints))
                    for k, r in enumerate(on):
                        p = plants[r]
                        jac[k] = _frame_jacobian(p.model, p._data, q[r], p._tool_frame,
                                                 _LOCAL_WORLD_ALIGNED)[:3]
                    tau = tau.copy()
                    tau[on] = tau[on] + np.matmul(self._ee_force, jac)
            if self._friction:
                tau = self._friction_torque(plants, tau, q, dq)
            elif self._rotor:
                acc = np.empty_like(tau)
                for k, p in enumerate(plants):
                    acc[k] = _aba(p.model, p._data, q[k], dq[k], tau[k])
                tau = tau - self._armature * acc
        elif self._viscous is not None:
            tau = tau - self._viscous * dq
        states = []
        for k, p in enumerate(plants):
            body, ids, c = p._pb_args
            _set_motors(body, ids, _TORQUE, forces=tau[k].tolist(), physicsClientId=c)
            _step_simulation(physicsClientId=c)
            states.append([x[:2] for x in _joint_states(body, ids, physicsClientId=c)])
        qdq = np.array(states)  # (k, n, 2)
        # the plants' own q/dq are set only where a plant method reads them (the slow
        # friction path); the batch holds the state
        return qdq[:, :, 0].copy(), qdq[:, :, 1].copy()

    def _friction_torque(self, plants: list, tau: np.ndarray, q: np.ndarray,
                         dq: np.ndarray) -> np.ndarray:
        """The torque handed to PyBullet under Coulomb friction (and rotor inertia): rows
        whose last pattern was "all sliding" try that pattern batched (one ABA per row, the
        check elementwise); the others, and those whose check fails, take
        :meth:`ArmPlant.acceleration` (the single env's decisions, in its order)."""
        total = tau - np.copysign(self._coulomb, dq)
        slide = [p._pattern == "slide" for p in plants]
        if all(slide):  # the common case: one ABA per row, nothing else per row
            acc = np.array([_aba(p.model, p._data, qk, vk, tk)
                            for p, qk, vk, tk in zip(plants, q, dq, total, strict=True)])
        else:
            acc = np.zeros_like(tau)
            for k in np.flatnonzero(slide):
                p = plants[k]
                acc[k] = _aba(p.model, p._data, q[k], dq[k], total[k])
        slide = np.array(slide)
        keep = dq * (dq + self._dt * acc)
        if not self._all_rub:
            keep = np.where(self._slides, keep, np.inf)
        ok = slide & (keep.min(axis=1) > 0.0)
        for p, t_k, tau_k, ok_k in zip(plants, total, tau, ok.tolist(), strict=True):
            if ok_k:  # as acceleration() leaves it (the warm start of its own solver)
                p._f = (t_k, tau_k)
        if not ok.all():
            total = total.copy()
            for k in np.flatnonzero(~ok):
                p = plants[k]
                p.q, p.dq = q[k], dq[k]
                acc[k], total[k] = p.acceleration(tau[k])
        if self._rotor:
            return total - self._armature * acc
        return total
