"""Deterministic contracts of the optimizers: benchmark functions at points of known value,
the CMA-ES constants of Hansen's tutorial (Table 1), CSS charges and harmony repair, MCSS
ranks and step-size adaptation, budgets and argument validation. Written to kill the mutants
mutation testing left alive in ``ntsmc_gym/optim`` (docs/testing.md)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ntsmc_gym.optim import ChargedSystemSearch, ModifiedChargedSystemSearch, minimize
from ntsmc_gym.optim._base import (
    OptimizeResult,
    PopulationOptimizer,
    sanitize_costs,
    validate_bounds,
)
from ntsmc_gym.optim.cmaes import CMAES, reflect_unit
from ntsmc_gym.optim.css import harmony_bound_repair
from ntsmc_gym.optim.de import latin_hypercube, run_de
from ntsmc_gym.optim.functions import (
    TEST_FUNCTIONS,
    ackley,
    griewank,
    rastrigin,
    rosenbrock,
    sphere,
)
from ntsmc_gym.optim.minimize import (
    METHOD_NAMES,
    METHODS,
    _as_float,
    check_method_name,
    make_optimizer,
    run_batches,
)


# ---------------------------------------------------------------- test functions
def test_functions_at_points_of_known_value():
    assert sphere([1.0, -2.0, 3.0]) == 14.0
    assert rosenbrock([1.0, 1.0, 1.0]) == 0.0
    # x = 0: each of the d-1 terms is (1 - 0)^2
    assert rosenbrock(np.zeros(4)) == 3.0
    # x = (2, 1): 100 (1 - 4)^2 + (1 - 2)^2
    assert rosenbrock([2.0, 1.0]) == 901.0
    # integers: cos(2 pi k) = 1, so rastrigin = sum k^2
    assert rastrigin([1.0, -2.0]) == pytest.approx(5.0, abs=1e-12)
    # half-integers: cos = -1, each term x^2 + 20
    assert rastrigin([0.5]) == pytest.approx(10 + 0.25 + 10, abs=1e-12)
    assert ackley(np.zeros(3)) == pytest.approx(0.0, abs=1e-12)
    # x = (1, 1): r = 1, mean cos = 1 -> -20 e^-0.2 - e + 20 + e
    assert ackley([1.0, 1.0]) == pytest.approx(20.0 - 20.0 * math.exp(-0.2), rel=1e-12)
    assert griewank(np.zeros(5)) == pytest.approx(0.0, abs=1e-15)
    # x_k = pi sqrt(k) / 2: every cosine 0, so 1 + sum x^2 / 4000
    x = np.pi * np.sqrt(np.arange(1, 4)) / 2
    assert griewank(x) == pytest.approx(1 + np.sum(x**2) / 4000, rel=1e-12)


def test_functions_are_vectorised_over_rows():
    X = np.array([[0.0, 0.0], [1.0, 1.0], [0.5, -0.5]])
    for name, (f, _) in TEST_FUNCTIONS.items():
        out = f(X)
        assert out.shape == (3,), name
        np.testing.assert_allclose(out, [f(x) for x in X], rtol=1e-12, err_msg=name)


def test_search_boxes_are_the_literature_ones():
    assert {k: v[1] for k, v in TEST_FUNCTIONS.items()} == {
        "sphere": 5.12, "rosenbrock": 5.0, "rastrigin": 5.12, "ackley": 32.768,
        "griewank": 600.0}
    assert TEST_FUNCTIONS["sphere"][0] is sphere and TEST_FUNCTIONS["griewank"][0] is griewank


# ---------------------------------------------------------------- base machinery
def test_validate_bounds_messages_name_the_entry():
    lo, hi = validate_bounds([(0, 1), (-2, 3)])
    np.testing.assert_array_equal(lo, [0.0, -2.0])
    np.testing.assert_array_equal(hi, [1.0, 3.0])
    with pytest.raises(ValueError, match=r"bounds\[1\] = \(2.0, 2.0\): lower bound must be < "
                                         r"upper bound"):
        validate_bounds([(0, 1), (2, 2)])
    with pytest.raises(ValueError, match=r"bounds\[0\] = \(nan, 1.0\) is not finite"):
        validate_bounds([(np.nan, 1)])
    with pytest.raises(ValueError, match=r"bounds\[0\] = \(-inf, 1.0\) is not finite"):
        validate_bounds([(-np.inf, 1)])
    with pytest.raises(ValueError, match=r"bounds=\['a', 'b'\] must be a sequence of"):
        validate_bounds(["a", "b"])
    with pytest.raises(ValueError, match=r"got shape \(0, 2\) from"):
        validate_bounds(np.zeros((0, 2)))
    with pytest.raises(ValueError, match=r"got shape \(2, 3\)"):
        validate_bounds(np.zeros((2, 3)))


def test_sanitize_costs_makes_every_non_finite_the_worst():
    out = sanitize_costs([1.0, np.nan, -np.inf, np.inf, -2.0], 5)
    np.testing.assert_array_equal(out, [1.0, np.inf, np.inf, np.inf, -2.0])
    np.testing.assert_array_equal(sanitize_costs(np.array([[1.0], [2.0]]), 2), [1.0, 2.0])
    with pytest.raises(ValueError, match=r"costs must have shape \(3,\), got \(2,\)"):
        sanitize_costs([1.0, 2.0], 3)


class _Fixed(PopulationOptimizer):
    """Proposes fixed points, to check the base class's bookkeeping."""

    method = "fixed"

    def __init__(self, points, **kw):
        super().__init__([(-1, 1)] * points.shape[1], n_agents=points.shape[0], **kw)
        self.points = points

    def _initial_population(self):
        return self.points

    def _propose(self):
        return self.points * 2.0  # half of them land outside: ask clips

    def _accept(self, x, costs):
        self.last = (x.copy(), costs.copy())


