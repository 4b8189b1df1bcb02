"""``ntsmc-gym bench optim --suite bbob``: the command around :mod:`.bbob` (the suite and its
ECDFs) and :mod:`.bbob_report` (the output set)."""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import scipy

import ntsmc_gym
from ntsmc_gym.apps.commands._common import Ranged, UniqueList
from ntsmc_gym.apps.outputs import OutputSet, atomic_write_json, check_output_path
from ntsmc_gym.apps.provenance import provenance, source_checkout
from ntsmc_gym.optim import mcss

from .bbob import (
    GROUPS,
    RUN_FIELDS,
    BBOBRun,
    closing_ratios,
    final_fraction,
    run_suite,
    select_runs,
    standard_instances,
)
from .bbob_methods import METHOD_LABELS, METHODS
from .bbob_report import summary_markdown, write_outputs
from .report import emit, fmt, summary

__all__ = ["build_parser", "closing_text", "load_runs", "main", "save_runs"]


# ---------------------------------------------------------------------------- provenance
def _mcss_source() -> str:
    """sha256 of the MCSS source file, and its last git commit when the package runs from its
    own checkout (:func:`~ntsmc_gym.apps.provenance.source_checkout`)."""

    path = Path(mcss.__file__)
    digest = hashlib.sha256(path.read_bytes()).hexdigest()[:12]
    text = f"ntsmc_gym/optim/mcss.py sha256 {digest}"
    if source_checkout() is None:
        return text
    try:
        kw = {"cwd": path.parent, "capture_output": True, "text": True, "timeout": 10}
        commit = subprocess.run(["git", "log", "-1", "--format=%h", "--", path.name],
                                check=True, **kw).stdout.strip()
        dirty = subprocess.run(["git", "diff", "--quiet", "HEAD", "--", path.name], **kw)
        if commit:
            text += f", last commit {commit}" + (" (modified since)" if dirty.returncode
                                                 else " (unmodified)")
    except (OSError, subprocess.SubprocessError):
        pass
    return text


def _versions() -> str:
    parts = [f"ntsmc-gym {ntsmc_gym.__version__}", f"numpy {np.__version__}",
             f"scipy {scipy.__version__}"]
    for name, mod in (("coco-experiment", "cocoex"), ("cma", "cma")):
        try:
            parts.append(f"{name} {__import__(mod).__version__}")
        except ImportError:
            parts.append(f"{name} not installed")
    return ", ".join(parts)


def _functions_text(functions: Sequence[int]) -> str:
    fs = list(functions)
    if fs == list(range(fs[0], fs[-1] + 1)) and len(fs) > 2:
        return f"f{fs[0]}-f{fs[-1]}"
    return ", ".join(f"f{f}" for f in fs)


# ---------------------------------------------------------------------------- command
#: population, standard instances and evaluations per dimension of the BBOB suite
AGENTS = Ranged(int, 4, 1000)
INSTANCES = Ranged(int, 1, 15)
BUDGET = Ranged(int, 1, 100_000)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="ntsmc-gym bench optim --suite bbob",
        description="MCSS, CSS, CMA-ES, differential evolution and random search on the "
                    "COCO/BBOB suite at equal budgets (runtime ECDFs, group summary).")
    p.add_argument("--suite", choices=["bbob"], default="bbob", help=argparse.SUPPRESS)
    p.add_argument("--functions", type=int, nargs="+", default=list(range(1, 25)),
                   metavar="F", help="BBOB function numbers (default 1..24)")
    p.add_argument("--dims", type=int, nargs="+", default=[2, 5, 10, 20],
                   help="dimensions (default 2 5 10 20)")
    p.add_argument("--instances", type=INSTANCES, default=3,
                   help="use the first N standard instances (default 3: instances 1-3)")
    p.add_argument("--budgets", "--budget-multiplier", dest="budgets", type=BUDGET, nargs="+",
                   default=[100, 1000], metavar="B",
                   help="evaluations per dimension, each a separate run (default 100 1000)")
    p.add_argument("--methods", nargs="+", default=list(METHODS), choices=list(METHOD_LABELS),
                   action=UniqueList,
                   help="default: " + " ".join(METHODS) + "; cma adds the package's own "
                        "CMA-ES (minimize(method='cma'))")
    p.add_argument("--n-agents", type=AGENTS, default=20,
                   help=f"CSS/MCSS population, {AGENTS.text} (20)")
    p.add_argument("--out", default=None,
                   help="write the output set (summary.md, runs.csv, ecdf.csv, results.json, "
                        "ecdf_dNN.png) to this directory, replacing a previous set")
    p.add_argument("--json", action="store_true", help="print the results as JSON")
    p.add_argument("--save-runs", default=None, metavar="FILE",
                   help="also save every run (runtimes to all 51 targets) as JSON")
    p.add_argument("--from-runs", default=None, metavar="FILE",
                   help="do not run: rebuild the summary and outputs from a --save-runs file")
    return p


def save_runs(path: str | Path, runs: Sequence[BBOBRun], config: dict) -> None:
    """Every run, with its runtimes to all targets, as JSON (atomically)."""
    atomic_write_json(path, {"config": config, "runs": [
        {**{k: getattr(r, k) for k in RUN_FIELDS}, "hits": r.hits.tolist()} for r in runs]})


