"""Tuning the disturbance-augmented UKF (filter "augmented") and the shipped tuned files."""

from __future__ import annotations

import json

import numpy as np
import pytest

import ntsmc_gym  # noqa: F401 - registers the env id
from ntsmc_gym.apps import tuning as T
from ntsmc_gym.envs import SCENARIOS
from ntsmc_gym.rollout import make_env
from ntsmc_gym.wrappers import (
    AugmentedUKFObservation,
    UKFObservation,
    load_tuned_covariances,
    make_observer,
    save_tuned_covariances,
)

TAU_MAX = (97.6, 186.4, 89.4, 24.2, 20.1, 21.3)
# log10 [Q_q x2, Q_dq x2, d_std x2, R_q x2]
THETA = np.array([-11.0, -12.0, -8.0, -9.0, -3.0, -2.5, -5.0, -4.0])


def test_parameterization_adds_the_disturbance_std_as_a_fraction_of_the_torque_limit() -> None:
    p = T.CovarianceParameterization(6, filter="augmented", torque_limits=TAU_MAX)
    assert p.kinds == ["Q_q", "Q_dq", "d_std", "R_q"] and p.dim == 8
    assert p.names[4] == "log10 d_std[0,1,2]"
    assert p.bounds()[4] == T.DEFAULT_LOG10_BOUNDS["d_std"]
    q, r = p.to_diagonals(THETA)
    assert q.shape == (18,) and r.shape == (6,)
    np.testing.assert_allclose(q[:3], 1e-11)
    np.testing.assert_allclose(q[6:9], 1e-8)
    np.testing.assert_allclose(q[9:12], 1e-9)
    # the random-walk variance of d: (fraction * tau_max)^2, per joint
    np.testing.assert_allclose(q[12:15], (1e-3 * np.array(TAU_MAX[:3])) ** 2)
    np.testing.assert_allclose(q[15:], (10**-2.5 * np.array(TAU_MAX[3:])) ** 2)
    np.testing.assert_allclose(p.from_diagonals(q, r), THETA)
    with pytest.raises(ValueError, match="needs torque_limits"):
        T.CovarianceParameterization(6, filter="augmented")
    with pytest.raises(ValueError, match="filter='kalman'"):
        T.CovarianceParameterization(6, filter="kalman")


def test_tuned_file_filter_kind_is_validated(tmp_path) -> None:
    path = tmp_path / "aug.json"
    save_tuned_covariances(path, np.full(18, 1e-8), np.full(6, 1e-5), scenario="full", cost=0.3,
                           seeds=[1000], robot="puma560", filter="augmented")
    tc = load_tuned_covariances(path)
    assert tc.filter == "augmented" and tc.n_joints == 6 and "filter" not in tc.extra
    assert json.loads(path.read_text())["filter"] == "augmented"
    with pytest.raises(ValueError, match="Q_diag must have 3n entries for filter 'augmented'"):
        save_tuned_covariances(tmp_path / "bad.json", np.full(13, 1e-8), np.full(6, 1e-5),
                               scenario="full", cost=0.3, seeds=[1], robot="puma560",
                               filter="augmented")
    with pytest.raises(ValueError, match="filter must be one of"):
        save_tuned_covariances(tmp_path / "bad.json", np.full(12, 1e-8), np.full(6, 1e-5),
                               scenario="full", cost=0.3, seeds=[1], robot="puma560",
                               filter="particle")
    # make_observer builds the augmented filter with exactly the file's Q and R
    env = make_observer(make_env("puma560", "full", episode_seconds=0.1), str(path))
    assert isinstance(env, AugmentedUKFObservation) and env.mode == "fixed"
    np.testing.assert_allclose(np.diag(env.ukf.Q), tc.Q_diag)
    np.testing.assert_allclose(np.diag(env.ukf.R), tc.R_diag)
    env.close()


@pytest.mark.slow  # a tuning run
def test_tiny_augmented_tuning_improves_on_its_start_and_reproduces_its_cost(tmp_path) -> None:
    out = tmp_path / "aug.json"
    kw = dict(scenario="full", filter="augmented", budget=16, seeds=(1000,),
              episode_seconds=0.4, optimizer_seed=0, n_agents=8)
    res = T.tune_ukf(progress=False, out=str(out), **kw)
    assert res.Q_diag.shape == (18,) and res.optimizer.nfev == 16
    assert res.optimizer.history == sorted(res.optimizer.history, reverse=True)
    episodes = T.record_episodes([1000], "puma560", "full", 0.4)
    param = T.CovarianceParameterization.for_spec(episodes[0].spec, filter="augmented")
    fun = T.UKFTuningCost(episodes, param)
    # better than the centre of the search box (a search that did nothing would not be)
    centre = np.mean(np.array(param.bounds()), axis=1)
    assert res.cost < fun(centre)
    # the written file, replayed through make_observer, scores the reported cost
    assert fun.score(fun.runs(lambda e: make_observer(e, str(out)))) == pytest.approx(
        res.cost, rel=1e-9)
    assert load_tuned_covariances(out).filter == "augmented"


@pytest.mark.parametrize("scenario", sorted(set(SCENARIOS) - {"reaching"}))
def test_shipped_tuned_files_load_run_and_were_tuned_on_training_seeds(scenario: str) -> None:
    path = T.tuned_path("puma560", scenario)
    tc = load_tuned_covariances(path)
    assert tc.filter == "ukf" and tc.scenario == scenario and tc.robot == "puma560"
    assert tc.Q_diag.shape == (12,) and tc.R_diag.shape == (6,)
    assert tc.extra["budget"] >= 400 and tc.extra["cost_kind"] == "rmse"
    # tuning seeds are disjoint from every evaluation seed range the docs use
    assert min(tc.seeds) >= 1000 and set(tc.seeds).isdisjoint(range(9000, 10000))
    env = make_env("puma560", scenario, str(path), episode_seconds=0.1)
    assert isinstance(env, UKFObservation)
    env.reset(seed=0)
    env.step(np.zeros(6))
    np.testing.assert_allclose(np.diag(env.ukf.Q), tc.Q_diag)
    env.close()