def test_ask_clips_tell_tracks_the_best_and_result_snapshots():
    pts = np.array([[0.5, 0.5], [-0.5, 0.2], [0.9, -0.9], [0.0, 0.1]])
    opt = _Fixed(pts, max_iter=3, seed=0)
    assert opt.total_iter == 3 and not opt.done
    assert opt.progress() == 0.0
    assert np.all(np.isnan(opt.best_x)) and opt.best_f == math.inf
    np.testing.assert_array_equal(opt.ask(), pts)
    opt.tell([3.0, 1.0, 2.0, 4.0])
    assert (opt.nfev, opt.nit, opt.best_f) == (4, 1, 1.0)
    np.testing.assert_array_equal(opt.best_x, [-0.5, 0.2])
    x2 = opt.ask()
    np.testing.assert_array_equal(x2, np.clip(pts * 2, -1, 1))
    opt.tell([5.0, 0.5, 6.0, 7.0])
    assert opt.best_f == 0.5
    np.testing.assert_array_equal(opt.best_x, [-1.0, 0.4])
    assert opt.progress() == 0.5  # one of the two moves made
    opt.ask()
    opt.tell([9.0, 9.0, 0.5, 9.0])  # a tie does not replace the best
    np.testing.assert_array_equal(opt.best_x, [-1.0, 0.4])
    assert opt.done and opt.progress() == 1.0
    res = opt.result("why")
    assert isinstance(res, OptimizeResult)
    assert (res.fun, res.nfev, res.nit, res.method, res.message) == (0.5, 12, 3, "fixed", "why")
    assert res.history == [1.0, 0.5, 0.5]
    res.x[0] = 99.0
    res.history.append(0.0)
    assert opt.best_x[0] == -1.0 and len(opt.history) == 3  # copies


def test_all_non_finite_costs_still_report_a_point():
    pts = np.array([[0.5, 0.5], [-0.5, 0.2], [0.9, -0.9], [0.0, 0.1]])
    opt = _Fixed(pts, max_iter=2)
    opt.ask()
    opt.tell([np.nan] * 4)
    assert opt.best_f == math.inf
    np.testing.assert_array_equal(opt.best_x, pts[0])
    opt.ask()
    opt.tell([np.nan, 1.0, np.nan, np.nan])
    assert opt.best_f == 1.0
    np.testing.assert_array_equal(opt.best_x, [-1.0, 0.4])


def test_budget_arithmetic():
    pts = np.zeros((5, 1))
    assert _Fixed(pts, max_iter=10, max_nfev=23).total_iter == 4  # 23 // 5
    assert _Fixed(pts, max_iter=3, max_nfev=100).total_iter == 3
    assert _Fixed(pts, max_iter=1).progress() == 0.0
    opt = _Fixed(pts, max_iter=5)
    for k in range(5):
        opt.ask()
        opt.tell(np.zeros(5))
        assert opt.progress() == pytest.approx(k / 4)


@pytest.mark.parametrize("kw,match", [
    ({"n_agents": 3}, "n_agents=3 must be an integer >= 4"),
    ({"n_agents": 4.5}, "n_agents=4.5 must be an integer >= 4"),
    ({"max_iter": 0}, "max_iter=0 must be an integer >= 1"),
    ({"max_iter": 1.5}, "max_iter=1.5 must be an integer >= 1"),
    ({"max_nfev": 3}, "max_nfev=3 must be an integer >= n_agents=4"),
    ({"max_nfev": 4.5}, "max_nfev=4.5 must be an integer >= n_agents=4"),
])
def test_population_arguments_are_named(kw, match):
    kw = {"n_agents": 4, **kw}
    with pytest.raises(ValueError, match=match):
        ChargedSystemSearch([(0, 1)], **kw)


def test_population_limits_are_accepted():
    opt = ModifiedChargedSystemSearch([(0, 1)], n_agents=4, max_iter=1, max_nfev=4)
    assert (opt.n_agents, opt.max_iter, opt.max_nfev, opt.total_iter) == (4, 1, 4, 1)


def test_uniform_initial_population_fills_the_box():
    opt = ChargedSystemSearch([(-3, 1), (10, 20)], n_agents=400, seed=0)
    x = opt.ask()
    assert x.shape == (400, 2)
    assert np.all(x[:, 0] >= -3) and np.all(x[:, 0] <= 1)
    assert np.all(x[:, 1] >= 10) and np.all(x[:, 1] <= 20)
    # uniform: the mean is the centre of the box within a few standard errors
    # std of U(a, b) is (b - a) / sqrt(12); 400 samples: standard error / 20
    assert abs(x[:, 0].mean() + 1.0) < 4 * 4 / 12**0.5 / 20
    assert abs(x[:, 1].mean() - 15.0) < 4 * 10 / 12**0.5 / 20
    assert x[:, 0].min() < -2.9 and x[:, 0].max() > 0.9


