"""Behaviour of the Charged System Search optimizers (ntsmc_gym.optim)."""

from __future__ import annotations

import numpy as np
import pytest

from ntsmc_gym.optim import (
    ChargedSystemSearch,
    ModifiedChargedSystemSearch,
    make_optimizer,
    minimize,
)
from ntsmc_gym.optim.functions import rastrigin, rosenbrock, sphere

METHODS = ["mcss", "css"]
SPHERE_BOUNDS = [(-5.12, 5.12)] * 5
ROSEN_BOUNDS = [(-5.0, 5.0)] * 5


def shifted_sphere(x: np.ndarray) -> float:
    """Module level (picklable for the process pool); minimum 0 at x = 0.3."""
    return float(np.sum((np.asarray(x) - 0.3) ** 2))


# ------------------------------------------------------------------ convergence
@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_sphere_5d_converges(method: str, seed: int) -> None:
    # budget 4000 evaluations (N = 20, 200 populations); tolerance f < 1e-6, |x|_inf < 1e-3
    res = minimize(
        sphere,
        SPHERE_BOUNDS,
        method=method,
        max_iter=10**6,
        max_nfev=4000,
        seed=seed,
        vectorized=True,
    )
    assert res.nfev == 4000
    assert res.fun < 1e-6
    assert np.max(np.abs(res.x)) < 1e-3


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_rosenbrock_5d_mcss_converges(seed: int) -> None:
    # budget 20000 evaluations; tolerance f < 1e-3 and |x - 1|_inf < 0.05
    res = minimize(
        rosenbrock,
        ROSEN_BOUNDS,
        method="mcss",
        max_iter=10**6,
        max_nfev=20000,
        seed=seed,
        vectorized=True,
    )
    assert res.fun < 1e-3
    assert np.max(np.abs(res.x - 1.0)) < 0.05


@pytest.mark.parametrize("seed", [0, 1])
def test_rosenbrock_5d_css_reaches_valley(seed: int) -> None:
    # The original CSS is much slower in the curved valley (see docs/optim_benchmark.md):
    # budget 40000 (N = 40), tolerance f < 1 (random points in the box average ~1e5).
    res = minimize(
        rosenbrock,
        ROSEN_BOUNDS,
        method="css",
        n_agents=40,
        max_iter=10**6,
        max_nfev=40000,
        seed=seed,
        vectorized=True,
    )
    assert res.fun < 1.0
    assert np.max(np.abs(res.x - 1.0)) < 1.0


def test_mcss_beats_css_on_rastrigin_at_equal_budget() -> None:
    kw = dict(max_iter=10**6, max_nfev=6000, vectorized=True)
    b = [(-5.12, 5.12)] * 10
    mc = [minimize(rastrigin, b, method="mcss", seed=s, **kw).fun for s in range(3)]
    cs = [minimize(rastrigin, b, method="css", seed=s, **kw).fun for s in range(3)]
    assert np.median(mc) < np.median(cs)


# ------------------------------------------------------------------ result bookkeeping
@pytest.mark.parametrize("method", METHODS)
def test_result_fields_and_history(method: str) -> None:
    calls = []
    res = minimize(
        shifted_sphere,
        [(-1, 1)] * 3,
        method=method,
        n_agents=8,
        max_iter=15,
        seed=3,
        callback=lambda it, x, f: calls.append((it, x.copy(), f)),
    )
    assert res.nit == 15 and res.nfev == 15 * 8
    assert len(res.history) == res.nit
    assert np.all(np.diff(res.history) <= 0)
    assert res.history[-1] == res.fun
    assert res.fun == pytest.approx(shifted_sphere(res.x))
    assert [c[0] for c in calls] == list(range(1, 16))
    assert calls[-1][2] == res.fun


def test_callback_true_stops_and_max_nfev_is_respected() -> None:
    res = minimize(
        shifted_sphere, [(-1, 1)] * 2, n_agents=6, max_iter=100, callback=lambda it, x, f: it >= 4
    )
    assert res.nit == 4 and "callback" in res.message
    res = minimize(shifted_sphere, [(-1, 1)] * 2, n_agents=6, max_iter=100, max_nfev=50)
    assert res.nfev == 48 and res.nit == 8


