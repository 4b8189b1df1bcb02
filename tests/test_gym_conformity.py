"""Gymnasium conformity of ``ArmTracking-v0``: TimeLimit and spec, render fps, check_env
headless, rendering options and the reference marker (which never changes the physics)."""

from __future__ import annotations

import sys
import types
import warnings

import gymnasium as gym
import numpy as np
import pybullet as pb
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.wrappers import RecordVideo, TimeAwareObservation, TimeLimit

import ntsmc_gym
from ntsmc_gym.envs import arm_tracking
from ntsmc_gym.envs.arm_tracking import ArmTrackingEnv
from ntsmc_gym.envs.rendering import Camera
from ntsmc_gym.envs.vector import ArmTrackingVectorEnv
from ntsmc_gym.wrappers.residual import ActionRepeat


def _gravity_action(env, info):
    """Gravity compensation from the true state (a test: it keeps the arm inside its limits
    for the whole default episode, so the episode ends by truncation)."""
    u = env.unwrapped
    model = u.nominal_model()
    return np.clip(model.gravity(info["q"]) / u.robot.torque_limits, -1.0, 1.0)


def _wrappers(env) -> list[type]:
    out = []
    while isinstance(env, gym.Wrapper):
        out.append(type(env))
        env = env.env
    return out


# ---------------------------------------------------------------------- TimeLimit and spec
@pytest.mark.parametrize("knobs, steps", [
    ({}, 2000),                                              # 4 s at 500 Hz
    ({"episode_seconds": 0.5}, 250),
    ({"episode_seconds": 6.0}, 3000),                        # longer than the default
    ({"control_freq": 250, "episode_seconds": 1.0}, 250),
    ({"physics_freq": 2000, "control_freq": 1000, "episode_seconds": 0.1}, 100),
])
def test_made_env_has_a_time_limit_of_its_own_episode_length(make_env, knobs, steps):
    env = make_env(**knobs)
    assert env.spec.max_episode_steps == steps == env.unwrapped.max_steps
    assert TimeLimit in _wrappers(env)
    assert gym.spec(ntsmc_gym.ENV_ID).max_episode_steps is None  # depends on the knobs


@pytest.mark.parametrize("knobs, steps", [({}, 2000), ({"episode_seconds": 0.5}, 250)])
def test_time_aware_observation_counts_and_truncates_at_the_last_step(make_env, knobs, steps):
    env = TimeAwareObservation(make_env(**knobs))
    assert env.max_timesteps == steps
    obs, info = env.reset(seed=0)
    assert obs[-1] == 0 and env.observation_space.contains(obs)
    for t in range(1, steps + 1):
        obs, _, term, trunc, info = env.step(_gravity_action(env, info))
        assert not term
        assert obs[-1] == t  # the time entry: steps elapsed
        assert trunc == (t == steps), t
    assert env.observation_space.contains(obs)
    assert not env.unwrapped._episode_ready  # the env's own truncation, at the same step


def test_normalized_time_reaches_one_at_the_end(make_env):
    env = TimeAwareObservation(make_env(episode_seconds=0.02), normalize_time=True)
    obs, info = env.reset(seed=0)
    for _ in range(10):
        obs, _, _, trunc, info = env.step(_gravity_action(env, info))
    assert trunc and obs[-1] == np.float32(1.0)


def test_explicit_max_episode_steps_shortens_and_the_spec_rebuilds(make_env):
    env = make_env(episode_seconds=0.1, max_episode_steps=20)
    assert env.spec.max_episode_steps == 20
    _, info = env.reset(seed=0)
    for t in range(1, 21):
        _, _, term, trunc, info = env.step(_gravity_action(env, info))
        assert trunc == (t == 20) and not term
    again = gym.make(make_env(episode_seconds=0.5).spec)  # the made env's spec rebuilds it
    try:
        assert again.spec.max_episode_steps == 250
        _, info = again.reset(seed=0)
        n = 0
        while True:
            _, _, term, trunc, info = again.step(_gravity_action(again, info))
            n += 1
            if term or trunc:
                break
        assert (n, trunc) == (250, True)
    finally:
        again.close()


def test_direct_construction_still_truncates_by_itself():
    env = ArmTrackingEnv(episode_seconds=0.02)
    try:
        _, info = env.reset(seed=0)
        flags = [env.step(_gravity_action(env, info))[3] for _ in range(10)]
        assert flags == [False] * 9 + [True]
    finally:
        env.close()


