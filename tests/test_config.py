"""The environment's configuration: flat keywords <-> sections, validation, the README table."""

from __future__ import annotations

import dataclasses
import math
import numbers
import pickle
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import ntsmc_gym
from ntsmc_gym.envs import scenarios
from ntsmc_gym.envs.disturbances import DisturbanceConfig
from ntsmc_gym.envs.knobs import knob, number
from ntsmc_gym.envs.noise import NoiseConfig
from ntsmc_gym.envs.scenarios import (
    FLAT_KNOBS,
    SCENARIOS,
    ArmTrackingConfig,
    scenario_table_markdown,
)
from ntsmc_gym.robots import ASSET_DIR
from ntsmc_gym.spec import task_spec

DEFAULTS = ArmTrackingConfig().flat()

#: A valid value different from the default, for every keyword (a new knob needs one here).
SAMPLE = dict(
    robot="ur5", armature=False, physics_freq=2000, control_freq=250, episode_seconds=1.0,
    measure_velocity=True, scenario="noise",
    trajectory="minjerk", traj_amplitude=(0.1, 0.3), traj_frequency=(0.2, 0.3), traj_margin=0.2,
    traj_components=2, traj_via_points=5, traj_segment_seconds=1.0, initial_error=0.01,
    noise_std=(0.001, 0.002), velocity_noise_std=(0.01, 0.02), noise_distribution="student_t",
    noise_dof=4.0, noise_drift=0.1, noise_drift_period=2.0, outlier_prob=0.01, outlier_scale=5.0,
    quantization=1e-4, measurement_delay=2,
    dist_sine=0.01, dist_sine_freq=(1.0, 3.0), dist_step=0.01, dist_step_time=0.5, dist_ou=0.01,
    dist_ou_tau=0.1, ee_force=(1.0, 2.0, 3.0), ee_force_time=0.5,
    payload_mass=0.5, link_mass_scale=(0.9, 1.1), viscous_friction=0.02, coulomb_friction=0.02,
    reward_error_scale=0.2, reward_effort_weight=0.0,
)


def _is_number(v) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool)


#: Keywords whose value is a number or a tuple of numbers.
NUMERIC = [k for k, v in DEFAULTS.items()
           if _is_number(v) or (isinstance(v, tuple) and all(map(_is_number, v)))]
RANGES = [k for k in NUMERIC if isinstance(DEFAULTS[k], tuple) and len(DEFAULTS[k]) == 2]


def _section_value(cfg: ArmTrackingConfig, name: str):
    sec = FLAT_KNOBS[name]
    return getattr(cfg if sec is None else getattr(cfg, sec), name)


# ---------------------------------------------------------------------- structure
def test_every_keyword_is_one_section_field_by_name():
    assert set(SAMPLE) == set(FLAT_KNOBS)  # keeps SAMPLE complete
    sections = {f.name: f.type for f in dataclasses.fields(ArmTrackingConfig)
                if "section" in f.metadata}
    assert sorted(sections) == ["disturbance", "mismatch", "noise", "reference", "reward"]
    for name, sec in FLAT_KNOBS.items():
        assert name not in sections
        holder = ArmTrackingConfig if sec is None else type(getattr(ArmTrackingConfig(), sec))
        (field,) = [f for f in dataclasses.fields(holder) if f.name == name]
        assert field.metadata["unit"] and field.metadata["doc"]
        assert f"`{name}`" in ArmTrackingConfig.__doc__  # the generated docstring table
    cfg = ArmTrackingConfig.from_scenario(SAMPLE["scenario"], **{
        k: v for k, v in SAMPLE.items() if k != "scenario"})
    for name, value in SAMPLE.items():
        assert value != DEFAULTS[name], name
        assert _section_value(cfg, name) == value
        assert cfg.flat()[name] == value


def test_duplicate_knob_names_are_refused_at_import(monkeypatch):
    @dataclasses.dataclass(frozen=True)
    class Clash:
        noise_std: float = knob(0.0, "rad", "a second noise_std", number(0.0))

    monkeypatch.setitem(scenarios._SECTIONS, "clash", Clash)
    with pytest.raises(TypeError, match="noise_std"):
        scenarios._flat_index()


