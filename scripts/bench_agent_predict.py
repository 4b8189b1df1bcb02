"""Per-call cost of asking a shipped agent's network for one action (one observation row).

Times, in one process and interleaved (so a loaded machine slows every variant alike):

* ``predict``: SB3's ``model.predict(row, deterministic=True)``, what ``AgentPredictor``
  called before;
* ``_predict``: the policy's own ``_predict`` under ``torch.no_grad()`` with SB3's
  unscale/clip (the generic path of :class:`~ntsmc_gym.apps.agents.agent.DeterministicAction`
  for a policy it does not know);
* ``direct``: :class:`~ntsmc_gym.apps.agents.agent.DeterministicAction`, what
  ``AgentPredictor`` calls now.

Every variant's actions are checked equal to ``predict``'s, bit for bit, first. Reports the
median over ``--repeats`` blocks of ``--calls`` calls, in µs per call, and each variant's
ratio to ``predict``. One torch thread (as in evaluation workers).

    python scripts/bench_agent_predict.py --agents ppo,sac,td3
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--agents", default="ppo,sac,td3")
    p.add_argument("--calls", type=int, default=500)
    p.add_argument("--repeats", type=int, default=15)
    args = p.parse_args(argv)

    import numpy as np
    import torch

    from ntsmc_gym.apps.evaluation.predictors import baseline_checkpoint
    from ntsmc_gym.apps.training import DeterministicAction, load_model

    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    print(f"torch {torch.__version__}, one thread; median of {args.repeats} x {args.calls} "
          "calls, one row each")
    print("| agent | predict (µs) | _predict (µs) | direct (µs) | predict / direct |")
    print("|---|---|---|---|---|")
    for name in args.agents.split(","):
        model = load_model(baseline_checkpoint(name))
        policy = model.policy
        fast = DeterministicAction(model)
        dim = model.observation_space.shape[0]
        rows = (rng.standard_normal((args.calls, dim)) * 3).astype(np.float32)

        def generic(row, policy=policy, low=model.action_space.low,
                    high=model.action_space.high):
            if policy.training:
                policy.set_training_mode(False)
            x = torch.as_tensor(row.reshape(1, -1))
            with torch.no_grad():
                a = policy._predict(x, deterministic=True).cpu().numpy().reshape(1, -1)
            return (policy.unscale_action(a) if policy.squash_output
                    else np.clip(a, low, high))[0]

        variants = {"predict": lambda row, m=model: m.predict(row, deterministic=True)[0],
                    "_predict": generic, "direct": fast}
        for row in rows[:50]:
            ref = variants["predict"](row)
            for key, f in variants.items():
                if not np.array_equal(f(row), ref):
                    raise SystemExit(f"{name}: {key} differs from predict")
        times: dict[str, list[float]] = {k: [] for k in variants}
        for _ in range(args.repeats):
            for key, f in variants.items():
                t0 = time.perf_counter()
                for row in rows:
                    f(row)
                times[key].append((time.perf_counter() - t0) / args.calls * 1e6)
        med = {k: statistics.median(v) for k, v in times.items()}
        print(f"| {name} | {med['predict']:.0f} | {med['_predict']:.0f} | {med['direct']:.0f} "
              f"| {med['predict'] / med['direct']:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
