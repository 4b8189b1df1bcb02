"""Everything ``ntsmc-gym`` can run, by name: controllers, RL agents, observers, scenarios and
robots, each with the facts the apps ask about it.

This module sits at the bottom of the apps' imports (it imports the core library only): CLI
choices and help texts, the tuning search spaces, the report's grouping and every "which kind
is this name" question read it. Adding a controller takes its module, one entry in the core's
constructor table (:data:`ntsmc_gym.policies.POLICIES`) and one :class:`ControllerEntry` here;
a test checks that the two tables list the same names.

>>> kind_of("sta"), family_of("sta"), kind_of("sac-residual")
('controller', 'sliding', 'agent')
>>> [c.name for c in CONTROLLERS.entries() if c.family == "sanity"]
['zero']
>>> AGENTS["td3-residual"].base
'pid'
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Generic, Literal, TypeVar

from ntsmc_gym import PACKAGE_DIR
from ntsmc_gym.envs.scenarios import SCENARIOS as _SCENARIO_OVERRIDES
from ntsmc_gym.policies import POLICIES
from ntsmc_gym.robots.models import BUILTIN as _BUILTIN_ROBOTS
from ntsmc_gym.wrappers.factory import OBSERVERS as _OBSERVER_FACTORIES

__all__ = [
    "AGENTS",
    "ALGORITHMS",
    "BASELINE_DIR",
    "CONTROLLERS",
    "FAMILIES",
    "GAINS_DIR",
    "MAIN_POLICY",
    "OBSERVERS",
    "ROBOTS",
    "SCENARIOS",
    "AgentEntry",
    "ControllerEntry",
    "Family",
    "GainRange",
    "ObserverEntry",
    "Registry",
    "RobotEntry",
    "ScenarioEntry",
    "disagreements",
    "family_of",
    "help_list",
    "is_checkpoint_path",
    "kind_of",
]

#: the shipped agents' directory (``ntsmc_gym/baselines/<name>/``)
BASELINE_DIR = PACKAGE_DIR / "baselines"
#: the shipped tuned gains (``ntsmc_gym/gains/<robot>_<scenario>_<policy>.json``)
GAINS_DIR = PACKAGE_DIR / "gains"

Family = Literal["classical", "sliding", "ablation", "sanity"]
#: controller families, in the report's order, with what each groups
FAMILIES: dict[str, str] = {
    "classical": "model-based laws without a sliding surface",
    "sliding": "sliding-mode laws (NN-NTSMC and its relatives)",
    "ablation": "NN-NTSMC with one part removed",
    "sanity": "rows that bound the scale (doing nothing)",
}

E = TypeVar("E")


class Registry(Mapping[str, E], Generic[E]):
    """An ordered, read-only table of entries by ``entry.name``; an unknown name raises
    ``ValueError`` listing the known ones (``KeyError`` stays for ``Mapping`` semantics only
    through :meth:`get`)."""

    def __init__(self, what: str, entries: tuple[E, ...]) -> None:
        self._what = what
        self._by_name: dict[str, E] = {}
        for e in entries:
            name = e.name  # type: ignore[attr-defined]
            if name in self._by_name:
                raise ValueError(f"{what} {name!r} registered twice")
            self._by_name[name] = e

    def __getitem__(self, name: str) -> E:
        try:
            return self._by_name[name]
        except (KeyError, TypeError):
            raise ValueError(f"unknown {self._what} {name!r}: expected one of "
                             f"{list(self._by_name)}") from None

    def __contains__(self, name: object) -> bool:
        return isinstance(name, str) and name in self._by_name

    def __iter__(self) -> Iterator[str]:
        return iter(self._by_name)

    def __len__(self) -> int:
        return len(self._by_name)

    def entries(self) -> tuple[E, ...]:
        """Every entry, in registration order."""
        return tuple(self._by_name.values())

    def names(self) -> list[str]:
        """Every name, in registration order."""
        return list(self._by_name)


# ------------------------------------------------------------------ controllers
@dataclass(frozen=True)
class GainRange:
    """One tuned config field: ``low <= value <= high`` (its units); ``log``: searched in
    log10 (decision variable ``log10(value)``), else linearly."""

    field: str
    low: float
    high: float
    log: bool = True

    def __post_init__(self) -> None:
        if not (math.isfinite(self.low) and math.isfinite(self.high) and self.low < self.high):
            raise ValueError(f"GainRange {self.field!r}: need finite low < high, got "
                             f"{self.low!r}, {self.high!r}")
        if self.log and self.low <= 0:
            raise ValueError(f"GainRange {self.field!r}: a log range needs low > 0, got "
                             f"{self.low!r}")

    def bounds(self) -> tuple[float, float]:
        """Range of the decision variable."""
        if self.log:
            return math.log10(self.low), math.log10(self.high)
        return float(self.low), float(self.high)

    def value(self, x: float) -> float:
        """Decision variable -> field value."""
        return float(10.0 ** x) if self.log else float(x)


@dataclass(frozen=True)
class ControllerEntry:
    """A model-based controller (a name of :data:`ntsmc_gym.policies.POLICIES`).

    Attributes:
        name: its CLI name.
        family: report group (:data:`FAMILIES`).
        summary: one line for help texts and the report.
        search_space: the gains ``tune-policy`` searches (empty: not tunable).
        untunable: why it cannot be tuned (``None`` when ``search_space`` is not empty).
    """

    name: str
    family: Family
    summary: str
    search_space: tuple[GainRange, ...] = ()
    untunable: str | None = None

    def __post_init__(self) -> None:
        if self.family not in FAMILIES:
            raise ValueError(f"controller {self.name!r}: family must be one of "
                             f"{list(FAMILIES)}, got {self.family!r}")
        if bool(self.search_space) == (self.untunable is not None):
            raise ValueError(f"controller {self.name!r}: give a search space or a reason it "
                             "is not tunable, not both")

    @property
    def config_class(self) -> type:
        """Its gains dataclass (fields are the keyword gains of ``make_policy``)."""
        return POLICIES[self.name][0].config_class

    @property
    def fixed(self) -> Mapping[str, object]:
        """Config fields the name fixes (e.g. ``switching="sat"`` for ``ntsmc-sat``)."""
        return dict(POLICIES[self.name][1])

    def gains_path(self, robot: str, scenario: str,
                   directory: str | os.PathLike = GAINS_DIR) -> Path:
        """Where its tuned gains for ``robot`` × ``scenario`` live (may not exist; a variant
        scenario reads its base's file, :attr:`ScenarioEntry.gains_from`)."""
        base = SCENARIOS[scenario].gains_from if scenario in SCENARIOS else scenario
        return Path(directory) / f"{Path(str(robot)).stem}_{base}_{self.name}.json"


_OMEGA = GainRange("omega", 3.0, 100.0)
_ZETA = GainRange("zeta", 0.3, 2.0, log=False)
_K = GainRange("k", 1.0, 1000.0)
_NN_SURFACE = (GainRange("beta", 2.0, 300.0), GainRange("k_s", 50.0, 5e4),
               GainRange("k_r", 0.1, 100.0))

#: every controller, in the report's order
CONTROLLERS: Registry[ControllerEntry] = Registry("policy", (
    ControllerEntry("zero", "sanity", "zero torque: the arm falls under gravity",
                    untunable="the zero-torque law has no gains"),
    ControllerEntry("pd", "classical", "PD + nominal gravity compensation", (_OMEGA, _ZETA)),
    ControllerEntry("pid", "classical", "PID + nominal gravity compensation, anti-windup",
                    (_OMEGA, _ZETA, GainRange("ki_ratio", 0.01, 1.0))),
    ControllerEntry("ctc", "classical", "computed torque on the nominal model", (_OMEGA, _ZETA)),
    ControllerEntry("smc", "sliding", "sliding mode, linear surface, saturated switching",
                    (GainRange("lam", 1.0, 100.0), _K, GainRange("phi", 0.01, 10.0))),
    ControllerEntry("sta", "sliding", "super-twisting (second-order sliding mode)",
                    (GainRange("lam", 1.0, 300.0), GainRange("k1", 0.1, 1000.0),
                     GainRange("k2", 1.0, 1e5))),
    ControllerEntry("ntsmc", "sliding", "non-singular terminal sliding mode, sign switching",
                    (GainRange("beta", 1.0, 300.0), _K)),
    ControllerEntry("ntsmc-sat", "sliding", "NTSMC with a saturated (boundary-layer) switch",
                    (GainRange("beta", 1.0, 300.0), _K, GainRange("phi", 1e-3, 0.5))),
    ControllerEntry("nn-off", "ablation", "NN-NTSMC with the network's learning off",
                    _NN_SURFACE),
    ControllerEntry("nn-ntsmc", "sliding", "NTSMC + an RBF network adapted online (the method)",
                    (*_NN_SURFACE, GainRange("gain", 1e4, 1e8),
                     GainRange("nn_band", 2e-3, 0.2))),
))

#: the method the report measures the others against
MAIN_POLICY = "nn-ntsmc"


# ------------------------------------------------------------------ RL agents
#: the Stable-Baselines3 algorithms the agents are trained with (their hyper-parameters and
#: classes: :mod:`ntsmc_gym.apps.agents.algorithms`)
ALGORITHMS: tuple[str, ...] = ("ppo", "sac", "td3")


@dataclass(frozen=True)
class AgentEntry:
    """A shipped SB3 agent (``ntsmc_gym/baselines/<name>/``).

    Attributes:
        name: its CLI name.
        algo: ``"ppo"``, ``"sac"`` or ``"td3"``.
        base: the controller it adds a residual to (``None``: pure RL).
        summary: one line for help texts.
    """

    name: str
    algo: str
    base: str | None
    summary: str

    def __post_init__(self) -> None:
        if self.algo not in ALGORITHMS:
            raise ValueError(f"agent {self.name!r}: algo must be one of {list(ALGORITHMS)}, "
                             f"got {self.algo!r}")
        if self.base is not None and self.base not in CONTROLLERS:
            raise ValueError(f"agent {self.name!r}: base {self.base!r} is not a controller")

    @property
    def directory(self) -> Path:
        """Where its files live."""
        return BASELINE_DIR / self.name

    @property
    def family(self) -> str:
        """Report group: ``"residual RL"`` or ``"pure RL"``."""
        return "residual RL" if self.base else "pure RL"


#: every shipped agent, in the report's order
AGENTS: Registry[AgentEntry] = Registry("agent", (
    AgentEntry("ppo", "ppo", None, "PPO, torques from the tracking observation"),
    AgentEntry("sac", "sac", None, "SAC, torques from the tracking observation"),
    AgentEntry("td3", "td3", None, "TD3, torques from the tracking observation"),
    AgentEntry("ppo-residual", "ppo", "pid", "PPO residual on top of tuned PID + gravity"),
    AgentEntry("sac-residual", "sac", "pid", "SAC residual on top of tuned PID + gravity"),
    AgentEntry("td3-residual", "td3", "pid", "TD3 residual on top of tuned PID + gravity"),
))


# ------------------------------------------------------------------ observers
@dataclass(frozen=True)
class ObserverEntry:
    """A state estimator (a name of :data:`ntsmc_gym.wrappers.factory.OBSERVERS`).

    Attributes:
        name: its CLI name.
        summary: one line for help texts.
        tuned_by: the ``tune-ukf --filter`` kind whose tuned file replaces its fixed
            covariances (``None``: nothing to tune).
        uses_truth: reads the simulator's true noise statistics (analysis only, never a
            fair competitor).
    """

    name: str
    summary: str
    tuned_by: Literal["ukf", "augmented"] | None = None
    uses_truth: bool = False


#: every observer; a tuned-covariance ``.json`` file is also accepted wherever an observer is
OBSERVERS: Registry[ObserverEntry] = Registry("observer", (
    ObserverEntry("adaptive", "UKF with Sage-Husa estimated R (the default)"),
    ObserverEntry("adaptive-qr", "UKF with Sage-Husa estimated Q and R and process-noise mean"),
    ObserverEntry("fixed", "UKF with fixed default covariances", tuned_by="ukf"),
    ObserverEntry("augmented", "18-state UKF that also estimates the joint-torque disturbance "
                  "(Sage-Husa R)", tuned_by="augmented"),
    ObserverEntry("fd", "finite differences of the measured q (no filter)"),
    ObserverEntry("oracle", "UKF given the true noise covariances (analysis only)",
                  uses_truth=True),
    ObserverEntry("none", "raw measurements (q only, or q and dq with measure_velocity)"),
))


# ------------------------------------------------------------------ scenarios, robots
@dataclass(frozen=True)
class ScenarioEntry:
    """A named set of environment knobs (:data:`ntsmc_gym.envs.scenarios.SCENARIOS`).

    Attributes:
        gains_from: the scenario whose tuned gains it uses (itself unless it is a variant).
    """

    name: str
    summary: str
    gains_from: str = ""

    def __post_init__(self) -> None:
        if not self.gains_from:
            object.__setattr__(self, "gains_from", self.name)

    @property
    def overrides(self) -> Mapping[str, object]:
        """Its knob values over the defaults."""
        return dict(_SCENARIO_OVERRIDES[self.name])


SCENARIOS: Registry[ScenarioEntry] = Registry("scenario", (
    ScenarioEntry("nominal", "exact model, no noise, no disturbance"),
    ScenarioEntry("noise", "sensor noise of unknown, drifting level and outliers"),
    ScenarioEntry("disturbance", "external torques (sine, steps, OU) and a tool force"),
    ScenarioEntry("mismatch", "payload, heavier links and friction the model does not know"),
    ScenarioEntry("full", "noise + disturbance + mismatch"),
    ScenarioEntry("reaching", "full, started 0.1 rad off the reference (the reaching phase)",
                  gains_from="full"),
))


@dataclass(frozen=True)
class RobotEntry:
    """A built-in arm (:data:`ntsmc_gym.robots.models.BUILTIN`); a URDF path is accepted
    wherever a robot is."""

    name: str
    summary: str
    extra: dict[str, str] = field(default_factory=dict)


ROBOTS: Registry[RobotEntry] = Registry("robot", (
    RobotEntry("puma560", "PUMA 560, 6 DOF, Corke's parameters with rotor inertia"),
    RobotEntry("ur5", "UR5, 6 DOF, published DH and inertias"),
))


# ------------------------------------------------------------------ questions
def is_checkpoint_path(name: str) -> bool:
    """Whether ``name`` names a file rather than a registered policy (``.pt``/``.zip``/``.json``
    suffix or a path separator)."""
    return name.endswith((".zip", ".pt", ".json")) or os.sep in name or "/" in name


def kind_of(name: str) -> Literal["controller", "agent", "checkpoint"]:
    """``"controller"``, ``"agent"`` (shipped) or ``"checkpoint"`` (a path); ``ValueError``
    for anything else."""
    if name in CONTROLLERS:
        return "controller"
    if name in AGENTS:
        return "agent"
    if isinstance(name, str) and is_checkpoint_path(name):
        return "checkpoint"
    raise ValueError(f"unknown policy {name!r}: expected one of "
                     f"{CONTROLLERS.names() + AGENTS.names()} or an SB3 checkpoint path")


def family_of(name: str) -> str:
    """The report group of a policy name: a controller family, ``"pure RL"``, ``"residual
    RL"`` or ``"RL checkpoint"`` (a path)."""
    kind = kind_of(name)
    if kind == "controller":
        return CONTROLLERS[name].family
    if kind == "agent":
        return AGENTS[name].family
    return "RL checkpoint"


def help_list(table: Registry, extra: str = "") -> str:
    """``name (summary); ...`` for an argparse help text (``%`` escaped)."""
    text = "; ".join(f"{e.name} ({e.summary})" for e in table.entries())
    return (text + (f"; {extra}" if extra else "")).replace("%", "%%")


def disagreements() -> list[str]:
    """Where this registry and the core's tables list different names (empty: they agree;
    a test keeps it so)."""
    out = []
    for what, ours, theirs in (("controller", set(CONTROLLERS), set(POLICIES)),
                               ("observer", set(OBSERVERS), set(_OBSERVER_FACTORIES)),
                               ("scenario", set(SCENARIOS), set(_SCENARIO_OVERRIDES)),
                               ("robot", set(ROBOTS), set(_BUILTIN_ROBOTS))):
        if ours != theirs:
            out.append(f"{what}s only in the registry {sorted(ours - theirs)}, only in the "
                       f"core {sorted(theirs - ours)}")
    return out