def test_one_default_per_knob():
    # Was 1.0 in DisturbanceConfig and 1.5 in ArmTrackingConfig; the README says 1.5 s.
    assert DisturbanceConfig().ee_force_time == 1.5 == DEFAULTS["ee_force_time"]
    assert ArmTrackingConfig().noise == NoiseConfig()
    for name, value in SCENARIOS["full"].items():
        assert ArmTrackingConfig.from_scenario("full").flat()[name] == pytest.approx(value)
    assert ArmTrackingConfig.from_scenario("nominal") == ArmTrackingConfig()


def test_sections_replace_and_config_keyword(make_env):
    cfg = ArmTrackingConfig(noise={"noise_std": 0.002}, episode_seconds=0.1)
    assert cfg.noise == NoiseConfig(noise_std=(0.002, 0.002))
    assert pickle.loads(pickle.dumps(cfg)) == cfg  # crosses process boundaries (VecEnvs)
    other = cfg.replace(dist_step=0.03)
    assert other.disturbance.dist_step == 0.03 and other.noise == cfg.noise
    assert cfg.disturbance.dist_step == 0.0  # frozen: a copy
    with pytest.raises(ValueError, match="scenario"):
        cfg.replace(scenario="full")
    with pytest.raises(ValueError, match="not_a_field"):
        ArmTrackingConfig(noise={"not_a_field": 1})
    with pytest.raises(ValueError, match="noise"):
        ArmTrackingConfig(noise=0.1)
    env = make_env(config=cfg)
    _, info = env.reset(seed=0)
    np.testing.assert_array_equal(info["noise_std"], np.full(6, 0.002))
    assert task_spec(env).max_steps == 50
    with pytest.raises(ValueError, match="either config or keyword"):
        gym.make(ntsmc_gym.ENV_ID, config=cfg, noise_std=0.1)
    with pytest.raises(ValueError, match="ArmTrackingConfig"):
        gym.make(ntsmc_gym.ENV_ID, config={"noise_std": 0.1})


def test_every_section_reaches_the_environment(make_env):
    kwargs = {k: v for k, v in SAMPLE.items() if k != "scenario"}
    env = make_env(scenario="noise", **kwargs)
    obs, info = env.reset(seed=0)
    spec = task_spec(env)
    assert (spec.robot, spec.control_dt, spec.physics_dt) == ("ur5", 1 / 250, 1 / 2000)
    assert spec.max_steps == 250 and spec.measures_velocity and obs.shape == (30,)
    q_ref = obs[spec.obs_layout["q_ref"]]
    np.testing.assert_allclose(np.abs(info["q"] - q_ref), 0.01, atol=1e-6)  # initial_error
    assert info["payload_mass"] == 0.5 and 0.9 <= info["link_mass_scale"] <= 1.1
    assert np.all((info["noise_std"] >= 0.9e-3) & (info["noise_std"] <= 1.1 * 2e-3))
    assert np.all((info["velocity_noise_std"] >= 0.009) & (info["velocity_noise_std"] <= 0.022))
    for _ in range(150):  # past dist_step_time = 0.5 s
        obs, _, term, trunc, info = env.step(np.zeros(6))
        assert not term
    assert np.all(np.abs(info["tau_dist"]) > 0)


def test_unknown_keywords_list_the_valid_ones():
    with pytest.raises(ValueError, match=r"not_a_knob.*valid: \[.*'noise_std'"):
        ArmTrackingConfig.from_scenario("noise", not_a_knob=1)
    with pytest.raises(ValueError, match="windy"):
        ArmTrackingConfig.from_scenario("windy")


# ---------------------------------------------------------------------- README
def test_readme_scenario_table_is_the_generated_one():
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text(encoding="utf-8")
    section = readme.split("\n### Scenarios\n", 1)[1].split("\n#", 1)[0]
    table = "\n".join(ln for ln in section.splitlines() if ln.startswith("|")) + "\n"
    generated = scenario_table_markdown()
    assert table == generated and generated in section
    for name in SCENARIOS["full"]:
        assert f"| `{name}` |" in generated


