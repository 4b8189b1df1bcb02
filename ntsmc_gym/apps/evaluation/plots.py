"""Plots (matplotlib, Agg backend, PNG): tracking, error, torques, estimation, comparison bars.

Each function takes ``{label: EpisodeTrace}`` (one episode per policy) or a list of metric
rows and writes one PNG atomically; it returns the path written. Policies keep one colour
across all plots of a run (:func:`policy_colors`), distinct for up to 20 policies.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ntsmc_gym.atomic import atomic_path  # noqa: E402
from ntsmc_gym.rollout import EpisodeTrace  # noqa: E402

from .stats import summarize  # noqa: E402

__all__ = ["plot_comparison", "plot_error", "plot_estimation", "plot_pareto", "plot_torques",
           "plot_tracking", "policy_colors", "save_gif"]

DPI = 80


def policy_colors(labels: Sequence[str]) -> dict[str, tuple[float, float, float, float]]:
    """One RGBA colour per label, all distinct: matplotlib's ``tab10`` for up to 10 labels
    (its default cycle), ``tab20`` with the ten strong shades first and their light
    counterparts after for up to 20, evenly spaced ``turbo`` colours beyond.

    >>> c = policy_colors([f"p{i}" for i in range(16)])
    >>> len(set(c.values())), c["p0"] == policy_colors(["p0"])["p0"]
    (16, True)
    """
    n = len(labels)
    if n <= 10:
        palette = list(matplotlib.colormaps["tab10"].colors)
    elif n <= 20:
        tab20 = list(matplotlib.colormaps["tab20"].colors)
        palette = tab20[0::2] + tab20[1::2]
    else:
        palette = [matplotlib.colormaps["turbo"](x) for x in np.linspace(0.05, 0.95, n)]
    return {label: matplotlib.colors.to_rgba(palette[i]) for i, label in enumerate(labels)}


def _line_style(i: int) -> str:
    """Solid for the first ten series, dash-dot after (a second cue beside the colour)."""
    return "-" if i < 10 else "-."


def save_figure(fig, path: str | os.PathLike) -> Path:
    """Write ``fig`` to ``path`` atomically and close it."""
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=DPI, bbox_inches="tight")
    finally:
        plt.close(fig)
    return Path(path)


def _joint_axes(n: int, title: str):
    cols = 2 if n > 1 else 1
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(10, 2.2 * rows), sharex=True, squeeze=False)
    fig.suptitle(title)
    flat = axes.ravel()
    for ax in flat[n:]:
        ax.set_visible(False)
    for ax in axes[-1]:
        ax.set_xlabel("t (s)")
    return fig, flat[:n]


def plot_tracking(traces: Mapping[str, EpisodeTrace], path: str | os.PathLike,
                  title: str = "Joint tracking") -> Path:
    """True joint angles of each policy against the reference (black dashed)."""
    first = next(iter(traces.values()))
    n = first.q.shape[1]
    fig, axes = _joint_axes(n, title)
    colors = policy_colors(list(traces))
    for j, ax in enumerate(axes):
        for i, (label, tr) in enumerate(traces.items()):
            ax.plot(tr.t, tr.q[:, j], _line_style(i), lw=1.0, label=label, color=colors[label])
        ax.plot(first.t, first.q_ref[:, j], "k--", lw=1.0, label="reference")
        ax.set_ylabel(f"q{j + 1} (rad)")
    axes[0].legend(fontsize=7, ncol=3)
    return save_figure(fig, path)


def plot_error(traces: Mapping[str, EpisodeTrace], path: str | os.PathLike,
               title: str = "Tracking error", delta: float | None = None) -> Path:
    """One policy: per-joint error. Several: max_j |e_j| per policy (log scale)."""
    if len(traces) == 1:
        label, tr = next(iter(traces.items()))
        n = tr.q.shape[1]
        fig, axes = _joint_axes(n, f"{title} ({label})")
        for j, ax in enumerate(axes):
            ax.plot(tr.t, tr.q[:, j] - tr.q_ref[:, j], lw=0.8)
            if delta:
                ax.axhline(delta, color="grey", ls=":", lw=0.8)
                ax.axhline(-delta, color="grey", ls=":", lw=0.8)
            ax.set_ylabel(f"e{j + 1} (rad)")
        return save_figure(fig, path)
    fig, ax = plt.subplots(figsize=(10, 4))
    colors = policy_colors(list(traces))
    for i, (label, tr) in enumerate(traces.items()):
        ax.semilogy(tr.t, np.maximum(np.max(np.abs(tr.q - tr.q_ref), axis=1), 1e-7),
                    _line_style(i), lw=0.8, label=label, color=colors[label])
    if delta:
        ax.axhline(delta, color="grey", ls=":", lw=1.0, label=f"δ = {delta:g} rad")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("max_j |e_j| (rad)")
    ax.set_title(title)
    ax.legend(fontsize=7, ncol=3)
    return save_figure(fig, path)


def plot_torques(traces: Mapping[str, EpisodeTrace], path: str | os.PathLike,
                 title: str = "Applied torques") -> Path:
    first = next(iter(traces.values()))
    n = first.tau.shape[1]
    fig, axes = _joint_axes(n, title)
    colors = policy_colors(list(traces))
    for j, ax in enumerate(axes):
        for i, (label, tr) in enumerate(traces.items()):
            ax.plot(tr.t[1:], tr.tau[:, j], _line_style(i), lw=0.6, label=label,
                    color=colors[label])
        ax.set_ylabel(f"τ{j + 1} (N·m)")
    axes[0].legend(fontsize=7, ncol=3)
    return save_figure(fig, path)


def plot_estimation(traces: Mapping[str, EpisodeTrace], path: str | os.PathLike,
                    title: str = "State-estimation error") -> Path:
    """RMS over joints of q_hat - q (rad) and dq_hat - dq (rad/s) per policy."""
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(10, 5), sharex=True)
    fig.suptitle(title)
    colors = policy_colors(list(traces))
    for i, (label, tr) in enumerate(traces.items()):
        style = dict(ls=_line_style(i), lw=0.7, label=label, color=colors[label])
        if tr.q_hat is not None:
            a1.plot(tr.t, np.sqrt(np.mean((tr.q_hat - tr.q) ** 2, axis=1)), **style)
        if tr.dq_hat is not None:
            a2.plot(tr.t, np.sqrt(np.mean((tr.dq_hat - tr.dq) ** 2, axis=1)), **style)
    a1.set_ylabel("RMS_j q error (rad)")
    a2.set_ylabel("RMS_j dq error (rad/s)")
    a2.set_xlabel("t (s)")
    a1.set_yscale("log")
    a2.set_yscale("log")
    a1.legend(fontsize=7, ncol=3)
    return save_figure(fig, path)


COMPARISON_METRICS = (("rmse", "RMSE (rad)", True), ("max_abs_error", "max |e| (rad)", True),
                      ("effort", "effort (N²m²s)", True), ("chattering", "chattering (N·m/s)",
                                                            True),
                      ("est_rmse_dq", "est. RMSE dq (rad/s)", True),
                      ("step_time_us", "predict time (µs)", True))


def plot_comparison(rows: Sequence[Mapping[str, Any]], path: str | os.PathLike,
                    policies: Sequence[str], scenarios: Sequence[str],
                    title: str = "Comparison (mean ± std over seeds)") -> Path:
    """Grouped bars: one panel per metric, groups = scenarios, bars = policies (log y)."""
    metrics = COMPARISON_METRICS
    fig, axes = plt.subplots(len(metrics), 1, figsize=(max(8, 1.6 * len(scenarios) + 4),
                                                       2.6 * len(metrics)), squeeze=False)
    fig.suptitle(title)
    width = 0.8 / max(len(policies), 1)
    x = np.arange(len(scenarios))
    colors = policy_colors(list(policies))
    for ax, (key, label, log) in zip(axes[:, 0], metrics, strict=True):
        for i, pol in enumerate(policies):
            means, stds = [], []
            for sc in scenarios:
                vals = [r[key] for r in rows if r["policy"] == pol and r["scenario"] == sc]
                m, s, _ = summarize(vals)
                means.append(m)
                stds.append(s)
            ax.bar(x + (i - (len(policies) - 1) / 2) * width, means, width, yerr=stds,
                   label=pol, color=colors[pol], capsize=2)
        ax.set_xticks(x)
        ax.set_xticklabels(scenarios)
        ax.set_ylabel(label)
        if log:
            ax.set_yscale("log")
    handles, names = axes[0, 0].get_legend_handles_labels()
    fig.tight_layout(rect=(0, 0, 1, 0.95))
    fig.legend(handles, names, loc="upper center", ncol=min(len(policies), 9), fontsize=8,
               bbox_to_anchor=(0.5, 0.965))
    return save_figure(fig, path)


def plot_pareto(rows: Sequence[Mapping[str, Any]], path: str | os.PathLike,
                policies: Sequence[str], scenarios: Sequence[str],
                title: str = "Tracking vs smoothness (mean ± std over seeds)") -> Path:
    """One panel per scenario: tracking RMSE (rad) against normalized chattering (1/s) per
    policy, log-log; lower-left is better on both."""
    fig, axes = plt.subplots(1, len(scenarios), figsize=(3.6 * len(scenarios) + 1, 3.6),
                             squeeze=False)
    fig.suptitle(title)
    colors = policy_colors(list(policies))
    markers = "osD^v<>pX*"
    for ax, sc in zip(axes[0], scenarios, strict=True):
        for i, pol in enumerate(policies):
            sel = [r for r in rows if r["policy"] == pol and r["scenario"] == sc]
            rm, rs, _ = summarize([r["rmse"] for r in sel])
            cm, cs, _ = summarize([r["chattering_norm"] for r in sel])
            if not (np.isfinite(rm) and np.isfinite(cm)) or rm <= 0 or cm <= 0:
                continue
            ax.errorbar(cm, rm, xerr=cs, yerr=rs, fmt=markers[i % len(markers)],
                        color=colors[pol], label=pol, capsize=2, ms=5)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_title(sc, fontsize=9)
        ax.set_xlabel("chattering / τmax (1/s)")
        ax.grid(True, which="both", alpha=0.3)
    axes[0, 0].set_ylabel("tracking RMSE (rad)")
    handles, names = axes[0, 0].get_legend_handles_labels()
    fig.tight_layout(rect=(0, 0, 1, 0.86))
    fig.legend(handles, names, loc="upper center", ncol=min(len(policies), 9), fontsize=8,
               bbox_to_anchor=(0.5, 0.94))
    return save_figure(fig, path)


def plot_joint_rmse(rows: Sequence[Mapping[str, Any]], path: str | os.PathLike,
                    title: str = "RMSE per joint (mean ± std over seeds)") -> Path:
    """Bars of the per-joint RMSE of one policy/scenario (``evaluate``)."""
    per = np.asarray([r["rmse_joint"] for r in rows], dtype=float)
    fig, ax = plt.subplots(figsize=(7, 3))
    j = np.arange(per.shape[1])
    ax.bar(j + 1, per.mean(axis=0), yerr=per.std(axis=0), capsize=3)
    ax.set_xlabel("joint")
    ax.set_ylabel("RMSE (rad)")
    ax.set_title(title)
    return save_figure(fig, path)


def save_gif(frames: Sequence[np.ndarray], path: str | os.PathLike, fps: float) -> Path:
    """Write RGB frames (H, W, 3) uint8 as an animated GIF with PIL (no ffmpeg)."""
    from PIL import Image

    if not frames:
        raise ValueError("no frames to write")
    imgs = [Image.fromarray(np.asarray(f, dtype=np.uint8)) for f in frames]
    with atomic_path(path) as tmp:
        imgs[0].save(tmp, save_all=True, append_images=imgs[1:], duration=int(1000 / fps),
                     loop=0)
    return Path(path)
