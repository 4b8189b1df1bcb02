"""SB3 training: outputs (models as plain parts), evaluation through the rollout, statistics
as JSON, pickle-free loading, resume, export, the train / export-baseline commands and their
validation."""

from __future__ import annotations

import argparse
import base64
import json
import math
import os
import re
import shutil
import signal
import subprocess
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

from ntsmc_gym.apps.errors import UserError
from ntsmc_gym.apps.training import (
    EVAL_SEED_OFFSET,
    AgentPredictor,
    EvalHistory,
    EvalResult,
    ObsStats,
    TrainConfig,
    agent_path,
    check_inputs,
    evaluate_predictor,
    load_agent_spec,
    load_model,
    load_obs_stats,
    load_replay_buffer,
    make_env_fn,
    model_record_path,
    obs_stats_path,
    portable_path,
    replay_buffer_path,
    save_model,
    save_obs_stats,
    train,
    train_command_line,
    train_state_path,
)
from ntsmc_gym.rollout import make_env

ABSOLUTE = re.compile(r"(?<![\w.~-])/(?:work|root|home|tmp)(?![\w-])")
TINY_SAC = dict(learning_starts=50, buffer_size=1_000, batch_size=32, train_freq=4,
                gradient_steps=1, policy_kwargs={"net_arch": [16, 16]})
SHORT = 0.1  # s: 50 control steps


@pytest.fixture(scope="module")
def sac_run(tmp_path_factory):
    """150 SAC steps with one evaluation (2 episodes) and one checkpoint at step 100."""
    out = tmp_path_factory.mktemp("sac") / "run"
    cfg = TrainConfig(algo="sac", out=str(out), timesteps=150, episode_seconds=SHORT,
                      eval_freq=100, eval_episodes=2, checkpoint_freq=100, hyperparams=TINY_SAC,
                      progress=False)
    return cfg, train(cfg)


def test_run_layout_and_portable_record(sac_run):
    cfg, res = sac_run
    out = Path(cfg.out)
    assert res.timesteps >= 150 and res.best_model_path == out / "best_model.pt"
    for model in (out / "model.pt", out / "best_model.pt", out / "checkpoints/step_100.pt"):
        assert model.is_file() and obs_stats_path(model).is_file(), model
        assert model_record_path(model).is_file() and train_state_path(model).is_file()
        assert not model.with_name(model.stem + "_vecnormalize.pkl").exists()  # no pickles
        assert not model.with_suffix(".zip").exists()
    assert replay_buffer_path(out / "checkpoints/step_100.pt").is_file()
    assert json.loads(model_record_path(out / "model.pt").read_text())["hyperparams"][
        "train_freq"] == TINY_SAC["train_freq"]
    assert not (out / "evaluations.npz").exists()
    text = (out / "train_config.json").read_text()
    record = json.loads(text)
    assert record["status"] == "complete" and record["timesteps"] == res.timesteps
    assert record["command"].startswith("ntsmc-gym train --algo sac --scenario full")
    assert record["config"]["out"] == "run"  # outside the working directory: the name only
    assert not ABSOLUTE.search(text), "the record names a machine path"
    assert record["eval_seeds"] == [EVAL_SEED_OFFSET, EVAL_SEED_OFFSET + 1]


def test_best_model_and_its_stats_reproduce_the_recorded_evaluation(sac_run):
    """The history is JSON; the saved best model, with the statistics saved beside it,
    scores exactly the recorded mean reward on the evaluation seeds (one rollout each)."""
    cfg, _ = sac_run
    out = Path(cfg.out)
    history = json.loads((out / "evaluations.json").read_text())
    assert history["timesteps"] == [100] and history["seeds"] == cfg.eval_seeds()
    # a real RMSE (not the sentinel pi of a non-finite error): the PD base tracks for 0.1 s
    assert history["mean_ep_length"] == [50.0] and 0 < history["mean_rmse"][0] < 0.5
    assert history["best"] == {"timesteps": 100, "mean_reward": history["mean_reward"][0],
                               "mean_rmse": history["mean_rmse"][0]}
    model = load_model(out / "best_model.pt", "sac")
    stats = load_obs_stats(obs_stats_path(out / "best_model.pt"))
    spec = load_agent_spec(agent_path(out / "best_model.pt"))
    assert spec == cfg.agent_spec()  # the wrappers are recorded beside the model
    env = make_env("puma560", "full", "adaptive", episode_seconds=SHORT)
    try:
        result = evaluate_predictor(env, AgentPredictor(model, stats, spec, env),
                                    cfg.eval_seeds())
    finally:
        env.close()
    assert result.mean_reward == pytest.approx(history["mean_reward"][0], rel=1e-12)
    assert result.mean_rmse == pytest.approx(history["mean_rmse"][0], rel=1e-12)


