"""Compare NN-NTSMC network-input forms on training seeds (docs/controllers.md, "Choice of the
default"); prints a Markdown table.

    python scripts/nn_ntsmc_inputs.py                      # every row, seeds 1000-1009
    python scripts/nn_ntsmc_inputs.py --seeds 1000-1004 --rows default,nn-off
    python scripts/nn_ntsmc_inputs.py --rows default --extra 'G1e7=nn-ntsmc:{"gain": 1e7}'

Per row and seed, two episodes (``make_env(robot, scenario, observer, episode_seconds=...,
initial_error=e0)``): ``e0 = 0`` gives RMSE and normalized chattering, ``e0 =
--reach-error`` gives the same plus the reaching time, the first time all ``|e_j|`` are below
``--band`` (``inf`` if never: counted as the episode length and flagged). Mean ± std
(sample std, ddof = 1) over seeds; reaching as mean (max). Serial, one process: the numbers
do not depend on the machine, only the run time does.

Only training seeds belong here (the default 1000-1009); the script refuses the evaluation
seeds 0-199 and 9000+ unless ``--allow-eval-seeds`` is given.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from ntsmc_gym.apps.evaluation import metrics
from ntsmc_gym.policies import make_policy
from ntsmc_gym.rollout import make_env, rollout

#: row label -> (policy name, config overrides)
ROWS: dict[str, tuple[str, dict]] = {
    "error (original)": ("nn-ntsmc", {"inputs": "error", "gain": 1.0e6, "nn_band": None}),
    "default": ("nn-ntsmc", {}),
    "reference, no band": ("nn-ntsmc", {"inputs": "reference", "nn_band": None}),
    "state": ("nn-ntsmc", {"inputs": "state"}),
    "error+reference": ("nn-ntsmc", {"inputs": "error+reference"}),
    "default + k_r_fraction 0.1": ("nn-ntsmc", {"k_r_fraction": 0.1}),
    "default + k_r_fraction 0.18": ("nn-ntsmc", {"k_r_fraction": 0.18}),
    "nn-off": ("nn-off", {}),
}
#: short names accepted by --rows
SHORT = {"error": "error (original)", "default": "default", "ref-noband": "reference, no band",
         "state": "state", "error+reference": "error+reference",
         "kr": "default + k_r_fraction 0.1", "kr-0.18": "default + k_r_fraction 0.18",
         "nn-off": "nn-off"}


def _seeds(text: str) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        part = part.strip()
        if "-" in part:
            a, b = (int(x) for x in part.split("-", 1))
            out.extend(range(a, b + 1))
        elif part:
            out.append(int(part))
    if not out:
        raise argparse.ArgumentTypeError("no seeds")
    return out


def _reaching_time(e: np.ndarray, dt: float, band: float) -> float:
    inside = np.flatnonzero(np.max(np.abs(e), axis=1) < band)
    return float(inside[0] * dt) if inside.size else float("inf")


def _episode(args, policy: str, cfg: dict, seed: int, e0: float) -> dict:
    env = make_env(args.robot, args.scenario, args.observer, episode_seconds=args.seconds,
                   initial_error=e0)
    try:
        tr = rollout(env, make_policy(policy, env, **cfg), seed, policy=policy)
    finally:
        env.close()
    e = tr.q - tr.q_ref
    return {"rmse": metrics.rmse(e) * 1e3,
            "chat": metrics.chattering_normalized(tr.tau, tr.dt, tr.torque_limits),
            "reach": _reaching_time(e, tr.dt, args.band), "terminated": tr.terminated}


def _ms(x: list[float], digits: int) -> str:
    a = np.asarray(x, dtype=float)
    sd = float(np.std(a, ddof=1)) if a.size > 1 else 0.0
    return f"{np.mean(a):.{digits}f} ± {sd:.{digits}f}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robot", default="puma560")
    ap.add_argument("--scenario", default="full")
    ap.add_argument("--observer", default="adaptive")
    ap.add_argument("--seconds", type=float, default=4.0, help="episode length, s")
    ap.add_argument("--seeds", type=_seeds, default=list(range(1000, 1010)),
                    help="e.g. 1000-1009 or 1000,1003 (training seeds)")
    ap.add_argument("--reach-error", type=float, default=0.1, help="initial error, rad")
    ap.add_argument("--band", type=float, default=0.01, help="reaching band, rad")
    ap.add_argument("--rows", default=",".join(SHORT),
                    help=f"comma-separated subset of {', '.join(SHORT)}")
    ap.add_argument("--extra", action="append", default=[],
                    help="extra row LABEL=POLICY:JSON (config overrides), repeatable")
    ap.add_argument("--allow-eval-seeds", action="store_true")
    ap.add_argument("-v", "--verbose", action="store_true", help="per-episode lines on stderr")
    args = ap.parse_args(argv)
    bad = [s for s in args.seeds if s < 200 or s >= 9000]
    if bad and not args.allow_eval_seeds:
        ap.error(f"evaluation seeds {bad} (use training seeds, e.g. 1000-1009)")
    rows: list[tuple[str, str, dict]] = []
    for key in (r.strip() for r in args.rows.split(",") if r.strip()):
        if key not in SHORT:
            ap.error(f"unknown row {key!r}; choose from {', '.join(SHORT)}")
        rows.append((SHORT[key], *ROWS[SHORT[key]]))
    for item in args.extra:
        label, _, rest = item.partition("=")
        policy, _, js = rest.partition(":")
        if not label or not policy:
            ap.error(f"--extra must be LABEL=POLICY:JSON, got {item!r}")
        rows.append((label, policy, json.loads(js) if js.strip() else {}))

    lines = [f"seeds {args.seeds[0]}-{args.seeds[-1]} ({len(args.seeds)}), {args.robot}, "
             f"{args.scenario}, observer {args.observer}, {args.seconds:g} s episodes; "
             f"reaching: e0 = {args.reach_error:g} rad, band {args.band * 1e3:g} mrad", "",
             "| row | config | RMSE e0=0, mrad | chat. e0=0, 1/s | "
             f"RMSE e0={args.reach_error:g}, mrad | chat. e0={args.reach_error:g}, 1/s | "
             "reaching, ms mean (max) |",
             "|---|---|---|---|---|---|---|"]
    t_start = time.perf_counter()
    for label, policy, cfg in rows:
        r0 = [_episode(args, policy, cfg, s, 0.0) for s in args.seeds]
        r1 = [_episode(args, policy, cfg, s, args.reach_error) for s in args.seeds]
        if args.verbose:
            for s, a, b in zip(args.seeds, r0, r1, strict=True):
                print(f"{label} seed {s}: {a} | {b}", file=sys.stderr, flush=True)
        reach = np.array([r["reach"] for r in r1])
        never = int(np.sum(~np.isfinite(reach)))
        reach = np.where(np.isfinite(reach), reach, args.seconds) * 1e3
        rs = f"{np.mean(reach):.0f} ({np.max(reach):.0f})"
        if never:
            rs += f", {never} never"
        term = sum(r["terminated"] for r in r0 + r1)
        cfg_text = (policy if policy != "nn-ntsmc" else "") + (
            json.dumps(cfg) if cfg else "")
        lines.append(
            f"| {label}{f' ({term} terminated)' if term else ''} | `{cfg_text or '{}'}` | "
            f"{_ms([r['rmse'] for r in r0], 2)} | {_ms([r['chat'] for r in r0], 3)} | "
            f"{_ms([r['rmse'] for r in r1], 2)} | {_ms([r['chat'] for r in r1], 3)} | {rs} |")
        print(f"[{time.perf_counter() - t_start:.0f} s] {label} done", file=sys.stderr,
              flush=True)
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
