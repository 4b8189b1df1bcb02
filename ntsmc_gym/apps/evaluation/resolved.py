"""Policy names resolved once, in the parent process, into what every episode runs.

:func:`resolve_run` turns the command line's strings (policy names or checkpoint paths,
scenario names, ``--gains``, ``--env``) into frozen :class:`ResolvedPolicy` cells, one per
policy and scenario: the concrete gains and the file they came from, the checkpoint path and
its SHA-256, and the robot, scenario and observer an agent was trained on. Workers (processes
or Ray tasks) receive these objects and only build what they describe; nothing is looked up
again per episode. The resolved run is written into ``results.json``.

An agent trained on another robot or with another observer than the run's is refused
(:class:`AgentMismatch`, a ``ValueError``) unless ``allow_mismatch`` (``--allow-agent-mismatch``),
in which case the run carries a warning the report prints. A different *scenario* is the point
of a comparison across scenarios: it is recorded, never refused.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ntsmc_gym.apps.agents.agent import agent_path, load_agent_spec
from ntsmc_gym.apps.agents.manifest import sha256
from ntsmc_gym.apps.registry import SCENARIOS, kind_of
from ntsmc_gym.envs.scenarios import ArmTrackingConfig

from .findings import policy_family
from .predictors import (
    baseline_checkpoint,
    describe_policy,
    make_predictor,
    resolve_gains,
    validate_policy_name,
)
from .settings import EvalSettings, make_env

__all__ = ["AgentMismatch", "ResolvedPolicy", "ResolvedRun", "resolve_policy", "resolve_run",
           "trained_on"]


class AgentMismatch(ValueError):
    """An agent's training robot or observer differs from the run's."""


@dataclass(frozen=True)
class ResolvedPolicy:
    """One policy on one scenario, as it will run.

    Attributes:
        name: as given (a registered name or a checkpoint path).
        label: its name in tables (the file stem for a checkpoint path).
        kind: ``"controller"``, ``"agent"`` (shipped) or ``"checkpoint"``.
        family: report group (:func:`~.findings.policy_family`).
        scenario: the scenario these gains are for.
        params: controller gains ``((field, value), ...)`` (empty: the config defaults).
        gains_source: ``"default"``, the gains file's name, or ``"checkpoint"``.
        checkpoint: absolute path of the model file (agents and checkpoints).
        sha256: of that file.
        trained_on: an agent's ``(("robot", ...), ("scenario", ...), ("observer", ...))``
            from its record (values ``None`` when the record does not say).
    """

    name: str
    label: str
    kind: str
    family: str
    scenario: str
    params: tuple[tuple[str, Any], ...] = ()
    gains_source: str = "default"
    checkpoint: str | None = None
    sha256: str | None = None
    trained_on: tuple[tuple[str, Any], ...] = ()

    def gains(self) -> dict[str, Any]:
        """The controller gains as ``make_policy`` keywords."""
        return dict(self.params)

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready record (``results.json``'s ``resolved``)."""
        out: dict[str, Any] = {"name": self.name, "label": self.label, "kind": self.kind,
                               "family": self.family, "scenario": self.scenario,
                               "gains_source": self.gains_source}
        if self.kind == "controller":
            out["gains"] = dict(self.params)
        else:
            out.update(checkpoint=self.checkpoint, sha256=self.sha256,
                       trained_on=dict(self.trained_on))
        return out


