r"""The adaptive UKF under a tripled disturbance: divergence, the guard, Q-and-R Sage-Husa.

Runs PUMA 560 episodes (4 s, batched: the seeds of one (observer, policy) in lockstep) and
prints, per observer and policy, the tracking RMSE, the position- and velocity-estimate RMSE,
the largest ratio of the estimated measurement std sqrt(R) to the true noise std, the guard's
trips, and the controllers' ranking by tracking RMSE against the oracle's. The numbers of
docs/estimation.md ("The adaptive filter under a large unmodelled torque") come from::

    python scripts/adaptive_divergence.py                    # full x3, the target table
    python scripts/adaptive_divergence.py --default --scenarios full,reaching --seeds 0-19
    python scripts/adaptive_divergence.py --default --scenarios nominal,noise,disturbance,mismatch \
        --seeds 0-4                                          # trips on the default scenarios
    python scripts/adaptive_divergence.py --default --scenarios full --policies ctc,nn-ntsmc \
        --seeds 100-104                                      # the estimator study's seeds
    python scripts/adaptive_divergence.py --default --guarded augmented --scenarios full,reaching \
        --policies ctc,nn-ntsmc --seeds 0-4,100-104

Observers (``--observers``, comma separated): a ``make_vector_observer`` name, optionally
``name:unguarded`` (the same with ``guard=False``, the estimator before the guard) or
``name:key=value;key=value`` (guard parameters, e.g. ``adaptive:boundary=0.5;q_gain=8``).
"""

from __future__ import annotations

import argparse
import hashlib
import itertools
import time

import gymnasium as gym
import numpy as np

import ntsmc_gym
from ntsmc_gym.filters import DivergenceGuard
from ntsmc_gym.policies import make_policy
from ntsmc_gym.rollout import rollout
from ntsmc_gym.wrappers import make_vector_observer

#: every disturbance term x3: the sine, step and OU amplitudes 0.02 -> 0.06 of tau_max, the
#: tool force -10 -> -30 N
TRIPLE = {"dist_sine": 0.06, "dist_step": 0.06, "dist_ou": 0.06, "ee_force": (0.0, 0.0, -30.0)}
POLICIES = ("pd", "pid", "ctc", "smc", "sta", "ntsmc", "nn-ntsmc")
OBSERVERS = ("adaptive:unguarded", "adaptive", "augmented:unguarded", "augmented",
             "adaptive-qr", "oracle")


class _Recorder(gym.vector.VectorWrapper):
    """Keeps, per step, the true noise std and the filter record of every row."""

    def __init__(self, env: gym.vector.VectorEnv) -> None:
        super().__init__(env)
        self.steps: list[tuple[np.ndarray, dict]] = []

    def step(self, actions):
        out = self.env.step(actions)
        info = out[-1]
        if "ukf" in info:
            self.steps.append((np.array(info["noise_std"]), dict(info["ukf"])))
        return out


def run(scenario: str, observer: str, policy: str, seeds: list[int], overrides: dict,
        episode_seconds: float) -> list[dict]:
    """One batch: per seed ``{"track", "q_hat", "dq_hat", "r_ratio", "trips"}`` (rad, rad/s)."""
    name, _, variant = observer.partition(":")
    if variant == "unguarded":
        options: dict = {"guard": False}
    elif variant:  # guard parameters, e.g. "adaptive:boundary=0.75,growth=4"
        fields = {k: float(v) for k, v in (kv.split("=") for kv in variant.split(";"))}
        options = {"guard": DivergenceGuard(**fields)}
    else:
        options = {}
    venv = gym.make_vec(ntsmc_gym.ENV_ID, num_envs=len(seeds),
                        vectorization_mode="vector_entry_point", robot="puma560",
                        scenario=scenario, autoreset_mode="Disabled",
                        episode_seconds=episode_seconds, **overrides)
    env = rec = _Recorder(make_vector_observer(venv, name, **options))
    try:
        traces = rollout(env, make_policy(policy, env), seed=seeds)
    finally:
        env.close()
    n = traces[0].q.shape[1]
    out = []
    for i, tr in enumerate(traces):
        T = tr.n_steps
        steps = rec.steps[:T]
        with np.errstate(divide="ignore", invalid="ignore"):  # noiseless scenarios: inf
            r_ratio = max((float(np.max(np.sqrt(np.diag(u["R"][i])[:n]) / std[i][:n]))
                           for std, u in steps), default=float("nan"))
        trips = int(steps[-1][1]["guard_trips"][i]) if steps and "guard_trips" in steps[-1][1] \
            else 0
        out.append({"track": float(np.sqrt(np.mean((tr.q - tr.q_ref) ** 2))),
                    "q_hat": float(np.sqrt(np.mean((tr.q_hat - tr.q) ** 2))),
                    "dq_hat": float(np.sqrt(np.mean((tr.dq_hat - tr.dq) ** 2))),
                    "r_ratio": r_ratio, "trips": trips, "terminated": bool(tr.terminated),
                    "digest": hashlib.sha256(tr.q.tobytes() + tr.q_hat.tobytes()
                                             + tr.tau.tobytes()).hexdigest()})
    return out