def test_vector_env_and_sync_vector_env_truncate_at_the_same_step():
    kw = dict(episode_seconds=0.02)
    native = gym.make_vec(ntsmc_gym.ENV_ID, num_envs=2, vectorization_mode="vector_entry_point",
                          **kw)
    sync = gym.make_vec(ntsmc_gym.ENV_ID, num_envs=2, vectorization_mode="sync", **kw)
    try:
        assert isinstance(native, ArmTrackingVectorEnv)
        assert sync.envs[0].spec.max_episode_steps == 10
        for venv in (native, sync):
            venv.reset(seed=0)
            truncs = [venv.step(np.zeros((2, 6)))[3].tolist() for _ in range(10)]
            assert truncs == [[False, False]] * 9 + [[True, True]]
    finally:
        native.close()
        sync.close()
    ArmTrackingVectorEnv(num_envs=1, max_episode_steps=10, **kw).close()  # its own length: fine
    with pytest.raises(ValueError, match="max_episode_steps=11.*10 steps"):
        ArmTrackingVectorEnv(num_envs=1, max_episode_steps=11, **kw)


# ---------------------------------------------------------------------- render fps
@pytest.mark.parametrize("control_freq", [500, 250])
def test_render_fps_is_the_control_rate_and_record_video_reads_it(make_env, control_freq,
                                                                   tmp_path, monkeypatch):
    env = make_env(render_mode="rgb_array", control_freq=control_freq, physics_freq=1000)
    assert env.metadata["render_fps"] == control_freq == env.unwrapped.metadata["render_fps"]
    assert ArmTrackingEnv.metadata["render_fps"] == 500  # the class: the default rate
    # RecordVideo reads the fps in its constructor, before it imports moviepy (not a
    # dependency): a stand-in module lets the real constructor run without it
    monkeypatch.setitem(sys.modules, "moviepy", sys.modules.get("moviepy")
                        or types.ModuleType("moviepy"))
    rec = RecordVideo(env, str(tmp_path / "video"), episode_trigger=lambda episode: True,
                      disable_logger=True)
    assert rec.frames_per_sec == control_freq
    # an agent deciding every 4 control steps renders at a quarter of the rate
    repeated = ActionRepeat(make_env(render_mode="rgb_array", control_freq=control_freq,
                                     physics_freq=1000), 4)
    assert repeated.metadata["render_fps"] == control_freq / 4


# ---------------------------------------------------------------------- check_env
@pytest.mark.parametrize("scenario", ["nominal", "full"])
def test_check_env_passes_with_the_render_check_on_a_headless_machine(make_env, monkeypatch,
                                                                      scenario):
    monkeypatch.setattr(arm_tracking, "display_available", lambda: False)
    env = make_env(scenario=scenario, episode_seconds=0.2)
    assert env.unwrapped.metadata["render_modes"] == ["rgb_array"]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # not even a warning
        check_env(env.unwrapped)
    with pytest.raises(RuntimeError, match="needs a display"):
        make_env(render_mode="human")


def test_render_modes_list_human_where_a_display_exists(make_env, monkeypatch):
    monkeypatch.setattr(arm_tracking, "display_available", lambda: True)
    assert make_env().metadata["render_modes"] == ["rgb_array", "human"]


# ---------------------------------------------------------------------- rendering options
def test_frame_size_and_camera(make_env):
    env = make_env(render_mode="rgb_array", render_width=64, render_height=48)
    env.reset(seed=0)
    img = env.render()
    assert img.shape == (48, 64, 3) and img.dtype == np.uint8 and img.std() > 1.0
    near = make_env(render_mode="rgb_array", render_width=64, render_height=48,
                    camera={"distance": 0.8, "yaw": -30.0})
    near.reset(seed=0)
    assert not np.array_equal(near.render(), img)
    cam = near.unwrapped._renderer.camera
    assert cam == Camera(distance=0.8, yaw=-30.0) and cam.pitch == -20.0
    same = make_env(render_mode="rgb_array", render_width=64, render_height=48,
                    camera=Camera(distance=0.8, yaw=-30.0))
    same.reset(seed=0)
    np.testing.assert_array_equal(same.render(), near.render())


