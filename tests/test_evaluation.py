"""Evaluation: metric definitions, runner determinism, serial == parallel, SB3 checkpoints."""

from __future__ import annotations

import json
import math
import zipfile

import numpy as np
import pytest

from ntsmc_gym.apps.evaluation import (
    CSV_COLUMNS,
    EpisodeTask,
    EvalSettings,
    SB3Predictor,
    chattering,
    check_checkpoint,
    control_effort,
    episode_metrics,
    make_env,
    make_predictor,
    max_abs_error,
    rmse,
    rmse_per_joint,
    run_task,
    run_tasks,
    settling_time,
    validate_policy_name,
    write_csv,
    write_json,
)
from ntsmc_gym.rollout import EpisodeTrace, rollout

SHORT = EvalSettings(episode_seconds=0.2)
METRIC_KEYS = [c for c in CSV_COLUMNS
               if c not in ("policy", "scenario", "seed", "step_time_us", "gains")]


# ------------------------------------------------------------------ metrics by hand
def test_rmse_max_per_joint_by_hand():
    e = np.array([[0.1, -0.2], [0.0, 0.0], [0.3, 0.1]])
    assert rmse(e) == pytest.approx(math.sqrt((0.01 + 0.04 + 0.09 + 0.01) / 6))
    np.testing.assert_allclose(rmse_per_joint(e), [math.sqrt(0.10 / 3), math.sqrt(0.05 / 3)])
    assert max_abs_error(e) == pytest.approx(0.3)


def test_settling_time_by_hand():
    dt = 0.01
    e = np.array([0.5, 0.02, 0.005, 0.02, 0.001, 0.0])[:, None]
    assert settling_time(e, dt, delta=0.01) == pytest.approx(4 * dt)  # last exit at index 3
    assert settling_time(np.zeros((5, 2)), dt) == 0.0
    late = np.array([0.0, 0.0, 0.05])[:, None]
    assert settling_time(late, dt, cap=False) == math.inf
    assert settling_time(late, dt) == pytest.approx(2 * dt)  # capped at the duration
    # the band applies to every joint: joint 2 keeps it unsettled until index 2
    two = np.array([[0.0, 0.5], [0.0, 0.5], [0.0, 0.0], [0.0, 0.0]])
    assert settling_time(two, dt) == pytest.approx(2 * dt)


def test_effort_and_chattering_by_hand():
    tau = np.array([[1.0, 2.0], [3.0, -1.0]])
    assert control_effort(tau, 0.1) == pytest.approx((1 + 4 + 9 + 1) * 0.1)
    tau = np.array([[0.0, 0.0], [1.0, -1.0], [0.0, 0.0]])
    assert chattering(tau, 0.5) == pytest.approx(4.0 / (3 * 0.5))
    assert chattering(np.ones((1, 3)), 0.5) == 0.0


@pytest.mark.parametrize("call", [
    lambda: rmse(np.array([[np.nan, 0.0]])),
    lambda: rmse(np.zeros((0, 2))),
    lambda: control_effort(np.ones((2, 2)), 0.0),
    lambda: settling_time(np.ones((2, 2)), 0.1, delta=-1.0),
])
def test_metrics_reject_bad_input(call):
    with pytest.raises(ValueError):
        call()


def _trace(e: np.ndarray, tau: np.ndarray, planned: int, terminated: bool) -> EpisodeTrace:
    t = np.arange(e.shape[0]) * 0.1
    z = np.zeros_like(e)
    T = tau.shape[0]
    return EpisodeTrace(policy="p", scenario="s", seed=0, dt=0.1, t=t, obs=e + 0.01,
                        actions=np.zeros_like(tau), q=e, dq=z, q_ref=z.copy(), dq_ref=z.copy(),
                        q_hat=e + 0.01, dq_hat=None, tau=tau, rewards=np.zeros(T), s=None,
                        step_us=np.ones(T), planned_steps=planned, terminated=terminated,
                        termination="joint_limit")


def test_terminated_episode_holds_last_error_to_planned_end():
    e = np.array([[0.0], [0.2]])
    tau = np.ones((1, 1))
    m = episode_metrics(_trace(e, tau, planned=3, terminated=True))
    # samples 0, 0.2 + two held samples of 0.2 -> rmse sqrt(3*0.04/4)
    assert m["rmse"] == pytest.approx(math.sqrt(3 * 0.04 / 4))
    assert m["terminated"] and not m["settled"]
    assert m["settling_time"] == pytest.approx(3 * 0.1)
    assert m["est_rmse_q"] == pytest.approx(0.01)
    assert math.isnan(m["est_rmse_dq"])  # no velocity estimate in this trace