# ---------------------------------------------------------------- CSS
def test_css_charges_are_linear_in_the_cost():
    opt = ChargedSystemSearch([(0, 1)], n_agents=5)
    q = opt._charges(np.array([1.0, 3.0, 2.0, np.inf, 5.0]))
    np.testing.assert_allclose(q, [1.0, 0.5, 0.75, 0.0, 0.0], atol=1e-9)
    np.testing.assert_array_equal(opt._charges(np.full(5, 2.0)), 1.0)
    np.testing.assert_array_equal(opt._charges(np.array([2.0, 2.0, np.inf, 2.0, 2.0])),
                                  [1.0, 1.0, 0.0, 1.0, 1.0])
    np.testing.assert_array_equal(opt._charges(np.full(5, np.inf)), 1.0)
    # a spread below 1e-12 relative to |f_best| counts as none
    np.testing.assert_array_equal(opt._charges(np.array([1e6, 1e6 + 1e-7, 1e6, 1e6, 1e6])),
                                  1.0)


def test_css_parameters():
    opt = ChargedSystemSearch([(0, 1), (0, 4)], n_agents=9, radius_fraction=0.25)
    assert opt.a == pytest.approx(1.0)  # 0.25 * max span
    assert opt.memory_size == 2  # 9 // 4
    assert ChargedSystemSearch([(0, 1)], n_agents=4).memory_size == 1
    assert (opt.cmcr, opt.par) == (0.95, 0.1)
    ChargedSystemSearch([(0, 1)], cmcr=0.0, par=1.0)  # limits allowed
    for name in ("cmcr", "par"):
        for bad in (-0.1, 1.1):
            with pytest.raises(ValueError, match=f"{name}={bad!r} must lie in \\[0, 1\\]"):
                ChargedSystemSearch([(0, 1)], **{name: bad})
    with pytest.raises(ValueError, match="radius_fraction=0 must be > 0"):
        ChargedSystemSearch([(0, 1)], radius_fraction=0)


def test_css_charged_memory_keeps_the_best_ever():
    opt = ChargedSystemSearch([(0, 1)], n_agents=8, max_iter=3, seed=0)
    seen = []
    for _ in range(3):
        x = opt.ask()
        c = (x[:, 0] - 0.3) ** 2
        seen += list(zip(c, x[:, 0], strict=True))
        opt.tell(c)
    best = sorted(seen)[:2]
    np.testing.assert_allclose(opt.mem_f, [b[0] for b in best])
    np.testing.assert_allclose(opt.mem_x[:, 0], [b[1] for b in best])


def test_harmony_repair_takes_memory_or_uniform_values_and_keeps_the_rest():
    lower, upper = np.array([0.0, 10.0]), np.array([1.0, 20.0])
    x = np.array([[0.5, 25.0], [-1.0, 15.0], [np.nan, 12.0]])
    memory = np.array([[0.25, 11.0]])
    rng = np.random.default_rng(0)
    out = harmony_bound_repair(x, lower, upper, memory, rng, cmcr=1.0, par=0.0)
    np.testing.assert_array_equal(out, [[0.5, 11.0], [0.25, 15.0], [0.25, 12.0]])
    assert np.isnan(x[2, 0]) and x[0, 1] == 25.0  # not modified in place
    # pitch adjustment: within bandwidth * range of the memory value
    out = harmony_bound_repair(np.full((200, 2), -5.0), lower, upper, memory, rng, cmcr=1.0,
                               par=1.0, bandwidth=0.01)
    assert np.all(np.abs(out[:, 0] - 0.25) <= 0.01) and np.all(np.abs(out[:, 1] - 11.0) <= 0.1)
    assert np.std(out[:, 1]) > 0.01
    # no memory: uniform in the box
    out = harmony_bound_repair(np.full((2000, 2), 99.0), lower, upper, memory, rng, cmcr=0.0)
    assert np.all((out >= lower) & (out <= upper))
    assert abs(out[:, 0].mean() - 0.5) < 0.05 and abs(out[:, 1].mean() - 15.0) < 0.5
    # nothing to repair: an equal copy
    inside = np.array([[0.5, 15.0]])
    out = harmony_bound_repair(inside, lower, upper, memory, rng)
    np.testing.assert_array_equal(out, inside)
    assert out is not inside


def test_harmony_repair_default_rates():
    # cmcr = 0.95: about 95 % of repaired values come from memory (par 0.1, bandwidth 1 %)
    lower, upper = np.zeros(1), np.ones(1)
    memory = np.array([[0.25]])
    out = harmony_bound_repair(np.full((4000, 1), 2.0), lower, upper, memory,
                               np.random.default_rng(1))
    near = np.abs(out[:, 0] - 0.25) <= 0.01
    exact = out[:, 0] == 0.25
    assert 0.93 < near.mean() < 0.97
    assert 0.83 < exact.mean() < 0.88  # 0.95 * 0.9 unadjusted


def test_css_first_move_has_no_velocity_and_later_moves_do():
    opt = ChargedSystemSearch([(-1, 1)] * 2, n_agents=6, max_iter=4, seed=3)
    opt.tell(np.sum(opt.ask() ** 2, axis=1))
    np.testing.assert_array_equal(opt.v, 0.0)
    x1 = opt.x.copy()
    x2 = opt.ask()
    opt.tell(np.sum(x2**2, axis=1))
    np.testing.assert_allclose(opt.v, x2 - x1, atol=1e-15)


