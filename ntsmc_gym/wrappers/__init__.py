"""Gymnasium wrappers that turn noisy joint measurements into state estimates.

All return ``[q_hat, dq_hat, q_ref, dq_ref, ddq_ref]`` (float32) with their own ``obs_layout``;
:class:`AugmentedUKFObservation` appends ``tau_dist_hat`` (the estimated joint-torque
disturbance, N·m).

For learning agents: :class:`TrackingObservation` (tracking-error features),
:class:`ResidualAction` (residual RL on a base controller), :class:`ActionRepeat` and
:class:`TrackingReward` (the learning reward).
"""

from .augmented import AugmentedUKFObservation
from .base import EstimatorObservation
from .factory import OBSERVERS, make_observer
from .finite_difference import FiniteDifferenceObservation
from .residual import ActionRepeat, ResidualAction, residual_command
from .reward import TrackingReward
from .tracking import TRACKING_KEYS, TrackingConfig, TrackingFeatures, TrackingObservation
from .tuned import TunedCovariances, load_tuned_covariances, save_tuned_covariances
from .ukf_observation import (
    OracleUKFObservation,
    UKFObservation,
    arm_covariances,
    chi2_quantile,
    default_covariances,
)

__all__ = [
    "OBSERVERS",
    "TRACKING_KEYS",
    "ActionRepeat",
    "AugmentedUKFObservation",
    "EstimatorObservation",
    "FiniteDifferenceObservation",
    "OracleUKFObservation",
    "ResidualAction",
    "TrackingConfig",
    "TrackingFeatures",
    "TrackingObservation",
    "TrackingReward",
    "TunedCovariances",
    "UKFObservation",
    "arm_covariances",
    "chi2_quantile",
    "default_covariances",
    "load_tuned_covariances",
    "make_observer",
    "residual_command",
    "save_tuned_covariances",
]
