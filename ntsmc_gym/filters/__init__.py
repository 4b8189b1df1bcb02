"""State estimation: scaled sigma points, the UKF and recursive noise statistics (numpy only)."""

from .linalg import FilterNumericalError, chol_solve, cholesky_jitter, floor_eigenvalues
from .noise import InnovationMatchingEstimator, SageHusaNoiseEstimator
from .sigma_points import MerweScaledSigmaPoints
from .ukf import NoiseEstimator, UnscentedKalmanFilter

__all__ = [
    "FilterNumericalError",
    "InnovationMatchingEstimator",
    "MerweScaledSigmaPoints",
    "NoiseEstimator",
    "SageHusaNoiseEstimator",
    "UnscentedKalmanFilter",
    "chol_solve",
    "cholesky_jitter",
    "floor_eigenvalues",
]