def load_runs(path: str | Path) -> tuple[list[BBOBRun], dict]:
    """Inverse of :func:`save_runs`."""
    data = json.loads(Path(path).read_text(encoding="utf-8"))
    runs = [BBOBRun(**{k: r[k] for k in RUN_FIELDS},
                    hits=np.asarray(r["hits"], dtype=np.int64)) for r in data["runs"]]
    for r in runs:
        r.best_delta = math.inf if r.best_delta is None else float(r.best_delta)
    return runs, data["config"]


def _command_text(args: argparse.Namespace) -> str:
    return ("ntsmc-gym bench optim --suite bbob --functions "
            + " ".join(map(str, args.functions)) + " --dims " + " ".join(map(str, args.dims))
            + f" --instances {args.instances} --budgets " + " ".join(map(str, args.budgets))
            + " --methods " + " ".join(args.methods) + f" --n-agents {args.n_agents}"
            + (" --out OUT" if args.out else ""))


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``ntsmc-gym bench optim --suite bbob``."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if any(not 1 <= f <= 24 for f in args.functions):
        parser.error("--functions must lie in 1..24")
    args.functions = sorted(set(args.functions))
    args.dims = sorted(set(args.dims))
    args.budgets = sorted(set(args.budgets))
    if any(d not in (2, 3, 5, 10, 20, 40) for d in args.dims):
        parser.error("--dims must be BBOB dimensions: 2 3 5 10 20 40")
    if args.n_agents < 4:
        parser.error("--n-agents must be >= 4")
    if any(b < 1 for b in args.budgets) or min(args.budgets) * min(args.dims) < args.n_agents:
        parser.error(f"every budget * d must be >= --n-agents {args.n_agents}")
    try:
        instances = standard_instances(args.instances)
    except ImportError as exc:
        parser.error(str(exc))
    except ValueError as exc:
        parser.error(str(exc))
    if "cmaes" in args.methods:
        try:
            import cma  # noqa: F401
        except ImportError:
            parser.error("CMA-ES needs the cma package: pip install -e '.[bench]'")

    try:  # check the targets before any work
        if args.out:
            OutputSet(args.out, command="bench optim --suite bbob")
        if args.save_runs:
            check_output_path(args.save_runs, kind="file")
    except ValueError as exc:
        parser.error(str(exc))
    if args.from_runs:
        try:
            runs, config = load_runs(args.from_runs)
            args.methods, args.budgets = config["methods"], config["budgets"]
            args.dims = config["dims"]
        except (OSError, ValueError, KeyError, TypeError, RecursionError) as exc:
            parser.error(f"--from-runs {args.from_runs}: {exc}")
    else:
        t0 = time.perf_counter()
        runs = run_suite(args.functions, args.dims, instances, args.budgets, args.methods,
                         args.n_agents, log=lambda s: print(s, file=sys.stderr, flush=True))
        config = {
            "functions": args.functions, "functions_text": _functions_text(args.functions),
            "dims": args.dims, "instances": instances, "budgets": args.budgets,
            "methods": args.methods, "n_agents": args.n_agents,
            "wall_seconds": time.perf_counter() - t0,
            "seed_rule": "10000 d + 100 f + instance, the same for every method and budget",
            "command": _command_text(args), "versions": _versions(), "mcss": _mcss_source(),
            "provenance": provenance(),
        }
    if args.save_runs:
        save_runs(args.save_runs, runs, config)
    top = args.budgets[-1]
    final = closing_ratios(runs, args.methods, top)
    outside = sum(r.n_outside for r in runs)
    over = sum(r.nfev > r.budget_per_dim * r.dim for r in runs)
    result = {"benchmark": "optim", "suite": "bbob", **config,
              "final_fraction_all": final, "points_outside_box": outside,
              "runs_over_budget": over,
              "groups": {str(b): {m: {str(d): {g: final_fraction(select_runs(runs, m, b, d, g))
                                               for g in ["all", *GROUPS]}
                                      for d in args.dims} for m in args.methods}
                         for b in args.budgets}}

    text = summary_markdown(runs, config)
    if args.out:
        names = write_outputs(args.out, runs, config, result)
        text += f"\nwrote {len(names)} files to {args.out}: {', '.join(names)}\n"
    text += f"\nevaluated points outside the box: {outside}; runs over budget: {over}\n"
    text += "\n" + closing_text(final, top)
    emit(result, text, args.json)
    return 0


def closing_text(final: dict[str, float], budget: int) -> str:
    """figure (MCSS), baseline (CMA-ES, or the first other method) and ratio lines."""
    others = [m for m in final if m != "mcss"]
    if "mcss" not in final or not others:
        return "ratio: none (--methods needs mcss and at least one other method)"
    first = "cmaes" if "cmaes" in others else others[0]
    what = f"fraction of (f, d, instance, target) reached at {budget} d evaluations"
    r = final["mcss"] / final[first] if final[first] > 0 else math.inf
    lines = [summary(f"MCSS {what}", final["mcss"], f"{METHOD_LABELS[first]}, same budgets",
                     final[first], "", f"MCSS / {METHOD_LABELS[first]}", r,
                     "(> 1: MCSS reaches more targets)")]
    for m in others:
        if m != first:
            rm = final["mcss"] / final[m] if final[m] > 0 else math.inf
            lines.append(f"ratio:    MCSS / {METHOD_LABELS[m]} = {fmt(rm)}")
    return "\n".join(lines)