# ------------------------------------------------------------------ runner
def _metrics(task: EpisodeTask) -> dict:
    m, _ = run_task(task)
    return {k: ("nan" if isinstance(m[k], float) and math.isnan(m[k]) else m[k])
            for k in METRIC_KEYS}


def test_same_seed_same_metrics_and_seed_matters():
    a = _metrics(EpisodeTask("nn-ntsmc", "full", 3, SHORT))
    b = _metrics(EpisodeTask("nn-ntsmc", "full", 3, SHORT))
    c = _metrics(EpisodeTask("nn-ntsmc", "full", 4, SHORT))
    assert a == b
    assert a != c
    assert a["rmse_steady"] == "nan"  # a 0.2 s episode has no steady window (t >= 1 s)
    assert a["terminated"] is False and a["steps"] == 100
    # real values (a non-finite error would become the sentinel pi, which isfinite accepts)
    assert 1e-4 < a["rmse"] <= a["max_abs_error"] < 0.05
    assert a["rmse_transient"] == pytest.approx(a["rmse"], rel=0.5)
    assert 0 < a["est_rmse_q"] < 0.01 and 0 < a["est_rmse_dq"] < 1.0
    assert 0 < a["effort"] and 0 <= a["chattering"]


@pytest.mark.slow
def test_serial_equals_parallel():
    tasks = [EpisodeTask(p, sc, s, SHORT) for p in ("pd", "nn-ntsmc")
             for sc, s in (("noise", 0), ("full", 1))]
    def clean(m):
        return {k: ("nan" if isinstance(m[k], float) and math.isnan(m[k]) else m[k])
                for k in METRIC_KEYS}

    serial = [clean(m) for m, _ in run_tasks(tasks, workers=1)]
    parallel = [clean(m) for m, _ in run_tasks(tasks, workers=2)]
    assert serial == parallel


def test_trace_records_truth_estimate_torque_and_sliding_variable():
    env = make_env("full", SHORT)
    try:
        pol = make_predictor("ntsmc", env)
        tr = rollout(env, pol, 0, policy="ntsmc", scenario="full")
    finally:
        env.close()
    steps = int(round(0.2 * 500))
    assert tr.tau.shape == (steps, 6) and tr.q.shape == (steps + 1, 6)
    assert tr.q_hat is not None and tr.dq_hat is not None
    assert tr.s is not None and tr.s.shape == (steps, 6)
    # the estimate is near the truth (noise std 1-3 mrad), yet not the truth itself
    err = np.sqrt(np.mean((tr.q_hat - tr.q) ** 2))
    assert 1e-5 < err < 3e-3
    assert np.sqrt(np.mean((tr.dq_hat[50:] - tr.dq[50:]) ** 2)) < 0.5
    np.testing.assert_allclose(tr.t[1] - tr.t[0], 1 / 500)


def test_unknown_policy_is_a_clear_error():
    with pytest.raises(ValueError, match="unknown policy 'nope'"):
        validate_policy_name("nope")
    with pytest.raises(ValueError, match="unknown scenario"):
        make_env("windy", SHORT)


# ------------------------------------------------------------------ files
def test_csv_has_exact_columns_and_json_has_no_nan(tmp_path):
    row = {c: 1.0 for c in CSV_COLUMNS} | {"policy": "pd", "scenario": "full", "seed": 0,
                                          "est_rmse_dq": float("nan")}
    write_csv([row], tmp_path / "r.csv")
    lines = (tmp_path / "r.csv").read_text().splitlines()
    assert lines[0] == ",".join(CSV_COLUMNS)
    write_json({"x": float("nan"), "y": [float("inf"), 1.0]}, tmp_path / "r.json")
    text = (tmp_path / "r.json").read_text()
    assert "NaN" not in text and "Infinity" not in text  # strict JSON
    assert json.loads(text) == {"x": None, "y": [None, 1.0]}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.csv", "r.json"]  # no temporary


# ------------------------------------------------------------------ SB3 checkpoints
@pytest.fixture
def sb3_checkpoint(untrained_ppo_checkpoint):
    """The shared untrained PPO checkpoint (conftest)."""
    return untrained_ppo_checkpoint


def test_sb3_checkpoint_loads_normalizes_and_evaluates(sb3_checkpoint):
    env = make_env("full", SHORT)
    try:
        pred = make_predictor(str(sb3_checkpoint), env)
        assert isinstance(pred, SB3Predictor) and pred.algo == "ppo"
        obs, _ = env.reset(seed=0)
        from ntsmc_gym.apps.agents.obs_stats import load_obs_stats
        from ntsmc_gym.apps.agents.paths import obs_stats_path

        norm = load_obs_stats(obs_stats_path(sb3_checkpoint)).normalize(obs)
        assert not np.allclose(norm, obs)  # the statistics are applied
        a_direct, _ = pred.model.predict(norm, deterministic=True)
        a, _ = pred.predict(obs)
        np.testing.assert_array_equal(a, a_direct)
    finally:
        env.close()
    m, tr = run_task(EpisodeTask(str(sb3_checkpoint), "full", 0, SHORT, keep_trace=True))
    assert m["steps"] >= 1
    # the metric is the RMSE of the recorded error (not the sentinel of a non-finite one)
    e = tr.q - tr.q_ref
    assert m["rmse"] == pytest.approx(np.sqrt(np.mean(e**2)), rel=1e-9) and m["rmse"] < 1.0


