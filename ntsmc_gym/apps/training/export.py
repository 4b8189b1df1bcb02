"""Export a run's model to a baseline directory (into the package's ``ntsmc_gym/baselines/<algo>``
only when asked, ``into_package``), and the table of the committed baselines.

``export_baseline(run, dest)`` writes ``dest/model.pt`` and ``dest/model.json`` (the policy
weights and the record that rebuilds the model, :mod:`.checkpoints`; for inference: no
optimizer states), ``model_obs_stats.json``, ``model_agent.json`` (the agent's wrappers and
what it was trained on, :mod:`.agent`) and ``train_config.json`` (the run's record with
portable paths and its evaluation history). The files are staged first and moved into
``dest`` at the end, the model's record last; a legacy ``dest/model.zip`` or
``model_train_state.pt`` left from an earlier export is removed. A run of an earlier
version (``model.zip``, ``best_model.zip``) is exported the same way (its zip read by the
legacy loader), so exporting also converts. When ``dest`` is a directory of the package's
baselines (or its parent holds a ``MANIFEST.json``), the SHA-256 of the new files is
recorded in that manifest (:mod:`.manifest`).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ntsmc_gym import PACKAGE_DIR
from ntsmc_gym.apps.agents.agent import TRAINED_ON, agent_path, load_agent_spec, save_agent_spec
from ntsmc_gym.apps.agents.checkpoints import load_model, write_model_files
from ntsmc_gym.apps.agents.manifest import MANIFEST, PACKAGE_BASELINES, update_manifest
from ntsmc_gym.apps.agents.obs_stats import load_obs_stats, save_obs_stats
from ntsmc_gym.apps.agents.paths import (
    EVALUATIONS,
    FINAL_MODEL,
    LEGACY_SUFFIX,
    MODEL_SUFFIX,
    TRAIN_CONFIG,
    model_record_path,
    obs_stats_path,
    train_state_path,
)
from ntsmc_gym.apps.outputs import atomic_write_json, check_output_path
from ntsmc_gym.apps.registry import AGENTS

from .config import ALGOS, TrainConfig, train_command_line
from .evaluation import EvalHistory

__all__ = ["BASELINE_NAMES", "WHICH", "PreparedExport", "baselines_table", "export_baseline",
           "prepare_export", "write_export"]

#: the shipped agents, in table order
BASELINE_NAMES = tuple(AGENTS)

WHICH = ("best_model", "model")


@dataclass
class PreparedExport:
    """A checked export: the run's record and its model, loaded (see :func:`prepare_export`)."""

    run: Path
    dest: Path
    which: str
    record: dict[str, Any]
    model: Any
    source: Path | None = None  # the model file read (X.pt, or a legacy X.zip)


def inside_package(path: str | os.PathLike) -> bool:
    """Whether ``path`` (resolved, symlinks followed) is inside the installed package."""
    target, package = Path(path).resolve(), PACKAGE_DIR.resolve()
    return target == package or package in target.parents


