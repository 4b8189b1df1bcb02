"""The plan and the numbers of ``ntsmc-gym sweep`` (pure: no episode runs here).

* :func:`plan_sweep` validates a knob and its values into a :class:`SweepPlan`: any numeric
  flat knob of :class:`~ntsmc_gym.envs.scenarios.ArmTrackingConfig`
  (:data:`~ntsmc_gym.envs.scenarios.FLAT_KNOBS`; ``robot``, ``scenario`` and
  ``episode_seconds`` belong to the command's own options), or a multiplier of
  :data:`MULTIPLIERS`, which scales a group of the scenario's knobs at once (``dist_scale``:
  every disturbance amplitude; ``noise_scale``: the noise std ranges, elementwise). A value is
  a number; a range knob (``link_mass_scale = (a, b)``) also takes ``a:b``, and a number ``v``
  there means ``(v, v)``. Values are run in ascending order (a range sits at its midpoint on
  the curves); every value is checked, by building its config, before any episode runs.
* **Reference**: the scenario's own value of the knob (1 for a multiplier). If it is not among
  the values it is run too and marked ``added``.
* :func:`breaking_points`: per policy, the smallest value at which it ends any episode early
  or its mean RMSE exceeds :data:`BREAK_FACTOR` times its own mean RMSE at the reference;
  "not reached" if none. :func:`sweep_summary`: means and 95 % intervals per value × policy.

>>> plan = plan_sweep("dist_scale", ["2", "0.5"], "full")
>>> [v.label for v in plan.values], plan.reference, dict(plan.values[-1].overrides)["dist_step"]
(['0.5', '1', '2'], '1', 0.04)
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ntsmc_gym.envs.scenarios import FLAT_KNOBS, SCENARIOS, ArmTrackingConfig

from .files import CSV_COLUMNS
from .settings import EvalSettings
from .stats import mean_ci, proportion_ci
from .summary import METRICS, summary_table

__all__ = ["BREAK_FACTOR", "CURVES", "FIXED_KNOBS", "MULTIPLIERS", "SWEEP_COLUMNS", "SweepPlan",
           "SweepValue", "breaking_points", "knob_overrides", "plan_sweep", "sweep_summary"]

#: a policy breaks where its mean RMSE exceeds this multiple of its RMSE at the reference
BREAK_FACTOR = 10.0

#: multiplier -> the scenario knobs it scales (every element of a range or vector)
MULTIPLIERS: dict[str, tuple[str, ...]] = {
    "dist_scale": ("dist_sine", "dist_step", "dist_ou", "ee_force"),
    "noise_scale": ("noise_std", "velocity_noise_std"),
}

#: knobs that the command's own options set, so they are not swept: knob -> option
FIXED_KNOBS: dict[str, str] = {"robot": "--robot", "scenario": "--scenario",
                               "episode_seconds": "--episode-seconds"}

#: the curves drawn: (summary key, axis label, file name); ``early_ends`` is the fraction of
#: episodes that ended early (Wilson interval), the others a mean (Student-t interval)
CURVES: tuple[tuple[str, str, str], ...] = (
    ("rmse", "tracking RMSE (rad)", "robustness_rmse.png"),
    ("chattering", "chattering (N·m/s)", "robustness_chattering.png"),
    ("early_ends", "episodes ended early (fraction)", "robustness_early_ends.png"),
)

#: columns of ``results.csv``: the knob and its value, then every column ``compare`` writes
SWEEP_COLUMNS = ("knob", "value", *CSV_COLUMNS)


@dataclass(frozen=True)
class SweepValue:
    """One point of a sweep.

    Attributes:
        label: the value as written in the files (``"2"``, ``"1:1.2"``).
        x: its position on the curves' axis (the number; a range's midpoint).
        value: the knob's value as the config stores it, or the multiplier.
        overrides: the environment options that set it, ``((knob, value), ...)``.
        added: ``True`` for the reference when it was not among the requested values.
    """

    label: str
    x: float
    value: Any
    overrides: tuple[tuple[str, Any], ...]
    added: bool = False


@dataclass(frozen=True)
class SweepPlan:
    """A validated sweep: the knob, the scenario and the values in ascending order.

    Attributes:
        knob: a flat knob or a multiplier name.
        scenario: the scenario whose defaults the values change.
        values: every value run, ascending by ``x`` (the reference included).
        reference: label of the reference value (the scenario's own; 1 for a multiplier).
        scaled: the knobs a multiplier scales (empty for a plain knob).
    """

    knob: str
    scenario: str
    values: tuple[SweepValue, ...]
    reference: str
    scaled: tuple[str, ...] = ()

    @property
    def labels(self) -> list[str]:
        return [v.label for v in self.values]

    def settings_for(self, base: EvalSettings, value: SweepValue) -> EvalSettings:
        """``base`` with ``value``'s overrides added to (or replacing) its env options."""
        options = {**dict(base.env_options), **dict(value.overrides)}
        return dataclasses.replace(base, env_options=tuple(options.items()))


# ------------------------------------------------------------------------------ the plan
def _is_real(v: Any) -> bool:
    return isinstance(v, int | float | np.integer | np.floating) and not isinstance(
        v, bool | np.bool_)


def _scaled(v: Any, factor: float) -> Any:
    if isinstance(v, tuple):
        return tuple(_scaled(x, factor) for x in v)
    return float(v) * factor + 0.0  # + 0.0: no -0.0


def knob_overrides(knob: str, value: Any, scenario: str) -> dict[str, Any]:
    """The environment options that set ``knob`` to ``value`` on ``scenario``: ``{knob:
    value}`` for a flat knob; for a multiplier of :data:`MULTIPLIERS` each knob it scales,
    at ``value`` times the scenario's own value (ranges and vectors elementwise).

    >>> knob_overrides("noise_scale", 2.0, "full")
    {'noise_std': (0.002, 0.006), 'velocity_noise_std': (0.04, 0.1)}
    """
    if knob in MULTIPLIERS:
        flat = ArmTrackingConfig.from_scenario(scenario).flat()
        return {k: _scaled(flat[k], float(value)) for k in MULTIPLIERS[knob]}
    return {knob: value}


def _label(v: Any) -> str:
    if isinstance(v, tuple):
        return _label(v[0]) if v[0] == v[1] else f"{_label(v[0])}:{_label(v[1])}"
    if isinstance(v, float):
        return str(int(v)) if v.is_integer() and abs(v) < 1e16 else repr(v)
    return str(v)


def _number(knob: str, text: str) -> int | float:
    t = text.strip()
    for cast in (int, float):
        try:
            return cast(t)
        except ValueError:
            continue
    raise ValueError(f"bad value {text!r} for knob {knob!r}: not a number")


def _factor(knob: str, text: str) -> float:
    """A multiplier's value: a finite number >= 0."""
    try:
        v = float(text.strip())
    except ValueError:
        v = float("nan")
    if not (math.isfinite(v) and v >= 0):
        raise ValueError(f"bad value {text!r} for multiplier {knob!r}: expected a finite "
                         "number >= 0")
    return v + 0.0  # -0 -> 0


def _parse(knob: str, text: str, default: Any) -> Any:
    """``text`` as a value of ``knob`` (before the config's own check)."""
    if ":" not in text:
        return _number(knob, text)
    if not (isinstance(default, tuple) and len(default) == 2):
        raise ValueError(f"bad value {text!r} for knob {knob!r}: a:b is for range knobs, "
                         f"{knob} takes one number")
    parts = text.split(":")
    if len(parts) != 2:
        raise ValueError(f"bad value {text!r} for knob {knob!r}: expected a number or a:b")
    try:
        return tuple(_number(knob, p) for p in parts)
    except ValueError:
        raise ValueError(f"bad value {text!r} for knob {knob!r}: expected a number or a:b of "
                         "numbers") from None


def _check_knob(knob: str, scenario: str) -> tuple[Any, tuple[str, ...]]:
    """``(reference value, scaled knobs)`` of ``knob`` on ``scenario``; ``ValueError`` if
    it cannot be swept."""
    if not isinstance(scenario, str) or scenario not in SCENARIOS:
        raise ValueError(f"unknown scenario {scenario!r}: expected one of {list(SCENARIOS)}")
    flat = ArmTrackingConfig.from_scenario(scenario).flat()
    if knob in FIXED_KNOBS:
        raise ValueError(f"knob {knob!r} is set by {FIXED_KNOBS[knob]}, not swept")
    if knob in MULTIPLIERS:
        scaled = MULTIPLIERS[knob]
        if not any(np.any(np.asarray(flat[k], dtype=float) != 0) for k in scaled):
            raise ValueError(f"multiplier {knob!r} changes nothing on scenario {scenario!r}: "
                             f"its knobs {list(scaled)} are all 0 there; pick a scenario "
                             "that sets them")
        return 1.0, scaled
    if knob not in FLAT_KNOBS:
        numeric = [k for k, v in flat.items() if k not in FIXED_KNOBS and (_is_real(v) or (
            isinstance(v, tuple) and len(v) == 2 and all(map(_is_real, v))))]
        raise ValueError(f"unknown knob {knob!r}: expected a multiplier {list(MULTIPLIERS)} "
                         f"or a numeric environment knob {sorted(numeric)}")
    default = flat[knob]
    is_range = isinstance(default, tuple) and len(default) == 2 and all(map(_is_real, default))
    if not (_is_real(default) or is_range):
        hint = " (for ee_force use the multiplier dist_scale)" if knob == "ee_force" else ""
        raise ValueError(f"knob {knob!r} cannot be swept: it is {default!r} on {scenario!r}, "
                         f"and a sweep needs a number or a range a:b{hint}")
    return default, ()


def _point(knob: str, scenario: str, text: str, value: Any, scaled: tuple[str, ...],
           base: Mapping[str, Any], added: bool = False) -> SweepValue:
    """Build the config of one value on top of the keywords ``base`` (the check of every
    knob it changes) and its point."""
    overrides = knob_overrides(knob, value, scenario)
    try:
        cfg = ArmTrackingConfig.from_scenario(scenario, **{**base, **overrides})
    except ValueError as exc:
        raise ValueError(f"bad value {text!r} for knob {knob!r}: {exc}") from None
    if scaled:
        norm: Any = float(value)
        overrides = {k: cfg.flat()[k] for k in overrides}
    else:
        norm = cfg.flat()[knob]
        overrides = {knob: norm}
    x = norm[0] / 2 + norm[1] / 2 if isinstance(norm, tuple) else float(norm)  # no overflow
    return SweepValue(_label(norm), x, norm, tuple(overrides.items()), added)


def plan_sweep(knob: str, values: Sequence[str], scenario: str, *,
               episode_seconds: float | None = None,
               env_options: Sequence[tuple[str, Any]] = ()) -> SweepPlan:
    """Validate a sweep before any episode runs.

    Args:
        knob: a flat knob of ``ArmTrackingConfig`` or a multiplier of :data:`MULTIPLIERS`.
        values: the values as typed (``"2"``, ``"1:1.2"`` for a range knob).
        scenario: the scenario whose defaults the values change.
        episode_seconds: the episode length, s (checked with each value; ``None``: default).
        env_options: further environment keywords of every episode, ``((name, value), ...)``
            (``--env``), checked together with each value; the swept knobs override them.

    Raises:
        ValueError: unknown or unsweepable knob, no values, a value that is not a number or
            that the config refuses (naming knob and value), two values that are the same
            or sit at the same point of the axis.
    """
    default, scaled = _check_knob(knob, scenario)
    base = dict(env_options)
    if episode_seconds is not None:
        base["episode_seconds"] = episode_seconds
    texts = list(values)
    if not texts:
        raise ValueError(f"no values given for knob {knob!r}")
    points: list[SweepValue] = []
    for text in texts:
        if not isinstance(text, str):
            raise ValueError(f"bad value {text!r} for knob {knob!r}: expected text")
        parsed = _factor(knob, text) if scaled else _parse(knob, text, default)
        p = _point(knob, scenario, text, parsed, scaled, base)
        for q, qtext in zip(points, texts, strict=False):
            if q.value == p.value:
                raise ValueError(f"values {qtext!r} and {text!r} of knob {knob!r} are the "
                                 f"same ({p.label}): give each value once")
            if q.x == p.x:
                raise ValueError(f"values {qtext!r} and {text!r} of knob {knob!r} sit at the "
                                 f"same point of the axis ({p.x:g}): give distinct midpoints")
        points.append(p)
    ref = _point(knob, scenario, _label(default), default, scaled, base, added=True)
    if any(p.value == ref.value for p in points):
        reference = ref.label
    elif any(p.x == ref.x for p in points):
        raise ValueError(f"a value of knob {knob!r} sits at the point of the axis of its "
                         f"reference {ref.label} on {scenario!r} without being it")
    else:
        points.append(ref)
        reference = ref.label
    points.sort(key=lambda p: p.x)
    return SweepPlan(knob, scenario, tuple(points), reference, scaled)


# ------------------------------------------------------------------------ the numbers
def sweep_summary(rows: Sequence[Mapping[str, Any]], order: Sequence[str],
                  policies: Sequence[str]) -> dict[str, dict[str, dict[str, Any]]]:
    """``{value label: {policy: cell}}``: the cell of
    :func:`~ntsmc_gym.apps.evaluation.summary.summary_table` with, per metric, the 95 %
    Student-t interval of the mean (``lo``, ``hi``) and ``early_ends`` (``mean``: the
    fraction of episodes ended early, ``lo``/``hi`` its Wilson interval)."""
    out: dict[str, dict[str, dict[str, Any]]] = {}
    for label in order:
        at = [r for r in rows if r["value"] == label]
        scenarios = list(dict.fromkeys(r["scenario"] for r in at)) or ["-"]
        cells = summary_table(at, policies, scenarios[:1])[scenarios[0]]
        for pol, cell in cells.items():
            sel = [r for r in at if r["policy"] == pol]
            for key in METRICS:
                _, lo, hi, _ = mean_ci([r[key] for r in sel])
                cell[key].update(lo=lo, hi=hi)
            p, lo, hi = proportion_ci(cell["ended_early"], cell["episodes"])
            cell["early_ends"] = {"mean": p, "lo": lo, "hi": hi, "n": cell["episodes"]}
        out[label] = cells
    return out


def breaking_points(rows: Sequence[Mapping[str, Any]], order: Sequence[str], reference: str,
                    policies: Sequence[str], factor: float = BREAK_FACTOR
                    ) -> dict[str, dict[str, Any]]:
    """Per policy, the first value of ``order`` (ascending) at which it ends any episode
    early or its mean RMSE exceeds ``factor`` times its mean RMSE at ``reference``.

    Args:
        rows: episode rows with ``policy``, ``value`` (a label of ``order``), ``rmse`` (rad)
            and ``terminated``.
        order: the value labels, ascending. reference: the reference's label.

    Returns:
        ``{policy: {"value": label or None, "reason": text, "reference_rmse": rad}}``;
        ``value`` ``None`` (written "not reached") when the policy never breaks.
    """
    if not factor > 0:
        raise ValueError(f"factor must be > 0, got {factor!r}")
    out: dict[str, dict[str, Any]] = {}
    for pol in policies:
        mine = [r for r in rows if r["policy"] == pol]
        ref = mean_ci([r["rmse"] for r in mine if r["value"] == reference])[0]
        point: dict[str, Any] = {"value": None, "reference_rmse": ref,
                                 "reason": f"no early end, mean RMSE <= {factor:g}× the "
                                           "reference's at every value"}
        for label in order:
            sel = [r for r in mine if r["value"] == label]
            early = sum(bool(r["terminated"]) for r in sel)
            mean = mean_ci([r["rmse"] for r in sel])[0]
            if early:
                point.update(value=label, reason=f"ended {early}/{len(sel)} episodes early")
            elif math.isfinite(ref) and ref > 0 and math.isfinite(mean) and mean > factor * ref:
                point.update(value=label, reason=f"mean RMSE {mean:.3g} rad = {mean / ref:.3g}× "
                                                 f"its {ref:.3g} rad at the reference")
            else:
                continue
            break
        out[pol] = point
    return out
