"""Gymnasium wrappers that turn noisy joint measurements into state estimates.

All return ``[q_hat, dq_hat, q_ref, dq_ref, ddq_ref]`` (float32) with their own ``obs_layout``;
:class:`AugmentedUKFObservation` appends ``tau_dist_hat`` (the estimated joint-torque
disturbance, N·m).

Each observer's estimation is one batched core (:mod:`.cores`: :class:`FiniteDifferenceCore`;
:mod:`.ukf_core`: :class:`UKFCore`, :class:`OracleUKFCore`, :class:`AugmentedUKFCore`, on a
:class:`~ntsmc_gym.filters.UKFBank`) with two thin shells: the ``gymnasium.Wrapper`` classes
(one episode, :func:`make_observer`) and :class:`VectorEstimatorObservation` (a vector env of
``B`` episodes, :func:`make_vector_observer`).

For learning agents: :class:`TrackingObservation` (tracking-error features),
:class:`ResidualAction` (residual RL on a base controller), :class:`ActionRepeat` and
:class:`TrackingReward` (the learning reward).
"""

from .augmented import AugmentedUKFObservation
from .base import EstimatorLayout, EstimatorObservation
from .cores import FiniteDifferenceCore, ObserverCore
from .factory import OBSERVER_CORES, OBSERVERS, make_observer, make_vector_observer
from .finite_difference import FiniteDifferenceObservation
from .residual import ActionRepeat, ResidualAction, residual_command
from .reward import TrackingReward
from .tracking import TRACKING_KEYS, TrackingConfig, TrackingFeatures, TrackingObservation
from .tuned import TunedCovariances, load_tuned_covariances, save_tuned_covariances
from .ukf_core import AugmentedUKFCore, OracleUKFCore, UKFCore
from .ukf_observation import (
    OracleUKFObservation,
    UKFObservation,
    arm_covariances,
    chi2_quantile,
    default_covariances,
)
from .vector_observation import VectorEstimatorObservation

__all__ = [
    "OBSERVERS",
    "OBSERVER_CORES",
    "TRACKING_KEYS",
    "ActionRepeat",
    "AugmentedUKFCore",
    "AugmentedUKFObservation",
    "EstimatorLayout",
    "EstimatorObservation",
    "FiniteDifferenceCore",
    "FiniteDifferenceObservation",
    "ObserverCore",
    "OracleUKFCore",
    "OracleUKFObservation",
    "ResidualAction",
    "TrackingConfig",
    "TrackingFeatures",
    "TrackingObservation",
    "TrackingReward",
    "TunedCovariances",
    "UKFCore",
    "UKFObservation",
    "VectorEstimatorObservation",
    "arm_covariances",
    "chi2_quantile",
    "default_covariances",
    "load_tuned_covariances",
    "make_observer",
    "make_vector_observer",
    "residual_command",
    "save_tuned_covariances",
]
