"""The robustness sweep behind ``ntsmc-gym sweep``: one knob over a list of values, every
policy at every value over the same seeds, summarized as curves and breaking points
(docs/robustness.md).

:mod:`.sweep_plan` validates the knob and values (:func:`plan_sweep`) and holds the
breaking-point rule; :mod:`.sweep_report` draws the curves and writes the tables. Here:
:func:`resolve_sweep` resolves every policy at every value before any episode, and
:func:`sweep_command` runs one :func:`~ntsmc_gym.apps.evaluation.episodes.run_tasks` call over
every (value, policy, seed), so ``workers``, ``batch`` and ``backend`` behave as in
``compare`` and a batch never mixes values (their settings differ), and writes one output
set: ``results.csv``, ``results.json``, ``breaking_points.csv``, ``report.md`` and one
robustness-curve PNG per metric of :data:`~.sweep_plan.CURVES`.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from ntsmc_gym.apps.outputs import OutputSet, atomic_write_text
from ntsmc_gym.apps.provenance import provenance

from .episodes import DEFAULT_BATCH, EpisodeTask, run_tasks
from .files import write_csv, write_json
from .resolved import ResolvedRun, resolve_run
from .runs import progress_bar
from .settings import EvalSettings
from .sweep_plan import (
    BREAK_FACTOR,
    CURVES,
    FIXED_KNOBS,
    MULTIPLIERS,
    SWEEP_COLUMNS,
    SweepPlan,
    SweepValue,
    breaking_points,
    knob_overrides,
    plan_sweep,
    sweep_summary,
)
from .sweep_report import breaking_table, plot_curve, rmse_table, sweep_report

__all__ = ["BREAK_FACTOR", "CURVES", "FIXED_KNOBS", "MULTIPLIERS", "SWEEP_COLUMNS", "SweepPlan",
           "SweepValue", "breaking_points", "knob_overrides", "plan_sweep", "resolve_sweep",
           "sweep_command", "sweep_summary"]


# ------------------------------------------------------------------------------- the job
def resolve_sweep(plan: SweepPlan, policies: Sequence[str], seeds: Sequence[int],
                  settings: EvalSettings, *, allow_mismatch: bool = False,
                  build: bool = True) -> dict[str, ResolvedRun]:
    """``{value label: ResolvedRun}``: :func:`~ntsmc_gym.apps.evaluation.resolved.resolve_run`
    of the policies on the plan's scenario at every value, the reference first (its errors
    as they are: a bad policy, observer or seed), then the others (``ValueError`` naming the
    knob and value). ``build``: also build the env and the policies at each value."""
    order = sorted(plan.values, key=lambda v: v.label != plan.reference)
    out: dict[str, ResolvedRun] = {}
    for v in order:
        try:
            out[v.label] = resolve_run(policies, [plan.scenario], seeds,
                                       plan.settings_for(settings, v),
                                       allow_mismatch=allow_mismatch, build=build)
        except ValueError as exc:
            if v.label == plan.reference:
                raise
            raise ValueError(f"bad value {v.label!r} for knob {plan.knob!r}: {exc}") from None
    return out


def sweep_command(plan: SweepPlan, policies: Sequence[str], episodes: int, seed: int,
                  out: str | Path | OutputSet, settings: EvalSettings, workers: int = 1,
                  command: str = "", quiet: bool = False, check: bool = True,
                  backend: str = "local", address: str | None = None,
                  batch: int = DEFAULT_BATCH, resolved: Mapping[str, ResolvedRun] | None = None,
                  allow_mismatch: bool = False, progress: bool = True) -> list[dict[str, Any]]:
    """Run every policy at every value of ``plan`` over seeds ``seed .. seed+episodes-1``
    (one :func:`run_tasks` call) and write the output set ``out`` (see the module doc).

    ``settings``: robot, observer, gains, episode length and base env options of every
    episode (each value's options are added, :meth:`SweepPlan.settings_for`); ``resolved``:
    :func:`resolve_sweep`'s result (resolved here if ``None``, the envs and policies built
    unless ``check=False``); ``allow_mismatch``: run agents trained on another robot or
    observer (a warning in the report); ``workers``/``backend``/``address``/``batch`` as in
    ``compare`` (no number depends on them); ``progress``: the episode bar. Returns the rows:
    the metrics of ``compare`` plus ``knob`` and ``value`` (the label)."""
    seeds = list(range(seed, seed + episodes))
    if resolved is None:
        resolved = resolve_sweep(plan, policies, seeds, settings, allow_mismatch=allow_mismatch,
                                 build=check)
    output = out if isinstance(out, OutputSet) else OutputSet(out, command="sweep")
    ref_run = resolved[plan.reference]
    labels = [ref_run.cell(p, plan.scenario).label for p in policies]
    tasks = [EpisodeTask(resolved[v.label].cell(p, plan.scenario), plan.scenario, s,
                         plan.settings_for(settings, v), label=lab)
             for v in plan.values for p, lab in zip(policies, labels, strict=True)
             for s in seeds]
    value_of = [v.label for v in plan.values for _ in policies for _ in seeds]
    prov = provenance()
    t0 = time.perf_counter()
    bar = None if quiet or not progress else progress_bar("sweep")
    res = run_tasks(tasks, workers, progress=bar, backend=backend, address=address,
                    batch=batch)
    rows = [{"knob": plan.knob, "value": label, **m} for label, (m, _) in zip(value_of, res,
                                                                               strict=True)]
    summary = sweep_summary(rows, plan.labels, labels)
    points = breaking_points(rows, plan.labels, plan.reference, labels)
    with output as staging:
        write_csv(rows, staging / "results.csv", columns=SWEEP_COLUMNS)
        images = [plot_curve(summary, plan, labels, key, ylabel, staging / name).name
                  for key, ylabel, name in CURVES]
        write_csv([{"policy": p, "knob": plan.knob, "breaking_point": pt["value"] or "not "
                    "reached", "reason": pt["reason"], "reference": plan.reference,
                    "reference_rmse": pt["reference_rmse"]} for p, pt in points.items()],
                  staging / "breaking_points.csv",
                  columns=("policy", "knob", "breaking_point", "reason", "reference",
                           "reference_rmse"))
        wall = time.perf_counter() - t0
        report = sweep_report(plan, labels, settings, seeds, command, wall, workers, prov,
                              summary, points, images, warnings=ref_run.warnings)
        atomic_write_text(staging / "report.md", report + "\n")
        write_json({"command": command, "provenance": prov, "knob": plan.knob,
                    "scenario": plan.scenario,
                    "scaled_knobs": list(plan.scaled), "reference": plan.reference,
                    "values": [{"label": v.label, "x": v.x, "value": v.value,
                                "env_options": dict(v.overrides), "added": v.added}
                               for v in plan.values],
                    "policies": list(policies), "labels": labels, "seeds": seeds,
                    "settings": settings.to_json(),
                    "resolved": {label: run.to_json() for label, run in resolved.items()},
                    "batch": batch, "wall_time_s": wall,
                    "rows": rows, "summary": summary, "breaking_points": points,
                    "break_factor": BREAK_FACTOR,
                    "files": ["report.md", "results.csv", "breaking_points.csv", *images]},
                   staging / "results.json")
    if not quiet:
        print(rmse_table(summary, plan, labels))
        print()
        print(breaking_table(points, plan))
        print(f"\nwrote {output.out} (report.md, results.csv, results.json, "
              f"breaking_points.csv and {len(images)} curves) in {wall:.0f} s")
    return rows
