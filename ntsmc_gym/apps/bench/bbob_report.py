"""The BBOB benchmark's outputs: Markdown summary, runs/ECDF CSV files, ECDF plots.

Written as one output set (:class:`ntsmc_gym.apps.outputs.OutputSet`): an interrupted run
leaves the previous complete set, never a mix.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ntsmc_gym.apps.outputs import OutputSet, atomic_write_json, atomic_write_text

from .bbob import (
    FINAL_TARGET,
    GROUPS,
    REPORTED_TARGETS,
    TARGETS,
    BBOBRun,
    ecdf_fraction,
    ecdf_grid,
    final_fraction,
    group_of,
    select_runs,
)
from .bbob_methods import METHOD_LABELS

__all__ = ["summary_markdown", "write_outputs"]


def _pct(v: float) -> str:
    return "n/a" if not math.isfinite(v) else f"{100 * v:.0f}%"


def summary_markdown(runs: Sequence[BBOBRun], config: dict) -> str:
    """The Markdown summary: per budget, per group and dimension, per method: the fraction
    of (function, instance, target) triples reached and the runs solved to 1e-8; then, at the
    largest budget, the runs solved per function."""
    methods, dims, budgets = config["methods"], config["dims"], config["budgets"]
    labels = [METHOD_LABELS[m] for m in methods]
    out = io.StringIO()
    w = out.write
    w("# BBOB results\n\n")
    w(f"Functions {config['functions_text']}, dimensions {', '.join(map(str, dims))}, "
      f"instances {', '.join(map(str, config['instances']))}, budgets "
      f"{' and '.join(f'{b} d' for b in budgets)} evaluations (each budget a separate run), "
      f"one run per method and problem (seed {config['seed_rule']}), N = "
      f"{config['n_agents']} agents for CSS/MCSS, methods {', '.join(labels)}. "
      f"Wall time {config['wall_seconds']:.0f} s.\n\n")
    w(f"Command: `{config['command']}`\n\n")
    w(f"Versions: {config['versions']}. MCSS source: {config['mcss']}.\n\n")
    w("Cells: fraction of (function, instance, target) triples reached, targets 10^2..10^-8 "
      "(51 targets, the runtime ECDF at the end of the run), and in brackets the runs "
      "solved to 1e-8. Bold: the best fraction in the row.\n")
    for b in budgets:
        w(f"\n## Budget {b} d evaluations\n\n")
        w("| group | d | " + " | ".join(labels) + " |\n")
        w("|---|---|" + "---|" * len(methods) + "\n")
        groups = ["all", *(g for g, fs in GROUPS.items() if set(fs) & set(config["functions"]))]
        for group in groups:
            for d in dims:
                cells = []
                for m in methods:
                    sel = select_runs(runs, m, b, d, group)
                    cells.append((final_fraction(sel), sum(r.solved for r in sel), len(sel)))
                best = max((c[0] for c in cells if math.isfinite(c[0])), default=math.nan)
                row = []
                for v, k, n in cells:
                    txt = f"{_pct(v)} ({k}/{n})"
                    row.append(f"**{txt}**" if math.isfinite(v) and v == best else txt)
                w(f"| {group} | {d} | " + " | ".join(row) + " |\n")
    b = budgets[-1]
    n_per = len(dims) * len(config["instances"])
    w(f"\n## Runs solved to 1e-8 per function, budget {b} d (of {n_per}: "
      f"{len(dims)} dimensions x {len(config['instances'])} instances)\n\n")
    w("| f | group | " + " | ".join(labels) + " |\n")
    w("|---|---|" + "---|" * len(methods) + "\n")
    for f in config["functions"]:
        cells = [sum(r.solved for r in select_runs(runs, m, b) if r.function == f)
                 for m in methods]
        w(f"| f{f} | {group_of(f)} | " + " | ".join(str(c) for c in cells) + " |\n")
    w("\n## Median final precision f - f_opt per function and dimension, budget "
      f"{b} d\n\n")
    w("| f | d | " + " | ".join(labels) + " |\n")
    w("|---|---|" + "---|" * len(methods) + "\n")
    for f in config["functions"]:
        for d in dims:
            cells = []
            for m in methods:
                sel = [r.best_delta for r in select_runs(runs, m, b, d) if r.function == f]
                med = float(np.median(sel)) if sel else math.nan
                cells.append("solved" if sel and all(v <= FINAL_TARGET for v in sel)
                             else f"{med:.2g}")
            w(f"| f{f} | {d} | " + " | ".join(cells) + " |\n")
    return out.getvalue()


def _runs_csv(runs: Sequence[BBOBRun]) -> str:
    buf = io.StringIO()
    wr = csv.writer(buf, lineterminator="\n")
    idx = [int(np.argmin(np.abs(np.log10(TARGETS) - math.log10(t)))) for t in REPORTED_TARGETS]
    wr.writerow(["method", "budget_per_dim", "function", "dim", "instance", "seed", "nfev",
                 "best_delta_f", *[f"evals_to_{t:.0e}" for t in REPORTED_TARGETS],
                 "seconds", "points_outside_box", "stop"])
    for r in runs:
        wr.writerow([r.method, r.budget_per_dim, r.function, r.dim, r.instance, r.seed, r.nfev,
                     f"{r.best_delta:.6g}", *[int(r.hits[k]) or "" for k in idx],
                     f"{r.seconds:.3f}", r.n_outside, r.stop])
    return buf.getvalue()


def _ecdf_rows(runs: Sequence[BBOBRun], config: dict) -> list[list]:
    rows = []
    for b in config["budgets"]:
        grid = ecdf_grid(b)
        for m in config["methods"]:
            for d in config["dims"]:
                for group in ["all", *GROUPS]:
                    sel = select_runs(runs, m, b, d, group)
                    if not sel:
                        continue
                    for g in grid:
                        rows.append([b, m, d, group, f"{g:.6g}",
                                     f"{ecdf_fraction(sel, g * d):.4f}"])
    return rows


def _plot_ecdf(path: Path, runs: Sequence[BBOBRun], config: dict, dim: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    budgets = config["budgets"]
    top = budgets[-1]
    grid = ecdf_grid(top)
    fig, axes = plt.subplots(2, 3, figsize=(13, 7.5), sharex=True, sharey=True)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, group in zip(axes.flat, ["all", *GROUPS], strict=True):
        for k, m in enumerate(config["methods"]):
            c = colors[k % len(colors)]
            sel = select_runs(runs, m, top, dim, group)
            ax.plot(grid, [ecdf_fraction(sel, g * dim) for g in grid], color=c,
                    label=METHOD_LABELS[m])
            for b in budgets[:-1]:  # the separate smaller-budget runs: one point each
                sel_b = select_runs(runs, m, b, dim, group)
                ax.plot([b], [final_fraction(sel_b)], "o", color=c, ms=5)
        for b in budgets[:-1]:
            ax.axvline(b, color="0.8", lw=0.8, ls=":")
        ax.set_xscale("log")
        ax.set_ylim(0, 1)
        ax.set_title(group if group != "all" else "all functions", fontsize=10)
        ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("evaluations / d")
    for ax in axes[:, 0]:
        ax.set_ylabel("fraction of (f, instance, target)")
    axes.flat[0].legend(fontsize=8, loc="upper left")
    fig.suptitle(f"BBOB runtime ECDF, d = {dim}, targets 1e2..1e-8; lines: runs with budget "
                 f"{top} d; dots: separate runs with budget "
                 + ", ".join(f"{b} d" for b in budgets[:-1]), fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=72)
    plt.close(fig)


def write_outputs(out: str | Path, runs: Sequence[BBOBRun], config: dict,
                  result: dict) -> list[str]:
    """Write the output set ``out`` atomically: ``summary.md``, ``runs.csv``, ``ecdf.csv``,
    ``results.json``, ``ecdf_dNN.png``; returns the file names."""

    names = []
    with OutputSet(out, command="bench optim --suite bbob") as staging:
        atomic_write_text(staging / "summary.md", summary_markdown(runs, config))
        atomic_write_text(staging / "runs.csv", _runs_csv(runs))
        buf = io.StringIO()
        wr = csv.writer(buf, lineterminator="\n")
        wr.writerow(["budget_per_dim", "method", "dim", "group", "evals_per_dim", "fraction"])
        wr.writerows(_ecdf_rows(runs, config))
        atomic_write_text(staging / "ecdf.csv", buf.getvalue())
        atomic_write_json(staging / "results.json", result)
        names += ["summary.md", "runs.csv", "ecdf.csv", "results.json"]
        for d in config["dims"]:
            name = f"ecdf_d{d:02d}.png"
            _plot_ecdf(staging / name, runs, config, d)
            names.append(name)
    return names