@pytest.mark.slow  # more training, then the commands
def test_resume_export_and_commands(sac_run, tmp_path, capsys):
    from ntsmc_gym.apps.commands import export_baseline as export_cmd
    from ntsmc_gym.apps.evaluation import SB3Predictor

    cfg, _ = sac_run
    out = Path(cfg.out)
    ckpt = out / "checkpoints" / "step_100.pt"
    res = train(TrainConfig(algo="sac", out=cfg.out, timesteps=250, episode_seconds=SHORT,
                            eval_freq=0, checkpoint_freq=0, resume=str(ckpt),
                            hyperparams=TINY_SAC, progress=False))
    assert 250 <= res.timesteps < 260
    record = json.loads((out / "train_config.json").read_text())
    assert record["timesteps"] == res.timesteps
    assert record["config"]["resume"] == "run/checkpoints/step_100.pt"
    assert "--resume run/checkpoints/step_100.pt" in record["command"]
    # export through the command: for inference (no optimizer states), same actions, portable
    # record
    p = argparse.ArgumentParser()
    export_cmd.add_arguments(p)
    dest = tmp_path / "export"
    assert export_cmd.run(p.parse_args([str(out), "--dest", str(dest), "--which", "model"])) == 0
    assert "exported model" in capsys.readouterr().out
    assert (dest / "model.pt").is_file() and (dest / "model.json").is_file()
    assert not train_state_path(dest / "model.pt").exists()
    assert json.loads((dest / "model.json").read_text())["train_state_sha256"] is None
    a, b = SB3Predictor(res.model_path), SB3Predictor(dest / "model.pt")
    obs = np.linspace(-1.0, 1.0, a.model.observation_space.shape[0]).astype(np.float32)
    np.testing.assert_array_equal(a.predict(obs)[0], b.predict(obs)[0])
    text = (dest / "train_config.json").read_text()
    exported = json.loads(text)
    assert exported["config"]["algo"] == "sac" and exported["exported_from"] == "model"
    assert exported["evaluations"]["timesteps"] == [100] and exported["evaluations"]["mean_rmse"]
    assert not ABSOLUTE.search(text)
    assert load_obs_stats(dest / "model_obs_stats.json").obs_dim == obs.shape[0]
    assert load_agent_spec(dest / "model_agent.json") == load_agent_spec(
        agent_path(res.model_path))
    with pytest.raises(UserError, match="does not exist"):
        export_cmd.run(p.parse_args([str(tmp_path / "absent"), "--dest", str(dest)]))


def test_replay_buffer_round_trips_without_pickle(sac_run):
    cfg, _ = sac_run
    ckpt = Path(cfg.out) / "checkpoints" / "step_100.pt"
    env = make_env_fn(cfg.env_kwargs(), cfg.observer, 0,
                      agent=load_agent_spec(agent_path(ckpt)))
    from stable_baselines3.common.vec_env import DummyVecEnv

    venv = DummyVecEnv([env])
    try:
        model = load_model(ckpt, "sac", env=venv)
        assert model.replay_buffer.pos == 0
        load_replay_buffer(model, replay_buffer_path(ckpt))
        with np.load(replay_buffer_path(ckpt), allow_pickle=False) as data:
            assert model.replay_buffer.pos == int(data["pos"]) >= 99  # steps stored by then
            np.testing.assert_array_equal(model.replay_buffer.observations, data["observations"])
    finally:
        venv.close()