# ---------------------------------------------------------------- MCSS
def test_mcss_ranks_and_parameters():
    opt = ModifiedChargedSystemSearch([(0, 1), (0, 2)], n_agents=5)
    opt.f = np.array([3.0, 1.0, 2.0, 1.0, np.inf])
    np.testing.assert_array_equal(opt._ranks(), [3, 0, 2, 1, 4])  # stable for ties
    assert opt.stall == 20 and ModifiedChargedSystemSearch([(0, 1)] * 15).stall == 30
    assert ModifiedChargedSystemSearch([(0, 1)], stall=7).stall == 7
    assert (opt.radius_start, opt.radius_end, opt.sigma0, opt.sigma) == (0.2, 1e-3, 0.3, 0.3)
    assert opt.memory_size == 1 and (opt.ps_target, opt.sigma_floor, opt.age_limit) == (
        0.2, 0.1, 20)
    np.testing.assert_array_equal(opt.span, [1.0, 2.0])
    np.testing.assert_array_equal(opt._to_x(np.array([[0.5, 0.5]])), [[0.5, 1.0]])
    with pytest.raises(ValueError, match=r"need 0 < radius_end=0.3 <= radius_start=0.2"):
        ModifiedChargedSystemSearch([(0, 1)], radius_end=0.3)
    with pytest.raises(ValueError, match=r"need 0 < radius_end=0 <= radius_start"):
        ModifiedChargedSystemSearch([(0, 1)], radius_end=0)
    with pytest.raises(ValueError, match="sigma0=0 must be > 0"):
        ModifiedChargedSystemSearch([(0, 1)], sigma0=0)
    ModifiedChargedSystemSearch([(0, 1)], radius_end=0.2)  # equal radii allowed


def _mcss_after_first(n=8, seed=0):
    opt = ModifiedChargedSystemSearch([(-1, 1)] * 2, n_agents=n, max_iter=50, seed=seed)
    x = opt.ask()
    opt.tell(np.sum(x**2, axis=1))
    return opt


def test_mcss_success_rule_and_greedy_acceptance():
    opt = _mcss_after_first()
    assert opt.sigma == 0.3 and np.all(opt.v == 0) and opt.k_v == 0.5
    u0, f0 = opt.u.copy(), opt.f.copy()
    x = opt.ask()
    trial_u = opt._trial_u.copy()
    # exactly 4 of 8 improve, the others get a worse cost
    costs = np.where(np.arange(8) < 4, f0 - 1.0, f0 + 1.0)
    opt.tell(costs)
    ps = 0.5
    assert opt.k_v == ps
    assert opt.sigma == pytest.approx(0.3 * math.exp((ps - 0.2) / 0.8), rel=1e-12)
    np.testing.assert_array_equal(opt.u[:4], trial_u[:4])
    np.testing.assert_array_equal(opt.u[4:], u0[4:])
    np.testing.assert_array_equal(opt.f, np.where(np.arange(8) < 4, costs, f0))
    np.testing.assert_allclose(opt.v[:4], trial_u[:4] - u0[:4])
    np.testing.assert_array_equal(opt.v[4:], 0.0)
    np.testing.assert_array_equal(opt._age, [0] * 4 + [1] * 4)
    np.testing.assert_allclose(x, opt._to_x(trial_u))
    # an equal cost is accepted (not worse) but is not a success
    opt.ask()
    t2 = opt._trial_u.copy()
    opt.tell(opt.f.copy())
    np.testing.assert_array_equal(opt.u, t2)
    assert opt.k_v == 0.0
    assert opt.sigma == pytest.approx(max(0.1, 0.3 * math.exp(0.3 / 0.8) * math.exp(-0.25)))


def test_mcss_sigma_is_kept_in_its_band():
    opt = _mcss_after_first()
    opt.sigma = 1.99
    opt.ask()
    opt.tell(opt.f - 1.0)  # all succeed: sigma grows by e^1 but stops at 2
    assert opt.sigma == 2.0
    opt.sigma = 0.101
    opt.ask()
    opt.tell(opt.f + 1.0)  # none succeed: sigma shrinks but stops at 0.1
    assert opt.sigma == 0.1


def test_mcss_reseeds_the_worst_quarter_after_a_stall():
    opt = ModifiedChargedSystemSearch([(-1, 1)] * 2, n_agents=8, max_iter=50, seed=1, stall=2)
    x = opt.ask()
    opt.tell(np.sum(x**2, axis=1))
    for _ in range(2):  # no improvement of the best for 2 iterations
        opt.ask()
        opt.tell(np.full(8, 100.0))
    assert opt._since_improve == 2 and opt.n_reseeds == 0
    opt.sigma = 1.0
    worst = np.argsort(opt.f, kind="stable")[-2:]
    opt.ask()
    assert opt.n_reseeds == 1 and opt.sigma == 0.3 and opt._since_improve == 0
    np.testing.assert_array_equal(np.flatnonzero(opt._forced), np.sort(worst))
    # forced points are accepted whatever their cost, and carry no velocity
    opt.tell(np.full(8, 1e9))
    np.testing.assert_array_equal(np.flatnonzero(opt.f == 1e9), np.sort(worst))
    np.testing.assert_array_equal(opt.v[worst], 0.0)


def test_mcss_trials_stay_in_the_unit_cube_and_the_memory_is_the_best_quarter():
    opt = ModifiedChargedSystemSearch([(-1, 1)] * 3, n_agents=8, max_iter=20, seed=2)
    seen = []
    while not opt.done:
        x = opt.ask()
        assert np.all((opt._trial_u >= 0) & (opt._trial_u <= 1))
        c = np.sum((x - 0.2) ** 2, axis=1)
        seen += list(c)
        opt.tell(c)
    np.testing.assert_allclose(np.sort(opt.mem_f), np.sort(seen)[:2])