def test_scenario_table_follows_the_scenarios(monkeypatch):
    monkeypatch.setitem(SCENARIOS, "noise", {**SCENARIOS["noise"], "noise_dof": 7.5})
    row = next(ln for ln in scenario_table_markdown().splitlines() if "`noise_dof`" in ln)
    assert row == "| `noise_dof` | - | 3 | 7.5 | 3 | 3 | 3 | 3 |"


# ---------------------------------------------------------------------- validation
def _raises_naming(name: str, bad, **kwargs) -> None:
    with pytest.raises(ValueError) as exc:
        gym.make(ntsmc_gym.ENV_ID, **{name: bad}, **kwargs)
    assert name in str(exc.value) and repr(bad) in str(exc.value), str(exc.value)


@pytest.mark.parametrize("name,bad", [
    ("outlier_scale", math.nan),  # used to give all-NaN observations
    ("quantization", math.nan),  # used to switch quantization off
    ("noise_std", -0.1),  # used to be a TypeError
    ("noise_std", (0.003, 0.001)),
    ("noise_std", (0.1,)),
    ("noise_std", (0.0, 0.1, 0.2)),
    ("noise_std", "0.1"),
    ("ee_force", (0.0, -10.0)),
    ("link_mass_scale", 0.0),
    ("noise_drift", 1.0),
    ("outlier_prob", 1.5),
    ("noise_distribution", "laplace"),
    ("measure_velocity", 1),
    ("armature", "yes"),
    ("traj_components", 2.5),
    ("robot", 3),
    ("physics_freq", 1000.0),
])
def test_bad_values_raise_naming_the_knob(name, bad):
    _raises_naming(name, bad)


@pytest.mark.parametrize("name", NUMERIC)
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, True])
def test_every_numeric_knob_refuses_nan_inf_and_bools(name, bad):
    _raises_naming(name, bad)
    if isinstance(DEFAULTS[name], tuple):
        _raises_naming(name, DEFAULTS[name][:-1] + (bad,))


@pytest.mark.parametrize("name", RANGES)
def test_ranges_take_a_scalar_or_a_pair(name):
    lo, hi = SAMPLE[name]
    cfg = ArmTrackingConfig.from_scenario(**{name: hi})
    assert _section_value(cfg, name) == (hi, hi)
    assert _section_value(ArmTrackingConfig.from_scenario(**{name: [lo, hi]}), name) == (lo, hi)
    for bad in [(hi, lo), (lo,), (lo, hi, hi), -1.0]:
        with pytest.raises(ValueError, match=name):
            ArmTrackingConfig.from_scenario(**{name: bad})


def test_scalar_noise_std_is_a_fixed_level(make_env):
    env = make_env(noise_std=0.002)
    _, info = env.reset(seed=0)
    np.testing.assert_array_equal(info["noise_std"], np.full(6, 0.002))


@pytest.mark.parametrize("kwargs,names", [
    (dict(physics_freq=1000, control_freq=300), ["physics_freq", "control_freq"]),
    (dict(physics_freq=2000, control_freq=1), ["physics_freq", "control_freq"]),
    (dict(episode_seconds=0.001), ["episode_seconds", "control_freq"]),
    (dict(traj_frequency=300.0), ["traj_frequency", "control_freq"]),
    (dict(trajectory="multisine", traj_frequency=100.0), ["traj_frequency", "traj_components"]),
    (dict(traj_segment_seconds=0.001), ["traj_segment_seconds", "control_freq"]),
    (dict(dist_sine_freq=600.0), ["dist_sine_freq", "physics_freq"]),
    (dict(robot=str(ASSET_DIR / "ur5.urdf"), armature=True), ["armature", "built-in"]),
])
def test_inconsistent_knobs_raise_naming_them(kwargs, names):
    with pytest.raises(ValueError) as exc:
        gym.make(ntsmc_gym.ENV_ID, **kwargs)
    assert all(n in str(exc.value) for n in names), str(exc.value)


