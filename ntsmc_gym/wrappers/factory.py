"""``make_observer(env, name)``: one entry point for the CLI and the evaluation code."""

from __future__ import annotations

import functools
import os
from collections.abc import Callable
from pathlib import Path

import gymnasium as gym

from .augmented import AugmentedUKFObservation
from .finite_difference import FiniteDifferenceObservation
from .tuned import load_tuned_covariances
from .ukf_observation import OracleUKFObservation, UKFObservation

__all__ = ["OBSERVERS", "make_observer"]

def _none(env: gym.Env, **kwargs) -> gym.Env:
    if kwargs:
        raise ValueError(f"observer 'none' takes no options, got {sorted(kwargs)}")
    return env


#: observer name -> ``factory(env, **options)`` (one registry style, as POLICIES and METHODS)
OBSERVERS: dict[str, Callable[..., gym.Env]] = {
    "none": _none,
    "fd": FiniteDifferenceObservation,
    "fixed": functools.partial(UKFObservation, covariances="fixed"),
    "adaptive": functools.partial(UKFObservation, covariances="adaptive"),
    "oracle": OracleUKFObservation,
    "augmented": AugmentedUKFObservation,
}


def make_observer(env: gym.Env, name: str | os.PathLike = "adaptive", **kwargs) -> gym.Env:
    """Wrap ``env`` with the named state estimator.

    ``"none"`` returns ``env`` unchanged (raw measurements); ``"fd"``
    :class:`FiniteDifferenceObservation`; ``"fixed"`` / ``"adaptive"`` :class:`UKFObservation`;
    ``"oracle"`` :class:`OracleUKFObservation` (analysis only); ``"augmented"``
    :class:`AugmentedUKFObservation` (also estimates the joint-torque disturbance, adds
    ``tau_dist_hat`` to the observation); any other string or path that
    ends in ``.json``: a UKF with those tuned covariances (the augmented UKF with fixed tuned Q and
    R if the file's ``filter`` is ``"augmented"``).  ``kwargs`` go to the wrapper.

    >>> import gymnasium as gym, ntsmc_gym
    >>> env = make_observer(gym.make("ntsmc_gym/ArmTracking-v0"), "fd")
    >>> sorted(env.get_wrapper_attr("task_spec").obs_layout)
    ['ddq_ref', 'dq', 'dq_ref', 'q', 'q_ref']
    >>> env.close()
    """
    if isinstance(name, str) and name in OBSERVERS:
        return OBSERVERS[name](env, **kwargs)
    if isinstance(name, str | os.PathLike) and Path(name).suffix == ".json":
        tuned = load_tuned_covariances(name)  # missing or bad file -> clear error
        if tuned.filter == "augmented":
            return AugmentedUKFObservation(env, covariances="fixed", Q=tuned.Q_diag,
                                           R=tuned.R_diag, **kwargs)
        return UKFObservation(env, covariances=name, **kwargs)
    raise ValueError(f"unknown observer {name!r}: expected one of {list(OBSERVERS)} or a path "
                     "to a tuned-covariance .json file")