@dataclass(frozen=True)
class ResolvedRun:
    """Every (policy, scenario) cell of a run, resolved, with the validated environment
    configuration of each scenario (``env``: scenario -> ``ArmTrackingConfig.flat()``)."""

    cells: tuple[ResolvedPolicy, ...]
    settings: EvalSettings
    seeds: tuple[int, ...]
    env: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()

    def cell(self, policy: str, scenario: str) -> ResolvedPolicy:
        """The cell of ``policy`` (as given) on ``scenario``."""
        for c in self.cells:
            if c.name == policy and c.scenario == scenario:
                return c
        raise KeyError(f"no cell for {policy!r} on {scenario!r}")

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready record of the whole resolution."""
        return {"cells": [c.to_json() for c in self.cells],
                "seeds": list(self.seeds),
                "env": {sc: {k: (list(v) if isinstance(v, tuple) else v) for k, v in flat.items()}
                        for sc, flat in self.env.items()},
                "warnings": list(self.warnings)}


def trained_on(path: Path) -> dict[str, Any]:
    """The robot, scenario and observer recorded for the model at ``path`` (``None`` for
    what the record does not say, or all ``None`` without a record)."""

    keys = ("robot", "scenario", "observer")
    rec = agent_path(path)
    if not rec.is_file():
        return dict.fromkeys(keys)
    spec = load_agent_spec(rec)
    known = getattr(spec, "trained_on", None)
    if callable(known):
        known = known()
    known = dict(known or {})
    return {k: known.get(k) for k in keys}


def resolve_policy(name: str, scenario: str, settings: EvalSettings) -> ResolvedPolicy:
    """Resolve ``name`` on ``scenario`` (``ValueError`` naming a bad name, file or gains)."""
    validate_policy_name(name)
    kind = kind_of(name)
    label = describe_policy(name)
    family = policy_family(label)
    if kind == "controller":
        params, source = resolve_gains(name, settings.robot, scenario, settings.gains)
        return ResolvedPolicy(name, label, kind, family, scenario,
                              params=tuple(sorted(params.items())), gains_source=source)
    path = (baseline_checkpoint(name) if kind == "agent" else Path(name)).resolve()
    return ResolvedPolicy(name, label, kind, family, scenario, gains_source="checkpoint",
                          checkpoint=str(path), sha256=sha256(path),
                          trained_on=tuple(trained_on(path).items()))


def _mismatch(cell: ResolvedPolicy, settings: EvalSettings) -> str | None:
    """Why ``cell``'s agent does not fit the run (``None``: it fits or nothing is known)."""
    rec = dict(cell.trained_on)
    robot = rec.get("robot")
    observer = rec.get("observer")
    run_robot = Path(str(settings.robot)).stem
    parts = []
    if robot is not None and Path(str(robot)).stem != run_robot:
        parts.append(f"trained on robot {robot!r}, this run uses {settings.robot!r}")
    if observer is not None and str(observer) != str(settings.observer):
        parts.append(f"trained with observer {observer!r}, this run uses "
                     f"{settings.observer!r}")
    return f"agent {cell.name!r} was " + " and ".join(parts) if parts else None


def resolve_run(policies: Sequence[str], scenarios: Sequence[str], seeds: Sequence[int],
                settings: EvalSettings, *, allow_mismatch: bool = False,
                build: bool = True) -> ResolvedRun:
    """Resolve every policy on every scenario and validate everything before any episode:
    names, seeds, the environment of each scenario (robot, observer, ``--env`` options) and
    each policy built once on it. ``AgentMismatch`` for an agent that does not fit the run
    (unless ``allow_mismatch``: then a warning in :attr:`ResolvedRun.warnings`).
    ``build=False`` skips building the envs and policies (the caller checked them)."""
    for s in seeds:
        if isinstance(s, bool) or not isinstance(s, int) or s < 0:
            raise ValueError(f"seed must be an integer >= 0, got {s!r}")
    for sc in scenarios:
        SCENARIOS[sc]  # ValueError naming it
    if len(set(policies)) != len(policies):
        raise ValueError(f"duplicate policy names in {list(policies)}")
    env_flat: dict[str, dict[str, Any]] = {}
    for sc in dict.fromkeys(scenarios):
        kw = settings.env_kwargs(sc)
        kw.pop("robot")
        kw.pop("scenario")
        env_flat[sc] = ArmTrackingConfig.from_scenario(sc, **kw).flat()
    first: dict[str, ResolvedPolicy] = {}  # an agent is the same file on every scenario
    cells_list = []
    for sc in scenarios:
        for p in policies:
            known = first.get(p)
            if known is not None and known.kind != "controller":
                cells_list.append(dataclasses.replace(known, scenario=sc))
            else:
                cell = resolve_policy(p, sc, settings)
                first.setdefault(p, cell)
                cells_list.append(cell)
    cells = tuple(cells_list)
    warnings = []
    for c in cells:
        if c.kind != "controller" and c.scenario == scenarios[0]:
            why = _mismatch(c, settings)
            if why and not allow_mismatch:
                raise AgentMismatch(f"{why}: refusing to run it (pass --allow-agent-mismatch "
                                    "to run it anyway, with a warning in the report)")
            if why:
                warnings.append(why + " (run anyway: --allow-agent-mismatch)")
    for i, sc in enumerate(dict.fromkeys(scenarios) if build else ()):
        env = make_env(sc, settings)
        try:
            for c in cells:
                if c.scenario == sc and (i == 0 or c.params):  # same observation everywhere
                    make_predictor(c.name, env, c.gains())
        finally:
            env.close()
    return ResolvedRun(cells, settings, tuple(seeds), env_flat, tuple(warnings))
