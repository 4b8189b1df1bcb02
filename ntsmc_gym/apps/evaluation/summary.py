"""Per-cell summaries of the episode rows and their tables (mean ± std per metric)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from .stats import paired_ratio
from .stats import summarize as _summarize

__all__ = ["METRICS", "format_table", "paired_table", "pm", "summary_table"]

#: Metric -> (header, unit, format) for tables.
METRICS = {
    "rmse": ("RMSE", "rad", "{:.3g}"),
    "rmse_steady": ("RMSE t>=1s", "rad", "{:.3g}"),
    "max_abs_error": ("max abs e", "rad", "{:.3g}"),
    "settling_time": ("settling", "s", "{:.3g}"),
    "effort": ("effort", "N²m²s", "{:.4g}"),
    "chattering": ("chattering", "N·m/s", "{:.4g}"),
    "chattering_norm": ("chattering/τmax", "1/s", "{:.3g}"),
    "hf_power_share": ("τ power >20Hz", "", "{:.2g}"),
    "est_rmse_q": ("est. RMSE q", "rad", "{:.3g}"),
    "est_rmse_dq": ("est. RMSE dq", "rad/s", "{:.3g}"),
    "est_bias_dq": ("est. bias dq", "rad/s", "{:.2g}"),
    "step_time_us": ("predict", "µs", "{:.0f}"),
}



def summary_table(rows: Sequence[Mapping[str, Any]], policies: Sequence[str],
                  scenarios: Sequence[str]) -> dict[str, dict[str, dict[str, Any]]]:
    """``{scenario: {policy: {metric: {"mean", "std", "n"}, "episodes", "ended_early"}}}``."""
    out: dict[str, dict[str, dict[str, Any]]] = {}
    for sc in scenarios:
        out[sc] = {}
        for pol in policies:
            sel = [r for r in rows if r["policy"] == pol and r["scenario"] == sc]
            dur = [r["steps"] / r["planned_steps"] for r in sel if r.get("planned_steps")]
            cell: dict[str, Any] = {"episodes": len(sel),
                                    "completed_fraction": (float(np.mean(dur)) if dur
                                                           else float("nan")),
                                    "ended_early": sum(bool(r["terminated"]) for r in sel),
                                    "settled": sum(bool(r.get("settled")) for r in sel)}
            for key in METRICS:
                m, s, n = _summarize([r[key] for r in sel])
                cell[key] = {"mean": m, "std": s, "n": n}
            out[sc][pol] = cell
    return out


def pm(cell: Mapping[str, Any], key: str) -> str:
    m, s = cell[key]["mean"], cell[key]["std"]
    if not math.isfinite(m):
        return "n/a"
    fmt = METRICS[key][2]
    return f"{fmt.format(m)} ± {fmt.format(s)}"


def format_table(summary: Mapping[str, Mapping[str, Any]], policies: Sequence[str],
                 markdown: bool = True) -> str:
    """One scenario's table, policies as rows, ``mean ± std`` per metric."""
    heads = (["policy"] + [f"{h} ({u})" if u else h for h, u, _ in METRICS.values()]
             + ["ended early"])
    body = []
    for pol in policies:
        c = summary[pol]
        body.append([pol] + [pm(c, k) for k in METRICS] + [f"{c['ended_early']}/{c['episodes']}"])
    if markdown:
        lines = ["| " + " | ".join(heads) + " |", "|" + "|".join("---" for _ in heads) + "|"]
        lines += ["| " + " | ".join(r) + " |" for r in body]
        return "\n".join(lines)
    widths = [max(len(h), *(len(r[i]) for r in body)) for i, h in enumerate(heads)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(heads, widths, strict=True))]
    lines += ["  ".join(v.ljust(w) for v, w in zip(r, widths, strict=True)) for r in body]
    return "\n".join(lines)




def paired_table(rows: Sequence[Mapping[str, Any]], policies: Sequence[str], scenario: str,
                 reference: str, key: str = "rmse") -> str:
    """Markdown table: each policy's paired ``key`` ratio to ``reference`` on ``scenario``
    (geometric mean over the shared seeds, bootstrap 95 % CI, Wilcoxon p)."""
    by = {(r["policy"], r["seed"]): r[key] for r in rows if r["scenario"] == scenario}
    ref_seeds = sorted(s for p, s in by if p == reference)
    lines = [f"| policy | {key} / {reference}'s (paired, geometric mean) | 95 % CI | "
             "Wilcoxon p | seeds | verdict |", "|---|---|---|---|---|---|"]
    for pol in policies:
        if pol == reference:
            continue
        seeds = [s for s in ref_seeds if (pol, s) in by]
        res = paired_ratio([by[(pol, s)] for s in seeds], [by[(reference, s)] for s in seeds])
        if not math.isfinite(res["ratio"]):
            lines.append(f"| {pol} | n/a | | | {res['n']} | |")
            continue
        if math.isfinite(res["lo"]) and res["hi"] < 1.0:
            verdict = f"better than {reference}"
        elif math.isfinite(res["lo"]) and res["lo"] > 1.0:
            verdict = f"worse than {reference}"
        else:
            verdict = "not separated"
        p = "n/a" if not math.isfinite(res["p_wilcoxon"]) else f"{res['p_wilcoxon']:.2g}"
        ci = ("n/a" if not math.isfinite(res["lo"])
              else f"[{res['lo']:.3g}, {res['hi']:.3g}]")
        lines.append(f"| {pol} | {res['ratio']:.3g} | {ci} | {p} | {res['n']} | {verdict} |")
    return "\n".join(lines)
