"""RL checkpoints that cannot run code: payloads in a zip's data fields or in the statistics
file run nothing, ``--trust-checkpoint`` is the only way to read a pickle, each loader
rejects a tampered shipped checkpoint, a tiny residual run resumes, and the agent record
(observation layout, residual base, gains) is recorded and restored."""

from __future__ import annotations

import base64
import json
import pickle
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest

from ntsmc_gym.apps.cli import main
from ntsmc_gym.apps.evaluation.predictors import (
    RL_BASELINES,
    TRUST_ENV,
    check_checkpoint,
    make_predictor,
    verify_baseline,
)
from ntsmc_gym.apps.training import (
    AgentPredictor,
    AgentSpec,
    TrainConfig,
    agent_path,
    export_baseline,
    load_agent_spec,
    load_model,
    load_obs_stats,
    obs_stats_path,
    train,
    update_manifest,
)
from ntsmc_gym.rollout import make_env

SHORT = 0.1
TINY = dict(learning_starts=20, buffer_size=1_000, batch_size=16, train_freq=4,
            gradient_steps=1, policy_kwargs={"net_arch": [16, 16]})


@pytest.fixture(scope="module")
def residual_run(tmp_path_factory):
    """60 agent steps of a SAC residual on PD (default gains), a checkpoint at step 30."""
    out = tmp_path_factory.mktemp("res") / "run"
    cfg = TrainConfig(algo="sac", out=str(out), timesteps=60, episode_seconds=SHORT,
                      eval_freq=0, checkpoint_freq=30, hyperparams=TINY, progress=False,
                      base="pd", base_gains="default", alpha=0.1,
                      tracking={"e_scale": 0.005}, seed=1000)
    return cfg, train(cfg)


class _Payload:
    """Unpickling this writes a marker file: proof that code from a file ran."""

    def __init__(self, marker: Path) -> None:
        self.marker = str(marker)

    def __reduce__(self):
        return (exec, (f"open({self.marker!r}, 'w').write('ran')",))


def _payload(marker: Path) -> str:
    return base64.b64encode(pickle.dumps(_Payload(marker))).decode()


def _copy_model(src: Path, dest_dir: Path) -> Path:
    dest_dir.mkdir(parents=True, exist_ok=True)
    for f in src.parent.iterdir():
        if f.name.startswith(src.stem + "_") or f == src:
            shutil.copyfile(f, dest_dir / f.name)
    return dest_dir / src.name


def _evaluate(model: Path, tmp_path: Path, *extra: str) -> int:
    return main(["evaluate", "--policy", str(model), "--scenario", "nominal", "--episodes", "1",
                 "--episode-seconds", "0.02", "--seed", "1000", "--out",
                 str(tmp_path / "eval"), *extra])


# ------------------------------------------------------------------ the agent record
def test_agent_record_layout_is_recorded_and_restored(residual_run, tmp_path):
    cfg, res = residual_run
    record = json.loads(agent_path(res.model_path).read_text())
    assert record["observation"]["layout"]["e"] == [0, 6]
    assert record["observation"]["layout"]["action"] == [54, 60]
    assert record["observation"]["config"]["e_scale"] == 0.005
    assert record["residual"]["base"] == "pd" and record["residual"]["alpha"] == 0.1
    spec = load_agent_spec(agent_path(res.model_path))
    assert spec == cfg.agent_spec() and spec.tracking["e_scale"] == 0.005
    env = make_env("puma560", "nominal", "adaptive", episode_seconds=SHORT)
    try:
        pred = make_predictor(str(res.model_path), env)
        assert isinstance(pred, AgentPredictor)
        assert pred.features.config.e_scale == 0.005 and pred.base is not None
        a, _ = pred.predict(env.reset(seed=1000)[0])
        assert a.shape == (6,) and np.all(np.abs(a) <= 1)
    finally:
        env.close()
    bad = dict(record, observation={**record["observation"],
                                    "layout": {**record["observation"]["layout"],
                                               "e": [6, 12]}})
    (tmp_path / "bad_agent.json").write_text(json.dumps(bad))
    with pytest.raises(ValueError, match="layout"):
        load_agent_spec(tmp_path / "bad_agent.json")


