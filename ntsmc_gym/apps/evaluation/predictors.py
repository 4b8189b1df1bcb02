"""Resolve a policy name or checkpoint path into something with SB3's ``predict``.

* controller names (``ntsmc_gym.policies.available_policies()``: pd, ctc, smc, ntsmc,
  ntsmc-sat, nn-ntsmc, ...) -> ``make_policy(name, env)``;
* the shipped agents :data:`RL_BASELINES` (``ppo``, ``sac``, ``td3`` and ``ppo-residual``,
  ``sac-residual``, ``td3-residual``) -> ``ntsmc_gym/baselines/<name>/model.pt``;
* a path to a model ``X.pt`` (its record ``X.json`` beside it; or an SB3 ``.zip`` of an
  earlier version) -> that model, with the observation statistics stored next to it
  (``X_obs_stats.json``) applied to every observation before the network.

A model with an agent record beside it (``X_agent.json``, every model trained by this
version) runs as :class:`~ntsmc_gym.apps.agents.agent.AgentPredictor` on the observed env:
its tracking observation, action repeat and residual base (with the gains recorded at
training time) are applied inside the predictor, so ``compare --policies pd,sac-residual``
just works. A model without one is a legacy raw-observation model (:class:`SB3Predictor`).

Loading never executes code from the files: the statistics, agent and model records are
JSON, the weights are read with ``torch.load(weights_only=True)`` (tensors only) by
:func:`ntsmc_gym.apps.agents.checkpoints.load_model`, which builds the SB3 model from its
record, and every shipped file is checked against ``ntsmc_gym/baselines/MANIFEST.json``
(SHA-256) first. A legacy SB3 ``.zip`` is read without unpickling by the frozen legacy
loader; only an explicit ``--trust-checkpoint`` (environment variable :data:`TRUST_ENV` =
``1``, inherited by worker processes) lets SB3 unpickle what that loader refuses, or reads a
pickled ``X_vecnormalize.pkl`` when no JSON statistics exist. A ``.pt`` model never needs it.
"""

from __future__ import annotations

import json
import os
import zipfile
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ntsmc_gym.apps.agents.agent import AgentPredictor, agent_path, load_agent_spec
from ntsmc_gym.apps.agents.checkpoints import checkpoint_info, load_model
from ntsmc_gym.apps.agents.manifest import MANIFEST, _read, check_shipped
from ntsmc_gym.apps.agents.obs_stats import load_obs_stats, load_trusted_vecnormalize
from ntsmc_gym.apps.agents.paths import model_stem, obs_stats_path
from ntsmc_gym.apps.gains import gains_path, resolve_gains
from ntsmc_gym.apps.registry import AGENTS, ALGORITHMS, BASELINE_DIR, CONTROLLERS, GAINS_DIR
from ntsmc_gym.policies import make_policy

if TYPE_CHECKING:
    from stable_baselines3.common.type_aliases import PolicyPredictor

__all__ = [
    "BASELINE_DIR",
    "TRUST_ENV",
    "set_trust_checkpoints",
    "trust_checkpoints",
    "verify_baseline",
    "GAINS_DIR",
    "RL_BASELINES",
    "SB3Predictor",
    "baseline_checkpoint",
    "check_checkpoint",
    "controller_names",
    "describe_policy",
    "detect_algo",
    "gains_path",
    "resolve_gains",
    "validate_policy_name",
]

#: the shipped agents' names (``ntsmc_gym/baselines/<name>``; the registry's :data:`AGENTS`)
RL_BASELINES = tuple(AGENTS)
#: environment variable set by ``--trust-checkpoint`` (crosses to worker processes)
TRUST_ENV = "NTSMC_GYM_TRUST_CHECKPOINT"


def trust_checkpoints() -> bool:
    """Whether the user passed ``--trust-checkpoint`` (``TRUST_ENV=1``)."""
    return os.environ.get(TRUST_ENV, "") == "1"


def set_trust_checkpoints(on: bool) -> None:
    """Set (or clear) :data:`TRUST_ENV` for this process and the workers it starts."""
    if on:
        os.environ[TRUST_ENV] = "1"
    else:
        os.environ.pop(TRUST_ENV, None)