# ---------------------------------------------------------------------- property-based
_ANY_FLOAT = st.floats(allow_nan=True, allow_infinity=True)
_WILD = st.one_of(
    _ANY_FLOAT,
    st.sampled_from([0, -0.0, -1.0, -1e-9, 1e-300, 1e300, -1e300, math.nan, math.inf, True,
                     False, None, "1", 10**400]),
    st.integers(-10**6, 10**6),
    st.tuples(_ANY_FLOAT, _ANY_FLOAT),
    st.lists(_ANY_FLOAT, max_size=4).map(tuple),
)
_CHOICES = dict(robot=["puma560", "ur5"], armature=[None, True, False],
                trajectory=["sine", "multisine", "minjerk"],
                noise_distribution=["gaussian", "student_t"],
                physics_freq=[250, 500, 1000, 2000], control_freq=[250, 500, 1000])


def _plausible(name: str) -> st.SearchStrategy:
    d = DEFAULTS[name]
    if name in _CHOICES:
        return st.sampled_from(_CHOICES[name])
    if name == "episode_seconds":
        return st.floats(0.002, 0.1)
    if isinstance(d, bool):
        return st.booleans()
    if isinstance(d, int):
        return st.integers(1, 2 * max(d, 2))  # a default of 0 (measurement_delay): 1..4
    if isinstance(d, float):
        return st.floats(0.0, 4 * max(d, 1.0)) if name != "initial_error" else st.one_of(
            st.floats(-0.2, 0.2), st.lists(st.floats(-0.2, 0.2), min_size=1, max_size=7))
    if len(d) == 3:
        return st.tuples(*[st.floats(-50.0, 50.0)] * 3)
    part = st.floats(0.0, 2 * max(d[1], 1.0))
    return st.one_of(part, st.tuples(part, part))  # may be reversed


_KNOBS = [k for k in FLAT_KNOBS if k != "scenario"]


@st.composite
def _configs(draw) -> tuple[str, dict]:
    """A scenario and 1-3 keywords, each plausible (3 in 4) or wild (NaN, inf, huge, bools,
    strings, ranges of any length...)."""
    names = draw(st.permutations(_KNOBS))[:draw(st.integers(1, 3))]
    values = {n: draw(_WILD if draw(st.integers(0, 3)) == 0 else _plausible(n)) for n in names}
    return draw(st.sampled_from(list(SCENARIOS))), values


@settings(max_examples=40, deadline=None, database=None)
@given(_configs())
def test_random_configs_build_a_finite_env_or_name_the_bad_knob(drawn):
    scenario, kwargs = drawn
    kwargs = {"episode_seconds": 0.02, **kwargs}
    try:
        cfg = ArmTrackingConfig.from_scenario(scenario, **kwargs)
        env = gym.make(ntsmc_gym.ENV_ID, scenario=scenario, disable_env_checker=True, **kwargs)
    except ValueError as exc:
        assert any(name in str(exc) for name in kwargs), (kwargs, str(exc))
        return
    same = {k: v for k, v in cfg.flat().items() if k != "scenario"}
    assert ArmTrackingConfig.from_scenario(scenario, **same) == cfg == cfg.replace()
    try:
        obs, info = env.reset(seed=0)
        lay = env.unwrapped.obs_layout
        w = cfg.reward.reward_effort_weight
        for _ in range(3):
            # isfinite(obs) would always hold (a non-finite state is zeroed): check values
            assert np.all(np.isfinite(info["q"])) and np.all(np.isfinite(info["dq"]))
            np.testing.assert_array_equal(obs[lay["q_ref"]], np.float32(info["q_ref"]))
            np.testing.assert_array_equal(obs[lay["dq_ref"]], np.float32(info["dq_ref"]))
            obs, reward, term, trunc, info = env.step(np.zeros(env.action_space.shape))
            assert -w <= reward <= 1.0 or info.get("termination") == "non_finite"
            if term or trunc:
                break
    finally:
        env.close()