def kendall_tau(a: list[str], b: list[str]) -> float:
    """Kendall's tau between two orderings of the same names."""
    pos = {p: i for i, p in enumerate(b)}
    pairs = list(itertools.combinations(a, 2))
    conc = sum(1 if pos[x] < pos[y] else -1 for x, y in pairs)
    return conc / len(pairs)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--guarded", default="adaptive",
                    help="with --default: the guarded observer (name[:guard parameters])")
    ap.add_argument("--default", action="store_true",
                    help="the default scenarios (no x3): count trips, RMSE with/without guard")
    ap.add_argument("--scenarios", default="nominal,noise,disturbance,mismatch,full,reaching")
    ap.add_argument("--observers", default=",".join(OBSERVERS))
    ap.add_argument("--policies", default=",".join(POLICIES))
    ap.add_argument("--seeds", default="0,1,2", help="e.g. 0,1,2 or 0-19")
    ap.add_argument("--episode-seconds", type=float, default=4.0)
    args = ap.parse_args()
    seeds = [i for tok in args.seeds.split(",") for i in (
        range(int(tok.split("-")[0]), int(tok.split("-")[1]) + 1) if "-" in tok else [int(tok)])]
    policies = args.policies.split(",")
    t0 = time.time()
    if args.default:
        print("| scenario | policy | episodes tripped | trips | untripped episodes bit for bit "
              "| tracking RMSE unguarded -> guarded (mrad), largest change "
              "| q̂ RMSE unguarded -> guarded (mrad) |")
        print("|---|---|---|---|---|---|---|")
        for scenario in args.scenarios.split(","):
            for policy in policies:
                base = args.guarded.partition(":")[0]
                off = run(scenario, f"{base}:unguarded", policy, seeds, {},
                          args.episode_seconds)
                on = run(scenario, args.guarded, policy, seeds, {}, args.episode_seconds)
                hit = [i for i, r in enumerate(on) if r["trips"]]
                d = [1e3 * (b["track"] - a["track"]) for a, b in zip(off, on, strict=True)]
                big = max(d, key=abs)
                same = all(a["digest"] == b["digest"] for a, b in zip(off, on, strict=True)
                           if not b["trips"])
                print(f"| {scenario} | {policy} | {len(hit)}/{len(seeds)} "
                      f"({', '.join(str(seeds[i]) for i in hit) or '-'}) | "
                      f"{sum(r['trips'] for r in on)} | {'yes' if same else 'NO'} | "
                      f"{1e3 * np.mean([r['track'] for r in off]):.3f} -> "
                      f"{1e3 * np.mean([r['track'] for r in on]):.3f}, {big:+.3f} | "
                      f"{1e3 * np.mean([r['q_hat'] for r in off]):.3f} -> "
                      f"{1e3 * np.mean([r['q_hat'] for r in on]):.3f} |", flush=True)
        print(f"({time.time() - t0:.0f} s)")
        return
    table: dict[tuple[str, str], list[dict]] = {}
    print("| observer | policy | tracking RMSE (mrad) | q̂ RMSE (mrad) | q̂̇ RMSE (rad/s) | "
          "max √R / σ | trips per episode |")
    print("|---|---|---|---|---|---|---|")
    for observer in args.observers.split(","):
        for policy in policies:
            res = run("full", observer, policy, seeds, TRIPLE, args.episode_seconds)
            table[observer, policy] = res

            def ms(key: str, scale: float = 1e3) -> str:
                v = scale * np.array([r[key] for r in res])  # noqa: B023
                return f"{v.mean():.2f} ± {v.std(ddof=1):.2f}" if len(v) > 1 else f"{v[0]:.2f}"

            print(f"| {observer} | {policy} | {ms('track')} | {ms('q_hat')} | "
                  f"{ms('dq_hat', 1.0)} | {max(r['r_ratio'] for r in res):.0f} | "
                  f"{np.mean([r['trips'] for r in res]):.1f} |", flush=True)
    print()
    observers = args.observers.split(",")
    means = {o: {p: np.mean([r["track"] for r in table[o, p]]) for p in policies}
             for o in observers}
    ranks = {o: sorted(policies, key=means[o].get) for o in observers}
    ref = ranks.get("oracle")
    for o in observers:
        q = np.mean([r["q_hat"] for p in policies for r in table[o, p]])
        line = f"{o}: ranking {' < '.join(ranks[o])}; mean q̂ RMSE {1e3 * q:.2f} mrad"
        if ref is not None and o != "oracle":
            qo = np.mean([r["q_hat"] for p in policies for r in table["oracle", p]])
            line += (f" ({q / qo:.2f}x the oracle's); Kendall tau vs oracle "
                     f"{kendall_tau(ranks[o], ref):+.2f}"
                     f"{' (same ranking)' if ranks[o] == ref else ''}")
        print(line)
    if ref is not None:  # the pairs ordered otherwise than under the oracle, seed by seed
        for o in observers:
            for x, y in itertools.combinations(ref, 2):  # x ahead of y under the oracle
                if o == "oracle" or ranks[o].index(x) < ranks[o].index(y):
                    continue
                diff = {k: [1e3 * (a["track"] - b["track"]) for a, b in
                            zip(table[k, x], table[k, y], strict=True)] for k in (o, "oracle")}
                print(f"  {o}: {x} - {y} per seed (mrad): "
                      f"{', '.join(f'{d:+.2f}' for d in diff[o])}; under the oracle "
                      f"{', '.join(f'{d:+.2f}' for d in diff['oracle'])}")
    print(f"({time.time() - t0:.0f} s)")


if __name__ == "__main__":
    main()
