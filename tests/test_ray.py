"""``--backend ray``: identical results to serial, clear errors, faults, the Ray Tune searcher.

Every Ray test shares one local Ray of 2 CPUs (the session fixture ``ray_local``); the
backend reuses it instead of starting its own.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from ntsmc_gym.apps.cli import main
from ntsmc_gym.apps.jobs import check_backend, make_pool, run_jobs
from ntsmc_gym.apps.ray_backend import RayPool, TaskFailed, check_address, describe_task
from ntsmc_gym.apps.tuning.search import population_search

TINY_COMPARE = ["compare", "--scenarios", "full", "--policies", "pd,nn-ntsmc", "--episodes", "2",
                "--episode-seconds", "0.5"]


@pytest.fixture
def ray(ray_local):
    """The session's Ray, with this module's helpers shipped to the workers by value (the
    test directory is not on a worker's ``sys.path``)."""
    ray_local.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    return ray_local


@dataclass(frozen=True)
class FakeEpisode:
    """A task shaped like an ``EpisodeTask``: what the failure report names."""

    policy: str
    scenario: str
    seed: int
    log: str = ""


def _square_or_raise(task: FakeEpisode) -> int:
    """Raises for seed 7 (every attempt), appending one line per attempt to ``task.log``."""
    if task.log:
        with open(task.log, "a") as f:
            f.write(f"{task.seed}\n")
    if task.seed == 7:
        raise ValueError(f"bad episode {task.seed}")
    return task.seed ** 2


def _fails_once(task: FakeEpisode) -> int:
    """Raises on its first attempt only (the attempts are counted in ``task.log``)."""
    log = Path(task.log)
    attempts = len(log.read_text().splitlines()) if log.exists() else 0
    log.write_text("x\n" * (attempts + 1))
    if attempts == 0:
        raise RuntimeError("transient failure")
    return task.seed


def _sleep_then_mark(task: FakeEpisode) -> int:
    if task.seed > 0:
        time.sleep(2.0)
        Path(task.log, f"done_{task.seed}").write_text("finished\n")
    return task.seed


def _sphere(x: np.ndarray) -> float:
    return float(np.sum((np.asarray(x) - 0.3) ** 2))


# ------------------------------------------------------------------ no Ray needed
def test_backend_ray_without_ray_says_how_to_install(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` now raises ImportError
    rc = main([*TINY_COMPARE, "--backend", "ray", "--out", str(tmp_path / "c")])
    err = capsys.readouterr().err
    assert rc == 2 and "pip install -e .[ray]" in err and "Traceback" not in err
    assert not (tmp_path / "c").exists()
    for argv in (["tune-ukf", "--out", str(tmp_path / "t.json")],
                 ["train", "--algo", "ppo", "--timesteps", "8", "--out", str(tmp_path / "r"),
                  "--seeds", "0,1"]):
        assert main([*argv, "--backend", "ray"]) == 2
        assert "pip install -e .[ray]" in capsys.readouterr().err


@pytest.mark.parametrize("argv, message", [
    (["--address", "auto"], "needs backend 'ray'"),
    (["--backend", "ray", "--address", "nohost"], "'nohost'"),
    (["--backend", "ray", "--address", "ray://head:99999"], "ray://head:99999"),
])
def test_bad_backend_options_exit_2_before_work(argv, message, tmp_path, capsys):
    assert main([*TINY_COMPARE, "--out", str(tmp_path / "c"), *argv]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "c").exists()


def test_backend_checks_and_task_descriptions():
    assert check_backend("local") == ("local", None)
    assert check_backend("ray", "ray://head:10001") == ("ray", "ray://head:10001")
    assert check_address("10.0.0.1:6379") == "10.0.0.1:6379"
    with pytest.raises(ValueError, match="'dask'"):
        check_backend("dask")
    with pytest.raises(ValueError, match="workers"):
        RayPool(workers=0)
    assert describe_task(FakeEpisode("pd", "full", 3)) == "(policy='pd', scenario='full', seed=3)"
    assert describe_task(np.arange(2)) == "array([0, 1])"


def test_train_seeds_are_checked_before_any_training(tmp_path, capsys):
    base = ["train", "--algo", "ppo", "--timesteps", "8", "--out", str(tmp_path / "r")]
    assert main([*base, "--seeds", "1,1"]) == 2
    assert "repeated seeds" in capsys.readouterr().err
    assert main([*base, "--seeds", "0,1", "--resume", str(tmp_path / "x.zip")]) == 2
    assert "resume" in capsys.readouterr().err
    assert main([*base, "--backend", "ray"]) == 2  # one run per seed: --seeds is needed
    assert "--seeds" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


# ------------------------------------------------------------------ on the session's Ray
@pytest.mark.slow  # starts the session's Ray (~10 s) and runs tasks on it
def test_ray_pool_keeps_task_order_and_reports_progress(ray):
    tasks = [FakeEpisode("pd", "full", s) for s in range(7)]  # seed 7 would raise
    seen: list[tuple[int, int]] = []
    with make_pool(2, "ray") as pool:
        out = pool.map(_square_or_raise, tasks, progress=lambda d, t: seen.append((d, t)))
        again = pool.map(_square_or_raise, tasks[:3])  # the same pool, the callable reused
    assert out == [s * s for s in range(7)] == run_jobs(_square_or_raise, tasks)
    assert again == [0, 1, 4]
    assert seen[-1] == (7, 7) and all(a[0] < b[0] for a, b in zip(seen, seen[1:], strict=False))
    assert ray.is_initialized()  # a Ray the pool did not start is left running


@pytest.mark.slow  # starts the session's Ray (~10 s) and runs tasks on it
def test_failed_task_is_retried_once_then_reported_with_its_seed(ray, tmp_path):
    log = tmp_path / "attempts.txt"
    tasks = [FakeEpisode("nn-ntsmc", "noise", s, str(log)) for s in (5, 7)]
    with pytest.raises(TaskFailed, match=r"policy='nn-ntsmc', scenario='noise', seed=7") as exc:
        run_jobs(_square_or_raise, tasks, backend="ray")
    assert isinstance(exc.value.__cause__, ValueError) and "bad episode 7" in str(exc.value)
    assert log.read_text().splitlines().count("7") == 2  # the first attempt and one retry
    flaky = FakeEpisode("pd", "full", 4, str(tmp_path / "flaky.txt"))
    assert run_jobs(_fails_once, [flaky], backend="ray") == [4]  # the retry succeeded


@pytest.mark.slow  # starts the session's Ray (~10 s) and runs tasks on it
def test_episode_that_raises_is_reported_with_policy_scenario_seed(ray, tmp_path):
    from ntsmc_gym.apps.evaluation.episodes import EpisodeTask, EvalSettings, run_tasks
    from ntsmc_gym.apps.evaluation.resolved import ResolvedPolicy

    missing = str(tmp_path / "no_such_model.zip")
    # resolved in the parent (the file was there then); gone when the task runs
    cell = ResolvedPolicy(missing, "no_such_model", "checkpoint", "RL checkpoint", "nominal",
                          gains_source="checkpoint", checkpoint=missing)
    task = EpisodeTask(cell, "nominal", 11, EvalSettings(episode_seconds=0.1))
    with pytest.raises(TaskFailed, match=r"scenario='nominal', seeds=\(11,\)") as exc:
        run_tasks([task], backend="ray")
    assert "no_such_model.zip" in str(exc.value)


@pytest.mark.slow  # starts the session's Ray (~10 s) and runs tasks on it
def test_ctrl_c_cancels_the_outstanding_tasks(ray, tmp_path):
    tasks = [FakeEpisode("pd", "full", s, str(tmp_path)) for s in range(4)]

    def interrupt(done: int, total: int) -> None:
        raise KeyboardInterrupt

    t0 = time.perf_counter()
    with pytest.raises(KeyboardInterrupt), RayPool() as pool:
        pool.map(_sleep_then_mark, tasks, progress=interrupt)
    assert time.perf_counter() - t0 < 4.0
    time.sleep(max(0.0, 2.5 - (time.perf_counter() - t0)))
    assert not list(tmp_path.glob("done_*"))  # no cancelled task ran to its end


@pytest.mark.slow  # starts the session's Ray (~10 s) and runs tasks on it
def test_population_search_on_ray_equals_local(ray):
    kw = dict(bounds=[(-1.0, 1.0)] * 3, budget=24, n_agents=6, seed=3, progress=False)
    local = population_search(_sphere, workers=1, **kw)
    remote = population_search(_sphere, workers=2, backend="ray", **kw)
    assert remote.nfev == local.nfev == 24
    assert remote.fun == local.fun and remote.history == local.history
    np.testing.assert_array_equal(remote.x, local.x)


@pytest.mark.slow  # starts the session's Ray (~10 s) and runs tasks on it
def test_compare_on_ray_matches_one_worker(ray, tmp_path, capsys):
    rows = {}
    for name, extra in (("serial", ["--workers", "1"]), ("ray", ["--backend", "ray"])):
        assert main([*TINY_COMPARE, "--out", str(tmp_path / name), *extra]) == 0
        rows[name] = json.loads((tmp_path / name / "results.json").read_text())["rows"]
    assert len(rows["serial"]) == len(rows["ray"]) == 4
    for a, b in zip(rows["serial"], rows["ray"], strict=True):
        assert a.keys() == b.keys()
        for key in a.keys() - {"step_time_us"}:
            if isinstance(a[key], float):
                assert b[key] == pytest.approx(a[key], abs=1e-12, rel=0), key
            elif isinstance(a[key], list):
                np.testing.assert_allclose(b[key], a[key], atol=1e-12, rtol=0)
            else:
                assert b[key] == a[key], key


@pytest.mark.slow  # starts the session's Ray (~10 s) and runs tasks on it
def test_tune_ukf_on_ray_writes_its_json(ray, tmp_path, capsys):
    out = tmp_path / "tuned.json"
    rc = main(["tune-ukf", "--budget", "8", "--episode-seconds", "0.2", "--episode-seeds", "0",
               "--no-progress", "--backend", "ray", "--out", str(out)])
    assert rc == 0
    data = json.loads(out.read_text())
    assert "Q_diag" in data and data["nfev"] == 8


@pytest.mark.slow  # starts the session's Ray (~10 s) and runs tasks on it
def test_mcss_searcher_follows_the_optimizer_whatever_the_completion_order(ray):
    from ntsmc_gym.apps.ray_tune import MCSSSearcher

    searcher = MCSSSearcher({"x": (-1.0, 1.0), "y": (-1.0, 1.0)}, metric="loss", mode="max",
                            budget=30, n_agents=6, seed=2)
    rng = np.random.default_rng(0)
    running: dict[str, dict] = {}
    n = 0
    while True:
        config = searcher.suggest(f"t{n}")
        if config == searcher.FINISHED:
            break
        if config is not None:
            running[f"t{n}"] = config
            n += 1
        if config is None or rng.random() < 0.3:  # complete a random running trial
            tid = list(running)[rng.integers(len(running))]
            c = running.pop(tid)
            searcher.on_trial_complete(tid, {"loss": -_sphere(np.array([c["x"], c["y"]]))})
    assert n == 30 and not running
    local = population_search(_sphere, [(-1.0, 1.0)] * 2, budget=30, n_agents=6, seed=2,
                              progress=False)
    best_config, best = searcher.best
    assert -best == local.fun  # mode="max" of the negated sphere: the same search
    assert [best_config["x"], best_config["y"]] == list(local.x)


@pytest.mark.slow  # starts the session's Ray (~10 s) and runs tasks on it
def test_ray_tune_experiment_with_the_mcss_searcher(ray, tmp_path):
    from ray import tune

    from ntsmc_gym.apps.ray_tune import MCSSSearcher

    def objective(config):
        return {"loss": _sphere(np.array([config["x"], config["y"]]))}

    searcher = MCSSSearcher(budget=24, n_agents=6, seed=1)  # metric, mode from the Tuner
    tuner = tune.Tuner(
        objective,
        param_space={"x": tune.uniform(-1.0, 1.0), "y": tune.uniform(-1.0, 1.0), "tag": "t"},
        tune_config=tune.TuneConfig(search_alg=searcher, num_samples=40, metric="loss",
                                    mode="min", reuse_actors=True),  # one actor, not 24
        run_config=tune.RunConfig(storage_path=str(tmp_path), name="mcss", verbose=0))
    results = tuner.fit()
    assert len(results) == 24 and not results.errors  # the budget, then FINISHED
    assert {r.config["tag"] for r in results} == {"t"}
    best_config, best_loss = searcher.best
    assert results.get_best_result().metrics["loss"] == pytest.approx(best_loss, rel=1e-12)
    local = population_search(_sphere, [(-1.0, 1.0)] * 2, budget=24, n_agents=6, seed=1,
                              progress=False)
    assert best_loss == pytest.approx(local.fun, rel=1e-12)
