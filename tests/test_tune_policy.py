"""Controller-gain tuning (tune_policy), its gains file and the ``tune-policy`` command."""

from __future__ import annotations

import argparse
import dataclasses
import json
import math

import numpy as np
import pytest

from ntsmc_gym.apps.commands import tune_policy as cmd
from ntsmc_gym.apps.errors import UserError
from ntsmc_gym.apps.tuning import (
    FAILED_EPISODE_COST,
    GAINS_FORMAT,
    SEARCH_SPACES,
    PolicyTuningConfig,
    PolicyTuningCost,
    default_params,
    load_gains,
    read_gains,
    save_gains,
    tune_policy,
)
from ntsmc_gym.apps.tuning.policy import UNTUNABLE
from ntsmc_gym.policies import POLICIES, make_policy
from ntsmc_gym.rollout import make_env, rollout

TINY = dict(scenario="full", observer="adaptive", seeds=(1000,), episode_seconds=0.3)


def independent_cost(policy: str, params: dict, seeds=(1000,), seconds=0.3,
                     weight: float = 1e-4) -> float:
    """Mean of RMSE + λ·chattering/τmax recomputed from scratch (fresh env, plain rollout,
    the metric written out by hand)."""
    env = make_env("puma560", "full", "adaptive", episode_seconds=seconds)
    try:
        costs = []
        for seed in seeds:
            tr = rollout(env, make_policy(policy, env, **params), seed)
            assert not tr.terminated
            rough = np.mean(np.abs(np.diff(tr.tau, axis=0)).sum(axis=0)
                            / (tr.torque_limits * tr.tau.shape[0] * tr.dt))
            costs.append(float(np.sqrt(np.mean((tr.q - tr.q_ref) ** 2))) + weight * rough)
    finally:
        env.close()
    return float(np.mean(costs))


def test_every_policy_has_a_search_space_over_its_config() -> None:
    assert set(SEARCH_SPACES) == set(POLICIES) - set(UNTUNABLE)
    for name, space in SEARCH_SPACES.items():
        cls, fixed = POLICIES[name]
        fields = {f.name for f in dataclasses.fields(cls.config_class)}
        assert 2 <= len(space) <= 5
        defaults = default_params(name)
        for g in space:
            assert g.field in fields and g.field not in fixed, (name, g.field)
            assert 0 < g.low < defaults[g.field] < g.high, (name, g.field)  # default inside
            lo, hi = g.bounds()
            assert g.value(lo) == pytest.approx(g.low) and g.value(hi) == pytest.approx(g.high)
            if g.log:
                assert g.value(0.5 * (lo + hi)) == pytest.approx(math.sqrt(g.low * g.high))


@pytest.fixture(scope="module")
def tuned(tmp_path_factory):
    out = tmp_path_factory.mktemp("gains") / "gains.json"
    res = tune_policy(policy="ctc", budget=8, progress=False, out=out, **TINY)
    return res, out


def test_tiny_run_improves_on_the_defaults_and_is_reproducible(tuned) -> None:
    res, out = tuned
    assert res.optimizer.nfev == 8
    # strictly better on the training seeds: the defaults are kept only if nothing beats them,
    # so <= alone could not fail; CTC's default ω = 30 rad/s is far from the optimum on full
    assert res.cost < 0.9 * res.default_cost
    assert res.default_cost == pytest.approx(independent_cost("ctc", default_params("ctc")),
                                             rel=1e-12)
    # the file's gains give the file's cost in an independent rollout
    name, params = load_gains(out)
    assert name == "ctc" and params == res.params
    assert independent_cost(name, params) == pytest.approx(res.cost, rel=1e-12)
    data = read_gains(out)
    assert data["format"] == GAINS_FORMAT and data["seeds"] == [1000]
    assert data["budget"] == 8 and data["method"] == "mcss" and data["observer"] == "adaptive"
    assert data["default_cost"] == res.default_cost and data["cost"] == res.cost
    space = {g.field: g for g in SEARCH_SPACES["ctc"]}
    for key, value in params.items():
        assert space[key].low <= value <= space[key].high


@pytest.mark.slow
def test_parallel_policy_tuning_identical_to_serial(tuned) -> None:
    res, _ = tuned
    # one population of the same 4 candidates (same optimizer seed), 2 per worker process
    parallel = tune_policy(policy="ctc", budget=4, progress=False, workers=2, **TINY)
    assert parallel.optimizer.nfev == 4 and res.optimizer.nit == 2
    assert parallel.optimizer.history[0] == res.optimizer.history[0]
    assert parallel.default_cost == res.default_cost


def test_terminated_episode_gets_the_penalty(monkeypatch) -> None:
    cost = PolicyTuningCost(PolicyTuningConfig(policy="pd", **TINY))
    real = rollout

    def terminating(env, predictor, seed, **kw):
        tr = real(env, predictor, seed, **kw)
        tr.terminated = True
        return tr

    monkeypatch.setattr("ntsmc_gym.apps.tuning.policy.rollout", terminating)
    assert cost.evaluate(default_params("pd")) == FAILED_EPISODE_COST
    monkeypatch.undo()
    assert cost.evaluate(default_params("pd")) < 0.1