def test_initial_residual_is_zero_with_small_std():
    """Agents start with a zero mean action (a residual agent as its base), std e^-2."""
    import torch
    from stable_baselines3 import PPO, SAC, TD3

    from ntsmc_gym.apps.training import init_policy

    env = AgentSpec(algo="sac", base="pd").wrap_env(
        make_env("puma560", "nominal", "adaptive", episode_seconds=SHORT))
    try:
        obs, _ = env.reset(seed=1000)
        obs = obs + 1.0  # any input
        for cls in (SAC, TD3, PPO):
            kw = {"n_steps": 16, "batch_size": 16} if cls is PPO else {}
            model = cls("MlpPolicy", env, device="cpu", seed=0, **kw,
                        policy_kwargs={"net_arch": [16, 16], **(
                            {"log_std_init": -2.0} if cls is PPO else {})})
            init_policy(model)
            a, _ = model.predict(obs, deterministic=True)
            np.testing.assert_array_equal(a, np.zeros(6, dtype=np.float32))
            if cls is SAC:
                _, log_std, _ = model.actor.get_action_dist_params(
                    torch.as_tensor(obs[None]))
                np.testing.assert_allclose(log_std.detach().numpy(), -2.0)
    finally:
        env.close()


def test_tiny_residual_run_resumes(residual_run):
    cfg, _ = residual_run
    ckpt = Path(cfg.out) / "checkpoints" / "step_32.zip"
    if not ckpt.is_file():  # the first multiple of 30 reached (one env: exactly 30)
        ckpt = Path(cfg.out) / "checkpoints" / "step_30.zip"
    assert agent_path(ckpt).is_file()
    res = train(TrainConfig(**{**cfg.__dict__, "timesteps": 90, "resume": str(ckpt),
                               "checkpoint_freq": 0}))
    assert res.timesteps >= 90
    record = json.loads((Path(cfg.out) / "train_config.json").read_text())
    assert record["status"] == "complete" and record["control_steps"] == 4 * res.timesteps
    assert load_agent_spec(agent_path(res.model_path)) == load_agent_spec(agent_path(ckpt))


# ------------------------------------------------------------------ no code from files
def _plant(model: Path, field: str, marker: Path) -> Path:
    """A copy ``evil.zip`` of ``model`` whose ``data`` entry ``field`` carries a payload (the
    statistics and agent record copied beside it)."""
    evil = model.with_name(f"evil_{field}.zip")
    with zipfile.ZipFile(model) as src, zipfile.ZipFile(evil, "w") as dst:
        for item in src.infolist():
            data = src.read(item.filename)
            if item.filename == "data":
                d = json.loads(data)
                entry = d.get(field) or {":type:": "<class 'builtins.object'>"}
                d[field] = {**entry, ":serialized:": _payload(marker)}
                data = json.dumps(d).encode()
            dst.writestr(item, data)
    for f in model.parent.iterdir():
        if f.name.startswith("model_"):
            shutil.copyfile(f, f.with_name(f.name.replace("model_", f"evil_{field}_")))
    return evil


_FIELDS = ["observation_space", "action_space", "policy_kwargs", "lr_schedule",
           "action_noise", "planted"]


def test_payload_in_zip_data_runs_nothing(residual_run, tmp_path):
    """Every pickled field of the zip's ``data`` (and an unknown planted one): the loader
    rebuilds the field from its plain siblings or refuses it, and never unpickles."""
    _, res = residual_run
    model = _copy_model(res.model_path, tmp_path / "m")
    env = make_env("puma560", "nominal", "adaptive", episode_seconds=SHORT)
    try:
        for field in _FIELDS:
            marker = tmp_path / f"ran_{field}.txt"
            evil = _plant(model, field, marker)
            try:
                make_predictor(str(evil), env).predict(env.reset(seed=1000)[0])
            except ValueError:
                pass  # refused: fine, nothing ran
            assert not marker.exists(), f"a payload in the model's data field {field!r} ran"
    finally:
        env.close()


@pytest.mark.slow  # end-to-end evaluate command
def test_evaluate_runs_no_payload_from_the_zip_data(residual_run, tmp_path):
    """The same through ``ntsmc-gym evaluate``: exit code 0 (loaded from plain fields) or 2
    (refused), the payload never runs."""
    _, res = residual_run
    model = _copy_model(res.model_path, tmp_path / "m")
    marker = tmp_path / "ran.txt"
    code = _evaluate(_plant(model, "observation_space", marker), tmp_path)
    assert not marker.exists(), "a payload in the model's data ran"
    assert code in (0, 2)


