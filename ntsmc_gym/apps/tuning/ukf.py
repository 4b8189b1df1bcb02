"""Offline tuning of the UKF's noise covariances with the modified Charged System Search.

What is tuned
    The decision vector holds log10 of the diagonals of Q (process noise, state
    ``x = [q, dq]``) and R (measurement noise of the measured positions, and velocities if the
    environment measures them). Entries are shared within *joint groups* (``groups="arm"``,
    the default): for a 6-joint arm the three large base joints (1-3) form one group and the
    wrist joints (4-6) another, because the two groups have inertias an order of magnitude
    apart and therefore very different model-error (process-noise) levels, while joints within
    a group are alike. ``groups="joint"`` tunes every joint separately (3n or 4n numbers),
    ``groups="one"`` shares each kind over all joints (3 or 4 numbers). The measurement noise
    of the ``noise`` scenario is drawn per joint *per episode*, so per-joint R cannot be
    learned from a few episodes anyway.

How it is scored
    A fixed set of seeded episodes is simulated once with a fixed, deterministic controller
    that reads only the measurements (:class:`MeasurementPD`: computed torque on the nominal
    model with a low-passed finite-difference velocity). Each candidate (Q, R) is scored by
    replaying exactly those recorded measurements and torques through the same
    :class:`~ntsmc_gym.wrappers.UKFObservation` the controllers use (:class:`ReplayEnv`), so
    every candidate sees identical data and the cost is a deterministic function of the
    decision vector. Because the data-collection controller does not use the estimate, the
    scored trajectories do not depend on the candidate; a filter that is good on this data
    is then used in closed loop.

    ``cost="rmse"`` (truth from ``info``): per episode,
    ``J = 0.5 (RMSE(q_hat - q) / RMSE(z - q) + RMSE(dq_hat - dq) / RMSE(v_lp - dq))``, i.e.
    the fraction of the error of the naive estimators that remains (raw measurement for q,
    the controller's low-passed finite difference ``v_lp`` for dq), averaged over joints
    (RMSE over all joints and steps) and then over episodes. Both terms are dimensionless and
    weigh a relative improvement of position and velocity equally.

    ``cost="nis"`` (truth-free): ``|mean NIS - dim z|`` over all steps of all episodes; a
    consistent filter has E[NIS] = dim z.

    A run whose estimate becomes non-finite, or whose filter raises, gets the large finite cost
    :data:`DIVERGED_COST`.

Entry points: :func:`tune_ukf` (the CLI's ``ntsmc-gym tune-ukf``; :func:`add_cli_arguments`
and :func:`run_from_args` wire it) and :func:`compare_estimators` (tuned vs adaptive vs oracle
vs badly scaled UKF on held-out seeds).
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from ntsmc_gym import PACKAGE_DIR
from ntsmc_gym.optim import make_optimizer

__all__ = [
    "DIVERGED_COST",
    "TUNED_DIR",
    "CovarianceParameterization",
    "EpisodeRecord",
    "MeasurementPD",
    "ReplayEnv",
    "TuneResult",
    "UKFTuningCost",
    "add_cli_arguments",
    "compare_estimators",
    "comparison_table",
    "record_episodes",
    "replay_estimator",
    "run_from_args",
    "tune_ukf",
    "tuned_path",
]

#: directory of the committed tuned-covariance files (``<robot>_<scenario>.json``)
TUNED_DIR = PACKAGE_DIR / "tuned"


def tuned_path(robot: str = "puma560", scenario: str = "noise") -> Path:
    """Path of the committed tuned covariances for ``robot`` / ``scenario`` (may not exist)."""
    return TUNED_DIR / f"{Path(str(robot)).stem}_{scenario}.json"


#: cost of a diverged or non-finite run (large, finite, so the optimizer can rank it)
DIVERGED_COST = 1e6

#: default log10 search ranges: Q_q (rad^2), Q_dq ((rad/s)^2), R_q (rad^2), R_dq ((rad/s)^2)
DEFAULT_LOG10_BOUNDS = {
    "Q_q": (-14.0, -4.0),
    "Q_dq": (-10.0, 0.0),
    "R_q": (-9.0, -3.0),
    "R_dq": (-6.0, 0.0),
}


# ====================================================================== parameterization
@dataclass(frozen=True)
class CovarianceParameterization:
    """Maps a decision vector (log10 values shared within joint groups) to Q and R diagonals.

    Args:
        n: number of joints.
        measures_velocity: R covers velocities too (``2 n`` entries instead of ``n``).
        groups: ``"arm"`` (joints 1-3 and 4..n; one group if n <= 3), ``"joint"``, ``"one"``,
            or an explicit list of joint-index lists covering every joint exactly once.
        log10_bounds: search range per kind (keys ``Q_q``, ``Q_dq``, ``R_q``, ``R_dq``).
    """

    n: int
    measures_velocity: bool = False
    groups: str | tuple[tuple[int, ...], ...] = "arm"
    log10_bounds: dict[str, tuple[float, float]] = field(
        default_factory=lambda: dict(DEFAULT_LOG10_BOUNDS)
    )

    def __post_init__(self) -> None:
        if int(self.n) != self.n or self.n < 1:
            raise ValueError(f"n={self.n!r} must be a positive integer")
        self.group_indices()  # validates

    def group_indices(self) -> list[list[int]]:
        """Joint indices of each group."""
        n, g = self.n, self.groups
        if g == "arm":
            return [list(range(n))] if n <= 3 else [[0, 1, 2], list(range(3, n))]
        if g == "joint":
            return [[j] for j in range(n)]
        if g == "one":
            return [list(range(n))]
        if isinstance(g, str):
            raise ValueError(f"groups={g!r}: expected 'arm', 'joint', 'one' or index lists")
        out = [sorted(int(j) for j in grp) for grp in g]
        flat = sorted(j for grp in out for j in grp)
        if flat != list(range(n)):
            raise ValueError(f"groups={g!r} must cover joints 0..{n - 1} exactly once")
        return out

    @property
    def kinds(self) -> list[str]:
        return ["Q_q", "Q_dq", "R_q"] + (["R_dq"] if self.measures_velocity else [])

    @property
    def names(self) -> list[str]:
        """Human-readable name of each decision variable, e.g. ``log10 Q_q[0,1,2]``."""
        return [
            f"log10 {k}[{','.join(map(str, grp))}]"
            for k in self.kinds
            for grp in self.group_indices()
        ]

    @property
    def dim(self) -> int:
        return len(self.kinds) * len(self.group_indices())

    def bounds(self) -> list[tuple[float, float]]:
        """Search box of the decision vector."""
        out = []
        for k in self.kinds:
            lo, hi = self.log10_bounds[k]
            if not lo < hi:
                raise ValueError(f"log10_bounds[{k!r}] = {(lo, hi)}: need low < high")
            out += [(float(lo), float(hi))] * len(self.group_indices())
        return out

    def to_diagonals(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Decision vector (dim,) -> (Q_diag (2n,), R_diag (n,) or (2n,))."""
        theta = np.asarray(theta, dtype=float).reshape(-1)
        if theta.shape != (self.dim,):
            raise ValueError(f"decision vector must have shape ({self.dim},), got {theta.shape}")
        groups = self.group_indices()
        per_kind = {}
        for k_i, k in enumerate(self.kinds):
            v = np.empty(self.n)
            for g_i, grp in enumerate(groups):
                v[grp] = 10.0 ** theta[k_i * len(groups) + g_i]
            per_kind[k] = v
        q_diag = np.concatenate([per_kind["Q_q"], per_kind["Q_dq"]])
        r_parts = [per_kind["R_q"]] + ([per_kind["R_dq"]] if self.measures_velocity else [])
        return q_diag, np.concatenate(r_parts)

    def from_diagonals(self, q_diag: np.ndarray, r_diag: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`to_diagonals` (group means of log10 values)."""
        q_diag, r_diag = np.asarray(q_diag, float), np.asarray(r_diag, float)
        n = self.n
        per_kind = {"Q_q": q_diag[:n], "Q_dq": q_diag[n:], "R_q": r_diag[:n]}
        if self.measures_velocity:
            per_kind["R_dq"] = r_diag[n:]
        return np.array(
            [
                np.mean(np.log10(per_kind[k][grp]))
                for k in self.kinds
                for grp in self.group_indices()
            ]
        )


# ====================================================================== data collection
class MeasurementPD:
    """The fixed data-collection controller; reads the observation only (never ``info``).

    Computed torque on the nominal model with the *measured* position ``z`` and a velocity
    estimate ``v`` from a first-order low-pass (cut-off ``cutoff_hz``) of the finite
    difference of ``z``:
    ``tau = M0(z) (ddq_ref + wn^2 (q_ref - z) + 2 wn (dq_ref - v)) + b0(z, v)``,
    scaled by the torque limits and clipped to the action box. Deterministic.

    Args:
        env: the (unwrapped or wrapped) ArmTracking environment.
        wn: closed-loop natural frequency, rad/s.
        cutoff_hz: velocity low-pass cut-off, Hz.
    """

    def __init__(self, env: gym.Env, wn: float = 8.0, cutoff_hz: float = 20.0) -> None:
        base = env.unwrapped
        self.model = base.nominal_model()
        self.layout = dict(base.obs_layout)
        self.tau_max = np.asarray(base.robot.torque_limits, dtype=float)
        self.dt = float(base.control_dt)
        self.wn = float(wn)
        tc = 1.0 / (2.0 * np.pi * cutoff_hz)
        self.alpha = self.dt / (tc + self.dt)
        self.v = np.zeros(len(self.tau_max))
        self.z_prev: np.ndarray | None = None

    def reset(self, obs: np.ndarray) -> None:
        obs = np.asarray(obs, dtype=float)
        self.z_prev = obs[self.layout["q"]].copy()
        self.v = obs[self.layout["dq_ref"]].copy()

    def velocity_after(self, obs: np.ndarray) -> np.ndarray:
        """Advance the velocity filter with a new observation; returns v (n,)."""
        z = np.asarray(obs, dtype=float)[self.layout["q"]]
        if self.z_prev is None:
            raise RuntimeError("call reset(obs) first")
        self.v = self.v + self.alpha * ((z - self.z_prev) / self.dt - self.v)
        self.z_prev = z.copy()
        return self.v

    def action(self, obs: np.ndarray) -> np.ndarray:
        """Action for the current observation (the velocity filter must be up to date)."""
        obs = np.asarray(obs, dtype=float)
        lay = self.layout
        z = obs[lay["q"]]
        acc = (
            obs[lay["ddq_ref"]]
            + self.wn**2 * (obs[lay["q_ref"]] - z)
            + 2.0 * self.wn * (obs[lay["dq_ref"]] - self.v)
        )
        tau = self.model.mass_matrix(z) @ acc + self.model.bias(z, self.v)
        return np.clip(tau / self.tau_max, -1.0, 1.0)


@dataclass
class EpisodeRecord:
    """One recorded episode (T control steps).

    Attributes:
        seed: ``reset`` seed.
        obs: (T+1, obs_dim) observations, the reset one first.
        actions: (T, n) actions applied.
        rewards: (T,); terminated, truncated: (T,) bool.
        infos: T+1 info dicts (truth).
        q, dq: (T+1, n) true state from ``info``.
        v_lp: (T+1, n) the controller's low-passed finite-difference velocity (naive dq).
        q_slice: where the measured positions sit in ``obs``.
    """

    seed: int
    obs: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    infos: list[dict]
    q: np.ndarray
    dq: np.ndarray
    v_lp: np.ndarray
    q_slice: slice

    @property
    def n_steps(self) -> int:
        return int(self.actions.shape[0])


def _make_env(robot: str, scenario: str, episode_seconds: float, **env_kwargs: Any) -> gym.Env:
    import ntsmc_gym  # noqa: F401 - registers the id

    return gym.make(
        "ntsmc_gym/ArmTracking-v0",
        robot=robot,
        scenario=scenario,
        episode_seconds=episode_seconds,
        **env_kwargs,
    )


def record_episodes(
    seeds: Sequence[int],
    robot: str = "puma560",
    scenario: str = "noise",
    episode_seconds: float = 2.0,
    **env_kwargs: Any,
) -> list[EpisodeRecord]:
    """Simulate one episode per seed with :class:`MeasurementPD` and record everything."""
    env = _make_env(robot, scenario, episode_seconds, **env_kwargs)
    out = []
    try:
        ctrl = MeasurementPD(env)
        for seed in seeds:
            obs, info = env.reset(seed=int(seed))
            ctrl.reset(obs)
            obs_l, infos, acts, rews, terms, truncs, vs = [obs], [info], [], [], [], [], [ctrl.v]
            done = False
            while not done:
                a = ctrl.action(obs)
                obs, r, term, trunc, info = env.step(a)
                ctrl.velocity_after(obs)
                obs_l.append(obs)
                infos.append(info)
                acts.append(a)
                rews.append(r)
                terms.append(term)
                truncs.append(trunc)
                vs.append(ctrl.v.copy())
                done = term or trunc
            out.append(
                EpisodeRecord(
                    seed=int(seed),
                    obs=np.array(obs_l),
                    actions=np.array(acts),
                    rewards=np.array(rews, dtype=float),
                    terminated=np.array(terms, dtype=bool),
                    truncated=np.array(truncs, dtype=bool),
                    infos=infos,
                    q=np.array([i["q"] for i in infos]),
                    dq=np.array([i["dq"] for i in infos]),
                    v_lp=np.array(vs),
                    q_slice=env.unwrapped.obs_layout["q"],
                )
            )
    finally:
        env.close()
    return out


# ====================================================================== replay
class ReplayEnv(gym.Env):
    """Plays back an :class:`EpisodeRecord` with the attributes the estimator wrappers read.

    ``step`` ignores its action and returns the recorded transition; ``action_to_torque``
    scales like the real environment, so a wrapper fed the recorded actions sees the recorded
    torques.

    Args:
        template: an ArmTracking env (unwrapped or wrapped) the episode was recorded on; its
            spaces, layout, rates, robot and nominal model are copied (the model is shared).
    """

    metadata = {"render_modes": []}

    def __init__(self, template: gym.Env) -> None:
        base = template.unwrapped
        self.task_spec = base.task_spec
        self.robot = base.robot
        self.n_joints = base.n_joints
        self.config = base.config
        self.obs_layout = dict(base.obs_layout)
        self.observation_space = base.observation_space
        self.action_space = base.action_space
        self.physics_freq = base.physics_freq
        self.control_freq = base.control_freq
        self.physics_dt = base.physics_dt
        self.control_dt = base.control_dt
        self.max_steps = base.max_steps
        self._tau_max = np.asarray(base.robot.torque_limits, dtype=float)
        self._model = base.nominal_model()
        self._episode: EpisodeRecord | None = None
        self._k = 0

    def nominal_model(self):
        return self._model

    def action_to_torque(self, action: np.ndarray) -> np.ndarray:
        return np.clip(np.asarray(action, dtype=float), -1.0, 1.0) * self._tau_max

    def load(self, episode: EpisodeRecord) -> None:
        self._episode = episode
        self._k = 0

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if self._episode is None:
            raise RuntimeError("ReplayEnv.load(episode) before reset()")
        self._k = 0
        return self._episode.obs[0].copy(), dict(self._episode.infos[0])

    def step(self, action: Any):
        ep = self._episode
        if ep is None or self._k >= ep.n_steps:
            raise RuntimeError("ReplayEnv: episode exhausted; reset() first")
        k = self._k
        self._k += 1
        return (
            ep.obs[k + 1].copy(),
            float(ep.rewards[k]),
            bool(ep.terminated[k]),
            bool(ep.truncated[k]),
            dict(ep.infos[k + 1]),
        )


def _find_attr(env: gym.Env, names: Sequence[str]) -> Any:
    e = env
    while True:
        for name in names:
            if name in vars(e):
                return vars(e)[name]
        if not hasattr(e, "env"):
            return None
        e = e.env


def replay_estimator(
    replay: ReplayEnv,
    episode: EpisodeRecord,
    make_estimator: Callable[[gym.Env], gym.Env],
) -> dict[str, Any]:
    """Run an estimator wrapper over a recorded episode.

    Returns a dict with ``q_hat``, ``dq_hat`` ((T+1, n) arrays), ``nis`` ((T,) or empty) and
    ``diverged`` (bool: the filter raised or produced non-finite values).
    """
    replay.load(episode)
    n = replay.n_joints
    try:
        wrapped = make_estimator(replay)
        lay = wrapped.get_wrapper_attr("obs_layout")
        obs, _ = wrapped.reset(seed=episode.seed)
        ukf = _find_attr(wrapped, ("ukf", "filter", "_ukf"))
        qs, dqs, nis = [obs[lay["q"]]], [obs[lay["dq"]]], []
        for a in episode.actions:
            obs, *_ = wrapped.step(a)
            qs.append(obs[lay["q"]])
            dqs.append(obs[lay["dq"]])
            if ukf is not None:
                nis.append(float(getattr(ukf, "nis", np.nan)))
            x = getattr(ukf, "x", None) if ukf is not None else None
            if x is not None and not np.all(np.isfinite(x)):
                raise FloatingPointError("non-finite state estimate")
        q_hat, dq_hat = np.array(qs, dtype=float), np.array(dqs, dtype=float)
        # a filter that had to be re-initialized (numerical failure) counts as diverged
        reinit = int(_find_attr(wrapped, ("n_reinit",)) or 0)
        diverged = reinit > 0 or not (np.all(np.isfinite(q_hat)) and np.all(np.isfinite(dq_hat)))
    except (FloatingPointError, np.linalg.LinAlgError, OverflowError):
        t = episode.n_steps + 1
        q_hat = np.full((t, n), np.nan)
        dq_hat = np.full((t, n), np.nan)
        nis, diverged = [], True
    return {"q_hat": q_hat, "dq_hat": dq_hat, "nis": np.array(nis), "diverged": diverged}


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def episode_metrics(episode: EpisodeRecord, run: dict[str, Any]) -> dict[str, float]:
    """RMSE of q (rad) and dq (rad/s), their naive references, the rmse cost and mean NIS."""
    z = episode.obs[:, episode_layout_q(episode)]
    naive_q = _rms(z - episode.q)
    naive_dq = _rms(episode.v_lp - episode.dq)
    if run["diverged"]:
        return {
            "rmse_q": math.inf,
            "rmse_dq": math.inf,
            "naive_rmse_q": naive_q,
            "naive_rmse_dq": naive_dq,
            "cost_rmse": DIVERGED_COST,
            "mean_nis": math.inf,
            "diverged": 1.0,
        }
    rq = _rms(run["q_hat"] - episode.q)
    rdq = _rms(run["dq_hat"] - episode.dq)
    cost = 0.5 * (rq / naive_q + rdq / naive_dq)
    nis = run["nis"]
    nis = nis[np.isfinite(nis)] if nis.size else nis
    return {
        "rmse_q": rq,
        "rmse_dq": rdq,
        "naive_rmse_q": naive_q,
        "naive_rmse_dq": naive_dq,
        "cost_rmse": float(min(cost, DIVERGED_COST)) if np.isfinite(cost) else DIVERGED_COST,
        "mean_nis": float(np.mean(nis)) if nis.size else math.nan,
        "diverged": 0.0,
    }


def episode_layout_q(episode: EpisodeRecord) -> slice:
    """Slice of the measured positions in ``episode.obs``."""
    return episode.q_slice


# ====================================================================== the cost
class UKFTuningCost:
    """Picklable cost ``theta -> float`` for MCSS (one evaluation = replay of all episodes).

    Args:
        episodes: recorded episodes (:func:`record_episodes`).
        robot, scenario, episode_seconds, env_kwargs: to rebuild the template environment
            lazily (also inside worker processes).
        parameterization: decision vector <-> (Q_diag, R_diag).
        cost: ``"rmse"`` or ``"nis"``.
    """

    def __init__(
        self,
        episodes: list[EpisodeRecord],
        robot: str,
        scenario: str,
        episode_seconds: float,
        parameterization: CovarianceParameterization,
        cost: str = "rmse",
        env_kwargs: dict | None = None,
    ) -> None:
        if cost not in ("rmse", "nis"):
            raise ValueError(f"cost={cost!r}: expected 'rmse' or 'nis'")
        self.episodes = episodes
        self.robot = robot
        self.scenario = scenario
        self.episode_seconds = float(episode_seconds)
        self.param = parameterization
        self.cost = cost
        self.env_kwargs = dict(env_kwargs or {})
        self._replay: ReplayEnv | None = None
        self._template: gym.Env | None = None

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state["_replay"] = None
        state["_template"] = None
        return state

    @property
    def replay(self) -> ReplayEnv:
        if self._replay is None:
            self._template = _make_env(
                self.robot, self.scenario, self.episode_seconds, **self.env_kwargs
            )
            self._replay = ReplayEnv(self._template)
        return self._replay

    def runs(self, make_estimator: Callable[[gym.Env], gym.Env]) -> list[dict[str, float]]:
        """Per-episode metrics of an arbitrary estimator factory on the recorded episodes."""
        return [
            episode_metrics(ep, replay_estimator(self.replay, ep, make_estimator))
            for ep in self.episodes
        ]

    def score(self, metrics: list[dict[str, float]]) -> float:
        """Aggregate per-episode metrics into the scalar cost."""
        if any(m["diverged"] for m in metrics):
            return DIVERGED_COST
        if self.cost == "rmse":
            val = float(np.mean([m["cost_rmse"] for m in metrics]))
        else:
            nis = [m["mean_nis"] for m in metrics]
            val = abs(float(np.mean(nis)) - self.dim_z)
        return val if np.isfinite(val) else DIVERGED_COST

    @property
    def dim_z(self) -> int:
        return self.param.n * (2 if self.param.measures_velocity else 1)

    def factory(self, theta: np.ndarray) -> Callable[[gym.Env], gym.Env]:
        """Estimator factory for decision vector ``theta`` (fixed Q/R UKF)."""
        q_diag, r_diag = self.param.to_diagonals(theta)
        return lambda env: make_fixed_ukf(env, q_diag, r_diag)

    def __call__(self, theta: np.ndarray) -> float:
        return self.score(self.runs(self.factory(theta)))


# ====================================================================== UKF construction
def make_fixed_ukf(env: gym.Env, q_diag: np.ndarray, r_diag: np.ndarray) -> gym.Env:
    """``UKFObservation`` with fixed diagonal Q and R."""
    from ntsmc_gym.wrappers import UKFObservation

    return UKFObservation(env, covariances="fixed", Q=np.asarray(q_diag), R=np.asarray(r_diag))


# ====================================================================== tuning
@dataclass
class TuneResult:
    """Outcome of :func:`tune_ukf`: tuned diagonals, the cost, the optimizer result."""

    Q_diag: np.ndarray
    R_diag: np.ndarray
    cost: float
    theta: np.ndarray
    names: list[str]
    optimizer: Any
    path: str | None = None


def tune_ukf(
    scenario: str = "noise",
    budget: int = 200,
    seeds: Sequence[int] = (0, 1, 2),
    cost: str = "rmse",
    robot: str = "puma560",
    episode_seconds: float = 2.0,
    workers: int = 1,
    progress: bool = True,
    out: str | None = None,
    seed: int = 0,
    n_agents: int | None = None,
    groups: str = "arm",
    method: str = "mcss",
    **env_kwargs: Any,
) -> TuneResult:
    """Tune the UKF's Q and R diagonals with MCSS (see the module docstring for the cost).

    Args:
        scenario: environment scenario the episodes are drawn from.
        budget: number of cost evaluations (each = a replay of every episode).
        seeds: episode seeds of the tuning set.
        cost: ``"rmse"`` (needs the simulator's truth) or ``"nis"`` (truth-free).
        robot: robot name or URDF path.
        episode_seconds: length of each tuning episode, s.
        workers: processes evaluating the population in parallel (result identical to 1).
        progress: show a tqdm bar with the best cost so far.
        out: write the tuned covariances to this JSON file (atomically), in the format
            :func:`ntsmc_gym.wrappers.tuned.load_tuned_covariances` reads.
        seed: optimizer seed.
        n_agents: population size (default ``clip(budget // 10, 6, 20)``).
        groups: sharing of the decision variables (:class:`CovarianceParameterization`).
        method: ``"mcss"`` (default) or ``"css"``.
        **env_kwargs: further environment options (e.g. ``measure_velocity=True``).

    Returns:
        :class:`TuneResult`.
    """
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("seeds must not be empty")
    if int(budget) != budget or budget < 4:
        raise ValueError(f"budget={budget!r} must be an integer >= 4")
    if not episode_seconds > 0:
        raise ValueError(f"episode_seconds={episode_seconds!r} must be > 0")
    if cost not in ("rmse", "nis"):
        raise ValueError(f"cost={cost!r}: expected 'rmse' or 'nis'")
    if n_agents is None:
        n_agents = int(np.clip(budget // 10, 6, 20))
    n_agents = min(int(n_agents), int(budget))
    episodes = record_episodes(seeds, robot, scenario, episode_seconds, **env_kwargs)
    template = _make_env(robot, scenario, episode_seconds, **env_kwargs)
    try:
        n = template.unwrapped.n_joints
        measures_velocity = "dq" in template.unwrapped.obs_layout
    finally:
        template.close()
    param = CovarianceParameterization(n, measures_velocity, groups)
    fun = UKFTuningCost(episodes, robot, scenario, episode_seconds, param, cost, env_kwargs)
    opt = make_optimizer(
        param.bounds(), method, n_agents=n_agents, max_iter=10**9, max_nfev=int(budget), seed=seed
    )
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=opt.total_iter * n_agents, desc=f"tune-ukf {cost}", unit="eval")
    pool = None
    if workers > 1:
        from concurrent.futures import ProcessPoolExecutor

        pool = ProcessPoolExecutor(max_workers=int(workers))
    try:
        while not opt.done:
            x = opt.ask()
            if pool is not None:
                costs = list(pool.map(fun, x))
            else:
                costs = [fun(xi) for xi in x]
            opt.tell(np.asarray(costs, dtype=float))
            if bar is not None:
                bar.update(len(x))
                bar.set_postfix(best=f"{opt.best_f:.4g}")
    finally:
        if pool is not None:
            pool.shutdown()
        if bar is not None:
            bar.close()
    res = opt.result()
    q_diag, r_diag = param.to_diagonals(res.x)
    best = float(min(res.fun, DIVERGED_COST))
    result = TuneResult(q_diag, r_diag, best, res.x, param.names, res, None)
    if out is not None:
        from ntsmc_gym.wrappers.tuned import save_tuned_covariances

        save_tuned_covariances(
            out,
            q_diag,
            r_diag,
            scenario=scenario,
            cost=best,
            seeds=seeds,
            robot=str(robot),
            cost_kind=cost,
            budget=int(budget),
            nfev=int(res.nfev),
            episode_seconds=float(episode_seconds),
            optimizer=method,
            optimizer_seed=int(seed),
            n_agents=int(n_agents),
            groups=groups,
            decision_vector=dict(zip(param.names, [float(v) for v in res.x], strict=True)),
        )
        result.path = str(out)
    return result


# ====================================================================== comparison
def _summary(metrics: list[dict[str, float]]) -> dict[str, float]:
    out: dict[str, float] = {}
    for key in ("rmse_q", "rmse_dq", "cost_rmse", "mean_nis", "diverged"):
        vals = np.array([m[key] for m in metrics], dtype=float)
        out[key] = float(np.mean(vals))
        out[key + "_std"] = float(np.std(vals))
    return out


def compare_estimators(
    tuned: str | Any,
    seeds: Sequence[int] = tuple(range(100, 110)),
    robot: str = "puma560",
    scenario: str = "noise",
    episode_seconds: float = 4.0,
    off_factor: float = 100.0,
    others: dict[str, str] | None = None,
    **env_kwargs: Any,
) -> dict[str, dict[str, float]]:
    """Estimation accuracy of the tuned UKF next to its reference filters, same data for all.

    Episodes (``seeds``: use seeds not in the tuning set) are recorded once with
    :class:`MeasurementPD` and replayed through every estimator:

    * ``tuned``: ``UKFObservation(env, covariances=tuned_json)``;
    * ``adaptive``: ``UKFObservation(env, "adaptive")`` (Sage-Husa R, default Q);
    * ``oracle``: :class:`~ntsmc_gym.wrappers.OracleUKFObservation` (true R from ``info``
      each step, default Q): analysis only;
    * ``fixed default``: ``UKFObservation(env, "fixed")``;
    * ``oracle R + tuned Q``: the oracle's true R with the tuned Q (isolates R);
    * ``tuned Q,R x{off}`` / ``tuned Q,R /{off}``: the tuned Q and R both multiplied /
      divided by ``off_factor`` (same Q/R ratio: mostly a change of the initial
      transient, since P0 follows R); ``tuned Q x{off}``, ``tuned R x{off}``: only one of
      them off (the Q/R ratio, hence the gain, is off by ``off_factor``);
    * ``finite difference`` and ``raw measurement``: the naive estimators of the cost
      (measured q; low-passed finite-difference dq).

    Args:
        tuned: path of a tuned-covariance JSON file.
        others: further tuned files to include, ``{row name: path}`` (e.g. a NIS-tuned one).

    Returns:
        ``{name: {"rmse_q", "rmse_dq", "cost_rmse", "mean_nis", "diverged"} and "_std"
        versions}``: means over episodes (RMSE in rad and rad/s, over joints and steps).
    """
    from ntsmc_gym.wrappers import OracleUKFObservation, UKFObservation, load_tuned_covariances

    path = str(tuned)
    tc = load_tuned_covariances(path)
    seeds = [int(s) for s in seeds]
    if not off_factor > 0:
        raise ValueError(f"off_factor={off_factor!r} must be > 0")
    episodes = record_episodes(seeds, robot, scenario, episode_seconds, **env_kwargs)
    n = episodes[0].q.shape[1]
    param = CovarianceParameterization(n, tc.R_diag.size == 2 * n, "joint")
    fun = UKFTuningCost(episodes, robot, scenario, episode_seconds, param, "rmse", env_kwargs)
    off = float(off_factor)
    factories: dict[str, Callable[[gym.Env], gym.Env]] = {
        "MCSS-tuned": lambda e: UKFObservation(e, covariances=path),
        "adaptive (Sage-Husa R)": lambda e: UKFObservation(e, covariances="adaptive"),
        "oracle (true R, default Q)": lambda e: OracleUKFObservation(e),
        "oracle R + tuned Q": lambda e: OracleUKFObservation(e, Q=tc.Q_diag),
        "fixed default": lambda e: UKFObservation(e, covariances="fixed"),
        f"tuned Q,R x{off:g}": lambda e: make_fixed_ukf(e, tc.Q_diag * off, tc.R_diag * off),
        f"tuned Q,R /{off:g}": lambda e: make_fixed_ukf(e, tc.Q_diag / off, tc.R_diag / off),
        f"tuned Q x{off:g}": lambda e: make_fixed_ukf(e, tc.Q_diag * off, tc.R_diag),
        f"tuned R x{off:g}": lambda e: make_fixed_ukf(e, tc.Q_diag, tc.R_diag * off),
    }
    for name, other in (others or {}).items():
        factories[name] = lambda e, p=str(other): UKFObservation(e, covariances=p)
    results = {name: _summary(fun.runs(fac)) for name, fac in factories.items()}
    naive = []
    for ep in episodes:
        run = {
            "q_hat": ep.obs[:, ep.q_slice].astype(float),
            "dq_hat": ep.v_lp,
            "nis": np.array([]),
            "diverged": False,
        }
        naive.append(episode_metrics(ep, run))
    results["raw q / low-passed FD dq"] = _summary(naive)
    return results


def comparison_table(results: dict[str, dict[str, float]], reference: str = "oracle") -> str:
    """Markdown table of :func:`compare_estimators` output, with ratios to ``reference``."""
    ref_name = next((k for k in results if k.startswith(reference)), None)
    ref = results[ref_name] if ref_name else None
    lines = [
        "| estimator | RMSE q (mrad) | RMSE dq (rad/s) | cost (rmse) | mean NIS | "
        f"cost / {reference} |",
        "|---|---|---|---|---|---|",
    ]
    for name, r in results.items():
        ratio = r["cost_rmse"] / ref["cost_rmse"] if ref else math.nan
        nis = "n/a" if not np.isfinite(r["mean_nis"]) else f"{r['mean_nis']:.2f}"
        lines.append(
            f"| {name} | {1e3 * r['rmse_q']:.3f} ± {1e3 * r['rmse_q_std']:.3f} | "
            f"{r['rmse_dq']:.4f} ± {r['rmse_dq_std']:.4f} | {r['cost_rmse']:.4f} | {nis} | "
            f"{ratio:.3f} |"
        )
    return "\n".join(lines) + "\n"


# ====================================================================== CLI wiring
def add_cli_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``tune-ukf`` options to ``parser``."""
    parser.add_argument("--scenario", default="noise", help="environment scenario (noise)")
    parser.add_argument("--budget", type=int, default=200, help="cost evaluations (200)")
    parser.add_argument("--out", default="tuned.json", help="output JSON (tuned.json)")
    parser.add_argument("--cost", choices=("rmse", "nis"), default="rmse")
    parser.add_argument("--workers", type=int, default=1, help="parallel processes (1)")
    parser.add_argument("--seed", type=int, default=0, help="optimizer seed (0)")
    parser.add_argument("--robot", default="puma560")
    parser.add_argument(
        "--episode-seconds", type=float, default=2.0, help="tuning episode length, s (2)"
    )
    parser.add_argument(
        "--episode-seeds",
        type=int,
        nargs="+",
        default=[0, 1, 2],
        help="seeds of the tuning episodes (0 1 2)",
    )
    parser.add_argument("--groups", choices=("arm", "joint", "one"), default="arm")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run_from_args(args: argparse.Namespace) -> int:
    """Run :func:`tune_ukf` from parsed CLI arguments; prints a summary, returns 0."""
    res = tune_ukf(
        scenario=args.scenario,
        budget=args.budget,
        seeds=args.episode_seeds,
        cost=args.cost,
        robot=args.robot,
        episode_seconds=args.episode_seconds,
        workers=args.workers,
        progress=not args.no_progress,
        out=args.out,
        seed=args.seed,
        groups=args.groups,
    )
    print(f"best {args.cost} cost {res.cost:.6g} after {res.optimizer.nfev} evaluations")
    for name, v in zip(res.names, res.theta, strict=True):
        print(f"  {name} = {v:.3f}")
    print(f"wrote {res.path}")
    return 0


def compare_main(argv: list[str] | None = None) -> int:
    """``python -m ntsmc_gym.apps.tuning compare [--tuned F] [--seeds ...]``: prints the table."""
    parser = argparse.ArgumentParser(prog="python -m ntsmc_gym.apps.tuning compare")
    parser.add_argument("--tuned", default=str(tuned_path()), help="tuned-covariance JSON")
    parser.add_argument("--seeds", type=int, nargs="+", default=list(range(100, 110)))
    parser.add_argument("--robot", default="puma560")
    parser.add_argument("--scenario", default="noise")
    parser.add_argument("--episode-seconds", type=float, default=4.0)
    parser.add_argument("--off-factor", type=float, default=100.0)
    parser.add_argument(
        "--also", nargs="*", default=[], metavar="NAME=PATH", help="more tuned files as rows"
    )
    args = parser.parse_args(argv)
    others = {}
    for item in args.also:
        name, sep, path = item.partition("=")
        if not sep:
            parser.error(f"--also expects NAME=PATH, got {item!r}")
        others[name] = path
    res = compare_estimators(
        args.tuned,
        args.seeds,
        args.robot,
        args.scenario,
        args.episode_seconds,
        args.off_factor,
        others,
    )
    print(comparison_table(res), end="")
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m ntsmc_gym.apps.tuning [tune options]`` (as ``ntsmc-gym tune-ukf``) or
    ``python -m ntsmc_gym.apps.tuning compare [options]``."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["compare"]:
        return compare_main(argv[1:])
    parser = argparse.ArgumentParser(prog="ntsmc-gym tune-ukf", description=__doc__.split("\n")[0])
    add_cli_arguments(parser)
    return run_from_args(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
