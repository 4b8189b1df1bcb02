"""A bank of ``B`` independent additive-noise UKFs stepped together (numpy and LAPACK only).

:class:`UKFBank` runs ``B`` filters of state dimension ``L`` with the linear *leading*
measurement ``z = x[:m]`` (``H = [I_m 0]``, what every arm observer uses), Van der Merwe's
scaled sigma points (:class:`~ntsmc_gym.filters.MerweScaledSigmaPoints`' weights), per-filter
mean ``x`` (B, L), covariance ``P`` (B, L, L), process noise ``Q`` (B, L, L) and measurement
noise ``R`` (B, m, m); the equations of :class:`~ntsmc_gym.filters.UnscentedKalmanFilter` with
``H`` (the two agree to round-off):

* ``predict(u, rows)``: one stacked Cholesky factorization of ``(L + lambda) P``, the
  ``B (2L+1)`` sigma points of all filters through the process model in **one** call
  ``fx(X (B (2L+1), L), u)`` (filter ``b``'s points are rows ``b (2L+1) .. (b+1) (2L+1) - 1``,
  ``u`` holds every filter's input), ``x = Wm @ Xf``, ``P = sum Wc dX dX^T + Q``;
* ``update(z, rows)``: ``S = P[:m, :m] + R`` (a stacked Cholesky test), one stacked solve
  for ``S^-1 [P_xz^T, y]``, ``x += K y``, ``P -= K S K^T``, NIS ``y^T S^-1 y``; then the
  optional noise estimator (:class:`SageHusaBank`, :class:`SageHusaQRBank` in
  :mod:`.bank_noise`) adapts ``R`` (and ``Q``) of the updated filters.
* noise means (``None`` unless an estimator sets them, e.g. :class:`SageHusaQRBank`):
  ``q_mean`` (B, L) is added to every propagated mean, ``r_mean`` (B, m) to every predicted
  measurement ``x[:m]``.

``rows`` (a (B,) bool mask, default all) names the filters that step; the others are left
exactly as they were. A numerical failure of one filter never raises: a factorization that
fails is repaired with growing jitter, as the single filter does (one matrix at a time, a
path the steady state never takes); if that fails too, or the process output or posterior is
not finite, the step is not applied to that filter and ``predict``/``update`` report it in
the returned (B,) bool mask (read-only), so the caller re-initializes only those filters.

Reproducibility: every operation acts on each filter's slice with shapes that do not depend
on ``B`` (``np.matmul`` and numpy's LAPACK kernels on stacks, elementwise arithmetic), so
filter ``i`` of a bank of ``B`` equals a bank of 1 fed filter ``i``'s inputs bit for bit
(tested, failures and repairs included). The bank never writes into its arrays in place: the
attributes may be shared, not copied, and are read-only by convention.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

from .bank_noise import SageHusaBank, SageHusaQRBank
from .linalg import as_covariance
from .sigma_points import MerweScaledSigmaPoints

__all__ = ["BankNoiseEstimator", "SageHusaBank", "SageHusaQRBank", "UKFBank"]

#: ``fx(X, u) -> X_next``: ``X`` the stacked points ``(B (2L+1), L)``, ``u`` the inputs.
BankProcessFn = Callable[[np.ndarray, Any], np.ndarray]


class BankNoiseEstimator(Protocol):
    """Adapts ``bank.R`` / ``bank.Q`` of the filters in ``rows`` after their update."""

    def reset(self, bank: UKFBank, rows: np.ndarray) -> None: ...

    def update(self, bank: UKFBank, rows: np.ndarray) -> None: ...


def _put(old: np.ndarray, new: np.ndarray, rows: np.ndarray, full: bool) -> np.ndarray:
    """``new`` where ``rows``, ``old`` elsewhere, as a new array (``new`` itself if ``full``)."""
    if full:
        return new
    out = old.copy()
    out[rows] = new[rows]
    return out


try:  # numpy's stacked LAPACK kernels behind np.linalg.cholesky / solve, without the public
    # wrappers' per-call checks (3-5x the kernel at these sizes). With the "invalid" flag
    # ignored, a matrix that fails comes back NaN instead of raising for the whole stack.
    from numpy.linalg._umath_linalg import cholesky_lo as _cholesky
    from numpy.linalg._umath_linalg import solve as _solve
except ImportError:  # pragma: no cover - the public face of the same kernels (a failure raises)
    _cholesky, _solve = np.linalg.cholesky, np.linalg.solve


def _jitter_factor(a: np.ndarray) -> tuple[np.ndarray | None, float]:
    """Lower factor of one symmetric ``a`` (n, n) that failed plain Cholesky, with the growing
    diagonal jitter of :func:`~ntsmc_gym.filters.linalg.chol_upper_jitter` (``1e-12 s`` to
    ``1e-4 s``, x10, ``s`` the mean absolute diagonal): ``(factor of a + eps I, eps)``, or
    ``(None, 0.0)`` if ``a`` is non-finite or no jitter works (the stacked kernel on a stack
    of one, so a bank of 1 takes the same steps)."""
    if not np.all(np.isfinite(a)):
        return None, 0.0
    scale = float(np.mean(np.abs(np.diag(a))))
    if not scale > 0.0:
        scale = 1.0
    eps, eye = 1e-12 * scale, np.eye(a.shape[0])
    while eps <= 1e-4 * scale * (1.0 + 1e-9):
        low = _cholesky((a + eps * eye)[None])[0]
        if np.isfinite(low[-1, -1]):
            return low, eps
        eps *= 10.0
    return None, 0.0


def _repair(a: np.ndarray, low: np.ndarray, rows: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Jitter repair of the factors ``low`` (B, n, n) of ``a`` that failed (NaN) in ``rows``:
    ``(low, jitter (B,), unrepaired (B,))``, the repaired factors in a copy of ``low`` (zero
    for those that stay unrepaired). One matrix at a time: the rare path."""
    low = low.copy()
    jitter, unrepaired = np.zeros(a.shape[0]), np.zeros(a.shape[0], dtype=bool)
    for i in np.flatnonzero(rows & ~np.isfinite(low[:, -1, -1])):
        f, jitter[i] = _jitter_factor(a[i])
        low[i] = 0.0 if f is None else f
        unrepaired[i] = f is None
    return low, jitter, unrepaired


