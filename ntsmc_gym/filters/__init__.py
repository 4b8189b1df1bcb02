"""State estimation: scaled sigma points, the UKF and recursive noise statistics (numpy and
scipy's LAPACK only).

* :class:`MerweScaledSigmaPoints` - Van der Merwe's scaled points (default ``alpha = 0.6``).
* :class:`UnscentedKalmanFilter` - additive-noise UKF; ``fx(X, u)`` / ``hx(X)`` act on the whole
  sigma-point batch ``(2L+1, L)``; same equations as filterpy 2.0.0 (agrees to round-off);
  symmetrized covariances, Cholesky with growing jitter (LAPACK ``dpotrf``), Cholesky solves
  (``dpotrs``), NIS, and a :class:`FilterNumericalError` (a ``FloatingPointError``) naming the
  step instead of NaNs. A linear measurement can be given as a matrix ``H`` (exact moments,
  no redraw of points). ``Q`` may be positive semi-definite.
* Noise estimators are composable objects passed as ``noise_estimator=`` (the filter calls
  ``update(ukf)`` after each measurement update):
  :class:`SageHusaNoiseEstimator` (fading factor ``b``; R by default, Q optional or
  alternating; residual or classical innovation form; Huber-type NIS clip for outliers) and
  :class:`InnovationMatchingEstimator` (sliding-window covariance matching). Both keep Q/R
  positive definite (eigenvalue floor, or skip the update).
* :class:`UKFBank` - ``B`` such filters with the leading measurement ``z = x[:m]`` stepped
  together (one process-model call on all ``B (2L+1)`` points, batched factorizations,
  per-filter failures reported as a mask instead of raised; row ``i`` of a bank equals a
  bank of 1 bit for bit), with :class:`SageHusaBank` (the diagonal innovation-form
  Sage-Husa R of the adaptive arm observer, per filter) and :class:`SageHusaQRBank` (Sage and
  Husa's Q and R with the noise means), each with an optional :class:`DivergenceGuard`
  (per-filter detection of a run-away R and recovery: R rolled back, Q inflated).

Example::

    ukf = UnscentedKalmanFilter(fx, hx, MerweScaledSigmaPoints(4), Q, R, x0, P0,
                                noise_estimator=SageHusaNoiseEstimator(b=0.99))
    for u, z in data:
        ukf.predict(u)
        ukf.update(z)
"""

from .bank import BankNoiseEstimator, SageHusaBank, SageHusaQRBank, UKFBank
from .guard import DivergenceGuard
from .linalg import FilterNumericalError, chol_solve, cholesky_jitter, floor_eigenvalues
from .noise import InnovationMatchingEstimator, SageHusaNoiseEstimator
from .sigma_points import MerweScaledSigmaPoints
from .ukf import NoiseEstimator, UnscentedKalmanFilter

__all__ = [
    "BankNoiseEstimator",
    "DivergenceGuard",
    "FilterNumericalError",
    "InnovationMatchingEstimator",
    "MerweScaledSigmaPoints",
    "NoiseEstimator",
    "SageHusaBank",
    "SageHusaQRBank",
    "SageHusaNoiseEstimator",
    "UKFBank",
    "UnscentedKalmanFilter",
    "chol_solve",
    "cholesky_jitter",
    "floor_eigenvalues",
]
