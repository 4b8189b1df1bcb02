"""AgentVecEnv: the agent's training stack batched on the vector env equals, row for row and
bit for bit, today's per-env stack (``make_env_fn`` thunks in a DummyVecEnv, seeded by SB3's
``seed``) stepped with the same actions, across episode ends inside an action repeat and the
resets that follow."""

from __future__ import annotations

import numpy as np
import pytest
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from ntsmc_gym.apps.training import AgentSpec, make_env_fn
from ntsmc_gym.apps.training.vec_adapter import AgentVecEnv
from ntsmc_gym.wrappers import ActionRepeat, ResidualAction

N, SEED, REPEAT = 4, 7, 4
EPISODE = 0.15  # s: 75 control steps = 18 agent steps of 4 and one of 3
ENV = {"robot": "puma560", "scenario": "full", "episode_seconds": EPISODE}

#: a pure agent, and a residual one on a weak PID (memory reset per episode) with full
#: authority, so that rows pushed hard reach a joint limit
SPECS = {
    "pure": AgentSpec(algo="sac", action_repeat=REPEAT, tracking={"e_scale": 0.02}),
    "residual": AgentSpec(algo="ppo", action_repeat=REPEAT, base="pid",
                          base_params={"omega": 2.0}, alpha=1.0,
                          reward={"action_weight": 0.1, "gamma": 0.99}),
}


def _actions(rng: np.random.Generator) -> np.ndarray:
    """Rows 0, 1: small random actions (they survive to the time limit); rows 2, 3: pushed
    towards +1 (they end on a joint limit, at different steps)."""
    a = rng.uniform(-1.0, 1.0, (N, 6))
    a[:2] *= 0.2
    a[2:] = np.clip(0.8 + 0.4 * a[2:], -1.0, 1.0)
    return a.astype(np.float32)


@pytest.mark.parametrize("name", sorted(SPECS))
def test_rows_equal_the_single_stack_bit_for_bit(name):
    spec = SPECS[name]
    new = AgentVecEnv(spec, ENV["robot"], ENV["scenario"], "adaptive", num_envs=N, seed=SEED,
                      episode_seconds=EPISODE)
    old = DummyVecEnv([make_env_fn(ENV, "adaptive", SEED + i, agent=spec) for i in range(N)])
    old.seed(SEED)  # what SB3's model does with its seed: row i's first episode is SEED + i
    rng = np.random.default_rng(0)
    ends: list[tuple[int, int, int, bool]] = []  # (agent step, row, repeat steps, truncated)
    try:
        assert new.observation_space == old.observation_space
        assert new.action_space == old.action_space
        np.testing.assert_array_equal(new.reset(), old.reset())
        for t in range(60):
            a = _actions(rng)
            obs, rew, done, infos = new.step(a)
            obs_o, rew_o, done_o, infos_o = old.step(a)
            np.testing.assert_array_equal(obs, obs_o, err_msg=f"step {t}")
            assert rew.dtype == rew_o.dtype == np.float32
            np.testing.assert_array_equal(rew, rew_o, err_msg=f"step {t}")
            np.testing.assert_array_equal(done, done_o, err_msg=f"step {t}")
            for i in range(N):
                got, want = infos[i], infos_o[i]
                for key in ("TimeLimit.truncated", "repeat_steps"):
                    assert got[key] == want[key], (t, i, key)
                assert ("terminal_observation" in got) == bool(done[i])
                if done[i]:
                    np.testing.assert_array_equal(got["terminal_observation"],
                                                  want["terminal_observation"])
                    assert got["terminal_observation"].dtype == np.float32
                    assert {k: got["episode"][k] for k in ("r", "l")} == \
                        {k: want["episode"][k] for k in ("r", "l")}
                    ends.append((t, i, got["repeat_steps"], got["TimeLimit.truncated"]))
    finally:
        new.close()
        old.close()
    # the run covers what it is meant to: ends inside a repeat, of both kinds, rows out of
    # step (one row resets while another goes on), and several episodes per row
    assert any(r < REPEAT and trunc for _, _, r, trunc in ends), ends
    assert any(r < REPEAT and not trunc for _, _, r, trunc in ends), ends
    assert len({t for t, *_ in ends}) > len(ends) / N, ends
    assert all(sum(i == row for _, i, *_ in ends) >= 2 for row in range(N)), ends


