"""The batched observers: the UKF filter bank against the single filter (round-off) and against
itself with one row (bit for bit), the batched Sage-Husa against the single estimator (bit for
bit), and every vector observer row against the one-episode observer on the same episode (bit
for bit, through autoresets, a mid-episode reset of one row, idle rows and a failed filter).

The vector env is a test double of the ``ArmTrackingVectorEnv`` contract: ``B`` single envs
stepped in a Python loop, ``info`` stacked Gymnasium-style with ``episode_start``/``stepped``.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector.utils import batch_space

import ntsmc_gym
from ntsmc_gym.filters import (
    DivergenceGuard,
    MerweScaledSigmaPoints,
    SageHusaBank,
    SageHusaNoiseEstimator,
    UKFBank,
    UnscentedKalmanFilter,
)
from ntsmc_gym.spec import task_spec
from ntsmc_gym.wrappers import (
    UKFObservation,
    arm_covariances,
    chi2_quantile,
    default_covariances,
    make_observer,
    make_vector_observer,
    save_tuned_covariances,
)

ENV_KW = {"scenario": "full", "episode_seconds": 0.1}  # 50 control steps: autoresets happen
#: every disturbance of ``full`` x3 (the adaptive filter's divergence, tests/test_divergence_guard)
TRIPLE = {"dist_sine": 0.06, "dist_step": 0.06, "dist_ou": 0.06, "ee_force": (0.0, 0.0, -30.0),
          "dist_step_time": 0.02, "ee_force_time": 0.03}


# ---------------------------------------------------------------- the test double
class LoopVectorEnv(gym.vector.VectorEnv):
    """``B`` ``ArmTracking-v0`` envs in a Python loop, with the vector contract's info.

    ``autoreset=True``: a finished row is reset by the next ``step`` (its observation is the
    new episode's first: ``episode_start``, not ``stepped``); ``False``: it stays idle
    (neither flag) until ``reset(options={"reset_mask": ...})``.
    """

    def __init__(self, num_envs: int, *, autoreset: bool = True, **env_kwargs) -> None:
        self.envs = [gym.make(ntsmc_gym.ENV_ID, **env_kwargs) for _ in range(num_envs)]
        self.num_envs = num_envs
        self.task_spec = task_spec(self.envs[0])
        self.single_observation_space = self.envs[0].observation_space
        self.single_action_space = self.envs[0].action_space
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.autoreset = autoreset
        self._done = np.zeros(num_envs, dtype=bool)
        self._obs = np.zeros(self.observation_space.shape, dtype=np.float32)

    def _info(self, infos: list[dict | None], start: np.ndarray, stepped: np.ndarray) -> dict:
        info: dict = {}
        for i, one in enumerate(infos):
            for key, value in (one or {}).items():
                value = np.asarray(value)
                if key not in info:
                    info[key] = np.zeros((self.num_envs, *value.shape), dtype=value.dtype)
                    info["_" + key] = np.zeros(self.num_envs, dtype=bool)
                info[key][i] = value
                info["_" + key][i] = True
        info["episode_start"], info["stepped"] = start, stepped
        return info

    def reset(self, *, seed=None, options=None):
        mask = np.ones(self.num_envs, dtype=bool)
        if options and "reset_mask" in options:
            mask = np.asarray(options["reset_mask"], dtype=bool)
        seeds = ([seed + i for i in range(self.num_envs)] if isinstance(seed, int)
                 else list(seed) if seed is not None else [None] * self.num_envs)
        infos: list[dict | None] = [None] * self.num_envs
        for i in np.flatnonzero(mask):
            self._obs[i], infos[i] = self.envs[i].reset(seed=seeds[i])
            self._done[i] = False
        return self._obs.copy(), self._info(infos, mask.copy(), np.zeros_like(mask))

    def step(self, actions):
        B = self.num_envs
        start, stepped = np.zeros(B, dtype=bool), np.zeros(B, dtype=bool)
        rew, term, trunc = np.zeros(B), np.zeros(B, dtype=bool), np.zeros(B, dtype=bool)
        infos: list[dict | None] = [None] * B
        for i, env in enumerate(self.envs):
            if self._done[i]:
                if self.autoreset:
                    self._obs[i], infos[i] = env.reset()
                    self._done[i], start[i] = False, True
                continue
            self._obs[i], rew[i], term[i], trunc[i], infos[i] = env.step(actions[i])
            stepped[i] = True
            self._done[i] = term[i] or trunc[i]
        return self._obs.copy(), rew, term, trunc, self._info(infos, start, stepped)

    def close(self, **kwargs):
        for env in self.envs:
            env.close()


def _pd_actions(venv, obs: np.ndarray) -> np.ndarray:
    """PD + gravity on each row's own estimate (closed loop through the observer)."""
    spec = venv.task_spec  # the observer's contract (its layout)
    lay, model = spec.obs_layout, spec.nominal_model()
    out = np.zeros((obs.shape[0], spec.n_joints), dtype=np.float32)
    for i, row in enumerate(obs.astype(float)):
        q, dq = row[lay["q"]], row[lay["dq"]]
        ddq = row[lay["ddq_ref"]] + 100.0 * (row[lay["q_ref"]] - q) + 20.0 * (
            row[lay["dq_ref"]] - dq)
        tau = model.mass_matrix(q) @ ddq + model.gravity(q)
        out[i] = np.clip(tau / spec.torque_limits, -1.0, 1.0)
    return out


def _nan_rows_fx(bank, rows: list[int]):
    """Wrap ``bank.fx`` so that the points of ``rows`` come out NaN (a diverged model)."""
    base, N = bank.fx, bank.num_sigmas

    def fx(X, u):
        out = base(X, u)
        for r in rows:
            out[r * N:(r + 1) * N] = np.nan
        return out

    return fx


# ----------------------------------------------------------------------- the bank
def _arm_problem(steps: int, seed: int):
    """Measurements ``z`` (steps+1, n) and applied torques (steps, n) of one ``full`` episode
    under PD on the truth, the arm's Q, R, P0, and the nominal model."""
    env = gym.make(ntsmc_gym.ENV_ID, scenario="full")
    spec = task_spec(env)
    n, model = spec.n_joints, spec.nominal_model()
    obs, info = env.reset(seed=seed)
    zs, taus = [obs[:n].astype(float)], []
    for _ in range(steps):
        q, dq = info["q"], info["dq"]
        ddq = 100.0 * (info["q_ref"] - q) + 20.0 * (info["dq_ref"] - dq)
        tau = model.mass_matrix(q) @ ddq + model.gravity(q)
        obs, _, term, trunc, info = env.step((tau / spec.torque_limits).astype(np.float32))
        assert not (term or trunc)
        zs.append(obs[:n].astype(float))
        taus.append(np.asarray(info["tau"], dtype=float))
    env.close()
    Q, R = arm_covariances(model, spec.torque_limits, spec.home, spec.control_dt)
    P0 = np.diag(np.concatenate([np.diag(R), np.ones(n)]))
    return np.array(zs), np.array(taus), Q, R, P0, model, spec.control_dt


def _arm_fx(model, n: int, points: int, dt: float):
    """Process model on ``points`` stacked points, torque row ``k // (points / B)``."""
    step = model.batch_stepper(points, dt)

    def fx(X, tau):
        tau = np.asarray(tau, dtype=float).reshape(-1, n)
        tb = np.repeat(tau, points // tau.shape[0], axis=0)
        out = np.empty_like(X)
        step(X[:, :n], X[:, n:], tb, out[:, :n], out[:, n:])
        return out

    return fx


@pytest.fixture(scope="module")
def arm_runs():
    return [_arm_problem(300, seed) for seed in (0, 1, 2)]


def _sage_husa(single: bool, m: int):
    kw = {"b": 0.99, "nis_clip": chi2_quantile(m), "prior_count": 20}
    if single:
        return SageHusaNoiseEstimator(adapt="R", method="innovation", diagonal=True, **kw)
    b = kw.pop("b")
    return SageHusaBank(b, **kw)


@pytest.mark.parametrize("adaptive", [False, True], ids=["fixed", "adaptive"])
def test_bank_agrees_with_the_single_filter_on_the_arm(arm_runs, adaptive):
    """300 steps of the 12-state arm UKF (25 points, the nominal model): the bank of 1 and
    ``UnscentedKalmanFilter`` with ``H = [I 0]`` (+ the single Sage-Husa) agree to 1e-10."""
    zs, taus, Q, R, P0, model, dt = arm_runs[0]
    n = zs.shape[1]
    L, N = 2 * n, 4 * n + 1
    x0 = np.concatenate([zs[0], np.zeros(n)])
    single = UnscentedKalmanFilter(_arm_fx(model, n, N, dt), None, MerweScaledSigmaPoints(L),
                                   Q, R, x0, P0, _sage_husa(True, n) if adaptive else None,
                                   H=np.eye(n, L))
    bank = UKFBank(_arm_fx(model, n, N, dt), 1, Q, R, x0, P0,
                   noise_estimator=_sage_husa(False, n) if adaptive else None)
    for k in range(len(taus)):
        single.predict(taus[k])
        single.update(zs[k + 1])
        assert not bank.predict(taus[k][None]).any()
        assert not bank.update(zs[k + 1][None]).any()
        np.testing.assert_allclose(bank.x[0], single.x, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(bank.P[0], single.P, rtol=1e-10, atol=1e-10 * P0.max())
        np.testing.assert_allclose(bank.R[0], single.R, rtol=1e-10, atol=1e-10 * R.max())
        np.testing.assert_allclose(bank.y[0], single.y, rtol=1e-7, atol=1e-12)
        assert bank.nis[0] == pytest.approx(single.nis, rel=1e-7, abs=1e-9)
    if adaptive:  # the outliers of ``full`` are down-weighted the same number of times
        assert bank.noise_estimator.n_clipped[0] == single.noise_estimator.n_clipped > 0
        assert not np.allclose(bank.R[0], R)


def test_row_of_a_bank_equals_a_bank_of_one_bit_for_bit(arm_runs):
    """B = 3 filters on three episodes, each step on a random subset of rows, one row's model
    diverging twice (reported, re-initialized alone), one row needing a jitter repair: every
    row equals a bank of 1 fed that row's inputs, bit for bit."""
    zs = np.stack([r[0] for r in arm_runs], axis=1)  # (T+1, B, n)
    taus = np.stack([r[1] for r in arm_runs], axis=1)
    _, _, Q, R, P0, model, dt = arm_runs[0]
    B, n = zs.shape[1], zs.shape[2]
    L, N = 2 * n, 4 * n + 1
    x0 = np.concatenate([zs[0], np.zeros((B, n))], axis=1)
    bank = UKFBank(_arm_fx(model, n, B * N, dt), B, Q, R, x0, P0,
                   noise_estimator=_sage_husa(False, n))
    ones = [UKFBank(_arm_fx(model, n, N, dt), 1, Q, R, x0[i], P0,
                    noise_estimator=_sage_husa(False, n)) for i in range(B)]
    rng = np.random.default_rng(7)
    good_fx = [bank.fx] + [o.fx for o in ones]
    for k in range(len(taus)):
        rows = rng.random(B) < 0.8
        fault = k in (40, 41)  # row 1's model diverges
        bank.fx, ones[1].fx = ((_nan_rows_fx(bank, [1]), _nan_rows_fx(ones[1], [0])) if fault
                               else (good_fx[0], good_fx[2]))
        if k == 100:  # a covariance only jitter can factor (rank-deficient, PSD)
            P = bank.P.copy()
            P[2] = np.outer(np.arange(1.0, L + 1), np.arange(1.0, L + 1)) * 1e-6
            bank.P = P
            ones[2].P = P[2:3].copy()
        failed = bank.predict(taus[k], rows)
        failed = failed | bank.update(zs[k + 1], rows & ~failed)
        assert failed[1] == (fault and rows[1]) and not failed[[0, 2]].any()
        for i, one in enumerate(ones):
            if rows[i]:
                f1 = one.predict(taus[k][i:i + 1])
                f1 = f1 | one.update(zs[k + 1][i:i + 1], ~f1)
                assert f1[0] == failed[i]
            for name in ("x", "P", "Q", "R", "y", "S", "Pzz", "K", "nis", "z", "n_repairs",
                         "n_steps"):
                np.testing.assert_array_equal(getattr(bank, name)[i], getattr(one, name)[0],
                                              err_msg=f"{name}, row {i}, step {k}")
            np.testing.assert_array_equal(bank.noise_estimator.k[i], one.noise_estimator.k[0])
        if failed.any():  # re-initialize the failed row only, from its measurement
            x_new = np.concatenate([zs[k + 1], np.zeros((B, n))], axis=1)
            bank.reset(failed, x_new, P0)
            for i in np.flatnonzero(failed):
                ones[i].reset(None, x_new[i], P0)
    assert bank.n_repairs[2] >= 1 and bank.noise_estimator.n_clipped.sum() > 0


class _Stub:
    """The attributes a noise estimator reads, for one filter (single) or a stack (bank)."""

    def __init__(self, y, Pzz, nis, R):
        self.y, self.Pzz, self.nis, self.R, self.batch = y, Pzz, nis, R, len(y)
        self.Q = np.eye(3)  # read (for its floor) by the single estimator's reset

    def set_noise(self, name, value, rows=None, validate=True):
        if rows is None:
            self.R = value
        else:
            self.R = np.where(rows[:, None, None], value, self.R)


@pytest.mark.parametrize("safeguard", ["floor", "skip"])
def test_batched_sage_husa_equals_the_single_estimator_bit_for_bit(safeguard):
    rng = np.random.default_rng(3)
    B, m, steps = 4, 6, 300
    R0 = np.diag(rng.uniform(1e-6, 4e-6, m))
    kw = {"nis_clip": chi2_quantile(m), "prior_count": 20, "safeguard": safeguard}
    singles = [SageHusaNoiseEstimator(b=0.99, adapt="R", method="innovation", diagonal=True,
                                      **kw) for _ in range(B)]
    stubs = [_Stub(np.zeros(m), np.zeros((m, m)), np.nan, R0) for _ in range(B)]
    bank = _Stub(np.zeros((B, m)), np.zeros((B, m, m)), np.full(B, np.nan), np.stack([R0] * B))
    est = SageHusaBank(0.99, **kw)
    est.reset(bank, np.ones(B, dtype=bool))
    for s, st in zip(singles, stubs, strict=True):
        s.reset(st)
    for k in range(steps):
        rows = rng.random(B) < 0.7
        y = rng.normal(0.0, 2e-3, (B, m)) * np.where(rng.random((B, 1)) < 0.03, 50.0, 1.0)
        pzz = np.einsum("bi,bj->bij", *(2 * [rng.uniform(1e-4, 2e-3, (B, m))]))
        if k % 50 == 7:
            pzz *= 1e3  # candidates below the floor: floored or skipped
        nis = np.einsum("bi,bi->b", y, y) / 4e-6
        bank.y, bank.Pzz, bank.nis = y, pzz, nis
        est.update(bank, rows)
        for i in np.flatnonzero(rows):
            stubs[i].y, stubs[i].Pzz, stubs[i].nis = y[i], pzz[i], float(nis[i])
            singles[i].update(stubs[i])
        for i in range(B):
            np.testing.assert_array_equal(bank.R[i], stubs[i].R, err_msg=f"row {i}, step {k}")
    for i, s in enumerate(singles):
        assert (est.k[i], est.n_clipped[i], est.n_skipped[i]) == (s.k, s.n_clipped, s.n_skipped)
    assert est.n_clipped.sum() > 0 and (safeguard == "floor" or est.n_skipped.sum() > 0)


def test_bank_validates_its_inputs():
    fx = lambda X, u: X  # noqa: E731
    L, m = 4, 2
    Q, R, P0 = 1e-3 * np.eye(L), 1e-2 * np.eye(m), np.eye(L)
    for kwargs, match in [({"batch": 0}, "batch must be a positive integer, got 0"),
                          ({"fx": 3}, "fx must be callable"),
                          ({"R": np.eye(5)}, "needs m <= len"),
                          ({"Q": -np.eye(L)}, r"Q\[0\] must be positive definite or positive semi"),
                          ({"R": np.ones((m, m))}, r"R\[0\] must be positive definite"),
                          ({"P0": np.ones((3, 3))}, r"P0 must have shape \(4, 4\) or"),
                          ({"x0": [np.nan] * L}, "x0 contains non-finite values")]:
        args = {"fx": fx, "batch": 2, "Q": Q, "R": R, "x0": np.zeros(L), "P0": P0, **kwargs}
        with pytest.raises(ValueError, match=match):
            UKFBank(**args)
    bank = UKFBank(fx, 2, Q, R, np.zeros(L), P0)
    with pytest.raises(ValueError, match=r"rows must be a \(2,\) bool mask, got int64"):
        bank.predict(None, np.array([1, 0]))
    with pytest.raises(ValueError, match=r"z must have shape \(2, 2\)"):
        bank.update(np.zeros(2))
    with pytest.raises(ValueError, match=r"z contains non-finite values in rows \[1\]"):
        bank.update(np.array([[0.0, 0.0], [np.nan, 0.0]]))
    bank.update(np.array([[0.0, 0.0], [np.nan, 0.0]]), np.array([True, False]))  # not read
    with pytest.raises(ValueError, match=r"P0\[1\] must be positive definite"):
        bank.reset(np.array([False, True]), np.zeros(L), -np.eye(L))
    with pytest.raises(ValueError, match="fx\\(X, u\\) must return shape"):
        UKFBank(lambda X, u: X[:-1], 2, Q, R, np.zeros(L), P0).predict(None)
    with pytest.raises(ValueError, match="name must be 'Q' or 'R'"):
        bank.set_noise("P", P0)
    for kwargs, match in [({"b": 1.0}, "b must be in"), ({"nis_clip": 0.0}, "nis_clip"),
                          ({"safeguard": "clip"}, "safeguard"), ({"rel_floor": 2.0}, "rel_floor"),
                          ({"prior_count": -1}, "prior_count")]:
        with pytest.raises(ValueError, match=match):
            SageHusaBank(**kwargs)


def test_a_failed_row_is_reported_not_raised():
    """An indefinite innovation covariance (R made indefinite behind the validation) and a
    non-finite model output fail their rows only; the failed rows keep their state."""
    L, m = 4, 2
    bank = UKFBank(lambda X, u: X * np.repeat(u, 2 * L + 1, axis=0), 3, 1e-3 * np.eye(L),
                   1e-2 * np.eye(m), np.ones(L), np.eye(L))
    x_before, P_before = bank.x.copy(), bank.P.copy()
    failed = bank.predict(np.array([[1.0], [np.inf], [1.0]]))
    np.testing.assert_array_equal(failed, [False, True, False])
    np.testing.assert_array_equal(bank.x[1], x_before[1])
    np.testing.assert_array_equal(bank.P[1], P_before[1])
    R = bank.R.copy()
    R[2] = -10.0 * np.eye(m)
    bank.set_noise("R", R, validate=False)
    failed = bank.update(np.zeros((3, m)))
    np.testing.assert_array_equal(failed, [False, False, True])
    assert np.isnan(bank.nis[2]) and np.isfinite(bank.nis[0]) and bank.n_steps.tolist() == [
        1, 1, 0]


# ------------------------------------------------------------- the vector observers
def _tuned_file(tmp_path) -> str:
    Q, R = default_covariances(gym.make(ntsmc_gym.ENV_ID))
    path = tmp_path / "tuned.json"
    save_tuned_covariances(path, 2 * np.diag(Q), 3 * np.diag(R), scenario="full", cost=0.5,
                           seeds=[0], robot="puma560")
    return str(path)


def _native(num_envs: int, *, autoreset: bool = True, **env_kw):
    """The native ``ArmTrackingVectorEnv`` (``gymnasium.make_vec``, vector entry point)."""
    return gym.make_vec(ntsmc_gym.ENV_ID, num_envs=num_envs,
                        vectorization_mode="vector_entry_point",
                        autoreset_mode="NextStep" if autoreset else "Disabled", **env_kw)


def _run_vector(name, options, env_kw, *, steps, autoreset=True, reset_row=None, idle=None,
                fault=None, make_venv=LoopVectorEnv):
    """Run the vector observer on 3 rows of ``make_venv`` (the test double by default);
    returns per-row event lists ``(kind, arg, obs row, record row)`` for the replay on
    one-episode observers."""
    venv = make_vector_observer(make_venv(3, autoreset=autoreset, **env_kw), name, **options)
    B = venv.num_envs
    events: list[list] = [[] for _ in range(B)]

    def log(obs, info, kinds, args):
        for i in range(B):
            if kinds[i] is not None:
                rec = ({k: v[i] for k, v in info["ukf"].items()} if "ukf" in info else None)
                if rec is not None:
                    assert info["_ukf"][i]
                events[i].append((kinds[i], args[i], obs[i].copy(), rec))

    seeds = [11, 12, 13]
    obs, info = venv.reset(seed=seeds)
    assert obs.shape == venv.observation_space.shape and obs.dtype == np.float32
    log(obs, info, ["reset"] * B, seeds)
    good_fx = getattr(getattr(venv.core, "bank", None), "fx", None)
    for k in range(steps):
        if reset_row is not None and k == reset_row[0]:
            mask = np.zeros(B, dtype=bool)
            mask[reset_row[1]] = True
            obs, info = venv.reset(seed=[None, 21, 22][:B], options={"reset_mask": mask})
            log(obs, info, ["reset" if m else None for m in mask], [None, 21, 22])
            continue
        if idle is not None and k == idle[0]:  # reset the idle rows
            mask = ~np.asarray(idle[1])
            obs, info = venv.reset(seed=[31, 32, 33], options={"reset_mask": mask})
            log(obs, info, ["reset" if m else None for m in mask], [31, 32, 33])
            continue
        if fault is not None:
            venv.core.bank.fx = (_nan_rows_fx(venv.core.bank, [fault[1]]) if k == fault[0]
                                 else good_fx)
        actions = _pd_actions(venv, obs)
        before = venv.core.estimate()
        obs, _, _, _, info = venv.step(actions)
        start, stepped = info["episode_start"], info["stepped"]
        kinds = ["reset" if s else ("step" if t else None) for s, t in zip(start, stepped,
                                                                          strict=True)]
        for i in np.flatnonzero(~start & ~stepped):  # idle: the estimate is untouched
            for part_before, part in zip(before, venv.core.estimate(), strict=True):
                np.testing.assert_array_equal(part[i], part_before[i])
        if fault is not None and k == fault[0] and "ukf" in info:
            np.testing.assert_array_equal(info["ukf"]["reinitialized"],
                                          np.arange(B) == fault[1])
        log(obs, info, kinds, [None if s else a for s, a in zip(start, actions, strict=True)])
    venv.close()
    return events, venv


def _replay_single(name, options, env_kw, events, *, fault_step=None):
    """The one-episode observer through the same events; asserts equality at each one."""
    env = make_observer(gym.make(ntsmc_gym.ENV_ID, **env_kw), name, **options)
    good_fx, steps = None, 0
    for kind, arg, obs_v, rec_v in events:
        if kind == "reset":
            obs, info = env.reset(seed=arg)
        else:
            if fault_step is not None:
                bank = env.core.bank
                good_fx = good_fx or bank.fx
                bank.fx = _nan_rows_fx(bank, [0]) if steps == fault_step else good_fx
            obs, _, _, _, info = env.step(arg)
            steps += 1
        np.testing.assert_array_equal(obs, obs_v, err_msg=f"{name} {kind} #{steps}")
        if rec_v is not None:
            assert sorted(info["ukf"]) == sorted(rec_v)
            for key, value in rec_v.items():
                np.testing.assert_array_equal(np.asarray(info["ukf"][key]), value,
                                              err_msg=f"{name} ukf[{key!r}] #{steps}")
    env.close()


OBSERVER_CASES = [
    ("fd", {}, {}),
    ("fixed", {}, {}),
    ("adaptive", {}, {}),
    ("oracle", {}, {}),
    ("augmented", {}, {}),
    ("tuned", {}, {}),
    ("adaptive", {}, {"measure_velocity": True}),
    ("oracle", {}, {"measure_velocity": True}),
    ("augmented", {"covariances": "fixed", "disturbance_std": 2e-3}, {"measure_velocity": True}),
    ("fd", {"cutoff_hz": 20.0}, {"measure_velocity": True}),
    ("adaptive-qr", {}, {}),
    # an eager divergence guard under tripled disturbances: it trips (and recovers) on every
    # row within the episodes, so the recovery path is held to the single observer too
    ("adaptive", {"guard": DivergenceGuard(boundary=0.05, growth=1.0)}, TRIPLE),
    ("augmented", {"guard": DivergenceGuard(boundary=0.05, growth=1.0)}, TRIPLE),
]


@pytest.mark.parametrize(("name", "options", "env_extra"), OBSERVER_CASES,
                         ids=[f"{c[0]}{'-mv' if c[2].get('measure_velocity') else ''}"
                              f"{'-guard' if 'guard' in c[1] else ''}" for c in OBSERVER_CASES])
def test_vector_rows_equal_the_single_observer_bit_for_bit(tmp_path, name, options, env_extra):
    """3 rows, 110 steps: two autoresets per row and row 1 reset mid-episode at step 20 (the
    others go on); every observation and ``info["ukf"]`` entry of every row equals the
    one-episode observer's on the same episode, bit for bit."""
    if name == "tuned":
        name = _tuned_file(tmp_path)
    env_kw = {**ENV_KW, **env_extra}
    events, venv = _run_vector(name, options, env_kw, steps=110, reset_row=(20, 1))
    assert [sum(e[0] == "reset" for e in ev) for ev in events] == [3, 3, 3]
    for row_events in events:
        _replay_single(name, options, env_kw, row_events)
    if "guard" in options:  # the recovery path was taken, on every row
        assert all(any(ev[3] is not None and ev[3]["guard_tripped"] for ev in row_events)
                   for row_events in events)


@pytest.mark.parametrize("name", ["adaptive", "augmented", "oracle"])
def test_rows_on_the_native_vector_env_equal_the_single_observer(name):
    """The same on ``ArmTrackingVectorEnv`` itself (its rows equal the single env with the
    same seed): autoresets and a mid-episode reset of row 1."""
    events, _ = _run_vector(name, {}, ENV_KW, steps=60, reset_row=(20, 1), make_venv=_native)
    for row_events in events:
        _replay_single(name, {}, ENV_KW, row_events)


@pytest.mark.parametrize("make_venv", [LoopVectorEnv, _native], ids=["double", "native"])
def test_idle_rows_keep_their_estimate_until_reset(make_venv):
    """Without autoreset, rows 0 and 2 finish at step 50 and idle (untouched, checked every
    step) while row 1, reset at step 20, runs on; then they are reset by mask."""
    events, _ = _run_vector("adaptive", {}, ENV_KW, steps=85, autoreset=False,
                            reset_row=(20, 1), idle=(75, [False, True, False]),
                            make_venv=make_venv)
    assert [sum(e[0] == "step" for e in ev) for ev in events] == [59, 70, 59]
    for row_events in events:
        _replay_single("adaptive", {}, ENV_KW, row_events)


def test_a_failed_row_is_reinitialized_alone():
    """Row 1's model diverges at step 10: only row 1 is re-initialized (the record says so),
    and it equals the one-episode observer with the same failure."""
    events, _ = _run_vector("fixed", {}, ENV_KW, steps=30, fault=(10, 1))
    for i, row_events in enumerate(events):
        _replay_single("fixed", {}, ENV_KW, row_events, fault_step=10 if i == 1 else None)
    reinit = [e[3]["reinitialized"] for e in events[1]]
    assert reinit.count(True) == 1 and reinit[11]


def test_vector_wrapper_contract_and_bad_inputs():
    venv = LoopVectorEnv(2, **ENV_KW)
    n = task_spec(venv.envs[0]).n_joints
    assert make_vector_observer(venv, "none") is venv
    obs_v = make_vector_observer(venv, "augmented")
    spec = obs_v.task_spec
    assert list(spec.obs_layout) == ["q", "dq", "q_ref", "dq_ref", "ddq_ref", "tau_dist_hat"]
    assert spec.obs_dim == 6 * n and obs_v.obs_layout == dict(spec.obs_layout)
    assert obs_v.single_observation_space.shape == (6 * n,)
    assert obs_v.observation_space.shape == (2, 6 * n)
    assert obs_v.observation_space.dtype == np.float32
    obs, info = obs_v.reset(seed=0)
    assert obs_v.observation_space.contains(obs)
    assert info["ukf"]["P_d"].shape == (2, n) and info["_ukf"].tolist() == [True, True]
    with pytest.raises(ValueError, match="unknown observer 'kalman'"):
        make_vector_observer(venv, "kalman")
    with pytest.raises(ValueError, match="observer 'none' takes no options"):
        make_vector_observer(venv, "none", b=0.9)
    with pytest.raises(ValueError, match="noise_estimator=.* is a single-filter estimator"):
        make_vector_observer(venv, "adaptive", noise_estimator=SageHusaNoiseEstimator())
    with pytest.raises(ValueError, match="venv must be a gymnasium.vector.VectorEnv"):
        make_vector_observer(venv.envs[0], "fd")
    with pytest.raises(ValueError, match="cutoff_hz must be a positive finite number"):
        make_vector_observer(venv, "fd", cutoff_hz=0)
    with pytest.raises(ValueError, match="covariances must be 'adaptive', 'fixed'"):
        make_vector_observer(venv, "fixed", covariances="magic")

    class NoFlags(LoopVectorEnv):
        def step(self, actions):
            obs, r, te, tr, info = super().step(actions)
            del info["stepped"]
            return obs, r, te, tr, info

    bad = make_vector_observer(NoFlags(2, **ENV_KW), "fd")
    bad.reset(seed=0)
    with pytest.raises(RuntimeError, match="info lacks 'stepped'"):
        bad.step(np.zeros((2, n), dtype=np.float32))
    bad.close()
    obs_v.close()


def test_single_wrapper_custom_noise_estimator_is_the_batch_one_path():
    """A custom single-filter estimator (the ``B = 1`` path, through ``env.ukf``) configured
    as the built-in Sage-Husa gives the built-in's numbers bit for bit; the residual form
    (which asks the filter for ``unscented_measurement``) runs too."""
    custom = SageHusaNoiseEstimator(b=0.99, adapt="R", method="innovation", diagonal=True,
                                    nis_clip=chi2_quantile(6), prior_count=20)
    envs = [UKFObservation(gym.make(ntsmc_gym.ENV_ID, **ENV_KW), "adaptive"),
            UKFObservation(gym.make(ntsmc_gym.ENV_ID, **ENV_KW), "adaptive",
                           noise_estimator=custom),
            UKFObservation(gym.make(ntsmc_gym.ENV_ID, **ENV_KW), "adaptive",
                           noise_estimator=SageHusaNoiseEstimator(b=0.99))]
    assert envs[1].ukf.noise_estimator is custom
    outs = [env.reset(seed=4) for env in envs]
    for _ in range(40):
        a = np.zeros(6, dtype=np.float32)
        outs = [env.step(a) for env in envs]
        np.testing.assert_array_equal(outs[1][0], outs[0][0])
        np.testing.assert_array_equal(outs[1][4]["ukf"]["R"], outs[0][4]["ukf"]["R"])
    assert custom.k == 40 and np.all(np.isfinite(outs[2][0]))
    assert not np.array_equal(outs[2][4]["ukf"]["R"], outs[0][4]["ukf"]["R"])
    for env in envs:
        env.close()
