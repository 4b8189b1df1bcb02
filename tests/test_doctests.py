"""The examples in the docstrings run and show what they claim."""

from __future__ import annotations

import doctest
import importlib

import pytest

MODULES = [
    "ntsmc_gym.spec",
    "ntsmc_gym.rollout",
    "ntsmc_gym.atomic",
    "ntsmc_gym.envs.scenarios",
    "ntsmc_gym.wrappers.factory",
    "ntsmc_gym.wrappers.finite_difference",
    "ntsmc_gym.wrappers.ukf_observation",
    "ntsmc_gym.wrappers.augmented",
    "ntsmc_gym.wrappers.reward",
    "ntsmc_gym.wrappers.tracking",
    "ntsmc_gym.apps.jobs",
    "ntsmc_gym.apps.outputs",
    "ntsmc_gym.apps.evaluation.stats",
    "ntsmc_gym.apps.evaluation.plots",
    "ntsmc_gym.apps.training.paths",
    "ntsmc_gym.apps.tuning.parameterization",
]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0, f"{name} has no examples"
    assert result.failed == 0