def test_missing_corrupt_and_statless_checkpoints(tmp_path, sb3_checkpoint):
    with pytest.raises(ValueError, match="does not exist"):
        check_checkpoint(tmp_path / "absent.zip")
    bad = tmp_path / "bad.zip"
    bad.write_bytes(b"this is not a zip file")
    with pytest.raises(ValueError, match="not a valid SB3 .zip"):
        check_checkpoint(bad)
    nodata = tmp_path / "nodata.zip"
    with zipfile.ZipFile(nodata, "w") as zf:
        zf.writestr("readme.txt", "hello")
    with pytest.raises(ValueError, match="corrupt or not an SB3 model"):
        check_checkpoint(nodata)
    lonely = tmp_path / "lonely.zip"
    lonely.write_bytes(sb3_checkpoint.read_bytes())
    with pytest.raises(ValueError, match="no observation statistics"):
        check_checkpoint(lonely)
    (tmp_path / "lonely_vecnormalize.pkl").write_bytes(b"a pickle is never read")
    with pytest.raises(ValueError, match="no observation statistics"):
        check_checkpoint(lonely)
    (tmp_path / "lonely_obs_stats.json").write_text("garbage")
    with pytest.raises(ValueError, match="not JSON"):
        SB3Predictor(lonely)


def test_checkpoint_with_wrong_observer_is_a_clear_error(sb3_checkpoint):
    env = make_env("full", EvalSettings(episode_seconds=0.2, observer="none"))
    try:
        with pytest.raises(ValueError, match="expects observations of shape"):
            make_predictor(str(sb3_checkpoint), env)
    finally:
        env.close()


# ------------------------------------------------------------------ new metrics and statistics
def test_normalized_chattering_and_hf_share_by_hand():
    from ntsmc_gym.apps.evaluation.metrics import chattering_normalized, hf_power_share

    dt = 0.002
    tau = np.zeros((500, 2))
    tau[::2, 0] = 10.0  # joint 0 switches 0/10 N·m every step (250 Hz)
    tau[:, 1] = 5.0 * np.sin(2 * np.pi * 1.0 * np.arange(500) * dt)  # joint 1: smooth 1 Hz
    lim = np.array([100.0, 50.0])
    # joint 0: 499 jumps of 10 N·m over 1 s / 100 N·m; joint 1 ~ 4 amplitudes of 5 per second
    expected = (499 * 10.0 / (100.0 * 500 * dt) + 4 * 5.0 / 50.0) / 2
    assert chattering_normalized(tau, dt, lim) == pytest.approx(expected, rel=2e-3)
    assert hf_power_share(tau[:, :1], dt, lim[:1]) > 0.99  # all switching
    assert hf_power_share(tau[:, 1:], dt, lim[1:]) < 1e-6  # all tracking
    with pytest.raises(ValueError, match="torque limits"):
        chattering_normalized(tau, dt, [1.0])


def test_window_rmse_and_bias():
    from ntsmc_gym.apps.evaluation.metrics import estimation_bias, window_rmse

    e = np.concatenate([np.full((500, 1), 0.1), np.full((500, 1), 0.01)])
    assert window_rmse(e, 0.002, 0.0, 1.0) == pytest.approx(0.1)
    assert window_rmse(e, 0.002, 1.0) == pytest.approx(0.01)
    x = np.zeros((10, 2))
    x_hat = x + np.array([0.02, -0.05])
    assert estimation_bias(x_hat, x) == pytest.approx(0.05)


def test_paired_ratio_detects_a_real_difference_and_not_noise():
    from ntsmc_gym.apps.evaluation.stats import paired_ratio, summarize

    rng = np.random.default_rng(1)
    ref = rng.uniform(1.0, 3.0, size=20)  # seeds differ a lot in difficulty
    better = ref * 0.8 * np.exp(rng.normal(0, 0.02, size=20))
    same = ref * np.exp(rng.normal(0, 0.02, size=20))
    r = paired_ratio(better, ref)
    assert r["hi"] < 1.0 and r["ratio"] == pytest.approx(0.8, rel=0.02) and r["p_wilcoxon"] < 1e-3
    s = paired_ratio(same, ref)
    assert s["lo"] < 1.0 < s["hi"]
    assert paired_ratio(better, ref) == r  # reproducible
    m, sd, n = summarize([1.0, 2.0, 3.0, float("nan")])
    assert (m, n) == (2.0, 3) and sd == pytest.approx(1.0)  # sample std, NaN ignored


