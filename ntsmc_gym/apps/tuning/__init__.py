"""Offline tuning: UKF noise covariances (MCSS) and controller gains."""

from .ukf import *  # noqa: F403
from .ukf import __all__  # noqa: F401
