"""One row of a :class:`~ntsmc_gym.filters.UKFBank` seen as one
:class:`~ntsmc_gym.filters.UnscentedKalmanFilter`.

The single-env UKF wrappers publish it as ``wrapper.ukf`` (analysis code reads ``ukf.x``,
``ukf.P``, ``ukf.nis``, ``ukf.y``, ``ukf.S``, ``ukf.Q``, ``ukf.R``), and it is what a custom
single-filter noise estimator (``noise_estimator=``, the protocol
:class:`~ntsmc_gym.filters.NoiseEstimator`) is handed on the ``B = 1`` path: it reads the
attributes of the last update and writes ``R``/``Q`` back with :meth:`FilterRowView.set_noise`.
Reads are views of the bank's arrays (the bank never writes into them: read-only by
convention); writes go through the bank.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ntsmc_gym.filters import UKFBank
from ntsmc_gym.filters.linalg import as_covariance, as_vector

__all__ = ["FilterRowView"]


def _row_getter(name: str, doc: str) -> property:
    def get(self: FilterRowView) -> np.ndarray:
        return getattr(self.bank, name)[self.row]

    return property(get, doc=doc)


class FilterRowView:
    """Row ``row`` of ``bank`` with the attributes of one filter (see the module doc).

    Args:
        bank: the filter bank. row: the row, ``0 <= row < bank.batch``.
        noise_estimator: the custom single-filter estimator adapting this row, if any
            (reported as :attr:`noise_estimator`; otherwise the bank's, or ``None``).
    """

    def __init__(self, bank: UKFBank, row: int = 0, noise_estimator: Any = None) -> None:
        if not 0 <= row < bank.batch:
            raise ValueError(f"row must be in [0, {bank.batch}), got {row!r}")
        self.bank, self.row = bank, int(row)
        self._custom = noise_estimator

    dim_x = property(lambda self: self.bank.dim_x, doc="State dimension ``L``.")
    dim_z = property(lambda self: self.bank.dim_z, doc="Measurement dimension ``m``.")
    points = property(lambda self: self.bank.points, doc="The sigma-point generator.")
    P = _row_getter("P", "Current covariance (L, L).")
    x_prior = _row_getter("x_prior", "Mean after the last predict (L,).")
    P_prior = _row_getter("P_prior", "Covariance after the last predict (L, L).")
    x_post = _row_getter("x", "Mean after the last update (the current mean) (L,).")
    P_post = _row_getter("P", "Covariance after the last update (the current one) (L, L).")
    y = _row_getter("y", "Innovation of the last update (m,).")
    S = _row_getter("S", "Innovation covariance of the last update (m, m).")
    Pzz = _row_getter("Pzz", "``S - R`` of the last update (m, m).")
    z = _row_getter("z", "Last measurement (m,) (NaN before the first update).")
    z_pred = _row_getter("z_pred", "Predicted measurement of the last update (m,).")
    K = _row_getter("K", "Gain of the last update (L, m).")

    @property
    def nis(self) -> float:
        """Normalized innovation squared of the last update (NaN before the first)."""
        return float(self.bank.nis[self.row])

    @property
    def n_steps(self) -> int:
        """Updates since the last reset."""
        return int(self.bank.n_steps[self.row])

    @property
    def n_repairs(self) -> int:
        """Jitter repairs since the last reset."""
        return int(self.bank.n_repairs[self.row])

    @property
    def noise_estimator(self) -> Any:
        """The estimator adapting this row's noise (``None`` for fixed covariances)."""
        return self._custom if self._custom is not None else self.bank.noise_estimator

    @property
    def x(self) -> np.ndarray:
        """Current mean (L,); assignment is validated (finite, shape (L,))."""
        return self.bank.x[self.row]

    @x.setter
    def x(self, value: Any) -> None:
        x = self.bank.x.copy()
        x[self.row] = as_vector("x", value, self.dim_x)
        self.bank.x = x

    @property
    def Q(self) -> np.ndarray:
        """Process-noise covariance (L, L); assignment is validated (symmetric PSD)."""
        return self.bank.Q[self.row]

    @Q.setter
    def Q(self, value: Any) -> None:
        self.set_noise("Q", value)

    @property
    def R(self) -> np.ndarray:
        """Measurement-noise covariance (m, m); assignment is validated (symmetric PD)."""
        return self.bank.R[self.row]

    @R.setter
    def R(self, value: Any) -> None:
        self.set_noise("R", value)

    def set_noise(self, name: str, value: Any, *, validate: bool = True) -> None:
        """Set ``"Q"`` or ``"R"`` of this row; ``validate=False`` for matrices that are
        symmetric positive definite by construction."""
        if name not in ("Q", "R"):
            raise ValueError(f"name must be 'Q' or 'R', got {name!r}")
        dim = self.dim_x if name == "Q" else self.dim_z
        if validate:
            value = as_covariance(name, value, dim, semidefinite=name == "Q")
        rows = np.zeros(self.bank.batch, dtype=bool)
        rows[self.row] = True
        self.bank.set_noise(name, value, rows, validate=False)

    def unscented_measurement(self, x: np.ndarray, P: np.ndarray
                              ) -> tuple[np.ndarray, np.ndarray]:
        """``(x[:m], P[:m, :m])`` (copies): the exact moments of the linear measurement."""
        m = self.dim_z
        return np.array(x[:m]), np.array(P[:m, :m])

    def __repr__(self) -> str:
        return f"FilterRowView(row={self.row}, bank={self.bank!r})"