def test_obs_stats_json_is_exact_and_checked(tmp_path):
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    venv = VecNormalize(DummyVecEnv([make_env_fn({"scenario": "full", "episode_seconds": SHORT},
                                                 "adaptive", 0)]), norm_reward=True)
    try:
        venv.reset()
        for _ in range(20):
            venv.step(np.zeros((1, 6), dtype=np.float32))
        path = save_obs_stats(venv, tmp_path / "s.json")
        stats = load_obs_stats(path)
        obs = np.linspace(-5.0, 5.0, stats.obs_dim)
        np.testing.assert_array_equal(stats.normalize(obs), venv.normalize_obs(obs))
        assert stats.count == venv.obs_rms.count and stats.norm_reward
        restored = stats.to_vecnormalize(DummyVecEnv([make_env_fn({"scenario": "full"},
                                                                  "adaptive", 1)]))
        np.testing.assert_array_equal(restored.obs_rms.var, venv.obs_rms.var)
        assert restored.ret_rms.var == venv.ret_rms.var
        restored.close()
    finally:
        venv.close()
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({**stats.to_json(), "obs": {"mean": [0.0], "var": [-1.0],
                                                        "count": 1}}))
    with pytest.raises(ValueError, match="var >= 0"):
        load_obs_stats(bad)
    bad.write_text("not json")
    with pytest.raises(ValueError, match="not JSON"):
        load_obs_stats(bad)
    with pytest.raises(FileNotFoundError):
        load_obs_stats(tmp_path / "absent.json")


def test_load_model_never_unpickles(monkeypatch, tmp_path, sac_run):
    """Models load with cloudpickle disabled (same actions as SB3's own save and load of
    the model); a legacy zip carrying an unknown pickled object is refused without running
    it."""
    import stable_baselines3.common.save_util as su

    from ntsmc_gym.apps.training import algo_class

    cfg, _ = sac_run
    pt = Path(cfg.out) / "model.pt"
    obs = np.linspace(-1.0, 1.0, 60).astype(np.float32)
    path = tmp_path / "sb3.zip"  # the same model through SB3's own save and load
    load_model(pt).save(str(path))
    expected = algo_class("sac").load(str(path), device="cpu").predict(obs, deterministic=True)
    monkeypatch.setattr(su.cloudpickle, "loads", lambda *a, **k: pytest.fail("unpickled"))
    for p in (pt, path):
        model = load_model(p, "sac", hyperparams=TINY_SAC)
        assert model.observation_space.shape == (60,) and model.action_space.shape == (6,)
        np.testing.assert_array_equal(model.predict(obs, deterministic=True)[0], expected[0])
    evil = tmp_path / "evil.zip"
    with zipfile.ZipFile(path) as src, zipfile.ZipFile(evil, "w") as dst:
        for item in src.infolist():
            data = src.read(item.filename)
            if item.filename == "data":
                d = json.loads(data)
                d["payload"] = {":type:": "<class 'os.system'>",
                                ":serialized:": base64.b64encode(b"x").decode()}
                data = json.dumps(d).encode()
            dst.writestr(item, data)
    with pytest.raises(ValueError, match="refusing to unpickle"):
        load_model(evil, "sac")
    with pytest.raises(ValueError, match="not the td3 MlpPolicy"):
        load_model(path, "td3")
    with pytest.raises(ValueError, match="is a sac model, not td3"):
        load_model(pt, "td3")


@pytest.mark.slow
def test_controller_under_subproc_vec_env_gets_integration_dt():
    """The spec crosses the process boundary with the plant's physics step, so a controller
    built from a SubprocVecEnv integrates its nominal model at that step."""
    from stable_baselines3.common.vec_env import SubprocVecEnv, VecNormalize

    from ntsmc_gym.policies import make_policy
    from ntsmc_gym.spec import task_spec

    fn = make_env_fn({"scenario": "nominal", "physics_freq": 2000, "episode_seconds": SHORT},
                     "adaptive", 0, monitor=False, ignore_sigint=True)
    venv = VecNormalize(SubprocVecEnv([fn], start_method="spawn"))
    try:
        assert task_spec(venv).physics_dt == pytest.approx(1 / 2000)
        policy = make_policy("ctc", venv)
        assert policy.model.integration_dt == pytest.approx(1 / 2000)
        venv.reset()
        action, _ = policy.predict(venv.get_original_obs())  # controllers take raw obs
        assert action.shape == (1, 6) and np.all(np.abs(action) <= 1)
    finally:
        venv.close()


