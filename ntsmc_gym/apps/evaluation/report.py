"""Results files (CSV, JSON, atomic), tables, the Markdown comparison report, and the two
commands built on them: :func:`evaluate_command` and :func:`compare_command`.

Every number in a report comes from the rows of that run; the text around the tables is
generated from them (nothing is typed in by hand), with the command line that produced it.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import platform
import sys
import time
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .predictors import BASELINE_DIR, RL_BASELINES, describe_policy, validate_policy_name
from .runner import EpisodeTask, EpisodeTrace, EvalSettings, make_env, run_episode, run_tasks
from .runner import summarize as _summarize

__all__ = [
    "CSV_COLUMNS",
    "compare_command",
    "evaluate_command",
    "format_table",
    "markdown_report",
    "summary_table",
    "write_csv",
    "write_json",
]

#: Columns of ``results.csv`` (one row per policy, scenario and seed).
CSV_COLUMNS = ("policy", "scenario", "seed", "rmse", "max_abs_error", "settling_time", "effort",
               "chattering", "est_rmse_q", "est_rmse_dq", "step_time_us")

#: Metric -> (header, unit, format) for tables.
METRICS = {
    "rmse": ("RMSE", "rad", "{:.3g}"),
    "max_abs_error": ("max abs e", "rad", "{:.3g}"),
    "settling_time": ("settling", "s", "{:.3g}"),
    "effort": ("effort", "N²m²s", "{:.4g}"),
    "chattering": ("chattering", "N·m/s", "{:.4g}"),
    "est_rmse_q": ("est. RMSE q", "rad", "{:.3g}"),
    "est_rmse_dq": ("est. RMSE dq", "rad/s", "{:.3g}"),
    "step_time_us": ("predict", "µs", "{:.0f}"),
}


# ---------------------------------------------------------------------------- files
def _atomic_write(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)
    return path


def _fmt_csv(v: Any) -> Any:
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("nan" if math.isnan(v) else str(v))
    return v


def write_csv(rows: Iterable[Mapping[str, Any]], path: str | os.PathLike,
              columns: Sequence[str] = CSV_COLUMNS) -> Path:
    """Tidy CSV, one row per episode, exactly ``columns`` (full float precision)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for r in rows:
        w.writerow([_fmt_csv(r[c]) for c in columns])
    return _atomic_write(Path(path), buf.getvalue())


def _json_safe(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: _json_safe(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_json_safe(x) for x in v]
    if isinstance(v, np.generic):
        return _json_safe(v.item())
    return v


def write_json(data: Any, path: str | os.PathLike) -> Path:
    """JSON (non-finite floats written as ``null``), atomically."""
    return _atomic_write(Path(path), json.dumps(_json_safe(data), indent=2) + "\n")


# ---------------------------------------------------------------------------- summaries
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


def _pm(cell: Mapping[str, Any], key: str) -> str:
    m, s = cell[key]["mean"], cell[key]["std"]
    if not math.isfinite(m):
        return "n/a"
    fmt = METRICS[key][2]
    return f"{fmt.format(m)} ± {fmt.format(s)}"


def format_table(summary: Mapping[str, Mapping[str, Any]], policies: Sequence[str],
                 markdown: bool = True) -> str:
    """One scenario's table, policies as rows, ``mean ± std`` per metric."""
    heads = ["policy"] + [f"{h} ({u})" for h, u, _ in METRICS.values()] + ["ended early"]
    body = []
    for pol in policies:
        c = summary[pol]
        body.append([pol] + [_pm(c, k) for k in METRICS] + [f"{c['ended_early']}/{c['episodes']}"])
    if markdown:
        lines = ["| " + " | ".join(heads) + " |", "|" + "|".join("---" for _ in heads) + "|"]
        lines += ["| " + " | ".join(r) + " |" for r in body]
        return "\n".join(lines)
    widths = [max(len(h), *(len(r[i]) for r in body)) for i, h in enumerate(heads)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(heads, widths, strict=True))]
    lines += ["  ".join(v.ljust(w) for v, w in zip(r, widths, strict=True)) for r in body]
    return "\n".join(lines)


def _ratio_text(a: float, b: float) -> str:
    """How ``b`` compares with ``a`` (``a`` the reference)."""
    if not (math.isfinite(a) and math.isfinite(b)) or a <= 0 or b <= 0:
        return "not comparable"
    r = b / a
    return f"{r:.2f}× of NN-NTSMC's" if r < 1 else f"{r:.1f}× NN-NTSMC's"


