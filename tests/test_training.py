"""SB3 training: outputs, VecNormalize statistics saved with the model, resume, validation."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from ntsmc_gym.apps.evaluation import EpisodeTask, EvalSettings, SB3Predictor, check_checkpoint, run_task
from ntsmc_gym.apps.training import (
    TrainConfig,
    export_baseline,
    replay_buffer_path,
    train,
    vecnormalize_path,
)


def test_sac_trains_checkpoints_and_resumes(tmp_path):
    hp = dict(learning_starts=50, buffer_size=1_000, batch_size=32, train_freq=4,
              gradient_steps=1)
    hp["policy_kwargs"] = {"net_arch": [16, 16]}
    cfg = TrainConfig(algo="sac", out=str(tmp_path), timesteps=150, episode_seconds=0.1,
                      eval_freq=100, eval_episodes=1, checkpoint_freq=100, hyperparams=hp,
                      progress=False)
    res = train(cfg)
    assert res.timesteps >= 150
    for p in (res.model_path, vecnormalize_path(res.model_path), tmp_path / "best_model.zip",
              vecnormalize_path(tmp_path / "best_model.zip"), tmp_path / "evaluations.npz"):
        assert p.is_file(), p
    ckpt = tmp_path / "checkpoints" / "step_100.zip"
    assert check_checkpoint(ckpt)[2] == "sac"
    assert replay_buffer_path(ckpt).is_file()
    # resume from the checkpoint up to 250 steps in total
    res2 = train(TrainConfig(algo="sac", out=str(tmp_path), timesteps=250, episode_seconds=0.1,
                             eval_freq=0, checkpoint_freq=0, resume=str(ckpt), progress=False))
    assert 250 <= res2.timesteps < 260
    record = json.loads((tmp_path / "train_config.json").read_text())
    assert record["timesteps"] == res2.timesteps and record["config"]["resume"] == str(ckpt)
    # the trained model evaluates through the runner
    m, _ = run_task(EpisodeTask(str(res2.model_path), "full", 0,
                                EvalSettings(episode_seconds=0.1)))
    assert math.isfinite(m["rmse"])
    # exporting (slim: optimizer moments dropped) keeps the policy's actions
    dest = export_baseline(tmp_path, tmp_path / "export", which="model")
    assert dest.stat().st_size < res2.model_path.stat().st_size
    a, b = SB3Predictor(res2.model_path), SB3Predictor(dest)
    obs = np.linspace(-1.0, 1.0, a.model.observation_space.shape[0]).astype(np.float32)
    np.testing.assert_array_equal(a.predict(obs)[0], b.predict(obs)[0])
    assert json.loads((dest.parent / "train_config.json").read_text())["config"]["algo"] == "sac"


@pytest.mark.parametrize("kwargs, message", [
    (dict(algo="a2c"), "unknown algo"),
    (dict(algo="ppo", timesteps=0), "timesteps"),
    (dict(algo="ppo", scenario="windy"), "unknown scenario"),
    (dict(algo="ppo", resume="nowhere.zip"), "does not exist"),
    (dict(algo="td3", hyperparams={"n_epochs": 3}), "unknown td3 hyper-parameter"),
])
def test_bad_config_is_a_value_error(tmp_path, kwargs, message):
    base = dict(out=str(tmp_path), timesteps=100)
    with pytest.raises(ValueError, match=message):
        train(TrainConfig(**{**base, **kwargs}))
