"""Configuration of the arm-tracking task and the named scenarios.

:class:`ArmTrackingConfig` holds the robot and timing knobs directly and the others in frozen
sections (``reference``, ``noise``, ``disturbance``, ``mismatch``, ``reward``). Every field of
a section *is* a keyword argument of ``gym.make`` under its own name (``noise_std`` is
``config.noise.noise_std``), so the default, unit, description and check of a knob are written
once, where the field is declared; :data:`FLAT_KNOBS` maps each keyword to its section and is
checked for duplicates at import. A scenario is only a set of keyword defaults
(:data:`SCENARIOS`); fractions refer to each joint's torque limit so that one scenario suits any
arm. A config is validated when it is built: a bad value raises ``ValueError`` naming the field.

One keyword is not a field: ``measurement_delay_s`` (seconds) is converted by
:meth:`ArmTrackingConfig.from_scenario` and :meth:`~ArmTrackingConfig.replace` into the knob
``measurement_delay`` (control steps, what the config stores), see
:func:`measurement_delay_steps`.

>>> cfg = ArmTrackingConfig.from_scenario("noise", dist_step=0.01)
>>> cfg.noise.noise_std, cfg.disturbance.dist_step, cfg.flat()["outlier_scale"]
((0.001, 0.003), 0.01, 10.0)
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np

from ntsmc_gym.envs.disturbances import DisturbanceConfig
from ntsmc_gym.envs.knobs import (
    check_fields,
    choice,
    documented,
    flag,
    fmt,
    knob,
    knob_rows,
    number,
    path_or_name,
    span,
)
from ntsmc_gym.envs.noise import MAX_MEASUREMENT_DELAY, NoiseConfig
from ntsmc_gym.envs.trajectories import TrajectoryConfig

__all__ = ["DELAY_SECONDS_KEY", "FLAT_KNOBS", "SCENARIOS", "ArmTrackingConfig", "MismatchConfig",
           "RewardConfig", "measurement_delay_steps", "scenario_table_markdown"]

_NOISE = dict(
    noise_std=(1e-3, 3e-3),
    velocity_noise_std=(0.02, 0.05),
    noise_drift=0.2,
    outlier_prob=1e-3,
    outlier_scale=10.0,
    quantization=2 * np.pi / 2**16,
)
_DISTURBANCE = dict(
    dist_sine=0.02,
    dist_step=0.02,
    dist_ou=0.02,
    ee_force=(0.0, 0.0, -10.0),
)
_MISMATCH = dict(
    payload_mass=1.0,
    link_mass_scale=(1.0, 1.2),
    viscous_friction=0.01,
    coulomb_friction=0.01,
)

SCENARIOS: dict[str, dict] = {
    "nominal": {},
    "noise": dict(_NOISE),
    "disturbance": dict(_DISTURBANCE),
    "mismatch": dict(_MISMATCH),
    "full": {**_NOISE, **_DISTURBANCE, **_MISMATCH},
    # the reaching phase: ``full`` started 0.1 rad off the reference on every joint (random
    # signs per episode), so the controllers must first reach the sliding surface
    "reaching": {**_NOISE, **_DISTURBANCE, **_MISMATCH, "initial_error": 0.1},
}
"""Scenario name -> keyword overrides (see the README's table, :func:`scenario_table_markdown`)."""

#: At most this many physics steps per control step (memory of the precomputed blocks).
MAX_SUBSTEPS = 1000
#: Longest episode, s (11.6 days; its step count stays an exact integer at any control rate).
MAX_EPISODE_SECONDS = 1e6


@documented
@dataclass(frozen=True)
class MismatchConfig:
    """Model-mismatch section: changes of the plant only, never of the nominal model."""

    payload_mass: float = knob(
        0.0, "kg", "point-like payload at the tool (a 4 cm solid sphere)", number(0.0, None))
    link_mass_scale: tuple[float, float] = knob(
        (1.0, 1.0), "factor range", "factor on every link's mass and inertia, drawn per episode",
        span(0.0, None, lo_open=True))
    viscous_friction: float = knob(
        0.0, "× τ_max per rad/s", "viscous joint friction", number(0.0, None))
    coulomb_friction: float = knob(
        0.0, "× τ_max", "Coulomb joint friction (with stiction)", number(0.0, None))

    def __post_init__(self) -> None:
        check_fields(self)


@documented
@dataclass(frozen=True)
class RewardConfig:
    """Reward section (for RL; the metrics do not use it):
    ``r = exp(-||q - q_ref|| / reward_error_scale) - reward_effort_weight · mean(a²)``."""

    reward_error_scale: float = knob(
        0.1, "rad", "tracking error at which the reward falls to 1/e",
        number(0.0, None, lo_open=True))
    reward_effort_weight: float = knob(
        0.01, "-", "weight of the mean squared normalized action", number(0.0, None))

    def __post_init__(self) -> None:
        check_fields(self)


#: The keyword giving ``measurement_delay`` in seconds (not a field: converted to control steps).
DELAY_SECONDS_KEY = "measurement_delay_s"
_seconds_check = number(0.0, None)


def measurement_delay_steps(seconds: Any, control_freq: int) -> int:
    """A sensor latency of ``seconds`` as control steps at ``control_freq`` Hz.

    It must be a whole number of control periods (to 1e-9 relative: ``0.006`` s at 500 Hz is
    3 steps); anything else is refused rather than rounded, so that the latency simulated is
    the one asked for.

    >>> measurement_delay_steps(0.006, 500)
    3

    Raises:
        ValueError: NaN, infinite, negative or non-numeric ``seconds``, not a whole number of
            control periods, or more than ``MAX_MEASUREMENT_DELAY`` steps (the message names
            ``measurement_delay_s`` and the value).
    """
    s = _seconds_check(DELAY_SECONDS_KEY, seconds)
    steps = s * control_freq
    if steps > MAX_MEASUREMENT_DELAY + 0.5:
        raise ValueError(f"{DELAY_SECONDS_KEY}={seconds!r} is {steps:.6g} control steps at "
                         f"control_freq={control_freq}, more than the {MAX_MEASUREMENT_DELAY} "
                         "allowed")
    k = round(steps)
    if abs(steps - k) > 1e-9 * max(1.0, steps):
        lo, hi = math.floor(steps), math.ceil(steps)
        raise ValueError(f"{DELAY_SECONDS_KEY}={seconds!r} is {steps:.6g} control periods "
                         f"(1/control_freq = 1/{control_freq} s), not a whole number: use "
                         f"{lo / control_freq:g} or {hi / control_freq:g} s, or "
                         "measurement_delay in control steps")
    return int(k)


def _section(cls: type) -> Any:
    return field(default_factory=cls, metadata={"section": cls})


@dataclass(frozen=True)
class ArmTrackingConfig:
    """All knobs of ``ntsmc_gym/ArmTracking-v0``: robot and timing fields, then sections.

    Build it with :meth:`from_scenario` (a scenario's defaults plus keyword overrides, as
    ``gym.make`` does) or directly from sections, e.g.
    ``ArmTrackingConfig(noise=NoiseConfig(noise_std=0.002))``; :meth:`replace` changes
    keywords, :meth:`flat` lists them all. Every keyword of ``gym.make``:
    """

    robot: str = knob(
        "puma560", "-", "`puma560`, `ur5` or the path of a URDF with revolute joints",
        path_or_name)
    armature: bool | None = knob(
        None, "-", "rotor inertia J_a on the mass-matrix diagonal, plant and model (None = "
        "robot default: on for `puma560` and `ur5`; a URDF path has none)",
        flag(none_ok=True))
    physics_freq: int = knob(
        1000, "Hz", "plant integration rate (a multiple of control_freq)",
        number(1, 100_000, integer=True))
    control_freq: int = knob(
        500, "Hz", "control rate (the action is held over a control period)",
        number(1, 100_000, integer=True))
    episode_seconds: float = knob(
        4.0, "s", f"episode length (at least one control period, at most "
        f"{MAX_EPISODE_SECONDS:g} s)", number(0.0, MAX_EPISODE_SECONDS, lo_open=True))
    measure_velocity: bool = knob(
        False, "-", "also measure joint velocities (noisy)", flag())
    scenario: str = knob(
        "nominal", "-", "name of the scenario whose defaults were used", choice(tuple(SCENARIOS)))
    reference: TrajectoryConfig = _section(TrajectoryConfig)
    noise: NoiseConfig = _section(NoiseConfig)
    disturbance: DisturbanceConfig = _section(DisturbanceConfig)
    mismatch: MismatchConfig = _section(MismatchConfig)
    reward: RewardConfig = _section(RewardConfig)

    def __post_init__(self) -> None:
        check_fields(self)
        for f in dataclasses.fields(self):
            cls = f.metadata.get("section")
            value = getattr(self, f.name)
            if cls is None or isinstance(value, cls):
                continue
            if not isinstance(value, Mapping):
                raise ValueError(f"{f.name} must be a {cls.__name__} or a mapping of its "
                                 f"fields, got {value!r}")
            unknown = sorted(set(value) - {g.name for g in dataclasses.fields(cls)})
            if unknown:
                raise ValueError(f"unknown {f.name} field(s) {unknown}")
            object.__setattr__(self, f.name, cls(**value))
        self._check_across_sections()

    def _check_across_sections(self) -> None:
        pf, cf = self.physics_freq, self.control_freq
        if pf % cf != 0:
            raise ValueError(f"physics_freq={pf} must be a multiple of control_freq={cf}")
        if pf // cf > MAX_SUBSTEPS:
            raise ValueError(f"physics_freq / control_freq = {pf}/{cf} exceeds {MAX_SUBSTEPS} "
                             "physics steps per control step")
        if round(self.episode_seconds * cf) < 1:
            raise ValueError(f"episode_seconds={self.episode_seconds!r} is shorter than one "
                             f"control period (1/control_freq = 1/{cf} s)")
        ref = self.reference
        if ref.trajectory == "multisine":
            top, of = ref.traj_frequency[1] * ref.traj_components, (
                f"traj_frequency={ref.traj_frequency!r} times traj_components="
                f"{ref.traj_components} (harmonics)")
        else:
            top, of = ref.traj_frequency[1], f"traj_frequency={ref.traj_frequency!r}"
        if top > cf / 2:
            raise ValueError(f"{of} exceeds the Nyquist frequency of control_freq={cf} Hz")
        if ref.traj_segment_seconds < 1.0 / cf:
            raise ValueError(f"traj_segment_seconds={ref.traj_segment_seconds!r} is shorter "
                             f"than one control period (1/control_freq = 1/{cf} s)")
        if self.disturbance.dist_sine_freq[1] > pf / 2:
            raise ValueError(f"dist_sine_freq={self.disturbance.dist_sine_freq!r} exceeds the "
                             f"Nyquist frequency of physics_freq={pf} Hz")

    # ------------------------------------------------------------------ flat keywords
    @classmethod
    def from_scenario(cls, scenario: str = "nominal", **overrides: Any) -> ArmTrackingConfig:
        """The scenario's defaults, then ``overrides`` (any keyword of :data:`FLAT_KNOBS`).

        Raises:
            ValueError: unknown scenario or keyword (listing the valid ones), or a bad value.
        """
        if not isinstance(scenario, str) or scenario not in SCENARIOS:
            raise ValueError(f"unknown scenario {scenario!r}: expected one of {list(SCENARIOS)}")
        return cls._from_flat({**SCENARIOS[scenario], **overrides, "scenario": scenario},
                              overrides)

    @classmethod
    def _from_flat(cls, flat: Mapping[str, Any],
                   explicit: Mapping[str, Any] = MappingProxyType({})) -> ArmTrackingConfig:
        """The config of the keywords ``flat``; ``explicit`` are those the caller passed (the
        rest are defaults), which decides what ``measurement_delay_s`` may conflict with."""
        if DELAY_SECONDS_KEY in explicit:
            if "measurement_delay" in explicit:
                raise ValueError(
                    f"give measurement_delay (control steps) or {DELAY_SECONDS_KEY} (s), not "
                    f"both: got measurement_delay={explicit['measurement_delay']!r}, "
                    f"{DELAY_SECONDS_KEY}={explicit[DELAY_SECONDS_KEY]!r}")
            flat = dict(flat)
            seconds = flat.pop(DELAY_SECONDS_KEY)
            cf = _CONTROL_FREQ.metadata["check"]("control_freq",
                                                  flat.get("control_freq", _CONTROL_FREQ.default))
            flat["measurement_delay"] = measurement_delay_steps(seconds, cf)
        unknown = sorted(set(flat) - set(FLAT_KNOBS))
        if unknown:
            raise ValueError(f"unknown environment option(s) {unknown}; valid: "
                             f"{sorted([*FLAT_KNOBS, DELAY_SECONDS_KEY])}")
        kwargs: dict[str, Any] = {k: v for k, v in flat.items() if FLAT_KNOBS[k] is None}
        for name, sec in _SECTIONS.items():
            kwargs[name] = sec(**{k: v for k, v in flat.items() if FLAT_KNOBS[k] == name})
        return cls(**kwargs)

    def flat(self) -> dict[str, Any]:
        """Every keyword and its value (robot and timing first, then section by section)."""
        return {k: getattr(self if sec is None else getattr(self, sec), k)
                for k, sec in FLAT_KNOBS.items()}

    def replace(self, **overrides: Any) -> ArmTrackingConfig:
        """A copy with some keywords changed (use :meth:`from_scenario` for another scenario)."""
        if "scenario" in overrides:
            raise ValueError("replace() keeps the scenario; use from_scenario(scenario, ...)")
        return self._from_flat({**self.flat(), **overrides}, overrides)


_CONTROL_FREQ = next(f for f in dataclasses.fields(ArmTrackingConfig) if f.name == "control_freq")
_SECTIONS: dict[str, type] = {f.name: f.metadata["section"]
                              for f in dataclasses.fields(ArmTrackingConfig)
                              if "section" in f.metadata}


def _flat_index() -> dict[str, str | None]:
    """Keyword -> section attribute (``None``: a direct field); raises on a duplicate name."""
    index: dict[str, str | None] = {}
    groups = [(None, ArmTrackingConfig)] + list(_SECTIONS.items())
    for sec, cls in groups:
        for name, *_ in knob_rows(cls):
            if name in index or name in _SECTIONS:
                raise TypeError(f"knob {name!r} of {cls.__name__} is not unique")
            index[name] = sec
        undocumented = [f.name for f in dataclasses.fields(cls)
                        if "unit" not in f.metadata and "section" not in f.metadata]
        if undocumented:
            raise TypeError(f"{cls.__name__} fields {undocumented} are not knobs")
    return index


FLAT_KNOBS: dict[str, str | None] = _flat_index()
"""Every keyword of ``gym.make`` -> the section holding it (``None``: a direct field)."""

_unknown_in_scenarios = sorted({k for v in SCENARIOS.values() for k in v} - set(FLAT_KNOBS))
if _unknown_in_scenarios:
    raise TypeError(f"SCENARIOS set unknown knobs {_unknown_in_scenarios}")


def _knob_rows_all() -> list[tuple[str, str | None, str, Any, str]]:
    rows = [(n, None, u, d, doc) for n, u, d, doc in knob_rows(ArmTrackingConfig)]
    for sec, cls in _SECTIONS.items():
        rows += [(n, sec, u, d, doc) for n, u, d, doc in knob_rows(cls)]
    return rows


ArmTrackingConfig.__doc__ = (ArmTrackingConfig.__doc__ or "").rstrip() + "\n\n" + "\n".join(
    ["    | knob | section | unit | default | description |", "    |---|---|---|---|---|"]
    + [f"    | `{n}` | {s or '-'} | {u} | {fmt(d)} | {doc} |"
       for n, s, u, d, doc in _knob_rows_all()]
) + "\n"


def scenario_table_markdown() -> str:
    """The README's scenario table: every knob of each section some scenario changes, its unit
    and its value in each scenario (the ``nominal`` column is the default)."""
    configs = {s: ArmTrackingConfig.from_scenario(s).flat() for s in SCENARIOS}
    touched = {FLAT_KNOBS[k] for v in SCENARIOS.values() for k in v}
    head = ["knob", "unit"] + [f"`{s}`" for s in SCENARIOS]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, sec, unit, _, _ in _knob_rows_all():
        if sec in touched:
            cells = [f"`{name}`", unit] + [fmt(configs[s][name]) for s in SCENARIOS]
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