def _clear(ca: Mapping[str, Any], cb: Mapping[str, Any], key: str) -> bool:
    """Difference of means larger than the sum of the two stds (clearly separated)."""
    a, b = ca[key], cb[key]
    vals = (a["mean"], b["mean"], a["std"], b["std"])
    return all(math.isfinite(v) for v in vals) and abs(a["mean"] - b["mean"]) > a["std"] + b["std"]


def findings(summary: Mapping[str, Mapping[str, Mapping[str, Any]]], policies: Sequence[str],
             scenarios: Sequence[str], main: str = "nn-ntsmc") -> list[str]:
    """Generated sentences about the numbers (each one computed from ``summary``)."""
    out: list[str] = []
    key_sc = "full" if "full" in scenarios else scenarios[-1]
    rl = [p for p in policies if p in RL_BASELINES or p not in (
        "pd", "ctc", "smc", "ntsmc", "ntsmc-sat", "nn-ntsmc")]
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
                sep = "" if _clear(ref, c, key) else " (within the spread over seeds)"
                parts.append(f"{word} {_pm(c, key)} vs {_pm(ref, key)}: "
                             f"{_ratio_text(a, b)}{sep}")
            early = (f"; {c['ended_early']}/{c['episodes']} of its episodes ended early "
                     "(joint limit or non-finite state), after "
                     f"{100 * c['completed_fraction']:.0f} % of the planned steps on average"
                     if c["ended_early"] else "")
            out.append(f"On `{key_sc}`, **{p}** against **{main}**: " + "; ".join(parts)
                       + early + ".")
    classical = [p for p in policies if p not in rl and p != main]
    if main in policies and classical:
        ref = summary[key_sc][main]
        parts = []
        for p in classical:
            c = summary[key_sc][p]
            a, b = ref["rmse"]["mean"], c["rmse"]["mean"]
            if math.isfinite(a) and math.isfinite(b) and a > 0:
                tag = "" if _clear(ref, c, "rmse") else ", RMSE difference within the spread"
                parts.append(f"{p} {b / a:.2f}× (chattering "
                             f"{c['chattering']['mean'] / ref['chattering']['mean']:.2f}×{tag})")
        if parts:
            out.append(f"On `{key_sc}`, tracking RMSE of the other controllers relative to "
                       f"{main}'s: " + "; ".join(parts) + ".")
    for sc in scenarios:
        cells = summary[sc]
        ok = [p for p in policies if math.isfinite(cells[p]["rmse"]["mean"])]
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


def _git_revision() -> str:
    """``<commit>`` (+ ``, uncommitted changes in ntsmc_gym/``) of the package's checkout."""
    import subprocess

    root = Path(__file__).resolve().parents[3]
    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, text=True,
                             capture_output=True, timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "ntsmc_gym"], cwd=root,
                               text=True, capture_output=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown revision"
    return f"commit {rev}" + (" with uncommitted changes in ntsmc_gym/" if dirty else "")


def markdown_report(rows: Sequence[Mapping[str, Any]], policies: Sequence[str],
                    scenarios: Sequence[str], settings: EvalSettings, seeds: Sequence[int],
                    command: str, wall_time_s: float, images: Mapping[str, Sequence[str]],
                    workers: int) -> str:
    summary = summary_table(rows, policies, scenarios)
    secs = settings.episode_seconds
    lines = [
        "# Comparison report",
        "",
        f"Produced by `{command}` in {wall_time_s:.0f} s of wall time ({workers} worker"
        f"{'s' if workers > 1 else ''}, {platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} CPUs, Python {sys.version.split()[0]}), "
        f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {_git_revision()}.",
        "",
        f"- Robot `{settings.robot}`; observer `{settings.observer}` for every policy (the "
        "same state estimator for all, so the comparison is fair).",
        f"- Seeds {list(seeds)} for every policy and scenario (same episodes: same reference, "
        "noise, disturbances, plant parameters); episode length "
        f"{'the scenario default (4 s)' if secs is None else f'{secs:g} s'}.",
        f"- Settling band δ = {settings.delta:g} rad; metric definitions in "
        "`ntsmc_gym/evaluation/metrics.py` (effort Σ τᵀτ·Δt, chattering Σ|Δτ| per second "
        "summed over joints, predict time = `predict` only, mean per step).",
        "- Values are mean ± std over the seeds (population std). `results.csv` has one row per "
        "policy, scenario and seed.",
    ]
    budgets = []
    for p in policies:
        rec = BASELINE_DIR / p / "train_config.json"
        if p in RL_BASELINES and rec.is_file():
            try:
                r = json.loads(rec.read_text())
                budgets.append(f"{p} {int(r['timesteps'])} steps "
                               f"({float(r['wall_time_s']):.0f} s)")
            except (ValueError, KeyError, TypeError):
                continue
    if budgets:
        lines.append("- RL baselines: the committed checkpoints `ntsmc_gym/baselines/<algo>/`, "
                     "trained on `full` with the adaptive UKF for " + ", ".join(budgets)
                     + " (docs/baselines.md).")
    lines += [
        "",
        "## Findings (generated from the numbers below)",
        "",
    ]
    lines += [f"- {s}" for s in findings(summary, policies, scenarios)]
    lines.append("")
    for sc in scenarios:
        lines += [f"## Scenario `{sc}`", "", format_table(summary[sc], policies), ""]
        for img in images.get(sc, []):
            lines.append(f"![{sc}: {Path(img).stem}]({img})")
        lines.append("")
    if images.get("_all"):
        lines += ["## All scenarios", ""]
        lines += [f"![comparison]({img})" for img in images["_all"]]
        lines.append("")
    return "\n".join(lines)


