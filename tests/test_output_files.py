"""Output files: what is written is what was computed (CSV = JSON, strict JSON, the tune-ukf
file), a failure mid-write leaves neither a partial file nor a temporary one, and damaged
checkpoint files give an error naming the file."""

from __future__ import annotations

import csv
import json
import math
import os
import zipfile

import numpy as np
import pytest

from ntsmc_gym.apps.evaluation import CSV_COLUMNS, EvalSettings, write_csv, write_json
from ntsmc_gym.apps.outputs import atomic_write_json
from ntsmc_gym.atomic import atomic_path, atomic_write_text


def strict_json(text: str):
    """``json.loads`` refusing ``NaN``/``Infinity`` (not JSON, though Python writes them)."""
    def refuse(name):
        raise ValueError(f"not strict JSON: {name}")
    return json.loads(text, parse_constant=refuse)


def _listing(d) -> list[str]:
    return sorted(os.listdir(d))  # hidden temporary files included


# ------------------------------------------------------------------ CSV = JSON
def _csv_value(text: str, json_value):
    if isinstance(json_value, bool):
        return text == "True"
    if isinstance(json_value, int):
        return int(text)
    if isinstance(json_value, float) or json_value is None:
        return float(text)
    return text


def test_evaluate_writes_the_same_numbers_to_csv_and_strict_json(tmp_path, monkeypatch):
    from ntsmc_gym.apps.evaluation import plots, runs

    monkeypatch.setattr(runs, "_plots_for", lambda *a, **k: [])  # the numbers only: fast
    monkeypatch.setattr(plots, "plot_joint_rmse", lambda *a, **k: None)
    out = tmp_path / "ev"
    rows = runs.evaluate_command("pd", "full", 2, 5, out, EvalSettings(episode_seconds=0.2),
                                 quiet=True)
    data = strict_json((out / "results.json").read_text())
    with open(out / "results.csv", newline="") as fh:
        table = list(csv.reader(fh))
    assert tuple(table[0]) == CSV_COLUMNS and len(table) == 3 == len(data["rows"]) + 1
    assert data["seeds"] == [5, 6] and [r[2] for r in table[1:]] == ["5", "6"]
    for line, jrow, row in zip(table[1:], data["rows"], rows, strict=True):
        for col, text in zip(CSV_COLUMNS, line, strict=True):
            j = jrow[col]
            if col == "gains":
                assert text == (j if isinstance(j, str) else str(j)) or json.loads(text) == j
                continue
            got = _csv_value(text, j)
            if j is None:  # non-finite in the run: "nan"/"inf" in the CSV, null in JSON
                assert not math.isfinite(got) and not math.isfinite(row[col]), col
            else:
                assert got == j == row[col], col  # full precision, both files
    # the values themselves are real: 0.2 s of PD on `full` tracks to about a centiradian
    for r in data["rows"]:
        assert 1e-4 < r["rmse"] < 0.05 and r["steps"] == 100 and r["terminated"] is False
        assert r["rmse"] <= r["max_abs_error"] < 0.2


def test_write_json_is_strict_and_write_csv_keeps_full_precision(tmp_path):
    write_json({"x": float("nan"), "y": [float("inf"), -float("inf"), 1.0],
                "z": np.float64(0.1) + 0.2}, tmp_path / "r.json")
    text = (tmp_path / "r.json").read_text()
    assert strict_json(text) == {"x": None, "y": [None, None, 1.0], "z": 0.1 + 0.2}
    row = {c: 0.0 for c in CSV_COLUMNS} | {"policy": "pd", "scenario": "full", "seed": 0,
                                          "rmse": 1 / 3, "est_rmse_dq": float("nan"),
                                          "settling_time": float("inf")}
    write_csv([row], tmp_path / "r.csv")
    with open(tmp_path / "r.csv", newline="") as fh:
        header, values = list(csv.reader(fh))
    got = dict(zip(header, values, strict=True))
    assert float(got["rmse"]) == 1 / 3
    assert got["est_rmse_dq"] == "nan" and got["settling_time"] == "inf"
    assert _listing(tmp_path) == ["r.csv", "r.json"]


# ------------------------------------------------------------------ atomic writes
class Boom(RuntimeError):
    pass


def test_exception_mid_write_leaves_the_old_file_and_no_temporary(tmp_path):
    target = tmp_path / "data.json"
    target.write_text("old")
    with pytest.raises(Boom), atomic_path(target) as tmp:
        tmp.write_text("half of the new con")
        raise Boom
    assert target.read_text() == "old" and _listing(tmp_path) == ["data.json"]
    fresh = tmp_path / "sub" / "new.csv"
    with pytest.raises(KeyboardInterrupt), atomic_path(fresh) as tmp:
        tmp.write_text("partial")
        raise KeyboardInterrupt
    assert not fresh.exists() and _listing(tmp_path / "sub") == []


def test_failing_serializers_write_nothing(tmp_path):
    target = tmp_path / "x.json"
    target.write_text("old")
    with pytest.raises(TypeError):
        atomic_write_json(target, {"a": 1.0, "b": object()})
    assert target.read_text() == "old"
    with pytest.raises(KeyError):  # a row without a column fails after the header
        write_csv([{c: 1.0 for c in CSV_COLUMNS}, {"policy": "pd"}], tmp_path / "r.csv")
    from ntsmc_gym.wrappers import save_tuned_covariances

    with pytest.raises(ValueError):
        save_tuned_covariances(tmp_path / "t.json", [1e-6, float("nan")], [1e-6], scenario="noise",
                               cost=0.1, seeds=[0], robot="puma560")
    assert _listing(tmp_path) == ["x.json"]


