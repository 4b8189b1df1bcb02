"""Small, numerically careful linear-algebra helpers for the filters (numpy only).

Everything here works on dense ``float64`` matrices of the sizes a UKF for a
robot arm uses (up to a few dozen states), so clarity beats cleverness.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "FilterNumericalError",
    "as_covariance",
    "as_vector",
    "chol_solve",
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


def cholesky_jitter(
    a: np.ndarray,
    *,
    step: str,
    quantity: str,
    rel_eps: float = 1e-12,
    max_rel_eps: float = 1e-4,
) -> tuple[np.ndarray, float]:
    """Lower Cholesky factor of ``a`` with growing diagonal jitter.

    Tries ``a`` as is first; on failure adds ``eps * I`` with ``eps`` starting at
    ``rel_eps * s`` and growing x10 up to ``max_rel_eps * s``, where ``s`` is the
    mean absolute diagonal (1 if that is 0).

    Returns:
        ``(L, eps)``: ``L @ L.T == a + eps*I`` and the jitter actually added (0.0 if none).

    Raises:
        FilterNumericalError: ``a`` is not finite, or no jitter up to the limit works.
    """
    if not np.isfinite(a.sum()):  # one reduction; NaN/inf propagate into the sum
        raise FilterNumericalError(step, quantity, "contains non-finite values")
    try:
        return np.linalg.cholesky(a), 0.0
    except np.linalg.LinAlgError:
        pass
    scale = float(np.mean(np.abs(np.diag(a))))
    if not scale > 0.0:
        scale = 1.0
    eps = rel_eps * scale
    eye = np.eye(a.shape[0])
    while eps <= max_rel_eps * scale * (1.0 + 1e-9):
        try:
            return np.linalg.cholesky(a + eps * eye), eps
        except np.linalg.LinAlgError:
            eps *= 10.0
    raise FilterNumericalError(
        step,
        quantity,
        f"is not positive definite (Cholesky failed with jitter up to {max_rel_eps:g}*{scale:.3g};"
        f" min eigenvalue {float(np.linalg.eigvalsh(symmetrize(a))[0]):.3g})",
    )


def chol_solve(low: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve ``(low @ low.T) x = b`` given the lower Cholesky factor ``low``.

    ``b`` may be a vector ``(n,)`` or a matrix ``(n, k)``.  Two triangular solves,
    no explicit inverse.
    """
    y = np.linalg.solve(low, b)
    return np.linalg.solve(low.T, y)


def is_positive_definite(a: np.ndarray) -> bool:
    """True if ``a`` is finite and a plain Cholesky factorization succeeds."""
    if not np.all(np.isfinite(a)):
        return False
    try:
        np.linalg.cholesky(a)
    except np.linalg.LinAlgError:
        return False
    return True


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


def as_covariance(name: str, a: object, dim: int, *, rtol: float = 1e-8) -> np.ndarray:
    """Validate a finite, symmetric, positive-definite ``(dim, dim)`` matrix.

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
    if not is_positive_definite(arr):
        w0 = float(np.linalg.eigvalsh(arr)[0])
        raise ValueError(f"{name} must be positive definite (smallest eigenvalue {w0:.3g})")
    return arr
