"""Small, numerically careful linear-algebra helpers for the filters (numpy, scipy's LAPACK).

Everything here works on dense ``float64`` matrices of the sizes a UKF for a robot arm uses
(up to a few dozen states). At these sizes the cost of a factorization is the call, not the
flops: ``np.linalg.cholesky`` spends about 9 µs on a 12 x 12 matrix in argument handling,
LAPACK's ``dpotrf`` called directly (``scipy.linalg.lapack``) about 2 µs, so the filters
factor and solve through :func:`chol_upper_jitter` and :func:`chol_solve`.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import lapack

__all__ = [
    "FilterNumericalError",
    "as_covariance",
    "as_vector",
    "chol_solve",
    "chol_upper_jitter",
    "cholesky_jitter",
    "floor_eigenvalues",
    "is_positive_definite",
    "symmetrize",
]


class FilterNumericalError(FloatingPointError):
    """A filter step produced a non-finite or unrecoverably indefinite quantity.

    ``step`` names the step ("predict", "update", "sigma_points", ...) and
    ``quantity`` the offending array, so a log line says where it broke.
    """

    def __init__(self, step: str, quantity: str, detail: str = "") -> None:
        self.step = step
        self.quantity = quantity
        msg = f"{step}: {quantity} {detail}".rstrip()
        super().__init__(msg)


def symmetrize(a: np.ndarray) -> np.ndarray:
    """Return ``(a + a.T) / 2`` (a new array)."""
    return 0.5 * (a + a.T)


def chol_upper_jitter(
    a: np.ndarray,
    *,
    step: str,
    quantity: str,
    rel_eps: float = 1e-12,
    max_rel_eps: float = 1e-4,
    check_finite: bool = True,
) -> tuple[np.ndarray, float]:
    """Upper Cholesky factor ``U`` (``U.T @ U == a + eps*I``) with growing diagonal jitter.

    LAPACK ``dpotrf`` on the upper triangle of ``a`` (``a`` is taken as symmetric). Tries
    ``a`` as is first; on failure adds ``eps * I`` with ``eps`` starting at ``rel_eps * s``
    and growing x10 up to ``max_rel_eps * s``, ``s`` the mean absolute diagonal (1 if 0).
    Row ``k`` of ``U`` is column ``k`` of the lower factor ``U.T``. ``check_finite=False``
    skips the up-front check for callers whose ``a`` is finite by construction (OpenBLAS's
    ``dpotrf`` does not reject NaN: a non-finite ``a`` may then give a non-finite ``U``
    without an error, which such callers catch in their own results).

    Returns:
        ``(U (n, n), eps)``: the factor and the jitter actually added (0.0 if none).

    Raises:
        FilterNumericalError: ``a`` is not finite, or no jitter up to the limit works.
    """
    if check_finite and not math.isfinite(np.add.reduce(a, axis=None)):
        raise FilterNumericalError(step, quantity, "contains non-finite values")
    u, info = lapack.dpotrf(a, lower=0)
    if info == 0:
        return u, 0.0
    if info < 0:  # pragma: no cover - an argument error is a bug here
        raise ValueError(f"dpotrf: illegal argument {-info}")
    if not math.isfinite(np.add.reduce(a, axis=None)):
        raise FilterNumericalError(step, quantity, "contains non-finite values")
    scale = float(np.mean(np.abs(np.diag(a))))
    if not scale > 0.0:
        scale = 1.0
    eps = rel_eps * scale
    eye = np.eye(a.shape[0])
    while eps <= max_rel_eps * scale * (1.0 + 1e-9):
        u, info = lapack.dpotrf(a + eps * eye, lower=0)
        if info == 0:
            return u, eps
        eps *= 10.0
    raise FilterNumericalError(
        step,
        quantity,
        f"is not positive definite (Cholesky failed with jitter up to {max_rel_eps:g}*{scale:.3g};"
        f" min eigenvalue {float(np.linalg.eigvalsh(symmetrize(a))[0]):.3g})",
    )


def cholesky_jitter(
    a: np.ndarray,
    *,
    step: str,
    quantity: str,
    rel_eps: float = 1e-12,
    max_rel_eps: float = 1e-4,
) -> tuple[np.ndarray, float]:
    """Lower Cholesky factor of ``a`` with growing diagonal jitter (see
    :func:`chol_upper_jitter`, whose transpose it returns).

    Returns:
        ``(L, eps)``: ``L @ L.T == a + eps*I`` and the jitter actually added (0.0 if none).

    Raises:
        FilterNumericalError: ``a`` is not finite, or no jitter up to the limit works.
    """
    u, eps = chol_upper_jitter(a, step=step, quantity=quantity, rel_eps=rel_eps,
                               max_rel_eps=max_rel_eps)
    return np.ascontiguousarray(u.T), eps


def chol_solve(low: np.ndarray, b: np.ndarray, *, lower: bool = True) -> np.ndarray:
    """Solve ``(low @ low.T) x = b`` given the lower Cholesky factor ``low``
    (``lower=False``: ``low`` is the upper factor ``U`` and the system is ``U.T @ U``).

    ``b`` may be a vector ``(n,)`` or a matrix ``(n, k)``. LAPACK ``dpotrs`` (two triangular
    solves), no explicit inverse.
    """
    b = np.asarray(b, dtype=float)
    vec = b.ndim == 1
    x, info = lapack.dpotrs(low, b[:, None] if vec else b, lower=int(lower))
    if info != 0:  # pragma: no cover - an argument error is a bug here
        raise ValueError(f"dpotrs: illegal argument {-info}")
    return x[:, 0] if vec else x


def is_positive_definite(a: np.ndarray) -> bool:
    """True if ``a`` is finite and a plain Cholesky factorization succeeds."""
    if not np.all(np.isfinite(a)):
        return False
    return lapack.dpotrf(np.asarray(a, dtype=float), lower=0)[1] == 0


def floor_eigenvalues(a: np.ndarray, floor: np.ndarray | float) -> np.ndarray:
    """Project symmetric ``a`` onto ``{eigenvalues >= floor}`` (eigenvalue clipping).

    ``floor`` is a scalar or a per-eigenvalue array (sorted ascending like ``eigh``).
    Returns a symmetric positive-definite matrix if ``floor > 0``.
    """
    w, v = np.linalg.eigh(symmetrize(a))
    w = np.maximum(w, floor)
    return symmetrize((v * w) @ v.T)


def as_vector(name: str, x: object, dim: int | None = None) -> np.ndarray:
    """Validate a finite 1-D float vector (optionally of length ``dim``); ValueError otherwise."""
    arr = np.array(x, dtype=float)
    if arr.ndim != 1 or (dim is not None and arr.shape[0] != dim):
        want = f"({dim},)" if dim is not None else "1-D"
        raise ValueError(f"{name} must have shape {want}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains non-finite values: {arr}")
    return arr


def as_covariance(name: str, a: object, dim: int, *, rtol: float = 1e-8,
                  semidefinite: bool = False) -> np.ndarray:
    """Validate a finite, symmetric, positive-definite ``(dim, dim)`` matrix.

    ``semidefinite=True`` also admits a singular positive semi-definite matrix (smallest
    eigenvalue ``>= -1e-10 *`` the largest), e.g. a process noise that enters through fewer
    channels than states (the discrete white-noise-acceleration block is rank 1 per joint).
    Returns a symmetrized float copy; raises ``ValueError`` naming ``name`` otherwise.
    """
    arr = np.array(a, dtype=float)
    if arr.shape != (dim, dim):
        raise ValueError(f"{name} must have shape ({dim}, {dim}), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains non-finite values")
    scale = max(float(np.max(np.abs(arr))), np.finfo(float).tiny)
    if np.max(np.abs(arr - arr.T)) > rtol * scale:
        raise ValueError(f"{name} must be symmetric")
    arr = symmetrize(arr)
    if is_positive_definite(arr):
        return arr
    w = np.linalg.eigvalsh(arr)
    if semidefinite:
        if w[-1] > 0.0 and w[0] >= -1e-10 * w[-1]:
            return arr
        raise ValueError(f"{name} must be positive definite or positive semi-definite "
                         f"(smallest eigenvalue {w[0]:.3g})")
    raise ValueError(f"{name} must be positive definite (smallest eigenvalue {w[0]:.3g})")
