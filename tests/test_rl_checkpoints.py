"""RL checkpoints that cannot run code: a model is a tensors-only ``X.pt`` and a JSON record
``X.json`` (a pickled object in the weights file is refused by ``weights_only``, a record
naming an object is refused); payloads in a legacy zip's data fields or in the statistics
file run nothing, ``--trust-checkpoint`` is the only way to read a pickle, each loader
rejects a tampered shipped checkpoint, the converted shipped agents act exactly as before,
the agent predictor's direct forward equals SB3's ``predict`` bit for bit, a tiny residual
run resumes, and the agent record (observation layout, residual base, gains, what it was
trained on) is recorded and restored."""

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
    DeterministicAction,
    TrainConfig,
    agent_path,
    check_inputs,
    export_baseline,
    load_agent_spec,
    load_model,
    load_obs_stats,
    model_record_path,
    obs_stats_path,
    train,
    train_state_path,
    update_manifest,
    write_model_files,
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
        if f.name.startswith(src.stem + "_") or f.name in (src.name, src.stem + ".json"):
            shutil.copyfile(f, dest_dir / f.name)
    return dest_dir / src.name


@pytest.fixture(scope="module")
def legacy_zip(residual_run, tmp_path_factory):
    """The tiny run's model as an SB3 ``.zip`` of earlier versions (SB3's own ``save``),
    its statistics and agent record beside it as ``model_*.json``."""
    _, res = residual_run
    d = tmp_path_factory.mktemp("legacy")
    load_model(res.model_path).save(str(d / "model.zip"))
    for f in (obs_stats_path(res.model_path), agent_path(res.model_path)):
        shutil.copyfile(f, d / f.name)
    return d / "model.zip"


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


def _checkpoint(cfg: TrainConfig) -> Path:
    """The tiny run's checkpoint (the first step at or after 30; one env: exactly 30)."""
    ckpt = Path(cfg.out) / "checkpoints" / "step_32.pt"
    return ckpt if ckpt.is_file() else Path(cfg.out) / "checkpoints" / "step_30.pt"


def test_tiny_residual_run_resumes(residual_run):
    cfg, _ = residual_run
    ckpt = _checkpoint(cfg)
    assert agent_path(ckpt).is_file() and train_state_path(ckpt).is_file()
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


def test_payload_in_zip_data_runs_nothing(legacy_zip, tmp_path):
    """Every pickled field of a legacy zip's ``data`` (and an unknown planted one): the
    legacy loader rebuilds the field from its plain siblings or refuses it, and never
    unpickles."""
    model = _copy_model(legacy_zip, tmp_path / "m")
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
def test_evaluate_runs_no_payload_from_the_zip_data(legacy_zip, tmp_path):
    """The same through ``ntsmc-gym evaluate``: exit code 0 (loaded from plain fields) or 2
    (refused), the payload never runs."""
    model = _copy_model(legacy_zip, tmp_path / "m")
    marker = tmp_path / "ran.txt"
    code = _evaluate(_plant(model, "observation_space", marker), tmp_path)
    assert not marker.exists(), "a payload in the model's data ran"
    assert code in (0, 2)


@pytest.mark.parametrize("where", ["json", "pkl"])
def test_payload_in_the_stats_file_runs_nothing(residual_run, legacy_zip, tmp_path, capsys,
                                                where):
    _, res = residual_run  # a pickled VecNormalize is looked for beside legacy zips only
    model = _copy_model(res.model_path if where == "json" else legacy_zip, tmp_path / "m")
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