def test_mcss_stuck_agents_restart_from_the_memory():
    opt = _mcss_after_first(n=8, seed=4)
    opt._age[:] = 0
    opt._age[3] = 21  # more than age_limit failures in a row
    opt.sigma = 0.0 + 1e-12  # agitation ~0: the trial is the memory member itself
    opt.ask()
    mem_u = (opt.mem_x - opt.lower) / opt.span
    assert np.min(np.max(np.abs(mem_u - opt._trial_u[3]), axis=1)) < 1e-9
    opt2 = _mcss_after_first(n=8, seed=4)
    opt2._age[:] = 0
    opt2._age[3] = 20  # not more than the limit: a force step
    opt2.sigma = 1e-12
    opt2.ask()
    assert np.min(np.max(np.abs(mem_u - opt2._trial_u[3]), axis=1)) > 1e-6


# ---------------------------------------------------------------- CMA-ES
@pytest.mark.parametrize("n,lam", [(2, 6), (5, 10), (10, 12)])
def test_cma_constants_are_those_of_hansens_table_1(n, lam):
    opt = CMAES([(0, 1)] * n, n_agents=lam)
    mu = lam // 2
    wp = np.array([math.log((lam + 1) / 2) - math.log(i) for i in range(1, lam + 1)])
    w = wp[:mu] / wp[:mu].sum()
    me = 1 / np.sum(w**2)
    assert opt.mu == mu
    np.testing.assert_allclose(opt.weights, w, rtol=1e-12)
    assert opt.mu_eff == pytest.approx(me, rel=1e-12)
    assert opt.c_sigma == pytest.approx((me + 2) / (n + me + 5), rel=1e-12)
    assert opt.d_sigma == pytest.approx(
        1 + 2 * max(0.0, math.sqrt((me - 1) / (n + 1)) - 1) + (me + 2) / (n + me + 5), rel=1e-12)
    assert opt.c_c == pytest.approx((4 + me / n) / (n + 4 + 2 * me / n), rel=1e-12)
    c1 = 2 / ((n + 1.3) ** 2 + me)
    cmu = min(1 - c1, 2 * (me - 2 + 1 / me) / ((n + 2) ** 2 + me))
    assert opt.c_1 == pytest.approx(c1, rel=1e-12)
    assert opt.c_mu == pytest.approx(cmu, rel=1e-12)
    assert opt.chi_n == pytest.approx(math.sqrt(n) * (1 - 1 / (4 * n) + 1 / (21 * n * n)),
                                      rel=1e-12)
    # active weights (eq. 53): the negative ones sum to -min(alpha_mu, alpha_mu_eff, alpha_posdef)
    neg = wp[mu:][wp[mu:] < 0]
    me_neg = neg.sum() ** 2 / np.sum(neg**2)
    alpha = min(1 + c1 / cmu, 1 + 2 * me_neg / (me + 2), (1 - c1 - cmu) / (n * cmu))
    np.testing.assert_allclose(opt.c_weights[:mu], w, rtol=1e-12)
    np.testing.assert_allclose(opt.c_weights[mu:], alpha * neg / np.abs(neg).sum(), rtol=1e-12)
    assert opt.c_weights[mu:].sum() == pytest.approx(-alpha, rel=1e-12)
    passive = CMAES([(0, 1)] * n, n_agents=lam, active=False)
    np.testing.assert_allclose(passive.c_weights, w, rtol=1e-12)


def test_cma_start_and_validation():
    opt = CMAES([(0, 2), (-1, 1)], n_agents=6, x0=[1.5, 0.0], sigma0=0.1, seed=0)
    np.testing.assert_allclose(opt.mean, [0.75, 0.5])
    assert opt.sigma == 0.1 and opt.generation == 0 and opt.restarts == 0
    np.testing.assert_array_equal(opt.C, np.eye(2))
    np.testing.assert_array_equal(opt.p_sigma, 0.0)
    free = CMAES([(0, 1)] * 3, n_agents=6, seed=1)
    assert np.all((free.mean >= 0.1) & (free.mean <= 0.9))
    assert (free.sigma0, free.tol_x, free.restart, free.active) == (0.2, 1e-11, True, True)
    for bad in (0.0, -1.0, np.inf, np.nan):
        with pytest.raises(ValueError, match=f"sigma0={bad!r} must be a finite number > 0"):
            CMAES([(0, 1)], sigma0=bad)
        with pytest.raises(ValueError, match=f"tol_x={bad!r} must be a finite number > 0"):
            CMAES([(0, 1)], tol_x=bad)
    for bad in ([2.0, 0.0], [0.5], [-0.1, 0.0]):
        with pytest.raises(ValueError, match=r"x0=.* must have shape \(2,\) and lie in the box"):
            CMAES([(0, 1), (-1, 1)], x0=bad)
    CMAES([(0, 1), (-1, 1)], x0=[0.0, 1.0])  # on the bounds is inside


def test_cma_samples_are_reflected_into_the_box():
    opt = CMAES([(0, 1)] * 2, n_agents=200, sigma0=3.0, seed=0)
    x = opt.ask()
    assert np.all((x >= 0) & (x <= 1))
    np.testing.assert_allclose(x, reflect_unit(opt.mean + opt.sigma * opt._y), atol=1e-15)
    assert np.all(np.abs(reflect_unit(np.array([0.3, 2.3, -1.7])) - 0.3) < 1e-12)


