"""The two evaluation jobs behind ``ntsmc-gym evaluate`` and ``ntsmc-gym compare``.

Both run their episodes through :func:`~ntsmc_gym.apps.evaluation.episodes.run_tasks` and
write their whole output set (CSV, JSON, report, plots) into a staging directory that
replaces ``out`` only when everything is written (:class:`ntsmc_gym.apps.outputs.OutputSet`).
The output path is checked before the first episode runs.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from tqdm import tqdm

from ntsmc_gym.apps.outputs import OutputSet, atomic_write_text
from ntsmc_gym.apps.provenance import provenance
from ntsmc_gym.rollout import EpisodeTrace, rollout
from ntsmc_gym.spec import task_spec

from .episodes import (
    DEFAULT_BATCH,
    EpisodeTask,
    EvalSettings,
    make_env,
    predictor_for,
    run_tasks,
)
from .files import write_csv, write_json
from .report import markdown_report
from .resolved import ResolvedPolicy, ResolvedRun, resolve_run
from .summary import METRICS, format_table, summary_table

__all__ = ["compare_command", "evaluate_command", "render_first_episode"]


def _progress(label: str):
    bar: dict[str, Any] = {}

    def cb(done: int, total: int) -> None:
        if "b" not in bar:
            bar["b"] = tqdm(total=total, desc=label, unit="episode", file=sys.stderr,
                            mininterval=0.5 if sys.stderr.isatty() else 30.0)
        bar["b"].update(done - bar["b"].n)
        if done >= total:
            bar["b"].close()

    return cb


#: public name of the episode progress bar (``progress_bar(label)`` -> ``cb(done, total)``)
progress_bar = _progress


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


def render_first_episode(policy: ResolvedPolicy, seed: int, settings: EvalSettings,
                         path: Path, fps: float = 25.0) -> Path:
    """Re-run one episode of ``policy`` (with its resolved gains) with
    ``render_mode="rgb_array"`` and write a GIF at about ``fps``."""
    from .plots import save_gif

    env = make_env(policy.scenario, settings, render_mode="rgb_array")
    try:
        dt = task_spec(env).control_dt
        every = max(1, int(round(1.0 / (dt * fps))))
        tr = rollout(env, predictor_for(policy, env), seed, policy=policy.label,
                     scenario=policy.scenario, frame_every=every)
        return save_gif(tr.frames, path, fps=1.0 / (every * dt))
    finally:
        env.close()


def check_inputs(policies: Sequence[str], scenarios: Sequence[str], seed: int,
                 settings: EvalSettings, *, episodes: int = 1,
                 allow_mismatch: bool = False) -> ResolvedRun:
    """Validate and resolve everything before any episode runs (``ValueError`` naming the
    bad value): every scenario builds an env with the settings' robot, observer and options,
    and every policy resolves (:func:`~.resolved.resolve_run`) and builds on it. Returns the
    resolved run of seeds ``seed .. seed + episodes - 1``."""
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    return resolve_run(policies, scenarios, list(range(seed, seed + episodes)), settings,
                       allow_mismatch=allow_mismatch)


def _print_rows(rows: Sequence[Mapping[str, Any]]) -> None:
    head = ["seed"] + [f"{h} ({u})" for h, u, _ in METRICS.values()] + ["ended early"]
    body = [[str(r["seed"])]
            + [METRICS[k][2].format(r[k]) if math.isfinite(r[k]) else "n/a" for k in METRICS]
            + ["yes" if r["terminated"] else "no"] for r in rows]
    widths = [max(len(h), *(len(b[i]) for b in body)) for i, h in enumerate(head)]
    print("  ".join(h.ljust(w) for h, w in zip(head, widths, strict=True)))
    for b in body:
        print("  ".join(v.ljust(w) for v, w in zip(b, widths, strict=True)))


def evaluate_command(policy: str, scenario: str, episodes: int, seed: int,
                     out: str | Path | OutputSet, settings: EvalSettings, workers: int = 1,
                     render: bool = False,
                     command: str = "", quiet: bool = False, check: bool = True,
                     backend: str = "local", address: str | None = None,
                     batch: int = DEFAULT_BATCH, resolved: ResolvedRun | None = None,
                     progress: bool = True) -> list[dict[str, Any]]:
    """Evaluate one policy on one scenario over seeds ``seed .. seed+episodes-1``; writes the
    output set ``out`` (a directory or an :class:`OutputSet`): ``report.md``,
    ``results.csv``, ``results.json``, the plots (and ``episode.gif`` with ``render``).
    ``check=False`` skips :func:`check_inputs` (the caller ran it). ``backend``/``address``:
    where the episodes run (:func:`~ntsmc_gym.apps.jobs.make_pool`); ``batch``: episodes in
    lockstep per process (results do not depend on it); ``resolved``: the run as
    :func:`check_inputs` resolved it (resolved here if ``None``); ``progress``: the bar."""
    seeds = list(range(seed, seed + episodes))
    if resolved is None:
        resolved = resolve_run([policy], [scenario], seeds, settings, build=check)
    output = out if isinstance(out, OutputSet) else OutputSet(out, command="evaluate")
    cell = resolved.cell(policy, scenario)
    label = cell.label
    tasks = [EpisodeTask(cell, scenario, s, settings, keep_trace=(i == 0), label=label)
             for i, s in enumerate(seeds)]
    prov = provenance()
    t0 = time.perf_counter()
    bar = None if quiet or not progress else _progress(f"evaluate {label}")
    res = run_tasks(tasks, workers, progress=bar,
                    backend=backend, address=address, batch=batch)
    rows = [m for m, _ in res]
    summary = summary_table(rows, [label], [scenario])
    with output as staging:
        write_csv(rows, staging / "results.csv")
        images = {scenario: _plots_for({label: res[0][1]}, staging, "", settings.delta,
                                       f"{label} on {scenario}")}
        from .plots import plot_joint_rmse

        plot_joint_rmse(rows, staging / "joint_rmse.png")
        images[scenario].append("joint_rmse.png")
        if render:
            render_first_episode(cell, seeds[0], settings, staging / "episode.gif")
            images[scenario].append("episode.gif")
        wall = time.perf_counter() - t0
        report = markdown_report(rows, [label], [scenario], settings, seeds, command, wall,
                                 images, workers, prov, warnings=resolved.warnings)
        atomic_write_text(staging / "report.md", report + "\n")
        write_json({"command": command, "provenance": prov,
                    "policy": policy, "scenario": scenario, "seeds": seeds,
                    "settings": settings.to_json(), "resolved": resolved.to_json(),
                    "batch": batch, "wall_time_s": wall,
                    "rows": rows,
                    "summary": summary[scenario][label],
                    "files": ["report.md", "results.csv", *images[scenario]]},
                   staging / "results.json")
    if not quiet:
        print(f"{label} on {scenario} (observer {settings.observer}, seeds {seeds[0]}.."
              f"{seeds[-1]}):")
        _print_rows(rows)
        print()
        print(format_table(summary[scenario], [label], markdown=False))
        print(f"\nwrote {output.out} (report.md, results.csv, results.json and "
              f"{len(images[scenario])} images) in {wall:.1f} s")
    return rows


def compare_command(policies: Sequence[str], scenarios: Sequence[str], episodes: int, seed: int,
                    out: str | Path | OutputSet, settings: EvalSettings,
                    workers: int = 1, command: str = "", quiet: bool = False, check: bool = True,
                    backend: str = "local", address: str | None = None,
                    batch: int = DEFAULT_BATCH, resolved: ResolvedRun | None = None,
                    progress: bool = True) -> list[dict[str, Any]]:
    """Every policy on every scenario with the same seeds; writes the output set ``out`` (a
    directory or an :class:`OutputSet`): ``report.md``, ``results.csv``, ``results.json`` and
    the PNGs. ``check=False`` skips :func:`check_inputs` (the caller ran it).
    ``backend``/``address``: where the episodes run (:func:`~ntsmc_gym.apps.jobs.make_pool`);
    ``batch``: episodes of one (policy, scenario) in lockstep per process (results do not
    depend on it); ``resolved``: the run as :func:`check_inputs` resolved it (resolved here
    if ``None``); ``progress``: the bar."""
    seeds = list(range(seed, seed + episodes))
    if resolved is None:
        resolved = resolve_run(policies, scenarios, seeds, settings, build=check)
    output = out if isinstance(out, OutputSet) else OutputSet(out, command="compare")
    labels = [resolved.cell(p, scenarios[0]).label for p in policies]
    tasks = [EpisodeTask(resolved.cell(p, sc), sc, s, settings, keep_trace=(i == 0), label=lab)
             for sc in scenarios for p, lab in zip(policies, labels, strict=True)
             for i, s in enumerate(seeds)]
    prov = provenance()
    t0 = time.perf_counter()
    res = run_tasks(tasks, workers, progress=None if quiet or not progress
                    else _progress("compare"),
                    backend=backend, address=address, batch=batch)
    rows = [m for m, _ in res]
    summary = summary_table(rows, labels, scenarios)
    with output as staging:
        write_csv(rows, staging / "results.csv")
        images: dict[str, list[str]] = {}
        for sc in scenarios:
            traces = {m["policy"]: tr for m, tr in res if tr is not None and m["scenario"] == sc}
            images[sc] = _plots_for(traces, staging, f"{sc}_", settings.delta,
                                    f"{sc} (seed {seeds[0]})")
        from .plots import plot_comparison, plot_pareto

        plot_comparison(rows, staging / "comparison.png", labels, scenarios)
        plot_pareto(rows, staging / "pareto.png", labels, scenarios)
        images["_all"] = ["comparison.png", "pareto.png"]
        wall = time.perf_counter() - t0
        report = markdown_report(rows, labels, scenarios, settings, seeds, command, wall,
                                 images, workers, prov, warnings=resolved.warnings)
        atomic_write_text(staging / "report.md", report + "\n")
        write_json({"command": command, "provenance": prov,
                    "policies": list(policies), "scenarios": list(scenarios),
                    "seeds": seeds, "settings": settings.to_json(),
                    "resolved": resolved.to_json(), "batch": batch,
                    "wall_time_s": wall,
                    "rows": rows, "summary": summary}, staging / "results.json")
    if not quiet:
        for sc in scenarios:
            print(f"\n== {sc} ==")
            print(format_table(summary[sc], labels, markdown=False))
        print(f"\nwrote {output.out} (report.md, results.csv, results.json and "
              f"{sum(len(v) for v in images.values())} images) in {wall:.0f} s")
    return rows