def test_trust_checkpoint_is_needed_for_a_pickled_vecnormalize(residual_run, legacy_zip,
                                                               tmp_path, monkeypatch):
    """Only beside a legacy zip, and only with --trust-checkpoint."""
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from ntsmc_gym.apps.training import make_env_fn

    cfg, res = residual_run
    model = _copy_model(legacy_zip, tmp_path / "m")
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
    new = _copy_model(res.model_path, tmp_path / "new")  # a .pt model: JSON statistics only
    obs_stats_path(new).unlink()
    shutil.copyfile(model.with_name("model_vecnormalize.pkl"),
                    new.with_name("model_vecnormalize.pkl"))
    with pytest.raises(ValueError, match="no observation statistics"):
        check_checkpoint(new)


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
    ("model.pt", lambda p: load_model(p, "sac")),
    ("model.json", lambda p: load_model(p.with_suffix(".pt"), "sac")),
    ("model_obs_stats.json", load_obs_stats),
    ("model_agent.json", load_agent_spec),
])
def test_each_loader_rejects_a_tampered_shipped_checkpoint(shipped, name, loader):
    d = shipped / "sac-residual"
    verify_baseline("sac-residual", shipped)
    loader(d / name)  # untouched: loads
    target = d / name
    data = target.read_bytes()
    target.write_bytes(data[:-1] + bytes([data[-1] ^ 1]) if name.endswith(".pt")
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


# ------------------------------------------------------------------ plain parts
def _rewrite_record(model: Path, **changes) -> None:
    """Change fields of ``model``'s record ``X.json`` (as an attacker controlling both files
    can: the weights' SHA-256 is updated to the weights file now beside it)."""
    from ntsmc_gym.apps.agents.manifest import sha256

    path = model_record_path(model)
    record = json.loads(path.read_text())
    record.update(changes)
    record["weights_sha256"] = sha256(model)
    path.write_text(json.dumps(record))


@pytest.mark.filterwarnings("ignore:Detected pickle protocol")  # the bare pickle's
def test_a_pickled_object_in_the_weights_file_is_refused(residual_run, tmp_path):
    """``torch.load(weights_only=True)`` refuses a ``.pt`` carrying a pickled object, in
    torch's own format or as a bare pickle, and the object's code never runs; a file of
    plain numbers is no state_dict either."""
    import torch

    _, res = residual_run
    marker = tmp_path / "ran.txt"
    state = torch.load(res.model_path, weights_only=True)
    env = make_env("puma560", "nominal", "adaptive", episode_seconds=SHORT)
    try:
        for i, write in enumerate([
                lambda p: torch.save({**state, "evil": _Payload(marker)}, p),
                lambda p: p.write_bytes(pickle.dumps({"w": _Payload(marker)})),
                lambda p: torch.save(_Payload(marker), p)]):
            model = _copy_model(res.model_path, tmp_path / f"m{i}")
            write(model)
            _rewrite_record(model)
            with pytest.raises(ValueError, match=r"weights_only=True\) refused"):
                load_model(model)
            with pytest.raises(ValueError, match="weights_only"):
                make_predictor(str(model), env)
            assert not marker.exists(), "a payload in the weights file ran"
        model = _copy_model(res.model_path, tmp_path / "numbers")
        torch.save({"a": 1, "b": [2.0]}, model)
        _rewrite_record(model)
        with pytest.raises(ValueError, match="not a state_dict of tensors"):
            load_model(model)
    finally:
        env.close()


@pytest.mark.parametrize("change, message", [
    ({"policy_kwargs": {"net_arch": [16, 16], "activation_fn": "os.system"}}, "activation"),
    ({"policy_kwargs": {"net_arch": [16, 16], "features_extractor_class": "os.system"}},
     "names an object"),
    ({"hyperparams": {"env": "CartPole-v1"}}, "not a hyper-parameter"),
    ({"hyperparams": {"replay_buffer_class": "os.system"}}, "not a hyper-parameter"),
    ({"policy": "CnnPolicy"}, "MlpPolicy"),
    ({"policy_kwargs": {"net_arch": [10**6, 10**6]}}, "layer sizes from 1 to 4096"),
    ({"hyperparams": {"buffer_size": 10**12}}, "buffer_size"),
    ({"algo": "a2c"}, "unknown algo"),
    ({"observation_space": {"type": "Dict"}}, "not a Box"),
    ({"action_noise": {"type": "ornstein"}}, "action_noise"),
    ({"version": 2}, "unsupported version"),
])
def test_a_record_naming_an_object_is_refused(residual_run, tmp_path, change, message):
    _, res = residual_run
    model = _copy_model(res.model_path, tmp_path / "m")
    _rewrite_record(model, **change)
    with pytest.raises(ValueError, match=message):
        load_model(model)


def test_an_argument_this_sb3_does_not_take(residual_run, tmp_path):
    """A hyper-parameter this SB3 version's constructor does not know (an SB3 upgrade that
    removed it): dropped with a warning for prediction, refused for continuing training."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    from ntsmc_gym.apps.training import make_env_fn

    cfg, res = residual_run
    model = _copy_model(res.model_path, tmp_path / "m")
    record = json.loads(model_record_path(model).read_text())
    _rewrite_record(model, hyperparams={**record["hyperparams"], "removed_knob": 3})
    with pytest.warns(UserWarning, match="takes no 'removed_knob'"):
        loaded = load_model(model)
    ref = load_model(res.model_path)
    row = np.linspace(-2, 2, 60).astype(np.float32)
    assert np.array_equal(loaded.predict(row, deterministic=True)[0],
                          ref.predict(row, deterministic=True)[0])
    venv = DummyVecEnv([make_env_fn(cfg.env_kwargs(), cfg.observer, 0,
                                    agent=load_agent_spec(agent_path(model)))])
    try:
        with pytest.raises(ValueError, match="'removed_knob' is not a hyper-parameter"):
            load_model(model, env=venv)
    finally:
        venv.close()


def test_weights_and_record_belong_together(residual_run, tmp_path):
    """Weights that are not the ones a record was written with (same network, another
    step) are refused; so is a record of another algorithm than asked for."""
    cfg, res = residual_run
    model = _copy_model(res.model_path, tmp_path / "m")
    other = _checkpoint(cfg)
    shutil.copyfile(other, model)
    with pytest.raises(ValueError, match="SHA-256 differs"):
        load_model(model)
    with pytest.raises(ValueError, match="is a sac model, not td3"):
        load_model(res.model_path, "td3")
    alone = _copy_model(res.model_path, tmp_path / "alone")
    model_record_path(alone).unlink()
    with pytest.raises(FileNotFoundError, match="model record"):
        load_model(alone)


def _spaces(low, high, dim=5):
    from gymnasium import spaces

    from ntsmc_gym.apps.agents.checkpoints import SpacesOnly

    return SpacesOnly(spaces.Box(-np.inf, np.inf, (dim,), np.float32),
                       spaces.Box(np.array(low, np.float32), np.array(high, np.float32)))


@pytest.mark.parametrize("algo, kwargs", [
    ("ppo", dict(n_steps=16, batch_size=16, policy_kwargs={"net_arch": [8]})),
    ("ppo", dict(n_steps=16, batch_size=16, use_sde=True,
                 policy_kwargs={"net_arch": {"pi": [8, 8], "vf": [4]}, "activation_fn": "Tanh"})),
    ("sac", dict(buffer_size=100, learning_starts=5, train_freq=(2, "episode"),
                 policy_kwargs={"net_arch": [8], "n_critics": 1})),
    ("sac", dict(buffer_size=100, use_sde=True, ent_coef=0.1, policy_kwargs={"net_arch": [8]})),
    ("td3", dict(buffer_size=100, action_noise_std=0.3, policy_kwargs={"net_arch": [8, 4]})),
])
def test_fresh_models_round_trip_and_the_direct_forward_is_sb3s(tmp_path, algo, kwargs):
    """A model of each kind (gSDE, non-symmetric action bounds, episode train_freq, action
    noise, another activation) saved as plain parts rebuilds with the same record, weights
    and actions; :class:`DeterministicAction` gives ``predict``'s actions bit for bit (its
    direct forward, or ``_predict`` where it knows no shortcut), for float32 and float64
    rows."""
    import torch
    from stable_baselines3.common.noise import NormalActionNoise

    from ntsmc_gym.apps.training import algo_class, model_record

    kw = dict(kwargs)
    pk = dict(kw.pop("policy_kwargs"))
    if "activation_fn" in pk:
        pk["activation_fn"] = getattr(torch.nn, pk["activation_fn"])
    if "action_noise_std" in kw:
        kw["action_noise"] = NormalActionNoise(np.zeros(3), kw.pop("action_noise_std") *
                                               np.ones(3))
    model = algo_class(algo)("MlpPolicy", _spaces([-2.0, 0.0, -1.0], [1.0, 3.0, 1.0]),
                             seed=3, device="cpu", policy_kwargs=pk, **kw)
    path = write_model_files(model, tmp_path / "m.pt")
    back = load_model(path, algo)
    assert {k: v for k, v in model_record(back).items() if k != "versions"} == \
        {k: v for k, v in model_record(model).items() if k != "versions"}
    for (k, a), (k2, b) in zip(model.policy.state_dict().items(),
                               back.policy.state_dict().items(), strict=True):
        assert k == k2 and torch.equal(a, b)
    fast = DeterministicAction(back)
    rng = np.random.default_rng(0)
    for scale in (0.1, 1.0, 30.0):
        for row in rng.standard_normal((20, 5)) * scale:
            for x in (row.astype(np.float32), row):
                a = model.predict(x, deterministic=True)[0]
                b = fast(x)
                assert a.dtype == b.dtype and np.array_equal(a, b)
                assert np.array_equal(back.predict(x, deterministic=True)[0], a)


@pytest.mark.parametrize("name", RL_BASELINES)
def test_shipped_agents_direct_forward_is_sb3_predict(name):
    """All six shipped agents: the agent predictor's direct forward equals SB3's
    ``predict(obs, deterministic=True)`` bit for bit on random observations."""
    from ntsmc_gym.apps.evaluation.predictors import baseline_checkpoint

    model = load_model(baseline_checkpoint(name))
    fast = DeterministicAction(model)
    rng = np.random.default_rng(11)
    rows = rng.standard_normal((200, 60)) * rng.choice([0.01, 0.3, 1.0, 3.0, 10.0],
                                                       size=(200, 1))
    for row in rows.astype(np.float32):
        assert np.array_equal(fast(row), model.predict(row, deterministic=True)[0])


def test_shipped_agents_act_as_before_the_conversion():
    """The six agents converted from their SB3 zips (scripts/convert_sb3_zip.py) give the
    actions the legacy loader gave, bit for bit, on the observations recorded then
    (tests/data/baseline_actions.json); no zip is shipped any more."""
    from ntsmc_gym.apps.evaluation.predictors import BASELINE_DIR, baseline_checkpoint

    ref = json.loads((Path(__file__).parent / "data" / "baseline_actions.json").read_text())
    assert sorted(ref["agents"]) == sorted(RL_BASELINES)
    for name, r in ref["agents"].items():
        assert not (BASELINE_DIR / name / "model.zip").exists()
        model = load_model(baseline_checkpoint(name), r["algo"])
        fast = DeterministicAction(model)
        assert len(r["observations"]) >= 8
        for obs, expected in zip(r["observations"], r["actions"], strict=True):
            x, e = np.array(obs, dtype=np.float32), np.array(expected, dtype=np.float32)
            assert np.array_equal(model.predict(x, deterministic=True)[0], e), name
            assert np.array_equal(fast(x), e), name


@pytest.mark.parametrize("name", ["ppo-residual", "sac"])
def test_agent_predictor_actions_equal_the_predict_path(name):
    """A batched episode of the agent predictor (direct forward) gives the same torques,
    bit for bit, as the same predictor asking SB3's ``predict`` (the path before)."""
    from ntsmc_gym.rollout import make_vector_env

    env = make_vector_env("puma560", "full", "adaptive", num_envs=3, episode_seconds=0.05)
    try:
        fast, slow = make_predictor(name, env), make_predictor(name, env)
        slow._act = lambda f: slow.model.predict(f, deterministic=True)[0]
        obs, _ = env.reset(seed=[1000, 1001, 1002])
        for _ in range(25):
            a, _ = fast.predict(obs)
            b, _ = slow.predict(obs)
            assert np.array_equal(a, b)
            obs, *_ = env.step(a)
    finally:
        env.close()


