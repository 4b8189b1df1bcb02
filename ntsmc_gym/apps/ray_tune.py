"""MCSS (or CSS) as a Ray Tune search algorithm: :class:`MCSSSearcher`.

The optimizer's ask/tell loop maps onto Tune's searcher interface one generation at a time:
``suggest`` hands out the candidates of the current population (``ask``) one per trial and
returns ``None`` (Tune waits) once all are out; ``on_trial_complete`` records each trial's
metric, and when the whole population is in, ``tell`` moves the charges and the next
``suggest`` starts the next generation. After ``budget`` evaluations ``suggest`` returns
``Searcher.FINISHED``. A trial that errors, or reports no (finite) metric, costs ``inf``
(the worst). With ``mode="max"`` the metric is negated. Use (``objective`` your trainable,
reporting ``loss``; ``tests/test_ray.py`` runs this)::

    from ray import tune
    searcher = MCSSSearcher({"x": (-2.0, 2.0)}, metric="loss", mode="min", budget=40)
    tune.Tuner(objective, tune_config=tune.TuneConfig(
        search_alg=searcher, num_samples=40, reuse_actors=True)).fit()

``reuse_actors=True`` keeps one Tune actor per CPU for every trial: without it each trial
starts a new actor (seconds each), which dominates for cheap objectives.

The space is either given here, ``{name: (low, high)}``, or taken from the Tuner's
``param_space``: ``tune.uniform(a, b)`` is searched linearly, ``tune.loguniform(a, b)`` in
log10; any other value in ``param_space`` is passed through unchanged. Requires Ray Tune
(``pip install -e .[ray]``).
"""

from __future__ import annotations

import math
import pickle
from collections.abc import Mapping
from typing import Any

import numpy as np

from ntsmc_gym.apps.ray_backend import INSTALL_HINT

try:
    from ray.tune.search import Searcher
except ImportError as exc:  # pragma: no cover - exercised only without Ray
    raise ImportError(f"ntsmc_gym.apps.ray_tune needs Ray Tune: {INSTALL_HINT}") from exc

from ntsmc_gym.apps.tuning.search import check_budget, check_method
from ntsmc_gym.optim import make_optimizer

__all__ = ["MCSSSearcher"]


def _domain_bounds(name: str, domain: Any) -> tuple[float, float, bool]:
    """``(low, high, log)`` of a Tune ``uniform``/``loguniform`` domain; ``ValueError``
    naming ``name`` for any other domain."""
    lower, upper = getattr(domain, "lower", None), getattr(domain, "upper", None)
    sampler = type(getattr(domain, "sampler", None)).__name__
    if type(domain).__name__ != "Float" or sampler not in ("_Uniform", "_LogUniform"):
        raise ValueError(f"param_space[{name!r}] = {domain!r}: MCSSSearcher searches only "
                         "tune.uniform(a, b) and tune.loguniform(a, b) dimensions")
    log = sampler == "_LogUniform"
    return (math.log10(lower), math.log10(upper), True) if log else (lower, upper, False)


