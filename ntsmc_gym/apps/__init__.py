"""The applications built on the core: evaluation, tuning, training, benchmarks, the CLI.

Nothing in the core (robots, dynamics, envs, filters, wrappers, policies, optim, spec, rollout)
imports from here.
"""