# ---------------------------------------------------------------------------- commands
def _progress(label: str):
    from tqdm import tqdm

    bar: dict[str, Any] = {}

    def cb(done: int, total: int) -> None:
        if "b" not in bar:
            bar["b"] = tqdm(total=total, desc=label, unit="episode", file=sys.stderr,
                            mininterval=0.5 if sys.stderr.isatty() else 30.0)
        bar["b"].update(done - bar["b"].n)
        if done >= total:
            bar["b"].close()

    return cb


def _plots_for(traces: Mapping[str, EpisodeTrace], out: Path, prefix: str,
               delta: float, title: str) -> list[str]:
    from . import plots

    names = []
    for kind, fn in (("tracking", plots.plot_tracking), ("error", plots.plot_error),
                     ("torques", plots.plot_torques), ("estimation", plots.plot_estimation)):
        path = out / f"{prefix}{kind}.png"
        kwargs = {"delta": delta} if kind == "error" else {}
        fn(traces, path, title=f"{title}: {kind}", **kwargs)
        names.append(path.name)
    return names


def render_first_episode(policy: str, scenario: str, seed: int, settings: EvalSettings,
                         path: Path, fps: float = 25.0) -> Path:
    """Re-run the first episode with ``render_mode="rgb_array"`` and write a GIF."""
    from .plots import save_gif
    from .predictors import make_predictor

    env = make_env(scenario, settings, render_mode="rgb_array")
    try:
        every = max(1, int(round(1.0 / (env.unwrapped.control_dt * fps))))
        predictor = make_predictor(policy, env)
        tr = run_episode(predictor, env, seed, policy=policy, scenario=scenario,
                         frame_every=every)
        return save_gif(tr.frames, path, fps=1.0 / (every * env.unwrapped.control_dt))
    finally:
        env.close()


def _check_scenarios(scenarios: Sequence[str]) -> None:
    from ntsmc_gym.envs.scenarios import SCENARIOS

    bad = [s for s in scenarios if s not in SCENARIOS]
    if bad:
        raise ValueError(f"unknown scenario(s) {bad}: expected names from {list(SCENARIOS)}")


