"""``make_observer(env, name)``: one entry point for the CLI and the evaluation code."""

from __future__ import annotations

import os
from pathlib import Path

import gymnasium as gym

from .finite_difference import FiniteDifferenceObservation
from .ukf_observation import OracleUKFObservation, UKFObservation

__all__ = ["OBSERVERS", "make_observer"]

OBSERVERS = ("none", "fd", "fixed", "adaptive", "oracle")


def make_observer(env: gym.Env, name: str | os.PathLike = "adaptive", **kwargs) -> gym.Env:
    """Wrap ``env`` with the named state estimator.

    ``"none"`` returns ``env`` unchanged (raw measurements); ``"fd"``
    :class:`FiniteDifferenceObservation`; ``"fixed"`` / ``"adaptive"`` :class:`UKFObservation`;
    ``"oracle"`` :class:`OracleUKFObservation` (analysis only); any other string or path that
    names an existing ``.json`` file: a UKF with those tuned covariances.  ``kwargs`` go to
    the wrapper.
    """
    if isinstance(name, str) and name in OBSERVERS:
        if name == "none":
            if kwargs:
                raise ValueError(f"observer 'none' takes no options, got {sorted(kwargs)}")
            return env
        if name == "fd":
            return FiniteDifferenceObservation(env, **kwargs)
        if name == "oracle":
            return OracleUKFObservation(env, **kwargs)
        return UKFObservation(env, covariances=name, **kwargs)
    if isinstance(name, str | os.PathLike) and Path(name).suffix == ".json":
        return UKFObservation(env, covariances=name, **kwargs)  # missing file -> clear error
    raise ValueError(f"unknown observer {name!r}: expected one of {list(OBSERVERS)} or a path "
                     "to a tuned-covariance .json file")