def test_eval_history_best_and_truncate(tmp_path):
    def res(rmse: float) -> EvalResult:
        return EvalResult((1,), (1.0,), (rmse,), (50,), (False,))

    h = EvalHistory([EVAL_SEED_OFFSET])
    assert h.add(100, res(0.02)) and not h.add(200, res(0.05)) and h.add(300, res(0.01))
    assert not h.add(400, res(math.nan))  # a failed evaluation is never the best
    h.write(tmp_path / "e.json")
    back = EvalHistory.read(tmp_path / "e.json")
    assert back.best == {"timesteps": 300, "mean_reward": 1.0, "mean_rmse": 0.01}
    back.truncate(250)  # resumed from step 250: the best at 300 is gone (lowest RMSE wins)
    assert back.columns()["timesteps"] == [100, 200] and back.best["timesteps"] == 100


def test_command_line_and_portable_paths(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    cfg = TrainConfig(algo="ppo", out=str(tmp_path / "runs" / "ppo"), timesteps=200_000,
                      n_envs=2, hyperparams={"gamma": 0.999})
    assert train_command_line(cfg) == (
        "ntsmc-gym train --algo ppo --scenario full --observer adaptive --timesteps 200000 "
        "--n-envs 2 --seed 0 --hyperparam gamma=0.999 --out runs/ppo")
    elsewhere = os.sep + "elsewhere"  # an absolute path of another machine
    tuned = TrainConfig(algo="sac", out="runs/sac", timesteps=10,
                        observer=f"{elsewhere}/tuned.json", robot=f"{elsewhere}/arm.urdf")
    assert tuned.portable()["observer"] == "tuned.json"
    assert "--observer tuned.json --robot arm.urdf" in train_command_line(tuned)
    assert portable_path(f"{elsewhere}/x/run") == "run"
    assert portable_path("a/../b") == "b" and portable_path(None) is None


@pytest.mark.parametrize("kwargs, message", [
    (dict(algo="a2c"), "unknown algo"),
    (dict(algo="ppo", timesteps=0), "timesteps"),
    (dict(algo="ppo", seed=-1), "seed"),
    (dict(algo="ppo", scenario="windy"), "unknown scenario"),
    (dict(algo="ppo", observer="magic"), "unknown observer"),
    (dict(algo="ppo", robot="r2d2"), "unknown robot"),
    (dict(algo="ppo", resume="nowhere.pt"), "does not exist"),
    (dict(algo="td3", hyperparams={"n_epochs": 3}), "unknown td3 hyper-parameter"),
])
def test_bad_config_is_a_value_error(tmp_path, kwargs, message):
    base = dict(out=str(tmp_path / "out"), timesteps=100)
    with pytest.raises(ValueError, match=message):
        train(TrainConfig(**{**base, **kwargs}))
    assert not (tmp_path / "out").exists()


def test_train_checks_output_directory_and_checkpoint(tmp_path, sac_run):
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "notes.txt").write_text("mine")
    with pytest.raises(ValueError, match="not empty"):
        check_inputs(TrainConfig(algo="ppo", out=str(busy), timesteps=100))
    cfg, _ = sac_run
    ckpt = str(Path(cfg.out) / "checkpoints" / "step_100.pt")
    with pytest.raises(ValueError, match="not a ppo model|trained with algo='sac'"):
        check_inputs(TrainConfig(algo="ppo", out=cfg.out, timesteps=1000, resume=ckpt))
    with pytest.raises(ValueError, match="already has 100 steps"):
        check_inputs(TrainConfig(algo="sac", out=cfg.out, timesteps=100, resume=ckpt))
    copy = tmp_path / "lonely.pt"
    shutil.copyfile(ckpt, copy)  # no record, agent record or statistics beside it
    resume = TrainConfig(algo="sac", out=str(tmp_path / "new"), timesteps=1000,
                         resume=str(copy))
    with pytest.raises(ValueError, match="has no agent record"):
        check_inputs(resume)
    shutil.copyfile(agent_path(ckpt), agent_path(copy))
    with pytest.raises(FileNotFoundError, match="model record"):
        check_inputs(resume)
    shutil.copyfile(model_record_path(ckpt), model_record_path(copy))
    with pytest.raises(FileNotFoundError, match="statistics"):
        check_inputs(resume)
    with pytest.raises(ValueError, match="trained with base=None"):  # the wrappers must agree
        check_inputs(TrainConfig(algo="sac", out=str(tmp_path / "new"), timesteps=1000,
                                 resume=str(copy), base="pd"))


