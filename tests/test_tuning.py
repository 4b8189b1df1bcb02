"""UKF covariance tuning (ntsmc_gym.apps.tuning) and its commands: short episodes, tiny budgets."""

from __future__ import annotations

import argparse
import json

import gymnasium as gym
import numpy as np
import pytest

import ntsmc_gym  # noqa: F401 - registers the env id
from ntsmc_gym.apps import tuning as T
from ntsmc_gym.apps.commands import compare_estimators as compare_cmd
from ntsmc_gym.apps.commands import tune_ukf as tune_cmd
from ntsmc_gym.apps.errors import UserError
from ntsmc_gym.rollout import make_env
from ntsmc_gym.spec import task_spec
from ntsmc_gym.wrappers import UKFObservation, load_tuned_covariances, save_tuned_covariances

SECONDS = 0.4
# log10 [Q_q arm, Q_q wrist, Q_dq arm, Q_dq wrist, R_q arm, R_q wrist]
THETA = np.array([-10.0, -10.0, -7.0, -7.0, -5.4, -5.4])


@pytest.fixture(scope="module")
def episodes() -> list[T.EpisodeRecord]:
    return T.record_episodes([0, 1], "puma560", "noise", SECONDS)


def make_cost(episodes, cost: str = "rmse") -> T.UKFTuningCost:
    return T.UKFTuningCost(episodes, T.CovarianceParameterization(6), cost)


