"""Hostile input named at its source: the command line's ranges, files held to the same checks,
the env's knobs, and the quiet parts (no banner, one line on Ctrl-C)."""

from __future__ import annotations

import json
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

import ntsmc_gym
from ntsmc_gym.apps.cli import main


def _exit_2(argv, capsys) -> str:
    """Run ``argv``; it must exit 2 (argparse or a user error) without a traceback."""
    try:
        code = main(argv)
    except SystemExit as exc:
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err, err
    assert err.splitlines()[-1].startswith("ntsmc-gym") and ": error: " in err
    return err.strip().splitlines()[-1]


@pytest.mark.parametrize("argv, names", [
    (["evaluate", "--policy", "pd", "--episode-seconds", "1e308"], ["--episode-seconds", "1e308"]),
    (["evaluate", "--policy", "pd", "--episode-seconds", "1e9"], ["--episode-seconds", "600"]),
    (["evaluate", "--policy", "pd", "--episodes", "100000000"], ["--episodes", "1000"]),
    (["train", "--algo", "sac", "--timesteps", "9", "--out", "x", "--n-envs", "100000"],
     ["--n-envs", "rows of one vector env"]),
    (["train", "--algo", "sac", "--timesteps", "9", "--out", "x", "--action-repeat", "1000000"],
     ["--action-repeat", "1000"]),
    (["tune-ukf", "--episode-seconds", "1e308"], ["--episode-seconds"]),
    (["tune-policy", "--policy", "pd", "--episode-seconds", "nan"], ["--episode-seconds"]),
    (["compare-estimators", "--episode-seconds", "inf"], ["--episode-seconds"]),
    (["compare-estimators", "--off-factor", "1e308"], ["--off-factor", "1000000"]),
    (["compare", "--scenarios", "nominal,nominal"], ["--scenarios", "'nominal' listed twice"]),
    (["compare", "--policies", "pd,pd"], ["--policies", "listed twice"]),
    (["tune-ukf", "--episode-seeds", "0-100000000"], ["--episode-seeds", "at most 1000"]),
    (["evaluate", "--policy", "pd", "--seed", "9" * 50], ["--seed", "2147483647"]),
    (["bench", "optim", "--methods", "mcss", "mcss"], ["--methods", "given twice"]),
])
def test_numbers_out_of_range_name_the_flag_at_parse_time(argv, names, capsys, tmp_path,
                                                         monkeypatch):
    monkeypatch.chdir(tmp_path)
    line = _exit_2(argv, capsys)
    for name in names:
        assert name in line, line
    assert not list(tmp_path.iterdir())  # nothing written


@pytest.mark.parametrize("extra, names", [
    (["--hyperparam", "gamma=abc"], ["--hyperparam gamma", "'abc'"]),
    (["--hyperparam", "gamma=0.9", "--hyperparam", "gamma=0.8"], ["given twice"]),
    (["--hyperparam", "buffer_size=1000000000"], ["buffer_size"]),
    (["--alpha", "0.5"], ["--alpha 0.5", "--base"]),
    (["--base-gains", "default"], ["--base-gains", "--base"]),
    (["--eval-freq", "0", "--eval-episodes", "3"], ["--eval-episodes 3", "--eval-freq 0"]),
    (["--action-repeat", "20", "--episode-seconds", "0.02"], ["--action-repeat 20", "10"]),
    (["--tracking", "e_scale=-1"], ["--tracking e_scale", "e_scale"]),
    (["--reward", "nope=1"], ["--reward nope"]),
    (["--resume", "."], ["is a directory"]),
])
def test_train_options_name_their_flag(extra, names, capsys, tmp_path):
    line = _exit_2(["train", "--algo", "sac", "--timesteps", "9",
                    "--out", str(tmp_path / "run"), *extra], capsys)
    for name in names:
        assert name in line, line
    assert not (tmp_path / "run").exists()


def test_replay_and_closed_loop_options_do_not_mix(capsys):
    assert "--policies applies to --closed-loop only" in _exit_2(
        ["compare-estimators", "--policies", "pd"], capsys)
    assert "--off-factor applies to the replay" in _exit_2(
        ["compare-estimators", "--closed-loop", "--off-factor", "10"], capsys)


def test_a_directory_given_as_a_checkpoint_says_so(tmp_path, capsys):
    (tmp_path / "model.zip").write_bytes(b"")
    line = _exit_2(["evaluate", "--policy", str(tmp_path), "--out", str(tmp_path / "o")],
                   capsys)
    assert "is a directory" in line and "model.zip" in line


def test_tuner_budgets_say_how_they_round(capsys):
    from ntsmc_gym.apps.commands.tune_ukf import check_population, rounding_note
    from ntsmc_gym.apps.errors import UserError

    assert rounding_note("tune-ukf", 40, 6) == ("tune-ukf: --budget 40 runs 36 evaluations "
                                                "(6 populations of 6)")
    assert rounding_note("tune-ukf", 60, 6) is None
    with pytest.raises(UserError, match="--method de needs populations of at least 5"):
        check_population("de", 4, 4)
    with pytest.raises(SystemExit):
        main(["tune-ukf", "--help"])
    assert "40 -> 36" in capsys.readouterr().out.replace("\n", " ").replace("  ", " ")