def test_cma_one_generation_moves_the_mean_to_the_weighted_best():
    opt = CMAES([(0, 1)] * 2, n_agents=6, sigma0=0.1, seed=0, x0=[0.5, 0.5])
    x = opt.ask()
    y = opt._y.copy()
    costs = np.array([5.0, 1.0, 4.0, 0.0, 3.0, 2.0])
    opt.tell(costs)
    order = np.argsort(costs)
    expect = 0.5 + 0.1 * (opt.weights @ y[order[:3]])
    np.testing.assert_allclose(opt.mean, expect, rtol=1e-12)
    assert opt.generation == 1
    # C stays symmetric positive definite and B, D are its eigen-decomposition
    np.testing.assert_allclose(opt.C, opt.C.T, atol=1e-15)
    np.testing.assert_allclose(opt.B @ np.diag(opt.D**2) @ opt.B.T, opt.C, atol=1e-12)
    assert x.shape == (6, 2)


def test_cma_restarts_on_flat_costs_only_when_enabled():
    opt = CMAES([(0, 1)] * 2, n_agents=6, seed=0)
    opt.ask()
    opt.tell(np.ones(6))
    assert opt.restarts == 1 and opt.sigma == 0.2 and opt.generation == 0
    np.testing.assert_array_equal(opt.C, np.eye(2))
    off = CMAES([(0, 1)] * 2, n_agents=6, seed=0, restart=False)
    off.ask()
    off.tell(np.ones(6))
    assert off.restarts == 0 and off.generation == 1


def test_cma_restart_criteria():
    opt = CMAES([(0, 1)] * 2, n_agents=6, seed=0, tol_x=1e-3)
    spread = np.arange(6.0)
    assert not opt._should_restart(spread)
    assert opt._should_restart(np.ones(6))  # flat
    partial = np.array([1.0, 1.0, np.inf, 1.0, 1.0, 1.0])
    assert not opt._should_restart(partial)  # not all finite: not "flat"
    opt.sigma = 1e-4  # sigma * max D < tol_x
    assert opt._should_restart(spread)
    opt.sigma = 0.2
    opt.D = np.array([1.0, 1e-8])  # condition 1e16 > 1e14
    assert opt._should_restart(spread)
    opt.D = np.array([1.0, 1e-6])  # condition 1e12
    assert not opt._should_restart(spread)
    opt.sigma = np.inf
    assert opt._should_restart(spread)


# ---------------------------------------------------------------- DE
def test_latin_hypercube_has_one_point_per_stratum_and_axis():
    lower, upper = np.array([-1.0, 0.0, 10.0]), np.array([1.0, 5.0, 11.0])
    x = latin_hypercube(10, lower, upper, np.random.default_rng(0))
    assert x.shape == (10, 3)
    u = (x - lower) / (upper - lower)
    for k in range(3):
        assert sorted(np.floor(u[:, k] * 10).astype(int)) == list(range(10))


def test_de_budget_history_and_validation():
    calls = []

    def f(x):
        calls.append(x.shape[0])
        return np.sum(x**2, axis=1)

    res = run_de(f, [(-1, 1)] * 2, n_agents=6, generations=5, seed=0)
    assert res.nfev == 30 == sum(calls) and res.nit == 5 and res.method == "de"
    assert all(c == 6 for c in calls)
    assert len(res.history) == 5 and all(np.diff(res.history) <= 0)
    assert res.fun == res.history[-1] == pytest.approx(np.sum(res.x**2))
    assert res.message == "maximum number of iterations or evaluations reached"
    stop = run_de(f, [(-1, 1)] * 2, n_agents=6, generations=5, seed=0,
                  callback=lambda k, x, fx: k == 2)
    assert stop.nit == 2 and stop.message == "stopped by callback"
    for bad, match in ((4, "n_agents=4: differential evolution needs >= 5"),
                       (5.5, "n_agents=5.5: differential evolution needs >= 5")):
        with pytest.raises(ValueError, match=match):
            run_de(f, [(-1, 1)], n_agents=bad, generations=2)
    for bad in (0, 2.5):
        with pytest.raises(ValueError, match=f"generations={bad!r} must be an integer >= 1"):
            run_de(f, [(-1, 1)], n_agents=5, generations=bad)
    one = run_de(f, [(-1, 1)], n_agents=5, generations=1, seed=0)
    assert one.nfev == 5 and one.nit == 1


def test_de_treats_non_finite_costs_as_worst():
    res = run_de(lambda x: np.where(x[:, 0] > 0, np.nan, np.sum(x**2, axis=1)),
                 [(-1, 1)] * 2, n_agents=6, generations=4, seed=1)
    assert res.x[0] <= 0 and np.isfinite(res.fun)


# ---------------------------------------------------------------- minimize
def test_method_names():
    assert METHOD_NAMES == ("mcss", "css", "cma", "de")
    assert set(METHODS) == {"css", "mcss", "cma"}
    assert check_method_name("MCSS") == "mcss" and check_method_name("De") == "de"
    for bad in ("pso", 3, None):
        with pytest.raises(ValueError, match=f"method={bad!r} unknown; choose one of "
                                             r"\['mcss', 'css', 'cma', 'de'\]"):
            check_method_name(bad)
    with pytest.raises(ValueError, match=r"method='DE' has no ask/tell optimizer .*"
                                         r"\['cma', 'css', 'mcss'\]"):
        make_optimizer([(0, 1)], method="DE")
    opt = make_optimizer([(0, 1)], method="CMA", n_agents=6, max_iter=3, seed=0, sigma0=0.3)
    assert isinstance(opt, CMAES) and opt.sigma0 == 0.3 and opt.total_iter == 3