def test_failing_rename_removes_the_temporary(tmp_path, monkeypatch):
    target = tmp_path / "a.txt"
    target.write_text("old")

    def no_rename(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", no_rename)
    with pytest.raises(OSError, match="disk full"):
        atomic_write_text(target, "new")
    assert target.read_text() == "old" and _listing(tmp_path) == ["a.txt"]


# ------------------------------------------------------------------ tune-ukf's file
def test_tune_ukf_file_contents(tmp_path, monkeypatch):
    from ntsmc_gym.apps import tuning as T
    from ntsmc_gym.apps.cli import main

    seen: list[float] = []
    real_call = T.UKFTuningCost.__call__

    def recording(self, theta):
        value = real_call(self, theta)
        seen.append(value)
        return value

    monkeypatch.setattr(T.UKFTuningCost, "__call__", recording)
    out = tmp_path / "tuned.json"
    assert main(["tune-ukf", "--budget", "4", "--episode-seconds", "0.2", "--episode-seeds", "0",
                 "3", "--optimizer-seed", "2", "--no-progress", "--out", str(out)]) == 0
    data = strict_json(out.read_text())
    q, r = np.array(data["Q_diag"]), np.array(data["R_diag"])
    assert q.shape == (12,) and r.shape == (6,)
    assert np.all(np.isfinite(q)) and np.all(q > 0) and np.all(np.isfinite(r)) and np.all(r > 0)
    assert data["seeds"] == [0, 3] and data["scenario"] == "noise"
    assert data["robot"] == "puma560" and data["cost_kind"] == "rmse"
    assert data["budget"] == 4 and data["nfev"] == 4 == len(seen)
    assert data["optimizer_seed"] == 2 and data["episode_seconds"] == 0.2
    # the written cost is the best one evaluated, so no worse than the first candidate
    assert data["cost"] == min(seen) <= seen[0] and 0 < data["cost"] < 1
    # the decision vector is log10 of the diagonals (groups: joints 0-2 arm, 3-5 wrist)
    theta = data["decision_vector"]
    assert len(theta) == 6
    v = list(theta.values())
    want_q = np.concatenate([np.repeat(10.0 ** np.array(v[0:2]), 3),
                             np.repeat(10.0 ** np.array(v[2:4]), 3)])
    np.testing.assert_allclose(q, want_q, rtol=1e-12)
    np.testing.assert_allclose(r, np.repeat(10.0 ** np.array(v[4:6]), 3), rtol=1e-12)
    lo, hi = np.array(T.CovarianceParameterization(6).bounds()).T
    assert np.all((lo <= v) & (v <= hi))


# ------------------------------------------------------------------ damaged checkpoints
@pytest.fixture
def tiny_ppo(untrained_ppo_checkpoint):
    """The shared untrained PPO checkpoint (conftest)."""
    return untrained_ppo_checkpoint


def _variant(src, name: str, member: str | None = None, data: bytes | None = None,
             stats_edit=None):
    """A copy of checkpoint ``src`` as ``name``.zip: ``member`` replaced by ``data``, the
    statistics edited by ``stats_edit(dict)``."""
    dest = src.parent / f"{name}.zip"
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dest, "w") as zout:
        for m in zin.namelist():
            zout.writestr(m, data if m == member else zin.read(m))
    stats = json.loads((src.parent / "model_obs_stats.json").read_text())
    if stats_edit is not None:
        stats_edit(stats)
    (src.parent / f"{name}_obs_stats.json").write_text(json.dumps(stats))
    return dest


@pytest.mark.parametrize("damage", ["garbage", "truncated"])
def test_corrupt_policy_weights_name_the_file(tiny_ppo, damage):
    from ntsmc_gym.apps.evaluation import SB3Predictor
    from ntsmc_gym.apps.training import load_model

    with zipfile.ZipFile(tiny_ppo) as zf:
        weights = zf.read("policy.pth")
    data = b"not a torch file" * 8 if damage == "garbage" else weights[: len(weights) // 3]
    bad = _variant(tiny_ppo, f"bad_{damage}", "policy.pth", data)
    for load in (lambda: load_model(bad, "ppo"), lambda: SB3Predictor(bad)):
        with pytest.raises(ValueError, match=f"could not load ppo model .*bad_{damage}.zip"):
            load()


def test_corrupt_policy_weights_exit_2_from_the_command(tiny_ppo, tmp_path, capsys):
    from ntsmc_gym.apps.cli import main

    bad = _variant(tiny_ppo, "bad_cli", "policy.pth", b"\x80\x02garbage")
    rc = main(["evaluate", "--policy", str(bad), "--episodes", "1", "--episode-seconds", "0.02",
               "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2 and "bad_cli.zip" in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("edit, message", [
    (lambda s: s["obs"].update(mean=s["obs"]["mean"][:-1], var=s["obs"]["var"][:-1]),
     r"have shape \(29,\), the model expects \(30,\)"),
    (lambda s: s["obs"].update(mean=s["obs"]["mean"][:-1]),
     r"obs mean and var must be non-empty and alike, got shapes \(29,\) and \(30,\)"),
])
def test_obs_stats_shape_mismatch_names_the_file_and_shapes(tiny_ppo, edit, message):
    from ntsmc_gym.apps.evaluation import make_env, make_predictor

    bad = _variant(tiny_ppo, "short_stats", stats_edit=edit)
    env = make_env("full", EvalSettings(episode_seconds=0.1))
    try:
        with pytest.raises(ValueError, match=message) as exc:
            make_predictor(str(bad), env)
        assert "short_stats_obs_stats.json" in str(exc.value)
    finally:
        env.close()