@pytest.mark.parametrize("method", METHODS)
def test_seeded_runs_are_reproducible(method: str) -> None:
    kw = dict(method=method, n_agents=10, max_iter=30)
    a = minimize(rastrigin, [(-5.12, 5.12)] * 4, seed=7, **kw)
    b = minimize(rastrigin, [(-5.12, 5.12)] * 4, seed=7, **kw)
    c = minimize(rastrigin, [(-5.12, 5.12)] * 4, seed=8, **kw)
    np.testing.assert_array_equal(a.x, b.x)
    assert a.history == b.history
    assert a.history != c.history


@pytest.mark.parametrize("method", METHODS)
def test_every_evaluated_point_respects_bounds(method: str) -> None:
    bounds = [(0.0, 1.0), (-3.0, -2.0), (10.0, 20.0), (-1e-3, 1e-3)]
    lo, hi = np.array(bounds).T
    seen = []

    def far_optimum(x: np.ndarray) -> float:
        # minimum far outside the box pushes the swarm against the bounds
        seen.append(np.array(x, copy=True))
        return float(np.sum((x - np.array([5.0, 5.0, -50.0, 1.0])) ** 2))

    res = minimize(far_optimum, bounds, method=method, n_agents=12, max_iter=60, seed=0)
    pts = np.array(seen)
    assert pts.shape == (res.nfev, 4)
    assert np.all(pts >= lo) and np.all(pts <= hi)
    # the dominant coordinate sits on its bound; MCSS (scale-free) finds the whole corner
    assert res.x[2] == pytest.approx(10.0, abs=0.05)
    if method == "mcss":
        np.testing.assert_allclose(res.x, [1.0, -2.0, 10.0, 1e-3], atol=0.05)


def test_serial_and_parallel_results_identical() -> None:
    kw = dict(method="mcss", n_agents=8, max_iter=12, seed=11)
    serial = minimize(shifted_sphere, [(-2, 2)] * 3, workers=1, **kw)
    parallel = minimize(shifted_sphere, [(-2, 2)] * 3, workers=2, **kw)
    np.testing.assert_array_equal(serial.x, parallel.x)
    assert serial.fun == parallel.fun
    assert serial.history == parallel.history


# ------------------------------------------------------------------ bad values
@pytest.mark.parametrize("method", METHODS)
def test_non_finite_costs_are_treated_as_worst(method: str) -> None:
    bad_values = [np.nan, np.inf, -np.inf, "not a number"]
    count = {"bad": 0}

    def holey(x: np.ndarray):
        # half the box (x0 > 0.5) returns garbage; the true optimum (0, 0, 0) is valid
        if x[0] > 0.5:
            count["bad"] += 1
            return bad_values[count["bad"] % len(bad_values)]
        return float(np.sum(x**2))

    res = minimize(holey, [(-2, 2)] * 3, method=method, n_agents=12, max_iter=150, seed=1)
    assert count["bad"] > 0
    assert np.isfinite(res.fun) and res.fun < 1e-3
    assert all(np.isfinite(res.history[k]) for k in range(len(res.history)) if k > 0)


@pytest.mark.parametrize("method", METHODS)
def test_all_costs_non_finite_does_not_crash(method: str) -> None:
    res = minimize(lambda x: np.nan, [(0, 1)] * 2, method=method, n_agents=5, max_iter=5, seed=0)
    assert res.fun == np.inf
    assert res.x.shape == (2,) and np.all((res.x >= 0) & (res.x <= 1))


def test_mcss_ignores_scale_of_one_huge_cost() -> None:
    # rank charges: one enormous (but finite) cost must not flatten the other charges
    opt = ModifiedChargedSystemSearch([(-1, 1)] * 2, n_agents=6, max_iter=3, seed=0)
    x = opt.ask()
    costs = np.sum(x**2, axis=1)
    costs[0] = 1e300
    opt.tell(costs)
    assert np.all(np.isfinite(opt.ask()))