class UKFBank:
    """``B`` additive-noise UKFs with the measurement ``z = x[:m]`` (see the module doc).

    Args:
        fx: batched process model ``fx(X, u)``: ``X`` (B (2L+1), L) C-contiguous, returns a
            new array of the same shape; ``u`` is what :meth:`predict` was given.
        batch: ``B`` (>= 1).
        Q: process noise, ``(L, L)`` for every filter or ``(B, L, L)``, symmetric PSD.
        R: measurement noise, ``(m, m)`` or ``(B, m, m)``, symmetric PD, ``1 <= m <= L``.
        x0: initial means ``(L,)`` or ``(B, L)``. P0: initial covariances ``(L, L)`` or
            ``(B, L, L)``, symmetric PD.
        alpha, beta, kappa: sigma-point parameters (:class:`MerweScaledSigmaPoints`).
        noise_estimator: optional :class:`BankNoiseEstimator` (e.g. :class:`SageHusaBank`).

    Attributes (per filter, leading axis ``B``): ``x``, ``P``, ``Q``, ``R``, ``x_prior``,
    ``P_prior`` (after predict), ``y`` (innovation), ``S`` (innovation covariance), ``Pzz``
    (``S - R``), ``z_pred``, ``z``, ``K`` (B, L, m), ``nis`` (B,; NaN before the first
    update), ``n_steps`` and ``n_repairs`` (updates and jitter repairs since the reset),
    ``q_mean`` (B, L) and ``r_mean`` (B, m), the noise means (``None``: zero).
    """

    def __init__(self, fx: BankProcessFn, batch: int, Q: Any, R: Any, x0: Any, P0: Any, *,
                 alpha: float = 0.6, beta: float = 2.0, kappa: float = 0.0,
                 noise_estimator: BankNoiseEstimator | None = None) -> None:
        if not callable(fx):
            raise ValueError(f"fx must be callable, got {fx!r}")
        if isinstance(batch, bool) or not isinstance(batch, int | np.integer) or batch < 1:
            raise ValueError(f"batch must be a positive integer, got {batch!r}")
        self.batch = int(batch)
        x0 = np.asarray(x0, dtype=float)
        R = np.asarray(R, dtype=float)
        if x0.ndim not in (1, 2) or x0.shape[-1] < 1:
            raise ValueError(f"x0 must have shape (L,) or ({batch}, L), got {x0.shape}")
        if R.ndim not in (2, 3) or R.shape[-1] != R.shape[-2] or R.shape[-1] < 1:
            raise ValueError(f"R must have shape (m, m) or ({batch}, m, m), got {R.shape}")
        self.dim_x, self.dim_z = int(x0.shape[-1]), int(R.shape[-1])
        if self.dim_z > self.dim_x:
            raise ValueError(f"R is {self.dim_z} x {self.dim_z}: the measurement z = x[:m] "
                             f"needs m <= len(x0) = {self.dim_x}")
        self.fx = fx
        self.points = MerweScaledSigmaPoints(self.dim_x, alpha, beta, kappa)
        self.num_sigmas = self.points.num_sigmas()
        self.Wm, self.Wc = self.points.weights()
        # half weights: P = H + H^T with H = dX^T (Wc/2 dX) is exactly symmetric
        self._half_wc = 0.5 * self.Wc[:, None]
        self._wm_nonzero = bool(np.all(self.Wm != 0.0))
        self.noise_estimator = noise_estimator
        #: process- and measurement-noise means (``None``: zero; set by a noise estimator)
        self.q_mean: np.ndarray | None = None
        self.r_mean: np.ndarray | None = None
        B, L, m = self.batch, self.dim_x, self.dim_z
        self.Q, self.R = np.zeros((B, L, L)), np.zeros((B, m, m))
        self.x, self.P = np.zeros((B, L)), np.zeros((B, L, L))
        self.n_repairs = np.zeros(B, dtype=np.int64)
        self.n_steps = np.zeros(B, dtype=np.int64)
        self._all = np.ones(B, dtype=bool)
        self._all.flags.writeable = False
        self._none = np.zeros(B, dtype=bool)  # the "no failure" result (shared, read-only)
        self._none.flags.writeable = False
        self.set_noise("Q", Q)
        self.set_noise("R", R)
        self.reset(None, x0, P0)

    # ----------------------------------------------------------------- helpers
    def _rows(self, rows: Any) -> tuple[np.ndarray, bool]:
        """The (B,) bool mask ``rows`` (``None``: all) and whether it is all of them."""
        if rows is None or rows is self._all:
            return self._all, True
        arr = np.asarray(rows)
        if arr.shape != (self.batch,) or arr.dtype != np.bool_:
            raise ValueError(f"rows must be a ({self.batch},) bool mask, got "
                             f"{arr.dtype} {arr.shape}")
        return arr, np.count_nonzero(arr) == arr.size

    def _stack(self, name: str, value: Any, shape: tuple[int, ...]) -> np.ndarray:
        arr = np.asarray(value, dtype=float)
        if arr.shape == shape:
            return arr
        if arr.shape != shape[1:]:
            raise ValueError(f"{name} must have shape {shape[1:]} or {shape}, got {arr.shape}")
        return np.broadcast_to(arr, shape)

    def reset(self, rows: Any, x0: Any, P0: Any, *, validate: bool = True) -> None:
        """Re-initialize the filters in ``rows`` (``None``: all) at mean ``x0`` ((L,) or
        (B, L)) and covariance ``P0`` ((L, L) or (B, L, L)); keeps their ``Q``/``R`` and
        resets the noise estimator's statistics of those filters. ``validate=False`` skips
        the checks of ``P0`` (finite, symmetric, positive definite) and ``x0`` (finite)."""
        rows, full = self._rows(rows)
        B, L, m = self.batch, self.dim_x, self.dim_z
        x0 = self._stack("x0", x0, (B, L))
        P0 = self._stack("P0", P0, (B, L, L))
        if validate:
            if not np.all(np.isfinite(x0[rows])):
                raise ValueError(f"x0 contains non-finite values in rows "
                                 f"{np.flatnonzero(rows & ~np.isfinite(x0).all(axis=1))}")
            P0 = np.array(P0)
            for i in np.flatnonzero(rows):
                P0[i] = as_covariance(f"P0[{i}]", P0[i], L)
        if not np.count_nonzero(rows):
            return
        self.x = self.x_prior = _put(self.x, np.array(x0), rows, full)
        self.P = self.P_prior = _put(self.P, np.array(P0), rows, full)
        for name, shape, fill in (("y", (m,), 0.0), ("z_pred", (m,), 0.0), ("S", (m, m), 0.0),
                                  ("Pzz", (m, m), 0.0), ("z", (m,), np.nan),
                                  ("K", (L, m), 0.0), ("nis", (), np.nan)):
            arr = getattr(self, name).copy() if hasattr(self, name) else np.empty((B, *shape))
            arr[rows] = fill
            setattr(self, name, arr)
        self.n_repairs = np.where(rows, 0, self.n_repairs)
        self.n_steps = np.where(rows, 0, self.n_steps)
        if self.noise_estimator is not None:
            self.noise_estimator.reset(self, rows)

    def set_noise(self, name: str, value: Any, rows: Any = None, *,
                  validate: bool = True) -> None:
        """Set ``"Q"`` ((L, L) or (B, L, L)) or ``"R"`` ((m, m) or (B, m, m)) of the filters
        in ``rows``. ``validate=False`` is for callers whose matrices are symmetric positive
        (semi-)definite by construction (no checks, no symmetrization; a (B, d, d) float
        array is kept, not copied: do not write into it afterwards)."""
        dim = self.dim_x if name == "Q" else self.dim_z
        shape = (self.batch, dim, dim)
        if not validate and (rows is None or rows is self._all) and value.__class__ is np.ndarray \
                and value.shape == shape and value.dtype == np.float64 and name in ("Q", "R"):
            setattr(self, name, value)  # the estimators' per-step path
            return
        if name not in ("Q", "R"):
            raise ValueError(f"name must be 'Q' or 'R', got {name!r}")
        rows, full = self._rows(rows)
        value = self._stack(name, value, shape)
        if validate or value.base is not None and value.strides[0] == 0:
            value = np.array(value)  # a broadcast matrix: one per filter
        if validate:
            for i in np.flatnonzero(rows):
                value[i] = as_covariance(name if self.batch == 1 else f"{name}[{i}]", value[i],
                                         dim, semidefinite=name == "Q")
        setattr(self, name, _put(getattr(self, name), value, rows, full))

    # --------------------------------------------------------------- the filter
    def _propagate(self, low: np.ndarray, u: Any
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """Sigma points ``[x, x + c_k, x - c_k]`` from the lower factors ``low`` of
        ``(L + lambda) P``, one ``fx`` call on all of them: ``(x_prior, P_prior, finite)``,
        ``finite`` ``None`` if every filter's factor and propagated mean are finite, else the
        (B,) bool of those that are."""
        B, N, L = self.batch, self.num_sigmas, self.dim_x
        x = self.x
        dev = low.transpose(0, 2, 1)  # rows k of the upper factor: the c_k
        X = np.empty((B, N, L))
        X[:, 0] = x
        np.add(x[:, None, :], dev, out=X[:, 1 : L + 1])
        np.subtract(x[:, None, :], dev, out=X[:, L + 1 :])
        Xf = self.fx(X.reshape(B * N, L), u)
        if Xf.__class__ is not np.ndarray or Xf.dtype != np.float64:
            Xf = np.asarray(Xf, dtype=float)
        if Xf.shape != (B * N, L):
            raise ValueError(f"fx(X, u) must return shape {(B * N, L)}, got {Xf.shape}")
        Xf = Xf.reshape(B, N, L)
        xm = np.matmul(self.Wm, Xf)
        dX = Xf - xm[:, None, :]
        H = np.matmul(dX.transpose(0, 2, 1), self._half_wc * dX)
        P = H + H.transpose(0, 2, 1) + self.Q
        # with no zero weight a non-finite point makes the mean non-finite; a failed factor
        # is NaN, and a NaN anywhere in P reaches its last diagonal entry
        check = xm if self._wm_nonzero else Xf.reshape(B, -1)
        diag = low[:, -1, -1]
        flat = check.reshape(-1)
        if math.isfinite(np.dot(flat, flat) + np.dot(diag, diag)):  # (cheaper than a sum)
            return xm, P, None
        return xm, P, np.isfinite(np.add.reduce(check, axis=1) + diag)

    def predict(self, u: Any, rows: Any = None) -> np.ndarray:
        """Propagate the filters in ``rows`` through ``fx(X, u)`` and add ``Q``.

        A covariance that fails its Cholesky factorization is repaired with growing jitter
        (counted in ``n_repairs``) and the points are propagated again (a second ``fx`` call,
        only in that case).

        Returns:
            (B,) bool, read-only: the filters in ``rows`` whose step failed and was not
            applied (a posterior covariance indefinite beyond jitter, or non-finite process
            output).

        Raises:
            ValueError: ``fx`` returned the wrong shape (a programming error, for all).
        """
        rows, full = self._rows(rows)
        failed = self._none
        if not full and not np.count_nonzero(rows):
            return failed
        with np.errstate(all="ignore"):
            a = self.points.scale * self.P
            low = _cholesky(a)
            xm, P, finite = self._propagate(low, u)
            if finite is not None and not finite[rows].all():  # the rare path
                low, jitter, unrepaired = _repair(a, low, rows)
                if jitter.any():
                    xm, P, finite = self._propagate(low, u)
                failed = rows & unrepaired
                if finite is not None:
                    failed |= rows & ~finite
                self.n_repairs = self.n_repairs + (rows & ~failed & (jitter > 0.0))
                if failed.any():
                    rows, full = rows & ~failed, False
        if self.q_mean is not None:
            xm = xm + self.q_mean
        self.x = self.x_prior = _put(self.x, xm, rows, full)
        self.P = self.P_prior = _put(self.P, P, rows, full)
        return failed

    def _gain(self, S: np.ndarray, y: np.ndarray, test: Any = 0.0
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
        """``(K^T (B, m, L), NIS, x_post, P_post, finite)`` for innovation covariances ``S``
        and innovations ``y``, one solve for ``S^-1 [P_xz^T, y]``; ``finite`` ``None`` if the
        whole solution (so every NIS and posterior) and ``test`` (B,) are finite, else the
        (B,) bool of the filters whose NIS, posterior mean and ``test`` are."""
        L, m = self.dim_x, self.dim_z
        x, P = self.x, self.P
        Pxz = P[:, :, :m]
        sol = _solve(S, np.concatenate((Pxz.transpose(0, 2, 1), y[:, :, None]), axis=2))
        KT, sy = sol[:, :, :L], sol[:, :, L]
        nis = np.matmul(y[:, None, :], sy[:, :, None])[:, 0, 0]
        xn = x + np.matmul(Pxz, sy[:, :, None])[:, :, 0]
        H = np.matmul(Pxz, KT)  # K S K^T = P_xz K^T
        Pn = P - 0.5 * (H + H.transpose(0, 2, 1))
        # K^T and S^-1 y finite (one square sum over the solution): so are NIS and posterior
        flat = sol.reshape(-1)
        if math.isfinite(np.dot(flat, flat) + np.dot(test, test)):
            return KT, nis, xn, Pn, None
        return KT, nis, xn, Pn, np.isfinite(nis + np.add.reduce(xn, axis=1) + test)

    def update(self, z: Any, rows: Any = None, *, check: bool = True) -> np.ndarray:
        """Measurement update of the filters in ``rows`` with ``z`` (B, m) (rows not in
        ``rows`` are not read); then the noise estimator adapts the updated filters.
        ``check=False`` skips the validation of ``z`` (a finite float (B, m) in ``rows``).
        An innovation covariance that fails its Cholesky test is repaired with jitter for
        the solve.

        Returns:
            (B,) bool, read-only: the filters in ``rows`` whose update failed and was not
            applied (innovation covariance indefinite beyond jitter, non-finite posterior).

        Raises:
            ValueError: ``z`` has the wrong shape or non-finite values in ``rows``.
        """
        rows, full = self._rows(rows)
        B, m = self.batch, self.dim_z
        if check:
            z = np.asarray(z, dtype=float)
            if z.shape != (B, m):
                raise ValueError(f"z must have shape ({B}, {m}), got {z.shape}")
            if not np.all(np.isfinite(z[rows])):
                raise ValueError(f"z contains non-finite values in rows "
                                 f"{np.flatnonzero(rows & ~np.isfinite(z).all(axis=1))}")
        failed = self._none
        if not full and not np.count_nonzero(rows):
            return failed
        zp, Pzz = self.x[:, :m], self.P[:, :m, :m]
        if self.r_mean is not None:
            zp = zp + self.r_mean
        with np.errstate(all="ignore"):
            S = Pzz + self.R
            y = z - zp
            low = _cholesky(S)  # the positive-definiteness test (NaN where it fails)
            KT, nis, xn, Pn, finite = self._gain(S, y, low[:, -1, -1])
            if finite is not None and not finite[rows].all():  # the rare path
                _, jitter, unrepaired = _repair(S, low, rows)
                if jitter.any():
                    eye = np.eye(m)
                    S_used = np.where(unrepaired[:, None, None], eye,
                                      S + jitter[:, None, None] * eye)
                    KT, nis, xn, Pn, finite = self._gain(S_used, y)
                failed = rows & unrepaired
                if finite is not None:
                    failed |= rows & ~finite
                if failed.any():
                    rows, full = rows & ~failed, False
        K = KT.transpose(0, 2, 1)
        if full:
            self.z, self.z_pred, self.Pzz, self.S, self.y = z, zp, Pzz, S, y
            self.nis, self.K, self.x, self.P = nis, K, xn, Pn
        else:
            self.z, self.z_pred = _put(self.z, z, rows, full), _put(self.z_pred, zp, rows, full)
            self.Pzz, self.S = _put(self.Pzz, Pzz, rows, full), _put(self.S, S, rows, full)
            self.y, self.nis = _put(self.y, y, rows, full), _put(self.nis, nis, rows, full)
            self.K = _put(self.K, K, rows, full)
            self.x, self.P = _put(self.x, xn, rows, full), _put(self.P, Pn, rows, full)
        self.n_steps = self.n_steps + rows
        if self.noise_estimator is not None and (full or np.count_nonzero(rows)):
            self.noise_estimator.update(self, rows)
        return failed

    def __repr__(self) -> str:
        return (f"UKFBank(batch={self.batch}, dim_x={self.dim_x}, dim_z={self.dim_z}, "
                f"points={self.points!r}, noise_estimator={self.noise_estimator!r})")