class MCSSSearcher(Searcher):
    """Ray Tune searcher around :func:`ntsmc_gym.optim.make_optimizer` (module docstring).

    Args:
        space: ``{name: (low, high)}`` (linear), or ``None`` to take the Tuner's
            ``param_space``.
        metric, mode: the reported metric and ``"min"``/``"max"`` (or from the Tuner).
        budget: evaluations, >= 4 (a run uses ``(budget // n_agents) * n_agents``).
        n_agents: population size (``None``: :func:`~ntsmc_gym.apps.tuning.search.default_agents`).
        method: ``"mcss"`` or ``"css"``. seed: the optimizer's seed.
    """

    def __init__(self, space: Mapping[str, tuple[float, float]] | None = None, *,
                 metric: str | None = None, mode: str | None = None, budget: int = 100,
                 n_agents: int | None = None, method: str = "mcss", seed: int = 0) -> None:
        if mode not in (None, "min", "max"):
            raise ValueError(f"mode={mode!r}: expected 'min' or 'max'")
        super().__init__(metric=metric, mode=mode)
        self.budget, self.n_agents = check_budget(budget, n_agents)
        self.method = check_method(method)
        self.seed = seed
        self._dims: list[tuple[str, float, float, bool]] = []
        self._constants: dict[str, Any] = {}
        if space is not None:
            self._set_space({k: tuple(v) for k, v in space.items()}, {})
        self._opt: Any = None
        self._generation = 0
        self._population: np.ndarray | None = None
        self._handed = 0
        self._costs: list[float | None] = []
        self._trials: dict[str, tuple[int, int]] = {}

    # ------------------------------------------------------------------ space
    def _set_space(self, bounds: Mapping[str, tuple], constants: Mapping[str, Any]) -> None:
        dims = []
        for name, b in bounds.items():
            low, high, log = (*b, False) if len(b) == 2 else b
            if not (math.isfinite(low) and math.isfinite(high) and low < high):
                raise ValueError(f"space[{name!r}] = {b!r}: expected finite (low, high), "
                                 "low < high")
            dims.append((str(name), float(low), float(high), bool(log)))
        if not dims:
            raise ValueError("the search space has no dimension")
        self._dims, self._constants = dims, dict(constants)

    def set_search_properties(self, metric: str | None, mode: str | None,
                              config: dict, **spec: Any) -> bool:
        """Take metric, mode and (if none was given) the space from the Tuner."""
        if metric is not None and self._metric is None:
            self._metric = metric
        if mode is not None and self._mode is None:
            if mode not in ("min", "max"):
                raise ValueError(f"mode={mode!r}: expected 'min' or 'max'")
            self._mode = mode
        if not self._dims and config:
            bounds, constants = {}, {}
            for name, value in config.items():
                if hasattr(value, "sample"):  # a Tune domain
                    bounds[name] = _domain_bounds(name, value)
                else:
                    constants[name] = value
            self._set_space(bounds, constants)
        return True

    def _config(self, x: np.ndarray) -> dict[str, Any]:
        out = dict(self._constants)
        for (name, _, _, log), v in zip(self._dims, x, strict=True):
            out[name] = float(10.0 ** v) if log else float(v)
        return out

    # ------------------------------------------------------------------ ask / tell
    def suggest(self, trial_id: str) -> dict[str, Any] | str | None:
        """The next candidate of the current generation; ``None`` while it is being
        evaluated; ``FINISHED`` once the budget is used."""
        if not self._dims:
            raise RuntimeError("MCSSSearcher has no search space: pass space= or a "
                               "param_space of tune.uniform/loguniform to the Tuner")
        if self._opt is None:
            self._opt = make_optimizer([(lo, hi) for _, lo, hi, _ in self._dims], self.method,
                                       n_agents=self.n_agents, max_iter=10**9,
                                       max_nfev=self.budget, seed=self.seed)
        if self._opt.done:
            return Searcher.FINISHED
        if self._population is None:
            self._population = self._opt.ask()
            self._handed, self._costs = 0, [None] * self.n_agents
        if self._handed >= self.n_agents:
            return None  # the generation barrier: wait for its last trials
        i, self._handed = self._handed, self._handed + 1
        self._trials[trial_id] = (self._generation, i)
        return self._config(self._population[i])

    def _cost(self, result: Mapping[str, Any] | None, error: bool) -> float:
        value = None if error or result is None else result.get(self._metric)
        try:
            v = float(value)
        except (TypeError, ValueError):
            return math.inf
        if not math.isfinite(v):
            return math.inf
        return -v if self._mode == "max" else v

    def on_trial_complete(self, trial_id: str, result: dict | None = None,
                          error: bool = False) -> None:
        """Record the trial's cost; ``tell`` the optimizer when its generation is complete."""
        generation, i = self._trials.pop(trial_id, (-1, -1))
        if generation != self._generation or self._population is None:
            return  # not one of ours, or of a generation already told
        self._costs[i] = self._cost(result, error)
        if all(c is not None for c in self._costs):
            self._opt.tell(np.asarray(self._costs, dtype=float))
            self._population = None
            self._generation += 1

    # ------------------------------------------------------------------ results, state
    @property
    def best(self) -> tuple[dict[str, Any], float] | None:
        """``(config, metric)`` of the best evaluated candidate, or ``None`` before any."""
        if self._opt is None or not np.all(np.isfinite(self._opt.best_x)):
            return None
        f = float(self._opt.best_f)
        return self._config(self._opt.best_x), (-f if self._mode == "max" else f)

    def get_state(self) -> dict[str, Any]:
        return {k: v for k, v in self.__dict__.items()}

    def set_state(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)

    def save(self, checkpoint_path: str) -> None:
        with open(checkpoint_path, "wb") as f:
            pickle.dump(self.get_state(), f)

    def restore(self, checkpoint_path: str) -> None:
        with open(checkpoint_path, "rb") as f:
            self.set_state(pickle.load(f))