def test_seed_reset_attributes_and_normalization():
    """SB3's ``seed`` reseeds the next reset; the VecEnv API answers as the per-env stack
    does; VecNormalize runs on top; bad arguments are named."""
    spec = SPECS["residual"]
    venv = AgentVecEnv(spec, "puma560", "nominal", "adaptive", num_envs=2, seed=3,
                       episode_seconds=0.02)
    try:
        first = venv.reset()
        venv.step(np.zeros((2, 6), dtype=np.float32))
        venv.seed(3)
        np.testing.assert_array_equal(venv.reset(), first)
        again = venv.reset()  # no seed: each row's stream goes on (another episode)
        assert not np.array_equal(again, first)
        assert venv.get_attr("render_mode") == [None, None]
        assert venv.get_attr("task_spec", indices=[0]) == [None]  # features: no contract
        assert venv.get_attr("repeat") == [REPEAT, REPEAT]
        assert venv.env_is_wrapped(Monitor) == [True, True]
        assert venv.env_is_wrapped(ResidualAction) == [True, True]
        assert venv.env_is_wrapped(ActionRepeat, indices=[1]) == [True]
        with pytest.raises(AttributeError, match="no attribute 'robot'"):
            venv.get_attr("robot")
        norm = VecNormalize(venv, norm_obs=True, norm_reward=True)
        norm.reset()
        for _ in range(6):  # 10 control steps per episode: ends inside a repeat of 4
            obs, rew, done, infos = norm.step(np.ones((2, 6), dtype=np.float32) * 0.1)
            assert obs.shape == (2, 60) and np.all(np.isfinite(obs))
        assert norm.obs_rms.count > 1
        with pytest.raises(ValueError, match=r"actions must have shape \(2, 6\)"):
            venv.step(np.zeros((3, 6), dtype=np.float32))
    finally:
        venv.close()
    venv.close()  # idempotent
    with pytest.raises(RuntimeError, match="closed"):
        venv.reset()
    with pytest.raises(ValueError, match="num_envs must be"):
        AgentVecEnv(spec, num_envs=0)
    with pytest.raises(ValueError, match="seed must be"):
        AgentVecEnv(spec, seed=-1)
    with pytest.raises(ValueError, match="spec must be an AgentSpec"):
        AgentVecEnv({"algo": "ppo"})


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_train_runs_on_the_adapter_and_resumes(algo, tmp_path):
    """``train`` with 2 envs and an agent trains on AgentVecEnv (VecNormalize on top),
    writes a checkpoint (with its replay buffer for SAC) and resumes from it."""
    import json

    from ntsmc_gym.apps.training import TrainConfig, replay_buffer_path, train
    from ntsmc_gym.apps.training.envs import make_vec_env

    hp = ({"n_steps": 16, "batch_size": 16, "n_epochs": 1} if algo == "ppo" else
          {"learning_starts": 8, "buffer_size": 500, "batch_size": 8, "train_freq": 2,
           "gradient_steps": 1})
    hp["policy_kwargs"] = {"net_arch": [8]}
    kw = dict(algo=algo, out=str(tmp_path / "run"), n_envs=2, episode_seconds=0.03,
              eval_freq=0, hyperparams=hp, progress=False, base="pd", base_gains="default")
    cfg = TrainConfig(timesteps=64, checkpoint_freq=32, **kw)
    venv = make_vec_env(cfg, cfg.agent_spec())
    try:
        assert isinstance(venv, AgentVecEnv) and venv.num_envs == 2
    finally:
        venv.close()
    res = train(cfg)
    assert res.timesteps >= 64
    ckpt = tmp_path / "run" / "checkpoints" / "step_32.pt"
    assert ckpt.is_file()
    assert replay_buffer_path(ckpt).is_file() == (algo == "sac")
    done = train(TrainConfig(timesteps=96, checkpoint_freq=0, resume=str(ckpt), **kw))
    assert done.timesteps >= 96
    record = json.loads((tmp_path / "run" / "train_config.json").read_text())
    assert record["status"] == "complete" and record["config"]["n_envs"] == 2


def test_tracking_features_leave_idle_rows_untouched():
    """``advance(..., idle=mask)``: idle rows keep their integral and last action (their
    next step equals a row that was never asked), the others advance as without a mask."""
    from ntsmc_gym.wrappers import TrackingFeatures

    n = 2
    layout = {k: slice(i * n, (i + 1) * n)
              for i, k in enumerate(("q", "dq", "q_ref", "dq_ref", "ddq_ref"))}
    rng = np.random.default_rng(1)
    obs = [rng.normal(size=(3, 5 * n)) * 0.01 for _ in range(4)]
    acts = [rng.uniform(-1, 1, (3, n)) for _ in range(4)]
    masked, plain = (TrackingFeatures(layout, n, 0.002) for _ in range(2))
    start, none = np.ones(3, dtype=bool), np.zeros(3, dtype=bool)
    idle = np.array([False, True, False])
    for f in (masked, plain):
        f.advance(obs[0], None, start)
        f.advance(obs[1], acts[1], none)
    masked.advance(obs[2], acts[2], none, idle)  # row 1 idles at this step
    out = masked.advance(obs[3], acts[3], none)
    plain.advance(obs[2], acts[2], none)
    ref = plain.advance(obs[3], acts[3], none)
    np.testing.assert_array_equal(out[[0, 2]], ref[[0, 2]])
    alone = TrackingFeatures(layout, n, 0.002)  # row 1 without the idle step
    alone.advance(obs[0][1], None, np.array([True]))
    alone.advance(obs[1][1], acts[1][1:2], np.array([False]))
    np.testing.assert_array_equal(out[1], alone.advance(obs[3][1], acts[3][1:2],
                                                        np.array([False]))[0])
    with pytest.raises(ValueError, match="both starting and idle"):
        masked.advance(obs[0], acts[0], idle, idle)