def verify_baseline(name: str, root: str | os.PathLike = BASELINE_DIR) -> Path:
    """Check every file of the shipped agent ``name`` against the SHA-256 manifest; returns
    its ``model.pt``. ``ValueError`` names the first missing, unlisted or modified file."""

    d = Path(root) / name
    manifest = Path(root) / MANIFEST
    if not manifest.is_file():
        raise ValueError(f"shipped agent {name!r}: the manifest {str(manifest)!r} is missing")
    listed = [k for k in _read(manifest) if k.startswith(name + "/")]
    for key in listed:
        if not (Path(root) / key).is_file():
            raise ValueError(f"shipped agent {name!r}: {key!r} is listed in the manifest "
                             "but missing")
    for f in sorted(d.iterdir()) if d.is_dir() else []:
        if f.is_file() and not f.name.startswith("."):
            if f"{name}/{f.name}" not in listed:
                raise ValueError(f"shipped agent {name!r}: {f.name!r} is not in the manifest "
                                 f"{str(manifest)!r}: refusing an unlisted file")
            check_shipped(f)
    return d / "model.pt"


def controller_names() -> list[str]:
    """The registered controllers' names."""
    return CONTROLLERS.names()


def baseline_checkpoint(algo: str) -> Path:
    """Path of the committed checkpoint of ``algo`` (may not exist)."""
    return BASELINE_DIR / algo / "model.pt"


def _stats_candidates(path: Path, trust: bool = False) -> list[Path]:
    """JSON statistics; with ``trust``, for a legacy zip, also SB3's pickled VecNormalize
    files (a ``.pt`` model always has JSON statistics)."""

    out = [obs_stats_path(path)]
    if trust and not path.name.endswith(".pt"):
        stem = model_stem(path)
        out += [path.with_name(stem + "_vecnormalize.pkl"), path.with_name("vecnormalize.pkl")]
    return out


def detect_algo(path: str | os.PathLike) -> str:
    """``"ppo"``, ``"sac"`` or ``"td3"`` from the checkpoint's own metadata."""

    path = Path(path)
    if agent_path(path).is_file():
        return load_agent_spec(agent_path(path)).algo
    if path.name.endswith(".pt"):  # its record says

        algo = checkpoint_info(path).algo
        if algo is None:  # pragma: no cover - a parsed record always names one
            raise ValueError(f"{str(path)!r} names no algorithm")
        return algo
    cfg = path.with_name("train_config.json")
    if cfg.is_file():
        try:
            algo = json.loads(cfg.read_text())["config"]["algo"]
            if algo in ALGORITHMS:
                return algo
        except (ValueError, KeyError, TypeError, OSError):
            pass
    with zipfile.ZipFile(path) as zf:
        text = zf.read("data").decode("utf-8", errors="replace")
    for algo in ("sac", "td3"):
        if f"stable_baselines3.{algo}" in text:
            return algo
    if "stable_baselines3.common.policies" in text or "n_epochs" in text:
        return "ppo"
    raise ValueError(f"{str(path)!r} is not a PPO, SAC or TD3 checkpoint")


def check_checkpoint(path: str | os.PathLike) -> tuple[Path, Path, str]:
    """Validate a checkpoint: returns ``(model path, stats path, algo)``.

    A model ``X.pt`` needs its record ``X.json`` (read and checked here); any other file is
    taken for a legacy SB3 ``.zip``. Raises ``ValueError`` with a clear message if the file
    is missing, its record missing or invalid, a legacy file is not a zip or lacks SB3 data,
    or there are no VecNormalize statistics beside it.
    """
    p = Path(path)
    if p.is_dir():
        inside = [str(p / n) for n in ("best_model.pt", "model.pt", "best_model.zip",
                                       "model.zip") if (p / n).is_file()]
        hint = f": did you mean {inside[0]!r}?" if inside else ""
        raise ValueError(f"checkpoint {str(p)!r} is a directory; expected a model file X.pt "
                         "with its record X.json and statistics X_obs_stats.json beside it "
                         f"(e.g. <run>/model.pt of ntsmc-gym train){hint}")
    if not p.is_file():
        raise ValueError(f"checkpoint {str(p)!r} does not exist")
    if p.name.endswith(".pt"):
        try:
            checkpoint_info(p)
        except FileNotFoundError as exc:
            raise ValueError(f"checkpoint {str(p)!r}: {exc}") from None
    else:
        try:
            with zipfile.ZipFile(p) as zf:
                names = set(zf.namelist())
                bad = zf.testzip()
        except (zipfile.BadZipFile, OSError) as exc:
            raise ValueError(f"checkpoint {str(p)!r} is not a valid SB3 .zip ({exc})") \
                from None
        if bad is not None or "data" not in names or "policy.pth" not in names:
            raise ValueError(f"checkpoint {str(p)!r} is corrupt or not an SB3 model "
                             f"(entries: {sorted(names)})")
    trust = trust_checkpoints()
    stats = next((c for c in _stats_candidates(p, trust) if c.is_file()), None)
    if stats is None:
        hint = "" if trust or p.name.endswith(".pt") else (
            " (a pickled VecNormalize file is read only with --trust-checkpoint)")
        raise ValueError(f"checkpoint {str(p)!r} has no observation statistics: expected "
                         f"{' or '.join(repr(str(c)) for c in _stats_candidates(p))}{hint}")
    return p, stats, detect_algo(p)


