"""Sentences about the numbers of a comparison, each computed from the summary."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from ntsmc_gym.apps.registry import CONTROLLERS, MAIN_POLICY, family_of

from .stats import paired_ratio
from .summary import pm as _pm

__all__ = ["RL_FAMILIES", "findings", "group_policies", "policy_family"]

#: report groups of learned policies (the rest are controller families of the registry)
RL_FAMILIES = ("pure RL", "residual RL", "RL checkpoint")


def policy_family(label: str) -> str:
    """The report group of a policy label: its registry family; a label the registry does not
    know is an RL checkpoint's file stem (``describe_policy``)."""
    try:
        return family_of(label)
    except ValueError:
        return "RL checkpoint"


def group_policies(policies: Sequence[str]) -> dict[str, list[str]]:
    """``{group: [labels]}`` in the registry's family order, then the RL groups; empty groups
    left out."""
    order = [*dict.fromkeys(e.family for e in CONTROLLERS.entries()), *RL_FAMILIES]
    groups: dict[str, list[str]] = {g: [] for g in order}
    for p in policies:
        groups[policy_family(p)].append(p)
    return {g: v for g, v in groups.items() if v}


def _ratio_text(a: float, b: float) -> str:
    """How ``b`` compares with ``a`` (``a`` the reference)."""
    if not (math.isfinite(a) and math.isfinite(b)) or a <= 0 or b <= 0:
        return "not comparable"
    r = b / a
    return f"{r:.2f}× of NN-NTSMC's" if r < 1 else f"{r:.1f}× NN-NTSMC's"


def _clear(ca: Mapping[str, Any], cb: Mapping[str, Any], key: str,
           pairs: tuple[list[float], list[float]] | None = None) -> bool:
    """Clearly separated: with per-seed ``pairs`` (values, reference) the paired ratio's
    bootstrap 95 % CI excludes 1 (:func:`~.stats.paired_ratio`); without them the difference
    of the means exceeds the sum of the two stds."""
    if pairs is not None:
        res = paired_ratio(*pairs)
        if math.isfinite(res["lo"]):
            return res["hi"] < 1.0 or res["lo"] > 1.0
    a, b = ca[key], cb[key]
    vals = (a["mean"], b["mean"], a["std"], b["std"])
    return all(math.isfinite(v) for v in vals) and abs(a["mean"] - b["mean"]) > a["std"] + b["std"]


def _pairs(rows: Sequence[Mapping[str, Any]] | None, scenario: str, policy: str,
           reference: str, key: str) -> tuple[list[float], list[float]] | None:
    """Per-seed ``key`` of ``policy`` and ``reference`` on the seeds both ran (or ``None``)."""
    if rows is None:
        return None
    by = {(r["policy"], r["seed"]): r[key] for r in rows if r["scenario"] == scenario}
    seeds = sorted(s for p, s in by if p == reference and (policy, s) in by)
    return [by[(policy, s)] for s in seeds], [by[(reference, s)] for s in seeds]


