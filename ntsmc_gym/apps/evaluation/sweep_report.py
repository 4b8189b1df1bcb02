"""The files of ``ntsmc-gym sweep`` that are read by people: the robustness curves (PNG) and
the Markdown tables and report (:mod:`.sweep_plan` holds the plan and the numbers,
:mod:`.sweep` the job)."""

from __future__ import annotations

import math
import os
import platform
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ntsmc_gym.apps.provenance import provenance_text
from ntsmc_gym.envs.scenarios import ArmTrackingConfig

from . import plots
from .settings import EvalSettings
from .summary import METRICS
from .sweep_plan import BREAK_FACTOR, SweepPlan, SweepValue

__all__ = ["breaking_table", "plot_curve", "rmse_table", "sweep_report", "value_name"]

#: metrics that cannot be negative: their intervals are shown cut at 0
NONNEGATIVE = ("rmse", "chattering", "early_ends")


def plot_curve(summary: Mapping[str, Mapping[str, Any]], plan: SweepPlan,
               policies: Sequence[str], key: str, ylabel: str, path: Path) -> Path:
    """One robustness curve: per policy the mean of ``key`` at each value of ``plan`` (x: the
    value, log scale when the values are positive and span more than 10×) and its 95 % band
    (``summary[label][policy][key]`` ``mean``/``lo``/``hi``, from
    :func:`~ntsmc_gym.apps.evaluation.sweep.sweep_summary`); a dotted line at the reference.
    Writes the PNG at ``path`` atomically and returns it."""
    xs = np.array([v.x for v in plan.values])
    ref_x = next(v.x for v in plan.values if v.label == plan.reference)
    fig, ax = plots.plt.subplots(figsize=(7, 4))  # plots set the Agg backend
    colors = plots.policy_colors(list(policies))
    means_all = []
    for pol in policies:
        cells = [summary[v.label][pol][key] for v in plan.values]
        mean, lo, hi = (np.array([c[k] for c in cells], dtype=float) for k in ("mean", "lo", "hi"))
        means_all.append(mean)
        ax.plot(xs, mean, "o-", color=colors[pol], label=pol, ms=4)
        if key in NONNEGATIVE:
            lo = np.maximum(lo, 0.0)
        ax.fill_between(xs, lo, hi, color=colors[pol], alpha=0.2, linewidth=0)
    if xs.min() > 0 and xs.max() > 10 * xs.min():
        ax.set_xscale("log")
    means = np.concatenate(means_all)
    pos = means[np.isfinite(means) & (means > 0)]
    if key != "early_ends" and pos.size and pos.max() > 10 * pos.min():
        ax.set_yscale("log")
        ax.set_ylim(bottom=pos.min() / 3)  # a band down to 0 is cut at the axis
    elif key == "early_ends":
        ax.set_ylim(-0.05, 1.05)
    elif key in NONNEGATIVE:
        ax.set_ylim(bottom=0.0)
    ax.axvline(ref_x, color="0.5", ls=":", lw=1)
    ax.set_xlabel(f"{plan.knob} (dotted: reference {plan.reference})")
    ax.set_ylabel(ylabel)
    ax.set_title(f"{ylabel} vs {plan.knob} on {plan.scenario} (mean, 95 % CI)", fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    return plots.save_figure(fig, path)


def value_name(plan: SweepPlan, v: SweepValue) -> str:
    """``v``'s label, tagged ``(reference)`` / ``(reference, added)`` where it applies."""
    tags = (["reference"] if v.label == plan.reference else []) + (["added"] if v.added else [])
    return f"{v.label} ({', '.join(tags)})" if tags else v.label


def rmse_table(summary: Mapping[str, Any], plan: SweepPlan, policies: Sequence[str]) -> str:
    """Markdown: one row per value, one column per policy, ``mean [95 % CI]`` of the tracking
    RMSE (rad; the interval cut at 0) and the early ends where there are any."""
    fmt = METRICS["rmse"][2]
    lines = [f"| {plan.knob} | " + " | ".join(policies) + " |",
             "|---|" + "---|" * len(policies)]
    for v in plan.values:
        cells = []
        for pol in policies:
            c = summary[v.label][pol]
            m, lo, hi = c["rmse"]["mean"], c["rmse"]["lo"], c["rmse"]["hi"]
            text = fmt.format(m) if math.isfinite(m) else "n/a"
            if math.isfinite(lo):
                text += f" [{fmt.format(max(lo, 0.0))}, {fmt.format(hi)}]"
            if c["ended_early"]:
                text += f", {c['ended_early']}/{c['episodes']} ended early"
            cells.append(text)
        lines.append(f"| {value_name(plan, v)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def breaking_table(points: Mapping[str, Mapping[str, Any]], plan: SweepPlan) -> str:
    """Markdown: the breaking point of each policy (:func:`~ntsmc_gym.apps.evaluation.sweep.
    breaking_points`), why, and its mean RMSE (rad) at the reference."""
    lines = [f"| policy | breaking point ({plan.knob}) | why | RMSE at reference (rad) |",
             "|---|---|---|---|"]
    for pol, p in points.items():
        ref = p["reference_rmse"]
        lines.append(f"| {pol} | {p['value'] or 'not reached'} | {p['reason']} | "
                     f"{METRICS['rmse'][2].format(ref) if math.isfinite(ref) else 'n/a'} |")
    return "\n".join(lines)


def sweep_report(plan: SweepPlan, policies: Sequence[str], settings: EvalSettings,
                 seeds: Sequence[int], command: str, wall: float, workers: int,
                 prov: Mapping[str, Any], summary: Mapping[str, Any],
                 points: Mapping[str, Any], images: Sequence[str],
                 warnings: Sequence[str] = ()) -> str:
    """``report.md``: the command, wall time (s) and provenance ``prov``, ``warnings`` (agent
    mismatches run anyway), what the knob changes, the breaking points, the RMSE table and
    the curves ``images`` (file names)."""
    secs = settings.episode_seconds
    if plan.scaled:
        flat = ArmTrackingConfig.from_scenario(plan.scenario).flat()
        knobs = ", ".join(f"`{k}` ({flat[k]!r})" for k in plan.scaled)
        what = (f"`{plan.knob}` multiplies {knobs} of `{plan.scenario}`; the reference is 1 "
                "(the scenario as it is)")
    else:
        what = (f"`{plan.knob}` is set to each value on `{plan.scenario}`; the reference is "
                f"the scenario's own value, {plan.reference}")
    added = [v for v in plan.values if v.added]
    options = ", ".join(f"`{k}={v!r}`" for k, v in settings.env_options)
    lines = [
        f"# Robustness sweep: `{plan.knob}` on `{plan.scenario}`", "",
        f"Produced by `{command}` in {wall:.0f} s of wall time ({workers} worker"
        f"{'s' if workers > 1 else ''}, {platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} CPUs), {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}.", "",
        f"- Software: {provenance_text(prov)}.",
        *[f"- **Warning:** {w}." for w in warnings],
        f"- {what}.",
        *([f"- The reference {added[0].label} was not among the values given: it was run too, "
           "for the breaking-point rule."] if added else []),
        f"- Robot `{settings.robot}`; observer `{settings.observer}` for every policy; gains "
        f"`{settings.gains}`; seeds {list(seeds)} at every value (the same episodes); episode "
        f"length {'the scenario default (4 s)' if secs is None else f'{secs:g} s'}"
        + (f"; every episode also with {options}" if options else "") + ".",
        "- Mean over the seeds with a 95 % Student-t interval; the early-end fraction with a "
        "95 % Wilson interval (intervals shown cut at 0). `results.csv` has one row per "
        "value, policy and seed.",
        "", "## Breaking points", "",
        f"Per policy, the smallest value at which it ends any episode early or its mean RMSE "
        f"exceeds {BREAK_FACTOR:g}× its own mean RMSE at the reference ({plan.reference}).", "",
        breaking_table(points, plan), "",
        "## Tracking RMSE (rad), mean [95 % CI]", "", rmse_table(summary, plan, policies), "",
        "## Robustness curves", "",
    ]
    lines += [f"![{Path(img).stem}]({img})" for img in images]
    return "\n".join(lines)