def parse(module, argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    module.add_arguments(parser)
    return parser.parse_args(argv)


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


def test_recording_is_computed_torque_on_low_passed_finite_differences(episodes) -> None:
    ep = episodes[0]
    again = T.record_episodes([0], "puma560", "noise", SECONDS)[0]
    np.testing.assert_array_equal(again.obs, ep.obs)
    np.testing.assert_array_equal(again.actions, ep.actions)
    assert ep.n_steps == round(SECONDS * 500) and not ep.terminated
    spec = ep.spec
    assert "dq" not in spec.obs_layout  # raw measurements, not the FD observation
    # the recorded applied torque is the clipped action times the limits
    np.testing.assert_allclose(ep.info["tau"][1:], np.clip(ep.actions, -1, 1) * spec.torque_limits,
                               rtol=1e-6)
    # the naive velocity is the 20 Hz first-order low-pass of the finite difference of z
    beta = 1.0 - np.exp(-2.0 * np.pi * T.DATA_CUTOFF_HZ * spec.control_dt)
    z, v = ep.z, np.zeros(6)
    expected = [v]
    for k in range(1, z.shape[0]):
        v = v + beta * ((z[k] - z[k - 1]) / spec.control_dt - v)
        expected.append(v)
    np.testing.assert_allclose(ep.dq_fd, np.array(expected), atol=1e-4)
    # and the action is computed torque with omega = 8 rad/s, zeta = 1 on (z, dq_fd)
    model = spec.nominal_model()
    lay = spec.obs_layout
    k = 50
    o = ep.obs[k].astype(float)
    acc = (o[lay["ddq_ref"]] - 64.0 * (z[k] - o[lay["q_ref"]])
           - 16.0 * (ep.dq_fd[k] - o[lay["dq_ref"]]))
    tau = model.inverse_dynamics(z[k][None], ep.dq_fd[k][None], acc[None])[0]
    np.testing.assert_allclose(ep.actions[k], np.clip(tau / spec.torque_limits, -1, 1),
                               atol=1e-4)


def test_replay_env_plays_back_and_publishes_only_the_contract(episodes) -> None:
    ep = episodes[0]
    replay = T.ReplayEnv(ep)
    assert task_spec(replay) is ep.spec
    for attr in ("robot", "nominal_model", "action_to_torque", "obs_layout", "config",
                 "episode"):
        assert not hasattr(replay, attr)
    obs, info = replay.reset(seed=123)
    np.testing.assert_array_equal(obs, ep.obs[0])
    for k in range(ep.n_steps):
        obs, reward, term, trunc, info = replay.step(np.full(6, 0.7))  # the action is ignored
        np.testing.assert_array_equal(obs, ep.obs[k + 1])
        np.testing.assert_array_equal(info["tau"], ep.info["tau"][k + 1])
        assert reward == ep.rewards[k]
        assert term is False and trunc is (k == ep.n_steps - 1)
    with pytest.raises(RuntimeError, match="over"):
        replay.step(np.zeros(6))
    # a UKF on the replay sees what it would have seen live: it beats the raw measurement
    run = T.replay_estimator(ep, lambda e: UKFObservation(e, covariances="fixed"))
    assert run["nis"].shape == (ep.n_steps,) and not run["diverged"]
    err_ukf = np.sqrt(np.mean((run["q_hat"] - ep.q) ** 2))
    err_raw = np.sqrt(np.mean((ep.z - ep.q) ** 2))
    assert err_ukf < 0.8 * err_raw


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
    r_too_small = cost(THETA + np.array([0, 0, 0, 0, -3.0, -3.0]))  # trusts noisy z blindly
    assert cost(THETA) < r_too_small


def test_nis_cost_path(episodes) -> None:
    cost = make_cost(episodes, "nis")
    good = cost(THETA)
    # R 1000x too small: innovations look huge relative to S, NIS >> dim z
    bad = cost(THETA + np.array([0, 0, 0, 0, -3.0, -3.0]))
    assert 0 <= good < bad
    # independent: the mean of yᵀ S⁻¹ y over every update, replayed through a fixed UKF whose
    # diagonals are built here from the decision vector (groups: joints 0-2, 3-5)
    for theta, value in ((THETA, good), (THETA + np.array([0, 0, 0, 0, -3.0, -3.0]), bad)):
        assert value == pytest.approx(abs(_mean_nis_by_hand(episodes, theta) - 6.0), rel=1e-9)
    assert bad > 50  # R 1000x too small: NIS far above dim z = 6


def _mean_nis_by_hand(episodes, theta) -> float:
    q_pos, q_vel, r = np.empty(6), np.empty(6), np.empty(6)
    for group, (iq, iv, ir) in ((slice(0, 3), (0, 2, 4)), (slice(3, 6), (1, 3, 5))):
        q_pos[group], q_vel[group], r[group] = 10.0 ** theta[[iq, iv, ir]]
    values = []
    for ep in episodes:
        est = UKFObservation(T.ReplayEnv(ep), covariances="fixed",
                             Q=np.concatenate([q_pos, q_vel]), R=r)
        est.reset(seed=ep.seed)
        for action in ep.actions:
            est.step(action)
            y, s = est.ukf.y, est.ukf.S
            values.append(float(y @ np.linalg.solve(s, y)))
    return float(np.mean(values))


def test_diverged_run_gets_large_finite_cost(episodes) -> None:
    class NaNEstimator(gym.Wrapper):
        def __init__(self, env):
            super().__init__(env)
            n = 6
            layout = {k: slice(i * n, (i + 1) * n)
                      for i, k in enumerate(("q", "dq", "q_ref", "dq_ref", "ddq_ref"))}
            self.task_spec = task_spec(env).with_layout(layout, 5 * n)

        def reset(self, **kw):
            _, info = self.env.reset(**kw)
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
    res = T.tune_ukf(scenario="noise", budget=12, seeds=(3,), cost="rmse", robot="puma560",
                     episode_seconds=0.3, optimizer_seed=1, progress=False, out=str(out))
    data = json.loads(out.read_text())
    assert data["seeds"] == [3] and data["scenario"] == "noise" and data["robot"] == "puma560"
    assert data["budget"] == 12 and data["cost"] == pytest.approx(res.cost)
    assert data["optimizer"] == "mcss" and data["optimizer_seed"] == 1
    tc = load_tuned_covariances(out)
    np.testing.assert_allclose(tc.Q_diag, res.Q_diag)
    assert res.optimizer.nfev == 12
    lo, hi = np.array(T.CovarianceParameterization(6).bounds()).T
    assert np.all(res.theta >= lo) and np.all(res.theta <= hi)
    # the reported cost is the cost of the written covariances on the same episodes
    again = T.UKFTuningCost(T.record_episodes([3], "puma560", "noise", 0.3),
                            T.CovarianceParameterization(6))
    fun = again.score(again.runs(lambda e: UKFObservation(e, covariances=str(out))))
    assert fun == pytest.approx(res.cost, rel=1e-9)
    assert list(data["decision_vector"].values()) == pytest.approx(list(res.theta), rel=1e-12)


@pytest.mark.slow
def test_parallel_tuning_identical_to_serial() -> None:
    kw = dict(budget=8, seeds=(0,), episode_seconds=0.2, optimizer_seed=2, n_agents=4)
    serial = T.tune_ukf(workers=1, progress=False, **kw)
    parallel = T.tune_ukf(workers=2, progress=False, **kw)
    assert serial.optimizer.nfev == parallel.optimizer.nfev == 8
    np.testing.assert_array_equal(serial.theta, parallel.theta)
    assert serial.cost == parallel.cost
    assert serial.optimizer.history == parallel.optimizer.history


def test_tune_ukf_command(tmp_path, capsys) -> None:
    out = tmp_path / "cli.json"
    args = parse(tune_cmd, ["--scenario", "noise", "--budget", "6", "--out", str(out), "--cost",
                            "nis", "--method", "css", "--optimizer-seed", "0",
                            "--episode-seconds", "0.2",
                            "--episode-seeds", "5", "--no-progress"])
    assert tune_cmd.run(args) == 0
    data = load_tuned_covariances(out)
    assert data.extra["cost_kind"] == "nis" and data.seeds == (5,)
    assert data.extra["optimizer"] == "css"
    assert "best nis cost" in capsys.readouterr().out


@pytest.mark.parametrize("argv, message", [
    (["--scenario", "windy"], "unknown scenario"),
    (["--episode-seeds", "1", "1"], "distinct"),
    (["--robot", "nope"], "nope"),
])
def test_tune_ukf_command_rejects_bad_input_before_work(argv, message, tmp_path) -> None:
    out = tmp_path / "never.json"
    args = parse(tune_cmd, [*argv, "--out", str(out), "--no-progress"])
    with pytest.raises(UserError, match=message):
        tune_cmd.run(args)
    assert not out.exists()


@pytest.mark.parametrize("argv", [["--episode-seconds", "0"], ["--workers", "0"],
                                  ["--optimizer-seed", "-1"], ["--episode-seeds", "1,x"],
                                  ["--method", "nelder-mead"], ["--budget", "2"]])
def test_tune_ukf_syntax_errors_exit_2(argv) -> None:
    with pytest.raises(SystemExit) as exc:
        parse(tune_cmd, argv)
    assert exc.value.code == 2


def test_bad_config_values() -> None:
    with pytest.raises(ValueError, match="cost='mse'"):
        T.UKFTuningConfig(cost="mse")
    with pytest.raises(ValueError, match="seeds must not be empty"):
        T.UKFTuningConfig(seeds=())
    with pytest.raises(ValueError, match="method='nelder-mead'"):
        T.UKFTuningConfig(method="nelder-mead")
    with pytest.raises(ValueError, match="seeds must be integers"):
        T.UKFTuningConfig(seeds=(-1,))


@pytest.fixture(scope="module")
def tuned_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("tuned") / "t.json"
    q, r = T.CovarianceParameterization(6).to_diagonals(THETA)
    save_tuned_covariances(path, q, r, scenario="noise", cost=0.1, seeds=[0], robot="puma560")
    return path


@pytest.mark.slow  # end-to-end command
def test_compare_estimators_command(tuned_file, tmp_path, capsys) -> None:
    out = tmp_path / "table.json"
    args = parse(compare_cmd, ["--tuned", str(tuned_file), "--episode-seeds", "50",
                               "--episode-seconds", "0.3", "--also", f"copy={tuned_file}",
                               "--out", str(out)])
    assert compare_cmd.run(args) == 0
    printed = capsys.readouterr().out
    assert "| MCSS-tuned |" in printed and "| copy |" in printed and "cost / oracle" in printed
    rows = json.loads(out.read_text())["rows"]
    assert {"MCSS-tuned", "oracle (true R, default Q)", "adaptive (Sage-Husa R)",
            "tuned Q,R x100", "copy", T.NAIVE_ROW} <= set(rows)
    # the same file gives the same row; the tuned filter beats the raw measurement
    assert rows["copy"] == rows["MCSS-tuned"]
    assert rows["MCSS-tuned"]["rmse_q"] < rows[T.NAIVE_ROW]["rmse_q"]
    assert rows[T.NAIVE_ROW]["cost_rmse"] == pytest.approx(1.0)
    md = tmp_path / "table.md"
    assert compare_cmd.run(parse(compare_cmd, ["--tuned", str(tuned_file), "--episode-seeds", "51",
                                               "--episode-seconds", "0.1", "--out",
                                               str(md)])) == 0
    assert md.read_text().startswith("| estimator |")


@pytest.mark.parametrize("argv, message", [
    (["--also", "nameonly"], "NAME=PATH"),
    (["--also", "x=missing.json"], "not found"),
    (["--episode-seeds", "3", "3"], "distinct"),
])
def test_compare_estimators_command_rejects_bad_input(argv, message, tuned_file,
                                                      tmp_path) -> None:
    out = tmp_path / "never.md"
    args = parse(compare_cmd, ["--tuned", str(tuned_file), *argv, "--out", str(out)])
    with pytest.raises(UserError, match=message):
        compare_cmd.run(args)
    assert not out.exists()


def test_compare_rejects_a_file_of_another_size(tmp_path) -> None:
    path = tmp_path / "small.json"
    save_tuned_covariances(path, np.ones(4) * 1e-8, np.ones(2) * 1e-6, scenario="noise",
                           cost=0.1, seeds=[0], robot="puma560")
    args = parse(compare_cmd, ["--tuned", str(path), "--episode-seeds", "1"])
    with pytest.raises(UserError, match="Q_diag has 4 entries"):
        compare_cmd.run(args)


def test_committed_tuned_file_loads_and_runs() -> None:
    path = T.tuned_path("puma560", "noise")
    tc = load_tuned_covariances(path)
    assert tc.Q_diag.shape == (12,) and tc.R_diag.shape == (6,)
    assert tc.robot == "puma560" and tc.scenario == "noise" and tc.extra["cost_kind"] == "rmse"
    # held-out seeds only in the evaluation: tuning seeds recorded in the file
    assert set(tc.seeds).isdisjoint(range(100, 110))
    env = make_env("puma560", "noise", str(path), episode_seconds=0.1)
    obs, info = env.reset(seed=0)
    for _ in range(20):
        obs, *_, info = env.step(np.zeros(6))
    # the tuned filter estimates the truth to about the noise level (1-3 mrad), not garbage
    assert np.max(np.abs(obs[:6] - info["q"])) < 0.01
    assert isinstance(env, UKFObservation)
    np.testing.assert_allclose(np.diag(env.ukf.Q), tc.Q_diag)
    env.close()