def findings(summary: Mapping[str, Mapping[str, Mapping[str, Any]]], policies: Sequence[str],
             scenarios: Sequence[str], main: str = MAIN_POLICY,
             rows: Sequence[Mapping[str, Any]] | None = None) -> list[str]:
    """Generated sentences about the numbers (each one computed from ``summary``; with the
    episode ``rows``, "separated" means the paired per-seed ratio's 95 % CI excludes 1)."""
    out: list[str] = []
    key_sc = "full" if "full" in scenarios else scenarios[-1]
    families = {p: policy_family(p) for p in policies}
    rl = [p for p in policies if families[p] in RL_FAMILIES]
    sanity = [p for p in policies if families[p] == "sanity"]
    if main in policies:
        ref = summary[key_sc][main]
        for p in rl:
            c = summary[key_sc][p]
            parts = []
            short = " over the steps run" if c["ended_early"] else ""
            for key, word in (("rmse", "tracking RMSE"), ("max_abs_error", "max |e|"),
                              ("effort", f"effort{short}"),
                              ("chattering", f"chattering{short}")):
                a, b = ref[key]["mean"], c[key]["mean"]
                sep = ("" if _clear(ref, c, key, _pairs(rows, key_sc, p, main, key))
                       else " (not separated over seeds)")
                parts.append(f"{word} {_pm(c, key)} vs {_pm(ref, key)}: "
                             f"{_ratio_text(a, b)}{sep}")
            early = (f"; {c['ended_early']}/{c['episodes']} of its episodes ended early "
                     "(joint limit or non-finite state), after "
                     f"{100 * c['completed_fraction']:.0f} % of the planned steps on average"
                     if c["ended_early"] else "")
            out.append(f"On `{key_sc}`, **{p}** against **{main}**: " + "; ".join(parts)
                       + early + ".")
    classical = [p for p in policies if p not in rl and p not in sanity and p != main]
    if main in policies and classical:
        ref = summary[key_sc][main]
        parts = []
        for p in classical:
            c = summary[key_sc][p]
            a, b = ref["rmse"]["mean"], c["rmse"]["mean"]
            if math.isfinite(a) and math.isfinite(b) and a > 0:
                tag = ("" if _clear(ref, c, "rmse", _pairs(rows, key_sc, p, main, "rmse"))
                       else ", RMSE difference not separated over seeds")
                parts.append(f"{p} {b / a:.2f}× (chattering "
                             f"{c['chattering']['mean'] / ref['chattering']['mean']:.2f}×{tag})")
        if parts:
            out.append(f"On `{key_sc}`, tracking RMSE of the other controllers relative to "
                       f"{main}'s: " + "; ".join(parts) + ".")
    ablations = [p for p in policies if families[p] == "ablation"]
    for p in ablations if main in policies else []:
        ratios = []
        for sc in scenarios:
            a, b = summary[sc][main]["rmse"]["mean"], summary[sc][p]["rmse"]["mean"]
            if math.isfinite(a) and math.isfinite(b) and a > 0:
                sep = "" if _clear(summary[sc][main], summary[sc][p], "rmse",
                                   _pairs(rows, sc, p, main, "rmse")) else " (not separated)"
                ratios.append(f"{sc} {b / a:.2f}×{sep}")
        if ratios:
            out.append(f"Ablation **{p}** ({CONTROLLERS[p].summary}): its tracking RMSE "
                       f"relative to {main}'s, " + ", ".join(ratios)
                       + " (below 1: the removed part did not help there).")
    for p in sanity:
        cells = [f"{sc} {_pm(summary[sc][p], 'rmse')} rad" for sc in scenarios]
        out.append(f"Sanity row **{p}** ({CONTROLLERS[p].summary}; left out of the rankings): "
                   "tracking RMSE " + ", ".join(cells) + ".")
    for sc in scenarios:
        cells = summary[sc]
        ok = [p for p in policies if p not in sanity and math.isfinite(cells[p]["rmse"]["mean"])]
        full = [p for p in ok if cells[p]["ended_early"] == 0]
        if not ok:
            continue
        best = min(ok, key=lambda p: cells[p]["rmse"]["mean"])
        worst = max(ok, key=lambda p: cells[p]["rmse"]["mean"])
        line = (f"`{sc}`: lowest tracking RMSE **{best}** ({_pm(cells[best], 'rmse')} rad), "
                f"highest **{worst}** ({_pm(cells[worst], 'rmse')} rad)")
        if full:
            calm = min(full, key=lambda p: cells[p]["chattering"]["mean"])
            line += (f"; least chattering among the policies that completed every episode "
                     f"**{calm}** ({_pm(cells[calm], 'chattering')} N·m/s)")
        if main in ok and best != main:
            rank = sorted(ok, key=lambda p: cells[p]["rmse"]["mean"]).index(main) + 1
            line += f"; {main} ranks {rank}/{len(ok)} on RMSE"
        out.append(line + ".")
    if main in policies and "ntsmc" in policies:
        ratios = []
        for sc in scenarios:
            a = summary[sc]["ntsmc"]["chattering"]["mean"]
            b = summary[sc][main]["chattering"]["mean"]
            if math.isfinite(a) and math.isfinite(b) and b > 0:
                ratios.append(f"{sc} {a / b:.1f}×")
        if ratios:
            out.append("Chattering of NTSMC with `sign` switching relative to NN-NTSMC: "
                       + ", ".join(ratios) + ".")
    early = [f"{p} on {sc} ({summary[sc][p]['ended_early']}/{summary[sc][p]['episodes']})"
             for sc in scenarios for p in policies if summary[sc][p]["ended_early"]]
    if early:
        out.append("Episodes that ended early (tracking metrics hold the last error to the "
                   "planned end; effort and chattering cover only the steps run): "
                   + ", ".join(early) + ".")
    else:
        out.append("No episode ended early (no joint-limit or non-finite termination).")
    unsettled = [f"{p} on {sc} ({summary[sc][p]['episodes'] - summary[sc][p]['settled']}/"
                 f"{summary[sc][p]['episodes']})" for sc in scenarios for p in policies
                 if summary[sc][p]["settled"] < summary[sc][p]["episodes"]]
    if unsettled:
        out.append("Not settled inside the band by the end of the episode (settling time = "
                   "episode duration): " + ", ".join(unsettled) + ".")
    est = [summary[sc][p]["est_rmse_dq"]["mean"] for sc in scenarios for p in policies]
    est = [v for v in est if math.isfinite(v)]
    if est:
        out.append(f"State-estimation RMSE of dq across all cells ranges from {min(est):.3g} to "
                   f"{max(est):.3g} rad/s (the estimate depends on the closed loop it runs in).")
    return out