def test_train_command_rejects_bad_input_before_any_work(tmp_path):
    from ntsmc_gym.apps.commands import train as train_cmd

    p = argparse.ArgumentParser()
    train_cmd.add_arguments(p)
    args = p.parse_args(["--algo", "ppo", "--timesteps", "10", "--out", str(tmp_path / "X"),
                         "--observer", "magic", "--hyperparam", "gamma=0.9"])
    assert args.hyperparam == [("gamma", 0.9)]
    with pytest.raises(UserError, match="unknown observer"):
        train_cmd.run(args)
    assert not (tmp_path / "X").exists()


def test_save_model_writes_statistics_beside_the_model(tmp_path):
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    venv = VecNormalize(DummyVecEnv([make_env_fn({"scenario": "nominal",
                                                  "episode_seconds": SHORT}, "adaptive", 0)]))
    try:
        model = PPO("MlpPolicy", venv, n_steps=32, batch_size=16, device="cpu",
                    policy_kwargs={"net_arch": [8]})
        path = save_model(model, tmp_path / "m.pt")
        assert sorted(q.name for q in tmp_path.iterdir()) == [
            "m.json", "m.pt", "m_obs_stats.json", "m_train_state.pt"]
        with pytest.raises(ValueError, match="must end with .pt"):
            save_model(model, tmp_path / "m.zip")
        assert ObsStats.from_json(json.loads(obs_stats_path(path).read_text())).obs_dim == 30
    finally:
        venv.close()


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_saves_a_resumable_checkpoint(sig, tmp_path, cli_command):
    """Ctrl-C (SIGINT) or SIGTERM mid-run: exit 130 within 30 s, a checkpoint at the step
    reached, the record says "interrupted" with its steps and wall time, and ``--resume``
    from that checkpoint completes the run."""
    out = tmp_path / "run"
    cmd = cli_command
    args = ["train", "--algo", "ppo", "--scenario", "nominal", "--observer", "adaptive",
            "--episode-seconds", "0.1", "--eval-freq", "0", "--checkpoint-freq", "0",
            "--hyperparam", "n_steps=64", "--hyperparam", "batch_size=64",
            "--hyperparam", "n_epochs=1", "--no-progress", "--out", str(out)]
    proc = subprocess.Popen([*cmd, *args, "--timesteps", "1000000"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True)
    record = out / "train_config.json"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if record.is_file() and list((out / "tb").glob("*/events*")):
            break
        time.sleep(0.2)
    time.sleep(3.0)  # some updates
    assert proc.poll() is None, proc.stderr.read().decode()[-2000:]
    os.kill(proc.pid, sig)
    try:
        _, err = proc.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        pytest.fail(f"train did not end within 30 s of {sig.name}")
    assert proc.returncode == 130, err.decode()[-2000:]
    assert "Traceback" not in err.decode()
    data = json.loads(record.read_text())
    steps = data["timesteps"]
    assert data["status"] == "interrupted" and steps >= 64 and data["wall_time_s"] > 0
    ckpt = out / "checkpoints" / f"step_{steps}.pt"
    assert ckpt.is_file() and f"--resume {ckpt}" in err.decode()
    done = subprocess.run([*cmd, *args, "--timesteps", str(steps + 64), "--resume", str(ckpt)],
                          capture_output=True, timeout=300)
    assert done.returncode == 0, done.stderr.decode()[-2000:]
    final = json.loads(record.read_text())
    assert final["status"] == "complete" and final["timesteps"] >= steps + 64
    assert final["wall_time_s"] > data["wall_time_s"]
