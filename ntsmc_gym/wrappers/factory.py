"""``make_observer(env, name)`` / ``make_vector_observer(venv, name)``: one entry point each for
the one-episode and the vector state observers (the same names and options)."""

from __future__ import annotations

import functools
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
from gymnasium.vector import VectorEnv

from .augmented import AugmentedUKFObservation
from .cores import FiniteDifferenceCore
from .finite_difference import FiniteDifferenceObservation
from .tuned import load_tuned_covariances
from .ukf_core import AugmentedUKFCore, OracleUKFCore, UKFCore
from .ukf_observation import OracleUKFObservation, UKFObservation
from .vector_observation import CoreFactory, VectorEstimatorObservation

__all__ = ["OBSERVERS", "OBSERVER_CORES", "make_observer", "make_vector_observer"]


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
    "adaptive-qr": functools.partial(UKFObservation, covariances="adaptive", adapt="QR",
                                     guard=True),
    "oracle": OracleUKFObservation,
    "augmented": AugmentedUKFObservation,
}

#: observer name -> batched core ``factory(spec, batch, **options)`` (the vector observers)
OBSERVER_CORES: dict[str, Callable[..., Any]] = {
    "fd": FiniteDifferenceCore,
    "fixed": functools.partial(UKFCore, covariances="fixed"),
    "adaptive": functools.partial(UKFCore, covariances="adaptive"),
    "adaptive-qr": functools.partial(UKFCore, covariances="adaptive", adapt="QR", guard=True),
    "oracle": OracleUKFCore,
    "augmented": AugmentedUKFCore,
}


def _is_tuned_file(name: object) -> bool:
    return isinstance(name, str | os.PathLike) and Path(name).suffix == ".json"


def _unknown(name: object) -> ValueError:
    return ValueError(f"unknown observer {name!r}: expected one of {list(OBSERVERS)} or a path "
                      "to a tuned-covariance .json file")


def make_observer(env: gym.Env, name: str | os.PathLike = "adaptive", **kwargs) -> gym.Env:
    """Wrap ``env`` with the named state estimator.

    ``"none"`` returns ``env`` unchanged (raw measurements); ``"fd"``
    :class:`FiniteDifferenceObservation`; ``"fixed"`` / ``"adaptive"`` :class:`UKFObservation`
    (``"adaptive-qr"``: with Sage and Husa's Q and R, ``adapt="QR"``);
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
    if _is_tuned_file(name):
        tuned = load_tuned_covariances(name)  # missing or bad file -> clear error
        if tuned.filter == "augmented":
            return AugmentedUKFObservation(env, covariances="fixed", Q=tuned.Q_diag,
                                           R=tuned.R_diag, **kwargs)
        return UKFObservation(env, covariances=name, **kwargs)
    raise _unknown(name)


def _core_factory(name: str | os.PathLike, kwargs: dict[str, Any]) -> CoreFactory:
    """``factory(spec, batch)`` of the named observer's core with ``kwargs``."""
    if isinstance(name, str) and name in OBSERVER_CORES:
        return functools.partial(OBSERVER_CORES[name], **kwargs)
    if _is_tuned_file(name):
        tuned = load_tuned_covariances(name)
        if tuned.filter == "augmented":
            return functools.partial(AugmentedUKFCore, covariances="fixed", Q=tuned.Q_diag,
                                     R=tuned.R_diag, **kwargs)
        return functools.partial(UKFCore, covariances=name, **kwargs)
    raise _unknown(name)


def make_vector_observer(venv: VectorEnv, name: str | os.PathLike = "adaptive",
                         **kwargs) -> VectorEnv:
    """Wrap the vector env ``venv`` (B episodes in lockstep) with the named state estimator,
    one batched core for all rows (:class:`VectorEstimatorObservation`): the names and
    options of :func:`make_observer`, ``"none"`` returns ``venv``. Row ``i`` of the result
    equals the one-episode observer on episode ``i`` bit for bit.

    ``noise_estimator=`` (a custom single-filter estimator) is refused: the vector observers
    estimate R with the built-in batched Sage-Husa (option ``b``).

    Raises:
        ValueError: an unknown name, a bad option or option value, ``venv`` not a vector env
            of ``ntsmc_gym/ArmTracking-v0``.
    """
    if not isinstance(venv, VectorEnv):
        raise ValueError(f"venv must be a gymnasium.vector.VectorEnv, got {type(venv).__name__}"
                         " (make_observer wraps one env)")
    if isinstance(name, str) and name == "none":
        if kwargs:
            raise ValueError(f"observer 'none' takes no options, got {sorted(kwargs)}")
        return venv
    if kwargs.get("noise_estimator") is not None:
        raise ValueError(f"noise_estimator={kwargs['noise_estimator']!r} is a single-filter "
                         "estimator: the vector observers take only the built-in Sage-Husa R "
                         "(option b); use make_observer for a custom one")
    return VectorEstimatorObservation(venv, _core_factory(name, kwargs), name=str(name))