def test_legacy_zip_loads_and_converts_to_the_same_actions(legacy_zip, tmp_path):
    """A legacy SB3 zip still loads by the safe legacy path; converted to plain parts it
    acts the same, bit for bit."""
    old = load_model(legacy_zip)
    new = load_model(write_model_files(old, tmp_path / "conv.pt"), "sac")
    rows = np.random.default_rng(5).standard_normal((50, 60)).astype(np.float32)
    for row in rows:
        assert np.array_equal(old.predict(row, deterministic=True)[0],
                              new.predict(row, deterministic=True)[0])


def test_checkpoint_restores_optimizer_states(residual_run):
    """Resuming rebuilds the optimizers' moments and SAC's entropy coefficient from
    ``X_train_state.pt`` (tensors only)."""
    import torch
    from stable_baselines3.common.vec_env import DummyVecEnv

    from ntsmc_gym.apps.training import make_env_fn

    cfg, _ = residual_run
    ckpt = _checkpoint(cfg)
    saved = torch.load(train_state_path(ckpt), weights_only=True)
    venv = DummyVecEnv([make_env_fn(cfg.env_kwargs(), cfg.observer, 0,
                                    agent=load_agent_spec(agent_path(ckpt)))])
    try:
        model = load_model(ckpt, "sac", env=venv)
        state = model.actor.optimizer.state_dict()["state"]
        ref = saved["optimizers"]["actor.optimizer"]["state"]
        assert state and set(state) == set(ref)
        for k in state:
            assert torch.equal(state[k]["exp_avg"], ref[k]["exp_avg"])
        assert torch.equal(model.log_ent_coef.detach(), saved["variables"]["log_ent_coef"])
        assert model.num_timesteps == int(ckpt.stem.split("_")[1])
    finally:
        venv.close()