def test_gains_resolution_tuned_default_and_directory(tmp_path):
    from ntsmc_gym.apps.gains import gains_path, resolve_gains, save_gains

    assert resolve_gains("pd", "puma560", "windy", "tuned") == ({}, "default")  # no file
    assert resolve_gains("ppo", "puma560", "full", "tuned") == ({}, "checkpoint")
    with pytest.raises(ValueError, match="a directory of gains files"):
        resolve_gains("pd", "puma560", "full", str(tmp_path / "absent"))
    with pytest.raises(ValueError, match="no gains file for 'pd'"):
        resolve_gains("pd", "puma560", "full", str(tmp_path))
    path = gains_path("pd", "puma560", "nominal", tmp_path)
    save_gains(path, {"policy": "pd", "params": {"omega": 12.0, "zeta": 0.9}, "cost": 0.01,
                      "seeds": [1000], "scenario": "nominal", "observer": "adaptive",
                      "robot": "puma560", "budget": 8, "method": "mcss", "optimizer_seed": 0})
    params, source = resolve_gains("pd", "puma560", "nominal", str(tmp_path))
    assert params == {"omega": 12.0, "zeta": 0.9} and source == path.name
    a, _ = run_task(EpisodeTask("pd", "nominal", 0, EvalSettings(episode_seconds=0.2,
                                                                 gains=str(tmp_path))))
    b, _ = run_task(EpisodeTask("pd", "nominal", 0, EvalSettings(episode_seconds=0.2,
                                                                 gains="default")))
    assert a["gains"] == path.name and b["gains"] == "default"
    assert a["rmse"] != b["rmse"]  # the file's gains were used


def test_findings_judge_separation_by_the_paired_ratio():
    """Seeds differ a lot in difficulty, so mean ± std overlap, but per seed the policy is
    always 1.3x worse: the finding must not call that 'not separated'."""
    from ntsmc_gym.apps.evaluation.findings import findings
    from ntsmc_gym.apps.evaluation.summary import METRICS, summary_table

    rng = np.random.default_rng(0)
    base = rng.uniform(1e-3, 5e-3, size=12)
    rows = []
    for s, b in enumerate(base):
        for pol, v in (("nn-ntsmc", b), ("ctc", 1.3 * b)):
            row = {k: 1.0 for k in METRICS}
            row.update({"policy": pol, "scenario": "full", "seed": s, "rmse": v,
                        "max_abs_error": v, "steps": 10, "planned_steps": 10,
                        "terminated": False, "settled": True})
            rows.append(row)
    summary = summary_table(rows, ["ctc", "nn-ntsmc"], ["full"])
    paired = " ".join(findings(summary, ["ctc", "nn-ntsmc"], ["full"], rows=rows))
    unpaired = " ".join(findings(summary, ["ctc", "nn-ntsmc"], ["full"]))
    assert "ctc 1.30×" in paired and "not separated" not in paired
    assert "RMSE difference not separated" in unpaired  # the old rule would say otherwise


def test_comparison_plots_give_every_policy_its_own_colour(tmp_path, monkeypatch):
    """16 policies (the report's count) get 16 distinct bar colours and the same colour for a
    policy in the bar chart and the Pareto plot; tab10's cycle repeated after ten."""
    from ntsmc_gym.apps.evaluation import plots

    figures = []

    def keep(fig, path):
        figures.append(fig)
        return path

    monkeypatch.setattr(plots, "save_figure", keep)
    policies = [f"p{i}" for i in range(16)]
    keys = [k for k, _, _ in plots.COMPARISON_METRICS] + ["chattering_norm"]
    rows = [{"policy": p, "scenario": "full", **{k: 1.0 + i for k in keys}}
            for i, p in enumerate(policies) for _ in range(2)]
    plots.plot_comparison(rows, tmp_path / "c.png", policies, ["full"])
    plots.plot_pareto(rows, tmp_path / "p.png", policies, ["full"])
    bar_ax = figures[0].axes[0]
    import matplotlib
    from matplotlib.container import BarContainer

    bar_colours = {c.get_label(): c.patches[0].get_facecolor() for c in bar_ax.containers
                   if isinstance(c, BarContainer)}
    assert set(bar_colours) == set(policies)
    assert len(set(bar_colours.values())) == 16
    pareto_colours = {c.get_label(): matplotlib.colors.to_rgba(c.lines[0].get_color())
                      for c in figures[1].axes[0].containers}
    assert set(pareto_colours) == set(policies)
    for p in policies:
        assert tuple(pareto_colours[p]) == tuple(bar_colours[p])