def test_run_batches_budget_for_every_method():
    for m in METHOD_NAMES:
        res = run_batches(lambda x: np.sum(x**2, axis=1), [(-1, 1)] * 2, method=m, n_agents=6,
                          max_iter=10, max_nfev=25, seed=0)
        assert res.nfev == 24 and res.nit == 4, m
        assert res.message == "maximum number of iterations or evaluations reached"
        res = run_batches(lambda x: np.sum(x**2, axis=1), [(-1, 1)] * 2, method=m, n_agents=6,
                          max_iter=3, seed=0, callback=lambda k, x, f: k == 2)
        assert res.nit == 2 and res.message == "stopped by callback", m


def test_run_batches_validates_de_budgets():
    f = lambda x: np.zeros(len(x))  # noqa: E731
    for bad in (3, 6.5):
        with pytest.raises(ValueError, match=f"max_nfev={bad!r} must be an integer >= "
                                             "n_agents=6"):
            run_batches(f, [(0, 1)], method="de", n_agents=6, max_nfev=bad)
    for bad in (0, 1.5):
        with pytest.raises(ValueError, match=f"max_iter={bad!r} must be an integer >= 1"):
            run_batches(f, [(0, 1)], method="de", n_agents=6, max_iter=bad)
    res = run_batches(f, [(0, 1)], method="de", n_agents=6, max_iter=5, max_nfev=6)
    assert res.nfev == 6


def test_minimize_converts_costs_and_validates_workers():
    assert _as_float(np.array([[2.5]])) == 2.5
    assert math.isnan(_as_float("abc")) and math.isnan(_as_float([1.0, 2.0]))
    assert math.isnan(_as_float(None))
    res = minimize(lambda x: "bad" if x[0] > 0 else float(x[0] ** 2), [(-1, 1)], method="css",
                   n_agents=6, max_iter=3, seed=0)
    assert res.x[0] <= 0 and np.isfinite(res.fun)
    vec = minimize(lambda X: np.sum(X**2, axis=1), [(-1, 1)] * 2, n_agents=6, max_iter=3,
                   seed=0, vectorized=True)
    ser = minimize(lambda x: float(np.sum(x**2)), [(-1, 1)] * 2, n_agents=6, max_iter=3, seed=0)
    assert vec.history == ser.history
    for bad in (0, 1.5, -1):
        with pytest.raises(ValueError, match=f"workers={bad!r} must be an integer >= 1"):
            minimize(sphere, [(0, 1)], workers=bad)
    with pytest.raises(ValueError, match="vectorized=True cannot be combined with workers > 1"):
        minimize(sphere, [(0, 1)], workers=2, vectorized=True)
    with pytest.raises(ValueError, match="method='nm' unknown"):
        minimize(sphere, [(0, 1)], method="nm")


# ---------------------------------------------------------------- second round (survivors)
def test_cma_first_covariance_update_follows_the_tutorial():
    # Hansen (2016) eqs. 45-47 from C = I, p_c = p_sigma = 0; C^(-1/2) y = y for C = I
    n, lam = 3, 8
    opt = CMAES([(0, 1)] * n, n_agents=lam, sigma0=0.2, seed=5, x0=[0.5] * n)
    opt.ask()
    y = opt._y.copy()
    costs = np.array([3.0, 1.0, 7.0, 0.5, 2.0, 6.0, 4.0, 5.0])
    opt.tell(costs)
    ys = y[np.argsort(costs)]
    mu = lam // 2
    y_w = opt.weights @ ys[:mu]
    cs, cc, c1, cmu, me = opt.c_sigma, opt.c_c, opt.c_1, opt.c_mu, opt.mu_eff
    p_sigma = math.sqrt(cs * (2 - cs) * me) * y_w
    np.testing.assert_allclose(opt.p_sigma, p_sigma, rtol=1e-12)
    h = np.linalg.norm(p_sigma) / math.sqrt(1 - (1 - cs) ** 2) < (1.4 + 2 / (n + 1)) * opt.chi_n
    p_c = h * math.sqrt(cc * (2 - cc) * me) * y_w
    np.testing.assert_allclose(opt.p_c, p_c, rtol=1e-12)
    w = opt.c_weights.copy()
    w[mu:] *= n / np.sum(ys[mu:] ** 2, axis=1)
    rank_mu = sum(wi * np.outer(yi, yi) for wi, yi in zip(w, ys, strict=True))
    delta = (1 - h) * cc * (2 - cc)
    C = ((1 + c1 * delta - c1 - cmu * opt.c_weights.sum()) * np.eye(n)
         + c1 * np.outer(p_c, p_c) + cmu * rank_mu)
    np.testing.assert_allclose(opt.C, C, rtol=1e-10, atol=1e-14)
    sigma = 0.2 * math.exp(min(1.0, cs / opt.d_sigma * (np.linalg.norm(p_sigma) / opt.chi_n - 1)))
    assert opt.sigma == pytest.approx(sigma, rel=1e-12)


def test_cma_step_size_change_is_capped_at_e_per_generation():
    opt = CMAES([(0, 1)] * 2, n_agents=6, sigma0=0.2, seed=0, restart=False)
    opt.ask()
    opt.p_sigma = np.full(2, 1e6)  # an absurd path length: the exponent is capped at 1
    opt.tell(np.arange(6.0))
    assert opt.sigma == pytest.approx(0.2 * math.e, rel=1e-12)


def test_css_equal_cost_threshold_is_relative_to_one_for_small_costs():
    opt = ChargedSystemSearch([(0, 1)], n_agents=4)
    # spread 1.5e-12 around 0: above 1e-12 * max(1, |f_best|), so charges are linear
    q = opt._charges(np.array([0.0, 1.5e-12, 0.75e-12, 1.5e-12]))
    # (the denominator carries its own 1e-12, so the best gets 0.6 here, the worst 0)
    assert q[1] == 0.0 and q[3] == 0.0 and q[0] > q[2] > 0.0