@pytest.mark.parametrize("where", ["json", "pkl"])
def test_payload_in_the_stats_file_runs_nothing(residual_run, tmp_path, capsys, where):
    _, res = residual_run
    model = _copy_model(res.model_path, tmp_path / "m")
    marker = tmp_path / "ran.txt"
    blob = pickle.dumps(_Payload(marker))
    stats = obs_stats_path(model)
    if where == "json":
        stats.write_bytes(blob)
    else:
        stats.unlink()
        model.with_name("model_vecnormalize.pkl").write_bytes(blob)
    assert _evaluate(model, tmp_path) == 2
    assert not marker.exists(), "a payload in the statistics file ran"
    err = capsys.readouterr().err
    assert ("not JSON" if where == "json" else "--trust-checkpoint") in err


def test_trust_checkpoint_is_needed_for_a_pickled_vecnormalize(residual_run, tmp_path,
                                                               monkeypatch):
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from ntsmc_gym.apps.training import make_env_fn

    cfg, res = residual_run
    model = _copy_model(res.model_path, tmp_path / "m")
    obs_stats_path(model).unlink()
    spec = load_agent_spec(agent_path(model))
    venv = VecNormalize(DummyVecEnv([make_env_fn(cfg.env_kwargs(), "adaptive", 0,
                                                 agent=spec)]))
    try:
        venv.reset()
        venv.save(str(model.with_name("model_vecnormalize.pkl")))
    finally:
        venv.close()
    monkeypatch.delenv(TRUST_ENV, raising=False)
    with pytest.raises(ValueError, match="trust-checkpoint"):
        check_checkpoint(model)
    monkeypatch.setenv(TRUST_ENV, "1")
    assert check_checkpoint(model)[1].name == "model_vecnormalize.pkl"
    env = make_env("puma560", "nominal", "adaptive", episode_seconds=SHORT)
    try:
        pred = make_predictor(str(model), env)
        assert pred.stats is not None and pred.stats.obs_dim == 60
    finally:
        env.close()


# ------------------------------------------------------------------ the manifest
@pytest.fixture()
def shipped(residual_run, tmp_path):
    """The tiny run exported as a shipped agent ``root/sac-residual`` with its manifest."""
    cfg, _ = residual_run
    root = tmp_path / "baselines"
    export_baseline(cfg.out, root / "sac-residual", which="model")
    update_manifest(root / "sac-residual")
    return root


@pytest.mark.parametrize("name, loader", [
    ("model.zip", lambda p: load_model(p, "sac")),
    ("model_obs_stats.json", load_obs_stats),
    ("model_agent.json", load_agent_spec),
])
def test_each_loader_rejects_a_tampered_shipped_checkpoint(shipped, name, loader):
    d = shipped / "sac-residual"
    verify_baseline("sac-residual", shipped)
    loader(d / name)  # untouched: loads
    target = d / name
    data = target.read_bytes()
    target.write_bytes(data[:-1] + bytes([data[-1] ^ 1]) if name.endswith(".zip")
                       else data + b" ")
    with pytest.raises(ValueError, match="does not match its SHA-256"):
        loader(target)
    with pytest.raises(ValueError, match="does not match its SHA-256"):
        verify_baseline("sac-residual", shipped)


def test_unlisted_or_missing_shipped_files_are_refused(shipped):
    d = shipped / "sac-residual"
    (d / "extra.json").write_text("{}")
    with pytest.raises(ValueError, match="not in the manifest"):
        verify_baseline("sac-residual", shipped)
    (d / "extra.json").unlink()
    (d / "model_agent.json").unlink()
    with pytest.raises(ValueError, match="listed in the manifest but missing"):
        verify_baseline("sac-residual", shipped)


@pytest.mark.parametrize("name", RL_BASELINES)
def test_shipped_agents_verify_and_run(name):
    from ntsmc_gym.apps.evaluation.predictors import BASELINE_DIR

    if not (BASELINE_DIR / name / "model_agent.json").is_file():
        pytest.skip(f"{name} is not shipped with an agent record")
    verify_baseline(name)
    env = make_env("puma560", "full", "adaptive", episode_seconds=0.02)
    try:
        pred = make_predictor(name, env)
        assert isinstance(pred, AgentPredictor)
        assert pred.spec.residual == name.endswith("-residual")
        a, _ = pred.predict(env.reset(seed=1000)[0])
        assert a.shape == (6,) and np.all(np.abs(a) <= 1)
    finally:
        env.close()