@pytest.mark.parametrize(
    ("bounds", "match"),
    [
        ([(0, 1), (2, 1)], r"bounds\[1\] = \(2.0, 1.0\)"),
        ([(0, 1), (1, 1)], r"bounds\[1\]"),
        ([(0, np.nan)], r"bounds\[0\].*not finite"),
        ([(0, np.inf)], r"bounds\[0\].*not finite"),
        ([0, 1], r"shape \(d, 2\)"),
        ([], r"shape \(d, 2\)"),
        ([(0, 1, 2)], r"shape \(d, 2\)"),
    ],
)
@pytest.mark.parametrize("method", METHODS)
def test_bad_bounds_raise_value_error(method: str, bounds, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        minimize(sphere, bounds, method=method)


def test_other_bad_arguments() -> None:
    with pytest.raises(ValueError, match="method='pso'"):
        minimize(sphere, [(0, 1)], method="pso")
    with pytest.raises(ValueError, match="n_agents=2"):
        minimize(sphere, [(0, 1)], n_agents=2)
    with pytest.raises(ValueError, match="max_iter=0"):
        minimize(sphere, [(0, 1)], max_iter=0)
    with pytest.raises(ValueError, match="workers=0"):
        minimize(sphere, [(0, 1)], workers=0)
    with pytest.raises(ValueError, match="cmcr=1.5"):
        ChargedSystemSearch([(0, 1)], cmcr=1.5)


# ------------------------------------------------------------------ ask / tell
@pytest.mark.parametrize("method", METHODS)
def test_ask_tell_protocol(method: str) -> None:
    opt = make_optimizer([(-1, 1)] * 3, method=method, n_agents=6, max_iter=4, seed=0)
    with pytest.raises(RuntimeError, match="ask"):
        opt.tell(np.zeros(6))
    x1 = opt.ask()
    np.testing.assert_array_equal(x1, opt.ask())  # idempotent until tell
    assert x1.shape == (6, 3)
    with pytest.raises(ValueError, match=r"shape \(6,\)"):
        opt.tell(np.zeros(5))
    while not opt.done:
        x = opt.ask()
        opt.tell(np.sum(x**2, axis=1))
    assert opt.nit == 4 and opt.nfev == 24
    res = opt.result()
    assert res.fun == min(res.history) and res.method == method


def test_bench_main_writes_table(tmp_path) -> None:
    from ntsmc_gym.apps.bench import optim as bench

    out = tmp_path / "table.md"
    rc = bench.main(
        [
            "--budget",
            "300",
            "--seeds",
            "2",
            "--dims",
            "2",
            "--functions",
            "sphere",
            "--n-agents",
            "10",
            "--out",
            str(out),
        ]
    )
    text = out.read_text()
    assert rc == 0
    assert "| sphere | 2 |" in text and "MCSS/CSS" in text


def test_mcss_bound_rule_moves_half_way_never_onto_the_bound():
    # a linear cost pulls every charged particle into the upper corner; MCSS's rule puts a
    # component that would leave the box half way between its old value and the bound, so
    # candidates approach the bound without landing on it (plain clipping, which ask()
    # would otherwise apply, puts them exactly on it)
    from ntsmc_gym.optim import ModifiedChargedSystemSearch

    opt = ModifiedChargedSystemSearch([(0.0, 1.0)] * 4, n_agents=10, max_iter=30, seed=0)
    opt.age_limit = 0  # no memory-based restarts, whose clip may touch the bound
    xs = []
    while not opt.done:
        x = opt.ask()
        xs.append(x)
        opt.tell(-x.sum(axis=1))
    xs = np.concatenate(xs)
    assert xs.max() > 0.99  # the particles were pushed against the bound
    assert (xs < 1.0).all() and (xs > 0.0).all()


def test_mcss_depends_on_cost_ranks_only():
    # rank-based charges, comparisons for memory and acceptance: any strictly increasing
    # transform of the cost gives the same candidates, point for point (cost-scaled,
    # linear charges would not)
    from ntsmc_gym.optim import ModifiedChargedSystemSearch

    def candidates(transform):
        opt = ModifiedChargedSystemSearch([(-5.0, 5.0)] * 3, n_agents=10, max_iter=20, seed=4)
        out = []
        while not opt.done:
            x = opt.ask()
            out.append(x)
            opt.tell(transform(np.array([rastrigin(v) for v in x])))
        return np.concatenate(out)

    plain = candidates(lambda f: f)
    assert np.array_equal(plain, candidates(lambda f: np.exp(f / 10.0)))
    assert np.array_equal(plain, candidates(lambda f: 1e6 * f**3 + 5.0))