def test_de_callback_sees_the_best_point_and_the_strategy_is_forwarded():
    seen = []
    res = run_de(lambda x: np.sum(x**2, axis=1), [(-1, 1)] * 2, n_agents=6, generations=3,
                 seed=0, callback=lambda k, x, f: seen.append((k, x, f)))
    assert [s[0] for s in seen] == [1, 2, 3]
    for _, x, f in seen:
        assert isinstance(x, np.ndarray) and x.shape == (2,)
        assert f == pytest.approx(np.sum(x**2))
    np.testing.assert_array_equal(seen[-1][1], res.x)
    other = run_de(lambda x: np.sum(x**2, axis=1), [(-1, 1)] * 2, n_agents=6, generations=3,
                   seed=0, strategy="rand1exp")
    assert other.history != res.history


def test_sanitize_costs_turns_missing_values_into_the_worst():
    np.testing.assert_array_equal(sanitize_costs([1.0, None, 2], 3), [1.0, np.inf, 2.0])


def test_protocol_message_and_defaults():
    opt = make_optimizer([(0, 1)])
    assert isinstance(opt, ModifiedChargedSystemSearch)
    assert (opt.n_agents, opt.max_iter, opt.max_nfev) == (20, 100, None)
    with pytest.raises(RuntimeError, match=r"^tell\(\) called without a pending ask\(\)$"):
        opt.tell(np.zeros(20))
    assert opt.result().message == "" and opt.result().method == "mcss"
    res = minimize(lambda X: np.sum(X**2, axis=1), [(-1, 1)], vectorized=True, seed=0)
    assert (res.nit, res.nfev, res.method) == (100, 2000, "mcss")


def test_cma_stalls_the_rank_one_path_when_the_step_path_is_long():
    # h_sigma = 0 when |p_sigma| / sqrt(1 - (1 - c_s)^(2g)) >= (1.4 + 2 / (n + 1)) chi_n:
    # then p_c = (1 - c_c) p_c = 0 from a zero start
    n = 3
    opt = CMAES([(0, 1)] * n, n_agents=8, sigma0=0.2, seed=0, restart=False)
    opt.ask()
    cs = opt.c_sigma
    target = 4.0 * opt.chi_n * math.sqrt(1 - (1 - cs) ** 2)  # between 1.9 and 9.4 chi_n
    opt.p_sigma = np.array([target / (1 - cs), 0.0, 0.0])
    opt.tell(np.arange(8.0))
    ratio = np.linalg.norm(opt.p_sigma) / math.sqrt(1 - (1 - cs) ** 2) / opt.chi_n
    assert 1.4 + 2 / (n + 1) < ratio < 1.4 + 2 * (n + 1)
    np.testing.assert_array_equal(opt.p_c, 0.0)


class _FixedRng:
    """Stands in for the generator in one MCSS proposal: every draw a known value."""

    def __init__(self, n, d):
        self.n, self.d = n, d

    def random(self, size=None):
        return np.full(size, 0.999) if size == (self.n, self.n) else np.full(size, 0.5)

    def uniform(self, low, high, size):
        return np.full(size, 1.5)

    def integers(self, low, high, size):
        return np.arange(size) % high if low == 0 else np.ones(size, dtype=int)


def test_mcss_proposal_follows_the_documented_move():
    # rules 1-5 and 8 of the class docstring with every random draw fixed
    n, d = 5, 2
    opt = ModifiedChargedSystemSearch([(0, 1)] * d, n_agents=n, max_iter=10, seed=0)
    opt.ask()
    opt.tell(np.zeros(n))  # initial population accepted
    rng = np.random.default_rng(3)
    opt.u = rng.uniform(0.2, 0.8, (n, d))
    opt.f = np.array([3.0, 1.0, 4.0, 0.5, 2.0])
    opt.v = rng.uniform(-0.05, 0.05, (n, d))
    opt.k_v, opt.sigma = 0.4, 0.3
    opt.rng = _FixedRng(n, d)
    opt.ask()
    u, t = opt.u, opt.progress()
    ranks = np.argsort(np.argsort(opt.f, kind="stable"), kind="stable").astype(float)
    q = 1 - ranks / (n - 1)
    c = 0.5 + ranks / (n - 1)
    a = 0.2 * (1e-3 / 0.2) ** t
    expect = np.empty((n, d))
    for j in range(n):
        acc, wsum = np.zeros(d), 0.0
        for i in range(n):
            # i pulls j if better; a worse i pulls with rank_j / (rank_i - rank_j) > 0.999
            if i == j or not (ranks[i] < ranks[j] or (ranks[i] > ranks[j] and
                                                     ranks[j] / (ranks[i] - ranks[j]) > 0.999)):
                continue
            r = np.linalg.norm(u[i] - u[j]) / np.sqrt(d)
            w = q[i] * (r / a**3 if r < a else 1 / r**2)
            acc += w * (u[i] - u[j])
            wsum += w
        acc = acc / wsum if wsum > 0 else acc
        r1, r2 = j % n, (j % n + 1) % n
        expect[j] = (u[j] + 0.5 * (1 + t) * c[j] * 1.5 * acc + 0.4 * 0.5 * opt.v[j]
                     + 0.3 * (u[r1] - u[r2]))
    expect = np.where(expect < 0, 0.5 * u, expect)
    expect = np.where(expect > 1, 0.5 * (u + 1), expect)
    np.testing.assert_allclose(opt._trial_u, expect, rtol=1e-12, atol=1e-15)
