"""RL agents as files: how a trained Stable-Baselines3 agent is stored, checked, loaded and run.

* :mod:`.algorithms` - the algorithms (PPO, SAC, TD3): SB3 classes, networks,
  :data:`~.algorithms.HYPERPARAMS` and their checks;
* :mod:`.paths` - file names of a run and of the files beside each model;
* :mod:`.manifest` - the SHA-256 manifest of the shipped agents;
* :mod:`.obs_stats` - normalization statistics as JSON;
* :mod:`.model_record`, :mod:`.checkpoints` - a model as plain parts (``X.pt`` weights,
  tensors only, and an ``X.json`` record) and :func:`~.checkpoints.load_model`, which
  rebuilds the SB3 model from them; :mod:`.legacy` reads the SB3 ``.zip`` of earlier
  versions without unpickling;
* :mod:`.agent` - :class:`~.agent.AgentSpec` (the agent's wrappers and what it was trained
  on; JSON beside every model) and :class:`~.agent.AgentPredictor`.

This package sits below evaluation and training (both use it; it uses neither). Importing it
does not import torch or SB3 (only the loaders do).
"""