# ------------------------------------------------------------------ files, same checks
def test_a_gains_file_value_is_checked_by_the_policy(tmp_path, capsys):
    data = json.loads((ntsmc_gym.PACKAGE_DIR / "gains" / "puma560_full_ctc.json").read_text())
    data["params"]["omega"] = -5
    (tmp_path / "puma560_full_ctc.json").write_text(json.dumps(data))
    line = _exit_2(["evaluate", "--policy", "ctc", "--gains", str(tmp_path), "--out",
                    str(tmp_path / "o")], capsys)
    assert "puma560_full_ctc.json" in line and "'params'" in line and "omega" in line
    assert "-5" in line


@pytest.mark.parametrize("value", [1e308, 0.0, -1.0, float("nan"), "x", True])
def test_a_tuned_covariance_out_of_range_names_file_and_key(tmp_path, value):
    from ntsmc_gym.wrappers import load_tuned_covariances

    good = json.loads((ntsmc_gym.PACKAGE_DIR / "tuned" / "puma560_noise.json").read_text())
    good["R_diag"][2] = value
    path = tmp_path / "t.json"
    path.write_text(json.dumps(good))
    with pytest.raises(ValueError, match=r"t\.json: R_diag") as exc:
        load_tuned_covariances(path)
    assert "R_diag" in str(exc.value)


def test_make_policy_names_the_gain(make_env):
    from ntsmc_gym.policies import make_policy

    env = make_env(measure_velocity=True, episode_seconds=0.02)
    with pytest.raises(ValueError, match="omega must be a number or one number per joint, "
                                         "got 'x'"):
        make_policy("ctc", env, omega="x")
    with pytest.raises(ValueError, match="gain must be a number, got 'x'"):
        make_policy("nn-ntsmc", env, gain="x")
    with pytest.raises(ValueError, match="n_centres must be at most 100"):
        make_policy("nn-ntsmc", env, n_centres=10**6)


# ------------------------------------------------------------------ the env's knobs
@pytest.mark.parametrize("seconds", [1e308, 1e9, float("inf")])
def test_episode_seconds_beyond_the_knob_range_is_a_value_error(seconds):
    with pytest.raises(ValueError, match="episode_seconds must be a finite number > 0 and "
                                         "<= 1e\\+06"):
        gym.make(ntsmc_gym.ENV_ID, episode_seconds=seconds)


@pytest.mark.parametrize("reference, what", [
    (lambda t: (np.zeros(3), np.zeros(3), np.zeros(3)), "q_d of shape (3,)"),
    (lambda t: (np.full(6, np.nan), np.zeros(6), np.zeros(6)), "a non-finite q_d"),
    (lambda t: (np.zeros(6), np.zeros(6)), "tuple"),
    (lambda t: (np.zeros(6), np.zeros(6), "x"), "ddq_d = 'x'"),
])
def test_a_reference_callable_is_checked_and_named(make_env, reference, what):
    env = make_env(trajectory=reference)
    with pytest.raises(ValueError, match="trajectory: the reference callable returned") as exc:
        env.reset(seed=0)
    assert what in str(exc.value) and "at t=0 s" in str(exc.value)


def test_monitor_under_the_observer_silences_sb3(recwarn):
    from stable_baselines3.common.evaluation import evaluate_policy

    from ntsmc_gym.policies import make_policy
    from ntsmc_gym.rollout import make_env

    env = make_env("puma560", "nominal", "adaptive", monitor=True, episode_seconds=0.02)
    try:
        evaluate_policy(make_policy("pd", env), env, n_eval_episodes=1)
    finally:
        env.close()
    assert not [w for w in recwarn if "Monitor" in str(w.message)]


# ------------------------------------------------------------------ the quiet parts
def test_export_refuses_the_installed_package_without_the_flag(tmp_path):
    from ntsmc_gym.apps.training.export import prepare_export

    with pytest.raises(ValueError, match="inside the installed package.*--into-package"):
        prepare_export(tmp_path, ntsmc_gym.PACKAGE_DIR / "baselines" / "sac")


def test_no_pybullet_banner_in_any_stream():
    code = ("import ntsmc_gym, gymnasium as gym; e = gym.make(ntsmc_gym.ENV_ID); "
            "e.reset(seed=0); e.close(); print('done')")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout == "done\n" and "pybullet build time" not in res.stderr


def test_children_started_in_the_block_ignore_sigint():
    """A child spawned inside ``children_ignore_sigint`` starts with SIGINT ignored, so a
    Ctrl-C during its start-up cannot become a traceback."""
    import multiprocessing
    import signal

    from ntsmc_gym.apps.signals import children_ignore_sigint

    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(1) as pool:
        assert pool.apply(_sigint_disposition) != "ignored"
    with children_ignore_sigint(), ctx.Pool(1) as pool:
        assert pool.apply(_sigint_disposition) == "ignored"
    assert signal.getsignal(signal.SIGINT) is not signal.SIG_IGN


def _sigint_disposition() -> str:
    import signal

    return "ignored" if signal.getsignal(signal.SIGINT) is signal.SIG_IGN else "handled"