# ------------------------------------------------------------------ trained on
def test_agent_record_says_what_it_was_trained_on(residual_run, tmp_path):
    cfg, res = residual_run
    record = json.loads(agent_path(res.model_path).read_text())
    assert record["trained_on"] == {"robot": "puma560", "scenario": "full",
                                    "observer": "adaptive"}
    assert load_agent_spec(agent_path(res.model_path)).trained_on == record["trained_on"]
    del record["trained_on"]  # a record of an earlier version: unknown
    (tmp_path / "old_agent.json").write_text(json.dumps(record))
    old = load_agent_spec(tmp_path / "old_agent.json")
    assert old.trained_on == {"robot": None, "scenario": None, "observer": None}
    with pytest.raises(ValueError, match="trained_on"):
        AgentSpec.from_json({**record, "trained_on": {"planet": "mars"}})


@pytest.mark.parametrize("name", RL_BASELINES)
def test_shipped_agents_were_trained_on_puma560_full_adaptive(name):
    """The records say what docs/baselines.md and each train_config.json say."""
    from ntsmc_gym.apps.evaluation.predictors import BASELINE_DIR

    spec = load_agent_spec(BASELINE_DIR / name / "model_agent.json")
    config = json.loads((BASELINE_DIR / name / "train_config.json").read_text())["config"]
    assert spec.trained_on == {"robot": "puma560", "scenario": "full", "observer": "adaptive"}
    assert spec.trained_on == {k: config[k] for k in ("robot", "scenario", "observer")}


def test_resume_keeps_what_the_agent_was_trained_on(residual_run, tmp_path):
    """Resuming on another scenario is refused (the record names one); a checkpoint whose
    record does not say (earlier versions) resumes, its fields staying unknown."""
    cfg, _ = residual_run
    ckpt = _checkpoint(cfg)
    base = {**cfg.__dict__, "timesteps": 1000, "out": str(tmp_path / "new")}
    with pytest.raises(ValueError, match="trained with scenario='full'"):
        check_inputs(TrainConfig(**{**base, "scenario": "nominal", "resume": str(ckpt)}))
    copy = _copy_model(ckpt, tmp_path / "old")
    record = json.loads(agent_path(copy).read_text())
    del record["trained_on"]
    agent_path(copy).write_text(json.dumps(record))
    check_inputs(TrainConfig(**{**base, "resume": str(copy)}))