def prepare_export(run_dir: str | os.PathLike, dest: str | os.PathLike,
                   which: str = "best_model", *, into_package: bool = False) -> PreparedExport:
    """Check an export and load its model (without unpickling), before writing anything.

    ``dest`` inside the installed package (where the shipped agents and their manifest
    live) is refused unless ``into_package`` (maintainers replacing a shipped agent).

    Raises:
        ValueError: ``which`` unknown; the model, its statistics or the run's record missing
            or unreadable; the model not an SB3 model of the recorded algo; ``dest`` not a
            writable directory, or inside the package without ``into_package``.
    """
    if which not in WHICH:
        raise ValueError(f"which must be one of {list(WHICH)}, got {which!r}")
    if inside_package(dest) and not into_package:
        raise ValueError(f"destination {str(dest)!r} is inside the installed package "
                         f"({str(PACKAGE_DIR)!r}): exporting there overwrites a shipped agent "
                         "and rewrites its manifest; choose a directory of your own, or pass "
                         "--into-package (maintainers) to replace it")
    run = Path(run_dir)
    if run.is_file():
        raise ValueError(f"run directory {str(run_dir)!r} is a file: expected the output "
                         "directory of ntsmc-gym train (holding model.pt, best_model.pt)")
    if not run.is_dir():
        raise ValueError(f"run directory {str(run_dir)!r} does not exist")
    src = run / f"{which}{MODEL_SUFFIX}"
    if not src.is_file() and (run / f"{which}{LEGACY_SUFFIX}").is_file():
        src = run / f"{which}{LEGACY_SUFFIX}"  # a run of an earlier version
    if not src.is_file():
        raise ValueError(f"{str(src)!r} does not exist (a run without evaluations has no "
                         "best_model: export --which model)")
    load_obs_stats(obs_stats_path(src))
    if agent_path(src).is_file():
        load_agent_spec(agent_path(src))
    try:
        record = json.loads((run / TRAIN_CONFIG).read_text(encoding="utf-8"))
        algo = record["config"]["algo"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{str(run / TRAIN_CONFIG)!r} is missing or unreadable ({exc})") \
            from None
    if algo not in ALGOS:
        raise ValueError(f"{str(run / TRAIN_CONFIG)!r} names an unknown algo {algo!r}")
    check_output_path(dest, kind="directory")
    model = load_model(src, algo, hyperparams=record.get("hyperparams"))
    return PreparedExport(run, Path(dest), which, record, model, src)


def _evaluations(run: Path) -> dict[str, list] | None:
    path = run / EVALUATIONS
    if path.is_file():
        return EvalHistory.read(path).columns()
    legacy = run / "evaluations.npz"  # runs of earlier versions (SB3 EvalCallback)
    if legacy.is_file():
        with np.load(legacy, allow_pickle=False) as d:
            return {"timesteps": d["timesteps"].tolist(),
                    "mean_reward": d["results"].mean(axis=1).tolist(),
                    "mean_ep_length": d["ep_lengths"].mean(axis=1).tolist()}
    return None


def _portable_record(record: dict[str, Any]) -> dict[str, Any]:
    """The record with portable paths and its command rebuilt from the configuration (records
    of earlier versions hold the absolute ``sys.argv``)."""
    out = dict(record)
    fields = set(TrainConfig.__dataclass_fields__)
    cfg = TrainConfig(**{k: v for k, v in record["config"].items() if k in fields})
    out["config"] = cfg.portable()
    out["command"] = train_command_line(cfg)
    return out


def _agent_record(prep: PreparedExport, src: Path) -> Any:
    """The run's agent record, with what it was trained on filled in from the run's
    configuration where the record does not say (records of earlier versions)."""
    spec = load_agent_spec(agent_path(src))
    config = _portable_record(prep.record)["config"]  # paths as train_config.json has them
    missing = {k: str(config[k]) for k in TRAINED_ON
               if getattr(spec, k) is None and isinstance(config.get(k), str) and config[k]}
    return dataclasses.replace(spec, **missing) if missing else spec


def write_export(prep: PreparedExport) -> Path:
    """Write a prepared export into ``prep.dest``; returns ``dest/model.pt``."""
    model, dest = prep.model, prep.dest
    src = prep.source or prep.run / f"{prep.which}{MODEL_SUFFIX}"
    out = _portable_record(prep.record)
    out["exported_from"] = prep.which
    evaluations = _evaluations(prep.run)
    if evaluations is not None:
        out["evaluations"] = evaluations
    dest.mkdir(parents=True, exist_ok=True)
    target = dest / FINAL_MODEL
    record = model_record_path(target)
    staging = Path(tempfile.mkdtemp(prefix=".export-", dir=dest))
    try:
        write_model_files(model, staging / FINAL_MODEL, train_state=False)
        save_obs_stats(load_obs_stats(obs_stats_path(src)), obs_stats_path(staging / FINAL_MODEL))
        if agent_path(src).is_file():
            save_agent_spec(_agent_record(prep, src), agent_path(staging / FINAL_MODEL),
                            int(model.action_space.shape[0]))
        atomic_write_json(staging / TRAIN_CONFIG, out)
        last = (FINAL_MODEL, record.name)
        for name in sorted(p.name for p in staging.iterdir()):
            if name not in last:
                os.replace(staging / name, dest / name)
        for name in last:  # the weights, then the record that names their SHA-256
            os.replace(staging / name, dest / name)
        for stale in (dest / f"{target.stem}{LEGACY_SUFFIX}", train_state_path(target)):
            stale.unlink(missing_ok=True)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    parent = dest.resolve().parent
    if parent == PACKAGE_BASELINES.resolve() or (parent / MANIFEST).is_file():
        update_manifest(dest.resolve())
    return target


def export_baseline(run_dir: str | os.PathLike, dest: str | os.PathLike,
                    which: str = "best_model", *, into_package: bool = False) -> Path:
    """Copy a run's ``which`` model (for inference) and statistics to ``dest``; returns
    ``dest/model.pt``. See the module docstring and :func:`prepare_export`."""
    return write_export(prepare_export(run_dir, dest, which, into_package=into_package))


def baselines_table(root: str | os.PathLike | None = None) -> str:
    """Markdown table of the committed baselines, read from their ``train_config.json``."""
    root = Path(root) if root is not None else PACKAGE_DIR / "baselines"
    lines = ["| agent | algo | base | agent steps | control steps | wall time (s) | "
             "agent steps/s | env steps/s | n_envs | best eval at step | "
             "best eval RMSE (rad) | model.pt (kB) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name in BASELINE_NAMES:
        f = root / name / TRAIN_CONFIG
        if not f.is_file():
            continue
        r = json.loads(f.read_text(encoding="utf-8"))
        ev = r.get("evaluations") or {}
        rmses = [math.inf if v is None else v for v in (ev.get("mean_rmse") or [])]
        at, rmse = "-", "-"
        if rmses and any(math.isfinite(v) for v in rmses):
            i = int(np.argmin(np.asarray(rmses, dtype=float)))
            at, rmse = ev["timesteps"][i], f"{rmses[i]:.3g}"
        size = (root / name / FINAL_MODEL).stat().st_size / 1024
        wall = float(r["wall_time_s"])
        agent = r.get("agent") or {}
        repeat = int(agent.get("action_repeat", 1))
        base = (agent.get("residual") or {}).get("base", "-")
        steps = int(r["timesteps"])
        lines.append(f"| {name} | {r['config']['algo']} | {base} | {steps} | {steps * repeat} | "
                     f"{wall:.0f} | {steps / wall:.0f} | {steps * repeat / wall:.0f} | "
                     f"{r['config']['n_envs']} | {at} | {rmse} | {size:.0f} |")
    return "\n".join(lines)
