"""CMA-ES and differential evolution behind ``minimize(method="cma" | "de")``: bounds, seed,
budget, batches; the tuners' ``--method`` flag; ``bench optim --suite tasks``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ntsmc_gym.optim import minimize
from ntsmc_gym.optim.cmaes import CMAES, reflect_unit
from ntsmc_gym.optim.de import latin_hypercube
from ntsmc_gym.optim.minimize import METHOD_NAMES, make_optimizer, run_batches

NEW = ["cma", "de"]
LOWER, UPPER = np.array([1.0, -3.0, 0.0]), np.array([2.0, 7.0, 1e-3])


class Recorder:
    """Picklable cost recording every point; the optimum (-10, 20, 5) lies outside the box,
    so a bounded method must push against the upper/lower faces."""

    def __init__(self) -> None:
        self.points: list[np.ndarray] = []

    def __call__(self, x: np.ndarray) -> float:
        x = np.asarray(x, dtype=float)
        self.points.append(x.copy())
        return float(np.sum((x - [-10.0, 20.0, 5.0]) ** 2))


def shifted_sphere(x: np.ndarray) -> float:
    return float(np.sum((np.asarray(x) - 0.3) ** 2))


def rotated_ellipsoid(x: np.ndarray) -> float:
    """Condition 1e4, rotated by a fixed orthogonal matrix, minimum 0 at 0.5."""
    q = np.linalg.qr(np.random.default_rng(7).standard_normal((4, 4)))[0]
    z = q @ (np.asarray(x) - 0.5)
    return float(np.sum(10.0 ** (4 * np.arange(4) / 3) * z**2))


@pytest.mark.parametrize("method", NEW)
@pytest.mark.parametrize("budget", [50, 103])
def test_budget_bounds_and_seed(method: str, budget: int) -> None:
    cost = Recorder()
    res = minimize(cost, np.column_stack([LOWER, UPPER]), method=method, n_agents=10,
                   max_iter=10**6, max_nfev=budget, seed=4)
    pts = np.array(cost.points)
    full = (budget // 10) * 10  # whole populations only, never more than the budget
    assert res.nfev == len(pts) == full <= budget and res.nit == full // 10
    assert len(res.history) == res.nit and np.all(np.diff(res.history) <= 0)
    assert np.all(pts >= LOWER) and np.all(pts <= UPPER)
    assert res.fun == pytest.approx(min(cost(p) for p in pts))
    assert np.all(res.x >= LOWER) and np.all(res.x <= UPPER)
    again = minimize(Recorder(), np.column_stack([LOWER, UPPER]), method=method, n_agents=10,
                     max_iter=10**6, max_nfev=budget, seed=4)
    other = minimize(Recorder(), np.column_stack([LOWER, UPPER]), method=method, n_agents=10,
                     max_iter=10**6, max_nfev=budget, seed=5)
    assert again.fun == res.fun and np.array_equal(again.x, res.x)
    assert again.history == res.history and other.history != res.history
    assert res.method == method


@pytest.mark.parametrize("method", NEW)
def test_pushes_to_the_right_corner(method: str) -> None:
    res = minimize(Recorder(), np.column_stack([LOWER, UPPER]), method=method, n_agents=10,
                   max_iter=60, seed=1)
    assert np.allclose(res.x, [1.0, 7.0, 1e-3], atol=0.05)


def test_cma_learns_a_rotated_ill_conditioned_valley() -> None:
    # the covariance learning is what CMA-ES has and CSS/MCSS lack (docs/optim_benchmark.md)
    res = minimize(rotated_ellipsoid, [(-5, 5)] * 4, method="cma", n_agents=8, max_iter=400,
                   seed=0)
    assert res.fun < 1e-10
    plain = minimize(rotated_ellipsoid, [(-5, 5)] * 4, method="cma", n_agents=8,
                     max_iter=400, seed=0, active=False)
    assert plain.fun < 1e-6


def test_de_converges_on_the_sphere() -> None:
    res = minimize(shifted_sphere, [(-5, 5)] * 3, method="de", n_agents=15, max_iter=200,
                   seed=0)
    assert res.fun < 1e-8 and np.allclose(res.x, 0.3, atol=1e-4)


@pytest.mark.parametrize("method", METHOD_NAMES)
def test_vectorized_and_callback_stop(method: str) -> None:
    calls: list[int] = []

    def stop_after_3(it: int, x: np.ndarray, f: float) -> bool:
        calls.append(it)
        return it == 3

    res = minimize(lambda x: np.sum(x**2, axis=1), [(-1, 1)] * 2, method=method, n_agents=6,
                   max_iter=50, seed=0, vectorized=True, callback=stop_after_3)
    assert calls == [1, 2, 3] and res.nit == 3 and res.nfev == 18
    assert res.message == "stopped by callback"


def test_batches_evaluate_whole_populations_in_any_order() -> None:
    # run_batches hands every population over at once; evaluating it in reverse (as a pool
    # might compute it) and putting the costs back in order changes nothing
    def reverse(x: np.ndarray) -> np.ndarray:
        c = [shifted_sphere(xi) for xi in x[::-1]]
        return np.array(c[::-1])

    for m in NEW:
        a = run_batches(reverse, [(-2, 2)] * 3, m, n_agents=6, max_iter=8, seed=2)
        b = run_batches(lambda x: np.array([shifted_sphere(xi) for xi in x]), [(-2, 2)] * 3,
                        m, n_agents=6, max_iter=8, seed=2)
        assert a.history == b.history and np.array_equal(a.x, b.x)


def test_parallel_de_and_cma_identical_to_serial() -> None:
    for m in NEW:
        serial = minimize(shifted_sphere, [(-1, 1)] * 2, method=m, n_agents=6, max_iter=4,
                          seed=3)
        parallel = minimize(shifted_sphere, [(-1, 1)] * 2, method=m, n_agents=6, max_iter=4,
                            seed=3, workers=2)
        assert serial.history == parallel.history and np.array_equal(serial.x, parallel.x)


def test_bad_values_are_named() -> None:
    with pytest.raises(ValueError, match=r"method='nelder'.*'mcss', 'css', 'cma', 'de'"):
        minimize(shifted_sphere, [(-1, 1)], method="nelder")
    with pytest.raises(ValueError, match="no ask/tell"):
        make_optimizer([(-1, 1)], method="de")
    with pytest.raises(ValueError, match="n_agents=4.*>= 5"):
        minimize(shifted_sphere, [(-1, 1)], method="de", n_agents=4)
    with pytest.raises(ValueError, match="max_nfev=3"):
        minimize(shifted_sphere, [(-1, 1)], method="de", n_agents=6, max_nfev=3)
    with pytest.raises(ValueError, match="sigma0=0"):
        CMAES([(-1, 1)], sigma0=0)
    with pytest.raises(ValueError, match="x0="):
        CMAES([(-1, 1)], x0=[2.0])


def test_helpers() -> None:
    u = np.array([-0.25, 0.0, 0.4, 1.0, 1.25, 2.5, -3.0])
    assert np.allclose(reflect_unit(u), [0.25, 0.0, 0.4, 1.0, 0.75, 0.5, 1.0])
    x = latin_hypercube(8, np.zeros(2), np.ones(2), np.random.default_rng(0))
    assert sorted(np.floor(x[:, 0] * 8).astype(int)) == list(range(8))
    assert sorted(np.floor(x[:, 1] * 8).astype(int)) == list(range(8))


# ------------------------------------------------------------------ the tuners' flag
@pytest.mark.parametrize("method", NEW)
def test_population_search_runs_every_method(method: str) -> None:
    from ntsmc_gym.apps.tuning.search import check_method, population_search

    assert check_method(method) == method
    res = population_search(shifted_sphere, [(-1, 1)] * 2, budget=23, n_agents=6,
                            method=method, seed=0, progress=False)
    assert res.nfev == 18 and res.fun < shifted_sphere(np.zeros(2))
    with pytest.raises(ValueError, match="expected one of"):
        check_method("nelder")


@pytest.mark.parametrize("command", ["tune_ukf", "tune_policy"])
def test_commands_accept_every_method(command: str) -> None:
    import argparse
    import importlib

    mod = importlib.import_module(f"ntsmc_gym.apps.commands.{command}")
    parser = argparse.ArgumentParser()
    mod.add_arguments(parser)
    extra = ["--policy", "pd"] if command == "tune_policy" else []
    for m in METHOD_NAMES:
        assert parser.parse_args([*extra, "--method", m]).method == m
    with pytest.raises(SystemExit):
        parser.parse_args([*extra, "--method", "nelder"])


def test_tune_policy_with_de(tmp_path) -> None:
    from ntsmc_gym.apps.tuning.policy import tune_policy

    res = tune_policy(policy="pd", scenario="full", observer="fd", budget=10, seeds=(1000,),
                      episode_seconds=0.02, method="de", progress=False,
                      out=tmp_path / "g.json")
    data = json.loads((tmp_path / "g.json").read_text())
    assert data["method"] == "de" and res.optimizer.nfev == data["nfev"] == 10


# ------------------------------------------------------------------ bench optim --suite tasks
def test_tasks_suite_tiny(tmp_path, capsys) -> None:
    from ntsmc_gym.apps import bench

    saved, table = tmp_path / "runs.json", tmp_path / "t.md"
    args = ["--suite", "tasks", "--tasks", "policy", "--budgets", "12", "--seeds", "2",
            "--policy-seconds", "0.02", "--methods", "cma", "de", "--save-runs", str(saved),
            "--out", str(table)]
    assert bench.run("optim", args) == 0
    out = capsys.readouterr().out
    assert "| 12 | 6 | CMA-ES | 2 |" in out and "| 12 | 6 | DE | 2 |" in out
    assert "held-out seeds [9300, 9301]" in out and "lowest median held-out cost" in out
    runs = json.loads(saved.read_text())["runs"]
    assert len(runs) == 4 and all(r["nfev"] == 12 for r in runs)
    assert all(np.isfinite(r["heldout"]) for r in runs)
    assert bench.run("optim", ["--suite", "tasks", "--from-runs", str(saved)]) == 0
    assert "| 12 | 6 | DE | 2 |" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        bench.run("optim", ["--suite", "tasks", "--budgets", "100", "400", "--seeds", "1", "2",
                            "3"])
