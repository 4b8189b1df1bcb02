"""The batched UKF observer cores: fixed / adaptive / tuned-file, oracle, disturbance-augmented.

Each runs a :class:`~ntsmc_gym.filters.UKFBank` of ``B`` filters (one per row) over the state
``x = [q, dq]`` (``[q, dq, d]`` for the augmented core), measurement ``z = x[:m]`` (``q``, or
``[q, dq]`` with measured velocities), process model the nominal model's ``step`` over one
control period applied to all ``B (2L+1)`` sigma points in one batched call (one
:class:`~ntsmc_gym.dynamics.BatchStepper`), each row's points under its own applied torque.
The covariance defaults, the adaptive noise estimate and the recovery rules are documented
in :mod:`ntsmc_gym.wrappers.ukf_observation` and :mod:`ntsmc_gym.wrappers.augmented`.

Recovery, per row: a row whose filter step fails numerically (the bank reports it) is
re-initialized from its current measurement, velocity (and disturbance) from its last finite
estimate; ``record()["reinitialized"]`` flags it and :attr:`UKFCore.n_reinit` counts it.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from ntsmc_gym.filters import DivergenceGuard, SageHusaBank, SageHusaQRBank, UKFBank
from ntsmc_gym.spec import ArmTaskSpec

from .cores import ObserverCore
from .covariances import _as_matrix, _positive, arm_covariances, chi2_quantile
from .filter_view import FilterRowView
from .tuned import load_tuned_covariances

__all__ = ["AugmentedUKFCore", "OracleUKFCore", "UKFCore"]


class UKFCore(ObserverCore):
    """UKF on ``[q, dq]`` per row; the arguments of
    :class:`~ntsmc_gym.wrappers.UKFObservation` after ``spec`` and ``batch``.

    ``noise_estimator`` (a single-filter :class:`~ntsmc_gym.filters.NoiseEstimator`, adaptive
    mode) needs ``batch == 1``: it is handed :attr:`view`, the filter seen as one
    :class:`~ntsmc_gym.filters.UnscentedKalmanFilter` (the single-env wrapper's path).

    Adaptive mode: ``adapt="R"`` (default) estimates ``R`` (:class:`~ntsmc_gym.filters.
    SageHusaBank`), ``adapt="QR"`` ``Q`` and ``R`` with the noise means ``noise_means``
    (default ``"q"``) and the ``Q`` form ``q_form`` (default ``"scaled"``)
    (:class:`~ntsmc_gym.filters.SageHusaQRBank`); ``guard`` is the divergence guard of
    either (:class:`~ntsmc_gym.filters.DivergenceGuard`; ``True``: its defaults; off by
    default for ``adaptive`` and ``augmented``, on for ``adaptive-qr``),
    its ``Q`` inflation acting per joint (all states of joint ``j``).
    """

    def __init__(
        self,
        spec: ArmTaskSpec,
        batch: int,
        covariances: str | os.PathLike = "adaptive",
        Q: Any = None,
        R: Any = None,
        *,
        P0_velocity_std: float = 1.0,
        alpha: float = 0.6,
        beta: float = 2.0,
        kappa: float = 0.0,
        b: float = 0.99,
        noise_estimator: Any = None,
        torque_noise_fraction: float = 0.1,
        position_std: float = 1e-3,
        velocity_std: float = 0.03,
        adapt: str = "R",
        noise_means: str | None = None,
        q_form: str | None = None,
        guard: DivergenceGuard | bool = False,
    ) -> None:
        super().__init__(spec, batch)
        if adapt not in ("R", "QR"):
            raise ValueError(f"adapt must be 'R' or 'QR', got {adapt!r}")
        for name, value in (("noise_means", noise_means), ("q_form", q_form)):
            if value is not None and adapt != "QR":
                raise ValueError(f"{name}={value!r} needs adapt='QR'")
        n = self.n
        self.dim_x = 2 * n + self._extra_dim()
        self.model = spec.nominal_model()
        Qx, R0 = arm_covariances(self.model, spec.torque_limits, spec.home, spec.control_dt,
                                 measure_velocity=self.measures_velocity,
                                 torque_noise_fraction=torque_noise_fraction,
                                 position_std=position_std, velocity_std=velocity_std)
        self.tuned = None
        if isinstance(covariances, str) and covariances in ("adaptive", "fixed"):
            self.mode = covariances
        elif isinstance(covariances, str | os.PathLike) and (
            str(covariances).endswith(".json") or os.path.isfile(covariances)
        ):
            self.mode = "tuned"
            self.tuned = load_tuned_covariances(covariances)
            if self.tuned.Q_diag.size != 2 * n:
                raise ValueError(f"{covariances}: Q_diag has {self.tuned.Q_diag.size} entries, "
                                 f"this env needs {2 * n}")
            if self.tuned.R_diag.size != self.dim_z:
                raise ValueError(f"{covariances}: R_diag has {self.tuned.R_diag.size} entries, "
                                 f"this env measures {self.dim_z} channels")
            if Path(str(self.tuned.robot)).stem != spec.robot:
                gym.logger.warn(f"covariances in {covariances} were tuned on robot "
                                f"{self.tuned.robot!r}, this env uses {spec.robot!r}")
            Qx, R0 = np.diag(self.tuned.Q_diag), np.diag(self.tuned.R_diag)
        else:
            raise ValueError(f"covariances must be 'adaptive', 'fixed' or a JSON path, "
                             f"got {covariances!r}")
        #: initial process and measurement noise, (L, L) and (m, m)
        self.Q0 = _as_matrix("Q", Q, self.dim_x) if Q is not None else self._default_Q(Qx)
        self.R0 = _as_matrix("R", R, self.dim_z) if R is not None else R0
        self.p0_vel = _positive("P0_velocity_std", P0_velocity_std)
        estimator = None
        self.custom_estimator = None
        if self.mode == "adaptive" and noise_estimator is not None:
            if self.batch != 1:
                raise ValueError(f"noise_estimator={noise_estimator!r} adapts one filter: it "
                                 f"needs batch 1, got {self.batch} (the batched observers "
                                 "estimate R with the built-in Sage-Husa, option b)")
            self.custom_estimator = noise_estimator
        elif self.mode == "adaptive":
            kw = {"nis_clip": chi2_quantile(self.dim_z), "prior_count": 20, "guard": guard,
                  "groups": n}
            estimator = (SageHusaBank(b, **kw) if adapt == "R" else
                         SageHusaQRBank(b, means=noise_means or "q", q_form=q_form or "scaled",
                                        **kw))
        elif noise_estimator is not None:
            raise ValueError("noise_estimator is only used with covariances='adaptive'")
        if adapt != "R" and estimator is None:
            raise ValueError(f"adapt={adapt!r} needs covariances='adaptive' (and no custom "
                             "noise_estimator)")
        self.adapt = adapt
        #: the divergence guard's per-row state (``None``: no guard, or not adaptive)
        self.guard = getattr(estimator, "guard", None)
        self._N = 2 * self.dim_x + 1  # sigma points per row
        self.fx = self._process_model()
        # validates Q/R (ValueError naming them) once, at construction
        self.bank = UKFBank(self.fx, self.batch, self.Q0, self.R0, np.zeros(self.dim_x),
                            self.P0(), alpha=alpha, beta=beta, kappa=kappa,
                            noise_estimator=estimator)
        self.points = self.bank.points
        #: row 0 of the bank as one filter (the single-env wrapper's ``ukf``)
        self.view = FilterRowView(self.bank, 0, self.custom_estimator)
        #: re-initializations after a numerical failure, per row (never reset)
        self.n_reinit = np.zeros(self.batch, dtype=np.int64)
        self.reinitialized = np.zeros(self.batch, dtype=bool)
        self._last_tail = np.zeros((self.batch, self.dim_x - n))  # last finite [dq, d]

    # ------------------------------------------------------------ subclass hooks
    def _extra_dim(self) -> int:
        """State entries after ``[q, dq]`` (0 here)."""
        return 0

    def _default_Q(self, Qx: np.ndarray) -> np.ndarray:
        """The process noise ``(L, L)`` from the ``[q, dq]`` block (default or tuned)."""
        return Qx

    def P0(self) -> np.ndarray:
        """Initial covariance ``(L, L)``: position variances ``R_q``, velocity variances
        ``R_dq`` (measured) or ``P0_velocity_std**2``."""
        n = self.n
        rq = np.diag(self.R0)[:n]
        rv = np.diag(self.R0)[n:] if self.measures_velocity else np.full(n, self.p0_vel**2)
        return np.diag(np.concatenate([rq, rv]))

    def _torques(self, X: np.ndarray, tau: np.ndarray, out: np.ndarray) -> None:
        """Per-point torques (B N, n) into ``out``: each row's ``tau`` on all its points."""
        out.reshape(-1, self._N, self.n)[:] = tau[:, None, :]

    def _process_model(self) -> Any:
        """``fx(X (B N, L), tau (B, n))``: the nominal model over one control period on all
        points of all rows (one batched call), a new array per call."""
        n, L, rows = self.n, self.dim_x, self.batch * self._N
        step = self.model.batch_stepper(rows, self.control_dt)  # model.step, checked once
        tb = np.empty((rows, n))  # per-point torques (reused buffer)

        def fx(X: np.ndarray, tau: np.ndarray) -> np.ndarray:
            if not X.flags.c_contiguous:  # the stepper reads rows of n contiguous entries
                X = np.ascontiguousarray(X, dtype=float)
            self._torques(X, tau, tb)
            out = np.empty((rows, L))
            step(X[:, :n], X[:, n : 2 * n], tb, out[:, :n], out[:, n : 2 * n])
            if L > 2 * n:  # extra states: a random walk, the mean is kept
                out[:, 2 * n :] = X[:, 2 * n :]
            return out

        return fx

    def _x0(self, z: np.ndarray, tail: np.ndarray) -> np.ndarray:
        """Initial means (B, L) from measurements and ``tail`` (``[dq, extra state]``)."""
        n = self.n
        if self.measures_velocity:
            return np.concatenate([z, tail[:, n:]], axis=1)
        return np.concatenate([z[:, :n], tail], axis=1)

    def _before_update(self, rows: np.ndarray, info: Mapping[str, Any]) -> None:
        """Hook for subclasses (the oracle sets R here)."""

    # ------------------------------------------------------------------- rows
    def _reinit(self, rows: np.ndarray, z: np.ndarray, tail: np.ndarray) -> None:
        bank = self.bank
        bank.set_noise("Q", self.Q0, rows, validate=False)  # validated at construction
        bank.set_noise("R", self.R0, rows, validate=False)
        bank.reset(rows, self._x0(z, tail), self.P0(), validate=False)
        if self.custom_estimator is not None and rows[0]:
            self.custom_estimator.reset(self.view)

    def start(self, rows: np.ndarray, z: np.ndarray, info: Mapping[str, Any]) -> None:
        if not np.count_nonzero(rows):
            return
        self._reinit(rows, np.nan_to_num(z), np.zeros((self.batch, self.dim_x - self.n)))
        self._before_update(rows, info)
        self.reinitialized = np.where(rows, False, self.reinitialized)
        self._last_tail = np.where(rows[:, None], self.bank.x[:, self.n:], self._last_tail)

    def advance(self, rows: np.ndarray, z: np.ndarray, tau: np.ndarray,
                info: Mapping[str, Any]) -> None:
        count = np.count_nonzero(rows)  # (cheaper than any / all on a few rows)
        if not count:
            return
        full = count == self.batch
        tau = self._check_torque(tau)
        bank = self.bank
        zf, tf = z.reshape(-1), tau.reshape(-1)
        if math.isfinite(np.dot(zf, zf) + np.dot(tf, tf)):
            go, u = rows, tau
        else:  # a row with a non-finite measurement or torque: zero torque, no update
            go = rows & np.isfinite(np.add.reduce(z, axis=1) + np.add.reduce(tau, axis=1))
            u = np.where(go[:, None], tau, 0.0)
        failed = bank.predict(u, None if full else rows)
        if np.count_nonzero(failed):
            ok, go = rows & ~failed, go & ~failed
        else:
            ok = rows
        self._before_update(ok, info)
        failed = failed | bank.update(z, None if go is rows and full else go, check=False)
        if self.custom_estimator is not None and go[0] and not failed[0]:
            self.custom_estimator.update(self.view)
        if np.count_nonzero(failed):
            self.n_reinit = self.n_reinit + failed
            self._reinit(failed, np.nan_to_num(z), self._last_tail)
            self._before_update(failed, info)
        # the filters' states are finite here (failed steps are not applied)
        tail = bank.x[:, self.n:]
        if full:
            self.reinitialized, self._last_tail = failed, tail
        else:
            self.reinitialized = np.where(rows, failed, self.reinitialized)
            self._last_tail = np.where(rows[:, None], tail, self._last_tail)

    def estimate(self) -> tuple[np.ndarray, ...]:
        x, n = self.bank.x, self.n
        return x[:, :n], x[:, n : 2 * n]

    def record(self) -> dict[str, np.ndarray]:
        """``P_diag`` (B, L), ``R`` (B, m, m), ``Q`` (B, L, L), ``nis`` (B,; NaN before the
        first update), ``reinitialized`` (B,) bool: new arrays. With the divergence guard
        also ``guard_tripped`` (B,) bool (it recovered the row in this step),
        ``guard_trips`` (B,) int (trips since the filter's reset) and ``guard_q_scale``
        (B, n) (the cumulative factor on each joint's process noise)."""
        bank = self.bank
        rec = {"P_diag": bank.P.diagonal(0, 1, 2).copy(), "R": bank.R.copy(),
               "Q": bank.Q.copy(), "nis": bank.nis.copy(),
               "reinitialized": self.reinitialized.copy()}
        guard = self.guard
        if guard is not None:
            rec["guard_tripped"] = np.array(guard.tripped, dtype=bool)
            rec["guard_trips"] = guard.n_trips.copy()
            rec["guard_q_scale"] = guard.q_scale.copy()
        return rec


class OracleUKFCore(UKFCore):
    """**Analysis only.** The fixed-Q UKF told each row's true noise level: before every
    update ``R = diag(info["noise_std"]**2)`` (and ``info["velocity_noise_std"]**2`` with
    measured velocities), variances floored at ``1e-12``. Options as :class:`UKFCore`
    (``covariances`` must be ``"fixed"``)."""

    def __init__(self, spec: ArmTaskSpec, batch: int, **kwargs: Any) -> None:
        kwargs.setdefault("covariances", "fixed")
        if kwargs["covariances"] != "fixed":
            raise ValueError("OracleUKFObservation uses covariances='fixed' (R comes from info)")
        super().__init__(spec, batch, **kwargs)
        self.info_keys = ("noise_std", "velocity_noise_std") if self.measures_velocity else (
            "noise_std",)
        self._R_zero = np.zeros((self.batch, self.dim_z, self.dim_z))

    def _before_update(self, rows: np.ndarray, info: Mapping[str, Any]) -> None:
        if not np.count_nonzero(rows):
            return
        for key in self.info_keys:
            if key not in info:
                raise ValueError(f"OracleUKFObservation needs info[{key!r}] from the env")
        var = [np.asarray(info[k], dtype=float) ** 2 for k in self.info_keys]
        r = np.maximum(np.concatenate(var, axis=-1), 1e-12)
        if r.shape != (self.batch, self.dim_z) or not np.all(np.isfinite(r[rows])):
            raise ValueError(f"info{list(self.info_keys)} must give {self.dim_z} finite noise "
                             f"stds per row ({self.batch} rows), got shape {r.shape}: {r}")
        m = self.dim_z
        R = self._R_zero.copy()  # zeros: finite variances >= 1e-12 on a diagonal are PD
        R.reshape(self.batch, -1)[:, :: m + 1] = r
        self.bank.set_noise("R", R, rows, validate=False)


class AugmentedUKFCore(UKFCore):
    """UKF on ``[q, dq, d]`` per row, ``d`` the joint-torque disturbance (a random walk;
    per-point torques ``tau + d_i``); see :class:`~ntsmc_gym.wrappers.AugmentedUKFObservation`
    for the arguments after ``spec`` and ``batch``."""

    extra_keys = ("tau_dist_hat",)

    def __init__(self, spec: ArmTaskSpec, batch: int, covariances: str = "adaptive",
                 Q: Any = None, R: Any = None, *, disturbance_std: float = 1e-3,
                 state_noise_scale: float = 0.1, initial_disturbance_std: float = 0.05,
                 **kwargs: Any) -> None:
        if not (isinstance(covariances, str) and covariances in ("adaptive", "fixed")):
            raise ValueError(f"covariances must be 'adaptive' or 'fixed' for the augmented "
                             f"filter (pass Q for a tuned (3n, 3n) process noise), got "
                             f"{covariances!r}")
        self.disturbance_std = _positive("disturbance_std", disturbance_std)
        self.state_noise_scale = _positive("state_noise_scale", state_noise_scale)
        self.initial_disturbance_std = _positive("initial_disturbance_std",
                                                 initial_disturbance_std)
        tau_max = np.asarray(spec.torque_limits, dtype=float)
        #: random-walk std of d per control step (N·m), (n,)
        self.sigma_d = self.disturbance_std * tau_max
        self._sigma_d0 = self.initial_disturbance_std * tau_max
        super().__init__(spec, batch, covariances, Q, R, **kwargs)

    def _extra_dim(self) -> int:
        return self.n

    def _default_Q(self, Qx: np.ndarray) -> np.ndarray:
        n2 = 2 * self.n
        Q = np.zeros((n2 + self.n, n2 + self.n))
        Q[:n2, :n2] = self.state_noise_scale * Qx
        Q[n2:, n2:] = np.diag(self.sigma_d**2)
        return Q

    def P0(self) -> np.ndarray:
        """``[q, dq]`` block as :meth:`UKFCore.P0`, ``d`` variances
        ``(initial_disturbance_std tau_max)**2``."""
        n2 = 2 * self.n
        P0 = np.zeros((n2 + self.n, n2 + self.n))
        P0[:n2, :n2] = super().P0()
        P0[n2:, n2:] = np.diag(self._sigma_d0**2)
        return P0

    def _torques(self, X: np.ndarray, tau: np.ndarray, out: np.ndarray) -> None:
        n, N = self.n, self._N
        np.add(X[:, 2 * n :].reshape(-1, N, n), tau[:, None, :], out=out.reshape(-1, N, n))

    def estimate(self) -> tuple[np.ndarray, ...]:
        x, n = self.bank.x, self.n
        return x[:, :n], x[:, n : 2 * n], x[:, 2 * n :]

    def record(self) -> dict[str, np.ndarray]:
        """:meth:`UKFCore.record` plus ``P_d`` (B, n), the variances of ``d``, (N·m)²."""
        rec = super().record()
        rec["P_d"] = rec["P_diag"][:, 2 * self.n :].copy()
        return rec