def evaluate_command(policy: str, scenario: str, episodes: int, seed: int, out: str | Path,
                     settings: EvalSettings, workers: int = 1, render: bool = False,
                     command: str = "", quiet: bool = False) -> list[dict[str, Any]]:
    """Evaluate one policy on one scenario over ``episodes`` seeds from ``seed``; write
    ``results.csv``, ``results.json``, the plots (and ``episode.gif`` with ``render``)."""
    _check_scenarios([scenario])
    validate_policy_name(policy)
    label = describe_policy(policy)
    out = Path(out)
    seeds = list(range(seed, seed + episodes))
    tasks = [EpisodeTask(policy, scenario, s, settings, keep_trace=(i == 0), label=label)
             for i, s in enumerate(seeds)]
    t0 = time.perf_counter()
    res = run_tasks(tasks, workers, progress=None if quiet else _progress(f"evaluate {label}"))
    wall = time.perf_counter() - t0
    rows = [m for m, _ in res]
    trace = res[0][1]
    write_csv(rows, out / "results.csv")
    summary = summary_table(rows, [label], [scenario])
    images = _plots_for({label: trace}, out, "", settings.delta, f"{label} on {scenario}")
    from .plots import plot_joint_rmse

    plot_joint_rmse(rows, out / "joint_rmse.png")
    images.append("joint_rmse.png")
    if render:
        render_first_episode(policy, scenario, seeds[0], settings, out / "episode.gif")
        images.append("episode.gif")
    write_json({"command": command, "policy": policy, "scenario": scenario, "seeds": seeds,
                "settings": _settings_dict(settings), "wall_time_s": wall, "rows": rows,
                "summary": summary[scenario][label], "files": ["results.csv", *images]},
               out / "results.json")
    if not quiet:
        table_rows = []
        for r in rows:
            table_rows.append({**{k: r[k] for k in METRICS}, "seed": r["seed"],
                               "ended_early": "yes" if r["terminated"] else "no"})
        print(f"{label} on {scenario} (observer {settings.observer}, seeds {seeds[0]}.."
              f"{seeds[-1]}):")
        head = ["seed"] + [f"{h} ({u})" for h, u, _ in METRICS.values()] + ["ended early"]
        body = [[str(r["seed"])] + [METRICS[k][2].format(r[k]) if math.isfinite(r[k]) else "n/a"
                                    for k in METRICS] + [r["ended_early"]] for r in table_rows]
        widths = [max(len(h), *(len(b[i]) for b in body)) for i, h in enumerate(head)]
        print("  ".join(h.ljust(w) for h, w in zip(head, widths, strict=True)))
        for b in body:
            print("  ".join(v.ljust(w) for v, w in zip(b, widths, strict=True)))
        print()
        print(format_table(summary[scenario], [label], markdown=False))
        print(f"\nwrote {out / 'results.csv'}, {out / 'results.json'} and {len(images)} "
              f"images in {wall:.1f} s")
    return rows


def _settings_dict(settings: EvalSettings) -> dict[str, Any]:
    return {"robot": settings.robot, "observer": settings.observer,
            "episode_seconds": settings.episode_seconds, "delta": settings.delta,
            "env_options": dict(settings.env_options)}


def compare_command(policies: Sequence[str], scenarios: Sequence[str], episodes: int, seed: int,
                    out: str | Path, settings: EvalSettings, workers: int = 1,
                    command: str = "", quiet: bool = False) -> list[dict[str, Any]]:
    """Every policy on every scenario with the same seeds; writes ``report.md``,
    ``results.csv``, ``results.json`` and the PNGs into ``out``."""
    _check_scenarios(scenarios)
    if len(set(policies)) != len(policies):
        raise ValueError(f"duplicate policy names in {list(policies)}")
    for p in policies:
        validate_policy_name(p)
    labels = [describe_policy(p) for p in policies]
    out = Path(out)
    seeds = list(range(seed, seed + episodes))
    tasks = [EpisodeTask(p, sc, s, settings, keep_trace=(i == 0), label=lab)
             for sc in scenarios for p, lab in zip(policies, labels, strict=True)
             for i, s in enumerate(seeds)]
    t0 = time.perf_counter()
    res = run_tasks(tasks, workers, progress=None if quiet else _progress("compare"))
    rows = [m for m, _ in res]
    write_csv(rows, out / "results.csv")
    images: dict[str, list[str]] = {}
    for sc in scenarios:
        traces = {m["policy"]: tr for m, tr in res if tr is not None and m["scenario"] == sc}
        images[sc] = _plots_for(traces, out, f"{sc}_", settings.delta,
                                f"{sc} (seed {seeds[0]})")
    from .plots import plot_comparison

    plot_comparison(rows, out / "comparison.png", labels, scenarios)
    images["_all"] = ["comparison.png"]
    wall = time.perf_counter() - t0
    summary = summary_table(rows, labels, scenarios)
    report = markdown_report(rows, labels, scenarios, settings, seeds, command, wall, images,
                             workers)
    _atomic_write(out / "report.md", report + "\n")
    write_json({"command": command, "policies": list(policies), "scenarios": list(scenarios),
                "seeds": seeds, "settings": _settings_dict(settings), "wall_time_s": wall,
                "rows": rows, "summary": summary}, out / "results.json")
    if not quiet:
        for sc in scenarios:
            print(f"\n== {sc} ==")
            print(format_table(summary[sc], labels, markdown=False))
        print(f"\nwrote {out / 'report.md'}, results.csv, results.json and "
              f"{sum(len(v) for v in images.values())} images in {wall:.0f} s")
    return rows
