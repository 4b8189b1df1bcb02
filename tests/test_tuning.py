"""UKF covariance tuning with MCSS (ntsmc_gym.apps.tuning): short episodes, tiny budgets."""

from __future__ import annotations

import argparse
import json

import gymnasium as gym
import numpy as np
import pytest

import ntsmc_gym  # noqa: F401 - registers the env id
from ntsmc_gym.apps import tuning as T
from ntsmc_gym.wrappers import UKFObservation, load_tuned_covariances

SECONDS = 0.4
# log10 [Q_q arm, Q_q wrist, Q_dq arm, Q_dq wrist, R_q arm, R_q wrist]
THETA = np.array([-10.0, -10.0, -7.0, -7.0, -5.4, -5.4])


@pytest.fixture(scope="module")
def episodes() -> list[T.EpisodeRecord]:
    return T.record_episodes([0, 1], "puma560", "noise", SECONDS)


def make_cost(episodes, cost: str = "rmse") -> T.UKFTuningCost:
    param = T.CovarianceParameterization(6)
    return T.UKFTuningCost(episodes, "puma560", "noise", SECONDS, param, cost)


def test_parameterization_groups_and_round_trip() -> None:
    p = T.CovarianceParameterization(6)
    assert p.group_indices() == [[0, 1, 2], [3, 4, 5]]
    assert p.dim == 6 and len(p.bounds()) == 6
    q, r = p.to_diagonals(THETA)
    assert q.shape == (12,) and r.shape == (6,)
    np.testing.assert_allclose(q[:3], 1e-10)
    np.testing.assert_allclose(q[6:9], 1e-7)
    np.testing.assert_allclose(r, 10**-5.4)
    np.testing.assert_allclose(p.from_diagonals(q, r), THETA)
    pv = T.CovarianceParameterization(6, measures_velocity=True, groups="joint")
    assert pv.dim == 24 and pv.to_diagonals(np.zeros(24))[1].shape == (12,)
    with pytest.raises(ValueError, match="groups="):
        T.CovarianceParameterization(6, groups=((0, 1), (1, 2, 3, 4, 5)))
    with pytest.raises(ValueError, match=r"shape \(6,\)"):
        p.to_diagonals(np.zeros(5))


def test_recorded_episodes_are_deterministic(episodes) -> None:
    again = T.record_episodes([0], "puma560", "noise", SECONDS)
    np.testing.assert_array_equal(again[0].obs, episodes[0].obs)
    np.testing.assert_array_equal(again[0].actions, episodes[0].actions)
    assert episodes[0].n_steps == round(SECONDS * 500)
    assert not episodes[0].terminated.any()  # the data controller keeps the arm in range


def test_cost_is_deterministic_for_a_decision_vector(episodes) -> None:
    cost = make_cost(episodes)
    a = cost(THETA)
    b = cost(THETA)
    c = make_cost(T.record_episodes([0, 1], "puma560", "noise", SECONDS))(THETA)
    assert np.isfinite(a) and 0 < a < 1  # better than the naive estimators
    assert a == b == c
    assert cost(THETA + np.array([0, 0, 0, 0, 2.0, 2.0])) != a


def test_rmse_cost_prefers_sensible_covariances(episodes) -> None:
    cost = make_cost(episodes)
    sensible = cost(THETA)
    r_too_small = cost(THETA + np.array([0, 0, 0, 0, -3.0, -3.0]))  # trusts noisy z blindly
    assert sensible < r_too_small


def test_nis_cost_path(episodes) -> None:
    cost = make_cost(episodes, "nis")
    good = cost(THETA)
    # R 1000x too small: innovations look huge relative to S, NIS >> dim z
    bad = cost(THETA + np.array([0, 0, 0, 0, -3.0, -3.0]))
    assert 0 <= good < bad
    runs = cost.runs(cost.factory(THETA))
    manual = abs(np.mean([m["mean_nis"] for m in runs]) - 6)
    assert good == pytest.approx(manual)


def test_diverged_run_gets_large_finite_cost(episodes) -> None:
    class NaNEstimator(gym.Wrapper):
        def __init__(self, env):
            super().__init__(env)
            n = 6
            self.obs_layout = {
                k: slice(i * n, (i + 1) * n)
                for i, k in enumerate(("q", "dq", "q_ref", "dq_ref", "ddq_ref"))
            }

        def reset(self, **kw):
            obs, info = self.env.reset(**kw)
            return np.full(30, np.nan), info

        def step(self, action):
            _, r, te, tr, info = self.env.step(action)
            return np.full(30, np.nan), r, te, tr, info

    cost = make_cost(episodes)
    metrics = cost.runs(NaNEstimator)
    assert all(m["diverged"] for m in metrics)
    assert cost.score(metrics) == T.DIVERGED_COST
    assert np.isfinite(T.DIVERGED_COST)


