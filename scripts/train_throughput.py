"""Training throughput of the SB3 baselines: agent steps (and control steps) per CPU second.

Builds the run's env as ``train`` does (``make_vec_env``: the batched
:class:`~ntsmc_gym.apps.training.vec_adapter.AgentVecEnv`, or with ``--legacy`` the per-env
stack in a DummyVecEnv / SubprocVecEnv), wraps it in ``VecNormalize`` as ``train`` does, and
times ``model.learn`` with :func:`time.process_time` (this process's CPU time: the number is
about the work, not about what else runs on a shared machine; with ``--legacy`` and more than
one env the workers' time is not counted, so use one env there). One warm-up chunk (a PPO
rollout, or the off-policy ``learning_starts``) is not timed; then ``--repeats`` chunks are.
A callback splits each chunk into rollout collection (env + action selection + buffer) and
the rest (gradient steps). One thread: ``OMP_NUM_THREADS=1`` and ``torch.set_num_threads(1)``.

    OMP_NUM_THREADS=1 python scripts/train_throughput.py --algo ppo --n-envs 16
    OMP_NUM_THREADS=1 python scripts/train_throughput.py --algo ppo --n-envs 1 --legacy
    OMP_NUM_THREADS=1 python scripts/train_throughput.py --algo sac --n-envs 16 \\
        --hyperparam gradient_steps=0

``--n-envs`` is not checked against ``train``'s limit (this script does not validate the
config), so a larger batch than the CLI allows today can be measured.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")


def _pair(text: str) -> tuple[str, object]:
    name, _, value = text.partition("=")
    try:
        return name, json.loads(value)
    except json.JSONDecodeError:
        return name, value


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--algo", default="ppo", choices=("ppo", "sac", "td3"))
    p.add_argument("--n-envs", type=int, default=16)
    p.add_argument("--legacy", action="store_true",
                   help="the per-env stack (DummyVecEnv, SubprocVecEnv if > 1 env)")
    p.add_argument("--scenario", default="full")
    p.add_argument("--observer", default="adaptive")
    p.add_argument("--base", default=None, help="residual base (default: a pure agent)")
    p.add_argument("--chunk", type=int, default=None,
                   help="agent steps per timed chunk (default: PPO one rollout of every env "
                        "but at least 4096 steps; off-policy 4096)")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--hyperparam", type=_pair, action="append", default=[],
                   metavar="NAME=VALUE")
    args = p.parse_args(argv)

    import torch
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import VecNormalize

    from ntsmc_gym.apps.training import TrainConfig
    from ntsmc_gym.apps.training.envs import close_vec_env, make_vec_env
    from ntsmc_gym.apps.training.train import CLIP_OBS, _new_model

    torch.set_num_threads(1)

    class Split(BaseCallback):
        """CPU seconds spent collecting rollouts (the rest of ``learn`` is training)."""

        def __init__(self) -> None:
            super().__init__()
            self.collect, self._t = 0.0, 0.0

        def _on_rollout_start(self) -> None:
            self._t = time.process_time()

        def _on_rollout_end(self) -> None:
            self.collect += time.process_time() - self._t

        def _on_step(self) -> bool:
            return True

    out = tempfile.mkdtemp(prefix="throughput_")
    cfg = TrainConfig(algo=args.algo, out=out, timesteps=10**9, scenario=args.scenario,
                      observer=args.observer, n_envs=args.n_envs, base=args.base,
                      hyperparams=dict(args.hyperparam), progress=False)
    hp = cfg.hyperparams_full()
    agent = cfg.agent_spec()
    n = args.n_envs
    if args.algo == "ppo":
        rollout = int(hp["n_steps"]) * n
        warm = rollout
        chunk = args.chunk or rollout * max(1, -(-4096 // rollout))
    else:
        warm = int(hp["learning_starts"]) + int(hp["train_freq"]) * n
        chunk = args.chunk or 4096
    venv = make_vec_env(cfg, agent, vector=not args.legacy)
    norm = args.algo == "ppo"
    venv = VecNormalize(venv, norm_obs=norm, norm_reward=norm, clip_obs=CLIP_OBS,
                        gamma=float(hp.get("gamma", 0.99)))
    try:
        model = _new_model(cfg, venv, hp, __import__("pathlib").Path(out))
        model.learn(total_timesteps=warm, progress_bar=False)
        label = (f"{args.algo} n_envs={n} {'legacy' if args.legacy else 'vector'} "
                 f"base={args.base} {args.scenario}/{args.observer} repeat="
                 f"{agent.action_repeat} {dict(args.hyperparam) or ''}")
        print(label, flush=True)
        rates = []
        for _ in range(args.repeats):
            split = Split()
            before = model.num_timesteps
            t0 = time.process_time()
            model.learn(total_timesteps=chunk, callback=split, reset_num_timesteps=False,
                        progress_bar=False)
            cpu = time.process_time() - t0
            steps = model.num_timesteps - before
            rates.append(steps / cpu)
            print(f"  {steps} agent steps in {cpu:.1f} CPU s: {steps / cpu:.0f} agent steps/s, "
                  f"{steps * agent.action_repeat / cpu:.0f} control steps/s; collection "
                  f"{split.collect:.1f} s ({steps / split.collect:.0f} agent steps/s), "
                  f"training {cpu - split.collect:.1f} s", flush=True)
        med = statistics.median(rates)
        print(f"  median {med:.0f} agent steps/s = {med * agent.action_repeat:.0f} control "
              "steps/s", flush=True)
    finally:
        close_vec_env(venv)
    return 0


if __name__ == "__main__":
    sys.exit(main())
