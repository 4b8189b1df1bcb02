"""The Markdown comparison report: provenance, generated findings, tables and plots.

Every number in a report comes from the rows of that run; the text around the tables is
generated from them (nothing is typed in by hand), with the command line that produced it.
"""

from __future__ import annotations

import json
import os
import platform
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from ntsmc_gym.apps.evaluation.predictors import GAINS_DIR
from ntsmc_gym.apps.provenance import provenance as current_provenance
from ntsmc_gym.apps.provenance import provenance_text
from ntsmc_gym.apps.registry import AGENTS, BASELINE_DIR, FAMILIES, MAIN_POLICY

from .episodes import EvalSettings
from .findings import findings, group_policies
from .summary import format_table, paired_table, summary_table

__all__ = ["markdown_report"]


def markdown_report(rows: Sequence[Mapping[str, Any]], policies: Sequence[str],
                    scenarios: Sequence[str], settings: EvalSettings, seeds: Sequence[int],
                    command: str, wall_time_s: float, images: Mapping[str, Sequence[str]],
                    workers: int, provenance: Mapping[str, Any] | None = None,
                    warnings: Sequence[str] = ()) -> str:
    """The report; ``provenance`` is :func:`ntsmc_gym.apps.provenance.provenance` taken when
    the run *started* (taken now if ``None``)."""
    prov = current_provenance() if provenance is None else provenance
    summary = summary_table(rows, policies, scenarios)
    secs = settings.episode_seconds
    lines = [
        "# Comparison report",
        "",
        f"Produced by `{command}` in {wall_time_s:.0f} s of wall time ({workers} worker"
        f"{'s' if workers > 1 else ''}, {platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} CPUs), {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}.",
        "",
        f"- Software: {provenance_text(prov)}.",
        f"- Robot `{settings.robot}`; observer `{settings.observer}` for every policy (the "
        "same state estimator for all, so the comparison is fair).",
        "- Policies by group: " + "; ".join(
            f"{g}{f' ({FAMILIES[g]})' if g in FAMILIES else ''}: "
            + ", ".join(f"`{p}`" for p in members)
            for g, members in group_policies(policies).items()) + ".",
        f"- Seeds {list(seeds)} for every policy and scenario (same episodes: same reference, "
        "noise, disturbances, plant parameters); episode length "
        f"{'the scenario default (4 s)' if secs is None else f'{secs:g} s'}.",
        *(["- Environment knobs set for every episode (`--env`): "
           + ", ".join(f"`{k}={v}`" for k, v in settings.env_options) + "."]
          if settings.env_options else []),
        *[f"- **Warning:** {w}." for w in warnings],
        f"- Settling band δ = {settings.delta:g} rad; metric definitions in the module "
        "`ntsmc_gym.apps.evaluation.metrics` (effort Σ τᵀτ·Δt; chattering Σ|Δτ| per second "
        "summed over joints; chattering/τmax the same per joint over its torque limit, "
        "averaged over joints; τ power >20Hz the share of the normalized torque's power above "
        "20 Hz; RMSE t>=1s the steady window; predict time = `predict` only, mean per step).",
        "- Values are mean ± sample std over the seeds. Paired comparisons: per-seed RMSE "
        "ratios to the reference policy, geometric mean with a bootstrap 95 % CI (2000 "
        "resamples) and the Wilcoxon signed-rank p. `results.csv` has one row per "
        "policy, scenario and seed.",
    ]
    used: dict[str, set[str]] = {}
    for r in rows:
        used.setdefault(r["policy"], set()).add(str(r.get("gains", "default")))
    tuned = {p: sorted(s - {"default", "checkpoint"}) for p, s in used.items()}
    lines.append(f"- Controller gains (`--gains {settings.gains}`): "
                 + "; ".join(f"{p} " + (", ".join(f"`{f}`" for f in tuned[p]) if tuned.get(p)
                                        else "defaults")
                             for p in policies if "checkpoint" not in used.get(p, set()))
                 + ".")
    lines += _tuning_provenance(tuned)
    budgets = []
    for p in policies:
        rec = BASELINE_DIR / p / "train_config.json"
        if p in AGENTS and rec.is_file():
            try:
                r = json.loads(rec.read_text())
                budgets.append(f"{p} {int(r['timesteps'])} steps "
                               f"({float(r['wall_time_s']):.0f} s)")
            except (ValueError, KeyError, TypeError):
                continue
    if budgets:
        lines.append("- RL baselines: the checkpoints shipped in `ntsmc_gym/baselines/<algo>/`, "
                     "trained on `full` with the adaptive UKF for " + ", ".join(budgets)
                     + " (how: baselines.md in the ntsmc-gym documentation).")
    lines += [
        "",
        "## Findings (generated from the numbers below)",
        "",
    ]
    lines += [f"- {s}" for s in findings(summary, policies, scenarios, rows=rows)]
    lines.append("")
    reference = MAIN_POLICY if MAIN_POLICY in policies else None
    for sc in scenarios:
        lines += [f"## Scenario `{sc}`", "", format_table(summary[sc], policies), ""]
        if reference is not None and len(policies) > 1:
            lines += [f"Paired tracking-RMSE ratios to {reference} on `{sc}`:", "",
                      paired_table(rows, policies, sc, reference), ""]
        for img in images.get(sc, []):
            lines.append(f"![{sc}: {Path(img).stem}]({img})")
        lines.append("")
    if images.get("_all"):
        lines += ["## All scenarios", ""]
        lines += [f"![comparison]({img})" for img in images["_all"]]
        lines.append("")
    return "\n".join(lines)




def _tuning_provenance(tuned: dict[str, list[str]]) -> list[str]:
    """One report line per distinct tuning setup of the gains files used: optimizer, budget,
    training seeds, episode length, observer and λ, read from the files themselves."""

    setups: dict[str, list[str]] = {}
    for names in tuned.values():
        for name in names:
            try:
                rec = json.loads((GAINS_DIR / name).read_text(encoding="utf-8"))
                seeds = [int(s) for s in rec["seeds"]]
                key = (f"{rec['method']} budget {int(rec['budget'])} on `{rec['scenario']}` "
                       f"with the `{rec['observer']}` observer, training seeds "
                       f"{_seed_span(seeds)}, {float(rec['episode_seconds']):g} s episodes, "
                       f"cost RMSE + {float(rec['chattering_weight']):g}·chattering/τmax")
            except (OSError, ValueError, KeyError, TypeError):
                continue
            setups.setdefault(key, []).append(name)
    return [f"- Tuning of those gains ({len(v)} files): {k}." for k, v in setups.items()]


def _seed_span(seeds: list[int]) -> str:
    s = sorted(seeds)
    if s == list(range(s[0], s[-1] + 1)) and len(s) > 2:
        return f"{s[0]}–{s[-1]}"
    return ", ".join(map(str, s))