def _good() -> dict:
    return {"format": GAINS_FORMAT, "policy": "ntsmc", "params": {"beta": 12.0, "k": 50},
            "cost": 0.01, "seeds": [1000], "scenario": "full", "observer": "adaptive",
            "robot": "puma560", "budget": 60, "method": "mcss", "optimizer_seed": 0}


@pytest.mark.parametrize("change, message", [
    (lambda d: d.pop("cost"), "missing key.*'cost'"),
    (lambda d: d.update(colour="red"), "unknown key.*'colour'"),
    (lambda d: d.update(policy="lqr"), "'policy' is 'lqr'"),
    (lambda d: d.update(format="v0"), "'format'"),
    (lambda d: d["params"].update(gamma=1.0), r"params\['gamma'\] is not a tunable field"),
    (lambda d: d["params"].update(switching="sat"), r"params\['switching'\] is not a tunable"),
    (lambda d: d["params"].update(beta="12"), r"params\['beta'\].*finite number"),
    (lambda d: d["params"].update(p=5.0), r"params\['p'\].*integer"),
    (lambda d: d.update(seeds=[-1]), "'seeds' must be a non-empty list of integers >= 0"),
    (lambda d: d.update(budget=True), "'budget' must be an integer"),
])
def test_bad_gains_files_fail_with_the_key_named(change, message, tmp_path) -> None:
    data = _good()
    change(data)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    with pytest.raises(ValueError, match=message):
        load_gains(path)


def test_gains_file_strictness(tmp_path) -> None:
    ok = tmp_path / "ok.json"
    save_gains(ok, {k: v for k, v in _good().items() if k != "format"})
    assert load_gains(ok) == ("ntsmc", {"beta": 12.0, "k": 50})
    nan = tmp_path / "nan.json"
    nan.write_text(ok.read_text().replace("0.01", "NaN"))
    with pytest.raises(ValueError, match="NaN"):
        load_gains(nan)
    code = tmp_path / "code.json"
    code.write_text("__import__('os').system('echo hi')")
    with pytest.raises(ValueError, match="not a valid gains JSON"):
        load_gains(code)
    with pytest.raises(FileNotFoundError, match="gains file not found"):
        load_gains(tmp_path / "missing.json")
    with pytest.raises(ValueError, match="'cost' must be a finite number"):
        save_gains(tmp_path / "never.json", {**_good(), "cost": float("inf")})
    assert not (tmp_path / "never.json").exists()


def parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    cmd.add_arguments(parser)
    return parser.parse_args(argv)


def test_tune_policy_command(tmp_path, capsys) -> None:
    out = tmp_path / "pd.json"
    args = parse(["--policy", "pd", "--budget", "4", "--episode-seeds", "1000", "--episode-seconds",
                  "0.2", "--method", "css", "--out", str(out), "--no-progress"])
    assert cmd.run(args) == 0
    printed = capsys.readouterr().out
    assert "RMSE + λ·chattering/τmax" in printed and f"wrote {out}" in printed
    assert read_gains(out)["chattering_weight"] == 1e-4
    data = read_gains(out)
    assert data["policy"] == "pd" and data["method"] == "css" and data["nfev"] == 4
    assert set(data["params"]) == {"omega", "zeta"}


@pytest.mark.parametrize("argv, message", [
    (["--policy", "lqr"], "unknown policy 'lqr'"),
    (["--policy", "ctc", "--observer", "none"], "needs joint velocities"),
    (["--policy", "ctc", "--observer", "magic"], "unknown observer"),
    (["--policy", "ctc", "--scenario", "windy"], "unknown scenario"),
    (["--policy", "ctc", "--episode-seeds", "1,1"], "distinct"),
])
def test_tune_policy_command_rejects_bad_input_before_work(argv, message, tmp_path) -> None:
    out = tmp_path / "never.json"
    with pytest.raises(UserError, match=message):
        cmd.run(parse([*argv, "--out", str(out), "--no-progress"]))
    assert not out.exists()


@pytest.mark.parametrize("argv", [["--episode-seeds", "1,x"], ["--episode-seeds", "-3"],
                                  ["--workers", "0"],
                                  ["--episode-seconds", "-1"], ["--method", "nelder-mead"],
                                  ["--budget", "3"]])
def test_syntax_errors_exit_2(argv) -> None:
    with pytest.raises(SystemExit) as exc:
        parse(["--policy", "ctc", *argv])
    assert exc.value.code == 2


def test_seed_lists() -> None:
    args = parse(["--policy", "ctc", "--episode-seeds", "5-7", "9"])
    assert args.episode_seeds == [(5, 6, 7), (9,)]
