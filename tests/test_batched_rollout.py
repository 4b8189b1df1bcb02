"""Batched episodes equal their seeds run alone, for every controller, observer and an RL agent.

Each case runs 10 seeds on a vector env of 8 rows (scenario ``full``: noise, disturbances,
mismatch, friction, tool force). One seed is sabotaged (full torque until a joint limit ends
it early), so its row restarts with the next seed while the other rows are mid-episode. Every
:class:`EpisodeTrace` field but the timing must equal the serial run's bit for bit (the
reward, a sum in another order, to 1e-12).
"""

from __future__ import annotations

import numpy as np
import pytest

from ntsmc_gym.apps.evaluation.predictors import make_predictor
from ntsmc_gym.rollout import make_env, make_vector_env, rollout

SEEDS = [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
SABOTAGED = 2
KNOBS = dict(episode_seconds=0.16)  # 80 steps; the sabotaged one ends after 58
FIELDS = ("t", "obs", "actions", "q", "dq", "q_ref", "dq_ref", "q_hat", "dq_hat", "tau", "s")


class Saboteur:
    """Wraps a predictor; on the episode whose first observation is ``marker`` it returns
    full torque (the arm runs into a joint limit), elsewhere the inner action."""

    def __init__(self, inner, marker: np.ndarray) -> None:
        self.inner, self.marker = inner, marker
        self._on = np.zeros(0, dtype=bool)

    @property
    def sliding_variable(self):
        return getattr(self.inner, "sliding_variable", None)

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        x = np.asarray(obs).reshape(-1, self.marker.size)
        start = np.asarray(episode_start, dtype=bool).reshape(-1)
        if self._on.shape[0] != x.shape[0]:
            self._on = np.zeros(x.shape[0], dtype=bool)
        for i in np.flatnonzero(start):
            self._on[i] = np.array_equal(x[i], self.marker)
        action, state = self.inner.predict(obs, state=state, episode_start=episode_start,
                                           deterministic=deterministic)
        action = np.array(action, dtype=np.float32).reshape(x.shape[0], -1)
        action[self._on] = 1.0
        return (action[0] if np.asarray(obs).ndim == 1 else action), state


def _run(policy: str, observer: str, **knobs):
    kw = {**KNOBS, **knobs}
    env = make_env("puma560", "full", observer, **kw)
    try:
        marker = np.asarray(env.reset(seed=SABOTAGED)[0], dtype=float)
        serial = [rollout(env, Saboteur(make_predictor(policy, env), marker), s, policy=policy)
                  for s in SEEDS]  # a fresh predictor per episode, as run_task did
    finally:
        env.close()
    venv = make_vector_env("puma560", "full", observer, num_envs=8, **kw)
    try:
        batched = rollout(venv, Saboteur(make_predictor(policy, venv), marker), SEEDS,
                          policy=policy)
    finally:
        venv.close()
    return serial, batched


def _assert_equal(serial, batched) -> None:
    assert [t.seed for t in batched] == SEEDS
    sab = batched[SEEDS.index(SABOTAGED)]
    assert sab.terminated and sab.n_steps < sab.planned_steps  # a restart mid-batch
    for a, b in zip(serial, batched, strict=True):
        for f in FIELDS:
            x, y = getattr(a, f), getattr(b, f)
            assert (x is None) == (y is None), (a.seed, f)
            if x is not None:
                np.testing.assert_array_equal(x, y, err_msg=f"seed {a.seed}, field {f}")
        np.testing.assert_allclose(a.rewards, b.rewards, rtol=0, atol=1e-12)
        assert (a.terminated, a.termination, a.planned_steps) == (
            b.terminated, b.termination, b.planned_steps)


@pytest.mark.slow
@pytest.mark.parametrize("policy", ["zero", "pd", "pid", "ctc", "smc", "sta", "ntsmc",
                                    "ntsmc-sat", "nn-ntsmc", "nn-off"])
def test_every_controller_batched_equals_serial(policy):
    _assert_equal(*_run(policy, "adaptive"))


@pytest.mark.slow
@pytest.mark.parametrize("observer", ["none", "fd", "fixed", "augmented", "oracle", "tuned"])
def test_every_observer_batched_equals_serial(observer):
    from ntsmc_gym import PACKAGE_DIR

    knobs = {}
    if observer == "none":
        knobs["measure_velocity"] = True
    if observer == "tuned":
        observer = str(PACKAGE_DIR / "tuned" / "puma560_full.json")
    _assert_equal(*_run("nn-ntsmc", observer, **knobs))


@pytest.mark.slow
def test_an_rl_agent_batched_equals_serial():
    _assert_equal(*_run("sac-residual", "adaptive"))