@pytest.mark.parametrize("kwargs, name, bad", [
    (dict(render_width=0), "render_width", 0),
    (dict(render_width=5000), "render_width", 5000),
    (dict(render_width=64.0), "render_width", 64.0),
    (dict(render_height=True), "render_height", True),
    (dict(render_height="48"), "render_height", "48"),
    (dict(render_height=float("nan")), "render_height", float("nan")),
    (dict(camera={"distance": -1.0}), "distance", -1.0),
    (dict(camera={"pitch": 120.0}), "pitch", 120.0),
    (dict(camera={"target": (0.0, 0.0)}), "target", (0.0, 0.0)),
    (dict(camera={"fov": 0.0}), "fov", 0.0),
    (dict(camera={"zoom": 2.0}), "zoom", "zoom"),
    (dict(camera="top"), "camera", "top"),
    (dict(reference_marker=1), "reference_marker", 1),
])
def test_bad_rendering_arguments_raise_naming_them(kwargs, name, bad):
    with pytest.raises(ValueError) as exc:
        gym.make(ntsmc_gym.ENV_ID, render_mode="rgb_array", **kwargs)
    msg = str(exc.value)
    assert name in msg and (bad if isinstance(bad, str) else repr(bad)) in msg, msg
    with pytest.raises(ValueError, match="does not render"):
        ArmTrackingVectorEnv(num_envs=1, **kwargs)


def test_reference_marker_is_visual_only_at_the_reference_tool_position(make_env):
    env = make_env(render_mode="rgb_array", scenario="reaching", render_width=160,
                   render_height=120)
    _, info = env.reset(seed=1)
    for _ in range(5):
        _, _, _, _, info = env.step(np.zeros(6))
    with_marker = env.render()
    u = env.unwrapped
    r, c = u._renderer, u._client
    assert r._body >= 0
    pos, _ = pb.getBasePositionAndOrientation(r._body, physicsClientId=c)
    np.testing.assert_allclose(pos, r.tool_position(info["q_ref"]), rtol=0, atol=1e-12)
    assert pb.getCollisionShapeData(r._body, -1, physicsClientId=c) == ()  # no collision
    assert pb.getDynamicsInfo(r._body, -1, physicsClientId=c)[0] == 0.0  # no mass
    # the forward kinematics is PyBullet's: the tool link at the true state
    tool = pb.getLinkState(u.plant.body, u.plant.tool_id, computeForwardKinematics=1,
                           physicsClientId=c)[4]
    np.testing.assert_allclose(r.tool_position(info["q"]), tool, rtol=0, atol=1e-6)  # µm
    plain = make_env(render_mode="rgb_array", scenario="reaching", render_width=160,
                     render_height=120, reference_marker=False)
    plain.reset(seed=1)
    for _ in range(5):
        plain.step(np.zeros(6))
    without = plain.render()
    assert plain.unwrapped._renderer._body < 0
    green = (with_marker[..., 1].astype(int) - with_marker[..., 0]) > 60
    assert green.sum() > (((without[..., 1].astype(int) - without[..., 0]) > 60).sum() + 5)


def _trace(env, seed: int, render: bool, steps: int = 40) -> np.ndarray:
    out = []
    for episode in range(2):  # the second one rebuilds the world (and the marker)
        obs, info = env.reset(seed=seed if episode == 0 else None)
        out += [obs, info["q"], info["dq"]]
        for _ in range(steps):
            obs, reward, term, trunc, info = env.step(_gravity_action(env, info))
            if render:
                frame = env.render()
                assert frame.shape == (24, 32, 3)
            out += [obs, info["q"], info["dq"], info["tau_dist"], [reward, term, trunc]]
    return np.concatenate([np.ravel(np.asarray(x, dtype=float)) for x in out])


def test_rendering_does_not_change_the_trajectory_bit_for_bit(make_env):
    kw = dict(scenario="full", measure_velocity=True, render_width=32, render_height=24)
    rendered = _trace(make_env(render_mode="rgb_array", **kw), 3, render=True)
    plain = _trace(make_env(**kw), 3, render=False)
    np.testing.assert_array_equal(rendered, plain)


def test_human_mode_marker_updates_do_not_change_the_trajectory(make_env):
    """What ``render_mode="human"`` adds to ``reset`` and ``step`` (aim the GUI camera, move
    the marker every step), run on a headless client: the same trajectory bit for bit."""
    kw = dict(scenario="full", measure_velocity=True)
    env = make_env(**kw)
    u = env.unwrapped
    u._renderer.aim_gui()
    u._human = True  # the GUI's per-step marker updates, without a window
    moved = _trace(env, 5, render=False)
    assert u._renderer._body >= 0
    pos, _ = pb.getBasePositionAndOrientation(u._renderer._body, physicsClientId=u._client)
    k = u._steps - u._cblock
    np.testing.assert_allclose(pos, u._renderer.tool_position(u._q_ref[k]), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(moved, _trace(make_env(**kw), 5, render=False))


# ---------------------------------------------------------------------- documentation
def test_the_docstring_has_a_version_history():
    doc = ArmTrackingEnv.__doc__
    history = doc.split("## Version History", 1)[1]
    assert "* v0:" in history
