"""Convert SB3 ``.zip`` models of earlier versions to plain parts (``X.pt`` + ``X.json``).

Each ``X.zip`` is read by the frozen legacy loader (:mod:`ntsmc_gym.apps.agents.legacy`:
no unpickling, every pickled field rebuilt from plain fields; ``--trust-checkpoint`` lets SB3
unpickle what it refuses, for files you made), then written as ``X.pt`` (the policy's
``state_dict``, tensors only) and ``X.json`` (the record that rebuilds the model) beside it.
The statistics ``X_obs_stats.json`` are kept as they are; an agent record ``X_agent.json``
that does not say what the agent was trained on gets the robot, scenario and observer of
the ``train_config.json`` beside it. No retraining: the weights are copied.

Every conversion is checked before anything is removed: the model rebuilt from the new
files (``load_model``) gives the same actions as the legacy model, bit for bit, on
``--checks`` random observations, through SB3's ``predict`` and through the agent
predictor's :class:`~ntsmc_gym.apps.agents.agent.DeterministicAction`.

    python scripts/convert_sb3_zip.py runs/sac/model.zip runs/sac/checkpoints/step_30000.zip \\
        --train-state                      # keep them resumable (optimizer states)
    python scripts/convert_sb3_zip.py --baselines --remove-zip \\
        --reference tests/data/baseline_actions.json   # the shipped agents (done once)

``--baselines`` converts the six shipped agents in ``ntsmc_gym/baselines/`` (their
``model.zip``, the manifest checked first) and re-hashes ``MANIFEST.json``; ``--reference``
writes the legacy model's actions on seeded observations, which
``tests/test_rl_checkpoints.py`` checks the converted agents against once the zips are gone.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np


def _packaged(path: Path) -> bool:
    from ntsmc_gym.apps.evaluation.predictors import BASELINE_DIR

    return path.resolve().parent.parent == BASELINE_DIR.resolve()


def _algo(zip_path: Path) -> str:
    from ntsmc_gym.apps.evaluation.predictors import detect_algo

    return detect_algo(zip_path)


def _train_config(zip_path: Path) -> dict[str, Any]:
    f = zip_path.with_name("train_config.json")
    if not f.is_file() and zip_path.parent.name == "checkpoints":
        f = zip_path.parent.parent / "train_config.json"
    try:
        return json.loads(f.read_text(encoding="utf-8")) if f.is_file() else {}
    except (OSError, ValueError):
        return {}


def _observations(dim: int, n: int, seed: int) -> np.ndarray:
    """Seeded observations over the ranges the features take (clipped at ±10)."""
    rng = np.random.default_rng(seed)
    x = rng.standard_normal((n, dim)) * rng.choice([0.1, 1.0, 3.0, 12.0], size=(n, 1))
    return x.astype(np.float32)


def _check(old: Any, new: Any, obs: np.ndarray, name: str) -> np.ndarray:
    """The legacy model's actions on ``obs``, after checking the new model gives them too."""
    from ntsmc_gym.apps.agents.agent import DeterministicAction

    fast = DeterministicAction(new)
    actions = []
    for row in obs:
        a_old = old.predict(row, deterministic=True)[0]
        for how, a in (("predict", new.predict(row, deterministic=True)[0]),
                       ("DeterministicAction", fast(row))):
            if a.dtype != a_old.dtype or not np.array_equal(a, a_old):
                raise SystemExit(f"{name}: the converted model's {how} differs from the "
                                 f"legacy model's by {np.max(np.abs(a - a_old)):.3g}: "
                                 "nothing removed")
        actions.append(a_old)
    return np.stack(actions)