def test_tiny_tuning_run_writes_loadable_json(tmp_path) -> None:
    out = tmp_path / "tuned.json"
    res = T.tune_ukf(
        scenario="noise",
        budget=12,
        seeds=[3],
        cost="rmse",
        robot="puma560",
        episode_seconds=0.3,
        workers=1,
        progress=False,
        out=str(out),
        seed=1,
    )
    data = json.loads(out.read_text())
    for key in ("Q_diag", "R_diag", "scenario", "cost", "seeds", "robot", "budget"):
        assert key in data
    assert data["seeds"] == [3] and data["scenario"] == "noise" and data["robot"] == "puma560"
    assert data["budget"] == 12 and data["cost"] == pytest.approx(res.cost)
    tc = load_tuned_covariances(out)
    np.testing.assert_allclose(tc.Q_diag, res.Q_diag)
    assert res.optimizer.nfev == 12
    # bounds of the search box respected
    lo, hi = np.array(T.CovarianceParameterization(6).bounds()).T
    assert np.all(res.theta >= lo) and np.all(res.theta <= hi)
    # the UKF wrapper loads the file and runs
    env = UKFObservation(
        gym.make("ntsmc_gym/ArmTracking-v0", scenario="noise", episode_seconds=0.1),
        covariances=str(out),
    )
    obs, _ = env.reset(seed=0)
    obs, *_ = env.step(np.zeros(6))
    assert np.all(np.isfinite(obs))
    np.testing.assert_allclose(np.diag(env.ukf.Q), tc.Q_diag)
    env.close()


def test_parallel_tuning_identical_to_serial() -> None:
    kw = dict(budget=12, seeds=[0], episode_seconds=0.2, progress=False, seed=2, n_agents=6)
    serial = T.tune_ukf(workers=1, **kw)
    parallel = T.tune_ukf(workers=2, **kw)
    np.testing.assert_array_equal(serial.theta, parallel.theta)
    assert serial.cost == parallel.cost


def test_cli_wiring(tmp_path, capsys) -> None:
    parser = argparse.ArgumentParser()
    T.add_cli_arguments(parser)
    out = tmp_path / "cli.json"
    args = parser.parse_args(
        [
            "--scenario",
            "noise",
            "--budget",
            "6",
            "--out",
            str(out),
            "--cost",
            "nis",
            "--workers",
            "1",
            "--seed",
            "0",
            "--episode-seconds",
            "0.2",
            "--episode-seeds",
            "5",
            "--no-progress",
        ]
    )
    assert T.run_from_args(args) == 0
    data = load_tuned_covariances(out)
    assert data.extra["cost_kind"] == "nis" and data.seeds == (5,)
    assert "best nis cost" in capsys.readouterr().out


def test_bad_arguments() -> None:
    with pytest.raises(ValueError, match="cost='mse'"):
        T.tune_ukf(cost="mse", budget=8, progress=False)
    with pytest.raises(ValueError, match="budget=2"):
        T.tune_ukf(budget=2, progress=False)
    with pytest.raises(ValueError, match="seeds"):
        T.tune_ukf(seeds=[], progress=False)


def test_compare_estimators_smoke(tmp_path) -> None:
    path = tmp_path / "t.json"
    q, r = T.CovarianceParameterization(6).to_diagonals(THETA)
    from ntsmc_gym.wrappers import save_tuned_covariances

    save_tuned_covariances(path, q, r, scenario="noise", cost=0.1, seeds=[0], robot="puma560")
    res = T.compare_estimators(str(path), seeds=[50], episode_seconds=0.3)
    assert {
        "MCSS-tuned",
        "oracle (true R, default Q)",
        "adaptive (Sage-Husa R)",
        "tuned Q,R x100",
    } <= set(res)
    assert all(np.isfinite(v["rmse_q"]) for v in res.values())
    # the tuned filter beats the raw measurement on position
    assert res["MCSS-tuned"]["rmse_q"] < res["raw q / low-passed FD dq"]["rmse_q"]
    table = T.comparison_table(res)
    assert "| MCSS-tuned |" in table and "cost / oracle" in table


def test_committed_tuned_file_loads() -> None:
    path = T.tuned_path("puma560", "noise")
    tc = load_tuned_covariances(path)
    assert tc.Q_diag.shape == (12,) and tc.R_diag.shape == (6,)
    assert tc.robot == "puma560" and tc.scenario == "noise" and tc.extra["cost_kind"] == "rmse"
    # held-out seeds only in the evaluation: tuning seeds recorded in the file
    assert set(tc.seeds).isdisjoint(range(100, 110))