def _load_stats(path: Path) -> Any:
    if path.suffix == ".pkl":  # only a candidate with --trust-checkpoint
        return load_trusted_vecnormalize(path)
    return load_obs_stats(path)


class SB3Predictor:
    """An SB3 model with its VecNormalize observation statistics, behind ``predict``.

    Args:
        path: the model ``X.pt`` (or a legacy SB3 ``.zip``).
        obs_dim: the observation size of the env it will run on (checked).
    """

    sliding_variable = None

    def __init__(self, path: str | os.PathLike, obs_dim: int | None = None) -> None:
        self.path, self.stats_path, self.algo = check_checkpoint(path)
        stats = _load_stats(self.stats_path)
        self._norm = stats if stats.norm_obs else None
        self.model = load_model(self.path, self.algo, trust=trust_checkpoints())
        expected = self.model.observation_space.shape
        if obs_dim is not None and expected != (obs_dim,):
            raise ValueError(f"checkpoint {str(self.path)!r} expects observations of shape "
                             f"{expected}, the env gives ({obs_dim},): use the observer it "
                             "was trained with (adaptive by default)")
        if self._norm is not None and (self._norm.obs_dim,) != expected:
            raise ValueError(f"VecNormalize statistics {str(self.stats_path)!r} have shape "
                             f"({self._norm.obs_dim},), the model expects {expected}")

    def predict(self, observation: np.ndarray, state: Any = None,
                episode_start: np.ndarray | None = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        obs = observation if self._norm is None else self._norm.normalize(observation)
        return self.model.predict(obs, state=state, episode_start=episode_start,
                                  deterministic=deterministic)


def validate_policy_name(name: str) -> str:
    """Return the kind (``"controller"`` or ``"sb3"``); ``ValueError`` if unusable."""
    if name in controller_names():
        return "controller"
    if name in RL_BASELINES:
        ckpt = baseline_checkpoint(name)
        if not ckpt.is_file():
            raise ValueError(f"no committed {name} baseline at {str(ckpt)!r}: train one with "
                             f"`ntsmc-gym train ...` (docs/baselines.md)")
        verify_baseline(name)
        check_checkpoint(ckpt)
        return "sb3"
    if name.endswith((".pt", ".zip")) or os.sep in name or Path(name).exists():
        check_checkpoint(name)
        return "sb3"
    raise ValueError(f"unknown policy {name!r}: expected one of "
                     f"{controller_names() + list(RL_BASELINES)} or a checkpoint .pt")


def make_predictor(name: str, env: Any, params: dict[str, Any] | None = None
                   ) -> PolicyPredictor:
    """Build the predictor for ``name`` on ``env`` (see the module docstring); ``params``
    are a controller's gains (fields of its config dataclass)."""
    kind = validate_policy_name(name)
    if kind == "controller":
        return make_policy(name, env, **(params or {}))
    if params:
        raise ValueError(f"{name!r} is an RL checkpoint: it takes no gains")
    path = baseline_checkpoint(name) if name in RL_BASELINES else Path(name)

    if agent_path(path).is_file():
        return _agent_predictor(path, env)
    return SB3Predictor(path, obs_dim=int(env.observation_space.shape[0]))


def _agent_predictor(path: Path, env: Any) -> Any:
    """An :class:`~ntsmc_gym.apps.agents.agent.AgentPredictor` for the model at ``path``."""

    model_path, stats_path, _ = check_checkpoint(path)
    spec = load_agent_spec(agent_path(model_path))
    stats = _load_stats(stats_path)
    model = load_model(model_path, spec.algo, trust=trust_checkpoints())
    if stats.norm_obs and (stats.obs_dim,) != tuple(model.observation_space.shape):
        raise ValueError(f"statistics {str(stats_path)!r} have shape ({stats.obs_dim},), the "
                         f"model expects {tuple(model.observation_space.shape)}")
    return AgentPredictor(model, stats, spec, env)


def describe_policy(name: str) -> str:
    """Short label: the name, or ``algo:file`` for a checkpoint path."""
    if name in RL_BASELINES or not (name.endswith((".pt", ".zip")) or os.sep in name):
        return name
    return Path(name).stem