def convert(zip_path: Path, *, train_state: bool, trust: bool, checks: int,
            seed: int) -> tuple[Path, dict[str, Any]]:
    """Write ``X.pt`` + ``X.json`` beside ``zip_path``; returns the new path and the
    reference (observations, actions)."""
    from ntsmc_gym.apps.agents.agent import agent_path, load_agent_spec, save_agent_spec
    from ntsmc_gym.apps.agents.checkpoints import load_model, write_model_files
    from ntsmc_gym.apps.agents.legacy import load_legacy_model
    from ntsmc_gym.apps.agents.manifest import update_manifest

    record = _train_config(zip_path)
    algo = _algo(zip_path)
    old = load_legacy_model(zip_path, algo, hyperparams=record.get("hyperparams"),
                            trust=trust)
    target = zip_path.with_suffix(".pt")
    write_model_files(old, target, train_state=train_state)
    agent = agent_path(zip_path)
    if agent.is_file():
        spec = load_agent_spec(agent)
        config = record.get("config") or {}
        missing = {k: str(config[k]) for k in ("robot", "scenario", "observer")
                   if getattr(spec, k) is None and isinstance(config.get(k), str)}
        if missing:
            save_agent_spec(dataclasses.replace(spec, **missing), agent,
                            int(old.action_space.shape[0]))
    if _packaged(zip_path):  # the new files must be listed before the loader reads them
        update_manifest(zip_path.parent.resolve())
    new = load_model(target, algo)
    obs = _observations(int(old.observation_space.shape[0]), checks, seed)
    actions = _check(old, new, obs, str(zip_path))
    return target, {"algo": algo, "observations": obs.tolist(), "actions": actions.tolist()}


def _format(reference: dict[str, Any]) -> str:
    """JSON with one observation or action row per line (float32 values, exact)."""
    head = {k: v for k, v in reference.items() if k != "agents"}
    lines = [json.dumps(head)[:-1] + ', "agents": {']
    agents = list(reference["agents"].items())
    for i, (name, ref) in enumerate(agents):
        lines.append(f' {json.dumps(name)}: {{"algo": {json.dumps(ref["algo"])},')
        for key in ("observations", "actions"):
            rows = [json.dumps(r) for r in ref[key]]
            lines.append(f'  {json.dumps(key)}: [')
            lines += [f"   {r}," for r in rows[:-1]] + [f"   {rows[-1]}"]
            lines.append("  ]," if key == "observations" else "  ]")
        lines.append(" }," if i < len(agents) - 1 else " }")
    return "\n".join([*lines, "}}"]) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("zips", nargs="*", type=Path, help="legacy SB3 .zip models")
    p.add_argument("--baselines", action="store_true",
                   help="the six shipped agents (ntsmc_gym/baselines/<name>/model.zip)")
    p.add_argument("--train-state", action="store_true",
                   help="also write the optimizer states X_train_state.pt (resumable)")
    p.add_argument("--remove-zip", action="store_true",
                   help="remove each .zip once its conversion is checked")
    p.add_argument("--trust-checkpoint", action="store_true",
                   help="let SB3 unpickle fields the legacy loader refuses (runs code from "
                        "the file: only for files you made)")
    p.add_argument("--checks", type=int, default=64, help="random observations checked")
    p.add_argument("--seed", type=int, default=20240611)
    p.add_argument("--reference", type=Path,
                   help="write the legacy models' actions on the first checked observations "
                        "here")
    p.add_argument("--reference-rows", type=int, default=8,
                   help="observations per model in --reference")
    args = p.parse_args(argv)

    from ntsmc_gym.apps.agents.manifest import update_manifest
    from ntsmc_gym.apps.evaluation.predictors import BASELINE_DIR, RL_BASELINES, verify_baseline

    zips = list(args.zips)
    if args.baselines:
        for name in RL_BASELINES:
            verify_baseline(name)  # the shipped files as committed
            zips.append(BASELINE_DIR / name / "model.zip")
    if not zips:
        p.error("give .zip models or --baselines")
    reference: dict[str, Any] = {"format": "ntsmc-gym/converted-actions", "seed": args.seed,
                                 "agents": {}}
    for z in zips:
        if not z.is_file():
            p.error(f"{z} does not exist")
        target, ref = convert(z, train_state=args.train_state, trust=args.trust_checkpoint,
                              checks=args.checks, seed=args.seed)
        reference["agents"][z.parent.name if _packaged(z) else str(z)] = {
            "algo": ref["algo"], "observations": ref["observations"][:args.reference_rows],
            "actions": ref["actions"][:args.reference_rows]}
        if args.remove_zip:
            z.unlink()
        if _packaged(z):
            update_manifest(z.parent.resolve())
        print(f"{z} -> {target} (+ {target.with_suffix('.json').name}); "
              f"{args.checks} observations: same actions bit for bit")
    if args.reference is not None:
        args.reference.parent.mkdir(parents=True, exist_ok=True)
        args.reference.write_text(_format(reference), encoding="utf-8")
        print(f"reference actions: {args.reference}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
