"""The equal-budget optimizer runs and the BBOB / UKF-task suites of ``bench optim``.

Tiny budgets only (2-D, 2 functions, 1 instance, 50 d evaluations). Tests that need the
``coco-experiment`` (``cocoex``) or ``cma`` package skip cleanly without them.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from ntsmc_gym.apps import bench
from ntsmc_gym.apps.bench.bbob_methods import METHODS, BudgetedObjective, StopRun, run_method


def _needs(*modules: str) -> None:
    for m in modules:
        pytest.importorskip(m)


def _methods_here() -> list[str]:
    """Every method whose package is installed (CMA-ES needs ``cma``)."""
    try:
        import cma  # noqa: F401
    except ImportError:
        return [m for m in METHODS if m != "cmaes"]
    return list(METHODS)


class CountingCost:
    """Vectorised shifted sphere that counts the points it evaluates and where they lie."""

    def __init__(self, centre: np.ndarray) -> None:
        self.centre = np.asarray(centre, dtype=float)
        self.calls = 0
        self.points: list[np.ndarray] = []

    def __call__(self, x: np.ndarray) -> np.ndarray:
        x = np.atleast_2d(x)
        self.calls += x.shape[0]
        self.points.append(x.copy())
        return np.sum((x - self.centre) ** 2, axis=1)


# ------------------------------------------------------------------ the budgeted objective
def test_objective_caps_a_population_at_the_budget_and_stops():
    cost = CountingCost(np.zeros(2))
    obj = BudgetedObjective(cost, [(-1, 1)] * 2, budget=5)
    obj(np.full((3, 2), 0.5))
    with pytest.raises(StopRun, match="budget"):
        obj(np.full((4, 2), 0.1))  # only 2 of the 4 are evaluated
    assert obj.nfev == cost.calls == 5
    assert obj.best_f == pytest.approx(0.02)
    with pytest.raises(StopRun):
        obj(np.zeros((1, 2)))
    assert cost.calls == 5


def test_objective_records_first_hits_of_targets_and_stops_at_the_final_one():
    f = BudgetedObjective(lambda x: x[:, 0], [(-1, 1)], budget=100, f_opt=0.0,
                          targets=[1.0, 0.1, 0.01], stop_target=0.01, keep_trace=True)
    f(np.array([[0.5], [2.0], [0.05]]))
    assert f.hits.tolist() == [1, 3, 0]
    with pytest.raises(StopRun, match="final target"):
        f(np.array([[0.3], [0.001], [0.5]]))
    assert f.hits.tolist() == [1, 3, 5]  # the whole population is evaluated and counted
    assert f.nfev == 6 and f.trace == [0.5, 0.5, 0.05, 0.05, 0.001, 0.001]
    assert f.n_outside == 1  # the 2.0


# ------------------------------------------------------------------ equal budgets
@pytest.mark.parametrize("method", [*_methods_here(), "cma"])
def test_every_method_uses_exactly_the_budget(method):
    # the optimum is not found to 1e-12 in 100 evaluations, so every run must use them all
    cost = CountingCost(np.array([0.3, -0.7]))
    obj = BudgetedObjective(cost, [(-5, 5)] * 2, budget=100, f_opt=0.0, targets=[1e-12],
                            stop_target=1e-12)
    why = run_method(method, obj, seed=3, n_agents=20)
    assert why == "budget used"
    assert obj.nfev == cost.calls == 100
    assert obj.n_outside == 0 and math.isfinite(obj.best_f)


def test_cmaes_respects_asymmetric_bounds():
    _needs("cma")
    lower, upper = np.array([1.0, -3.0, 0.0]), np.array([2.0, 7.0, 1e-3])
    cost = CountingCost(np.array([-10.0, 20.0, 5.0]))  # optimum outside: a box corner wins
    obj = BudgetedObjective(cost, np.column_stack([lower, upper]), budget=600)
    run_method("cmaes", obj, seed=1)
    pts = np.vstack(cost.points)
    assert pts.shape[0] == 600 and obj.n_outside == 0
    assert np.all(pts >= lower) and np.all(pts <= upper)
    assert np.allclose(obj.best_x, [1.0, 7.0, 1e-3], atol=0.05)


# ------------------------------------------------------------------ BBOB runner
def test_bbob_runner_tiny_budget_every_method():
    _needs("cocoex")
    from ntsmc_gym.apps.bench.bbob import run_suite

    methods = _methods_here()
    runs = run_suite([1, 15], [2], [1], [50], methods)
    assert len(runs) == 2 * len(methods)
    for m in methods:
        mine = [r for r in runs if r.method == m]
        assert sorted(r.function for r in mine) == [1, 15]
        for r in mine:
            assert math.isfinite(r.best_delta) and r.best_delta >= 0
            assert 0 < r.nfev <= 100 and r.n_outside == 0
            assert r.hits.shape == (51,) and np.all(np.diff(r.hits[r.hits > 0]) >= 0)
    # f15 (rotated Rastrigin) is not solved in 100 evaluations: the full budget is used
    assert all(r.nfev == 100 for r in runs if r.function == 15)


@pytest.mark.slow  # end to end
def test_bbob_command_writes_the_output_set(tmp_path, capsys):
    _needs("cocoex", "cma")
    out = tmp_path / "bbob"
    saved = tmp_path / "runs.json"
    args = ["--suite", "bbob", "--functions", "1", "15", "--dims", "2", "--instances", "1",
            "--budgets", "25", "50", "--out", str(out)]
    assert bench.run("optim", [*args, "--save-runs", str(saved)]) == 0
    text = capsys.readouterr().out
    assert "baseline: CMA-ES (IPOP)" in text and "measured in the same run" in text
    assert "ratio:    MCSS / CMA-ES (IPOP) = " in text
    names = {p.name for p in out.iterdir()}
    assert {"summary.md", "runs.csv", "ecdf.csv", "results.json", "ecdf_d02.png"} <= names
    summary = (out / "summary.md").read_text()
    assert "| separable | 2 |" in summary and str(tmp_path) not in summary
    assert "points outside the box: 0; runs over budget: 0" in text
    # the outputs can be rebuilt from the saved runs without running anything
    again = tmp_path / "again"
    assert bench.run("optim", ["--suite", "bbob", "--from-runs", str(saved),
                               "--out", str(again)]) == 0
    assert (again / "ecdf.csv").read_text() == (out / "ecdf.csv").read_text()


def test_bbob_command_rejects_bad_options():
    _needs("cocoex")
    for bad in (["--functions", "25"], ["--dims", "7"], ["--budgets", "5"],
                ["--instances", "99"]):
        with pytest.raises(SystemExit) as exc:
            bench.run("optim", ["--suite", "bbob", *bad])
        assert exc.value.code == 2


# ------------------------------------------------------------------ the real tuning task
def test_ukf_suite_runs_on_a_tiny_budget(capsys):
    assert bench.run("optim", ["--suite", "ukf", "--budget", "12", "--seeds", "1",
                               "--episode-seconds", "0.05", "--methods", "mcss", "css",
                               "de_n", "--n-agents", "6"]) == 0
    out = capsys.readouterr().out
    assert "| MCSS |" in out and "| CSS |" in out
    assert "baseline: CSS, same budget and seeds" in out


@pytest.mark.slow  # end to end
def test_quick_bbob_run_is_real_and_within_budget(tmp_path, capsys):
    """The documented quick run (``--dims 2 5 --budget-multiplier 100``) on 4 of the 24
    functions (one per group shown in docs/optim_benchmark.md) and one instance."""
    _needs("cocoex", "cma")
    out = tmp_path / "quick"
    assert bench.run("optim", ["--suite", "bbob", "--dims", "2", "5", "--budget-multiplier",
                               "100", "--instances", "1", "--functions", "1", "10", "15", "20",
                               "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "points outside the box: 0; runs over budget: 0" in text
    summary = (out / "summary.md").read_text()
    assert "## Budget 100 d evaluations" in summary and "| all | 5 |" in summary
    runs = (out / "runs.csv").read_text().splitlines()
    assert len(runs) == 1 + 4 * 2 * len(_methods_here())  # header + f x d x methods
