"""The ``ntsmc-gym`` command end to end on tiny budgets, and its error handling."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from ntsmc_gym.apps.cli import main
from ntsmc_gym.apps.evaluation import CSV_COLUMNS

TINY = ["--episode-seconds", "0.2"]


def _read_csv(path):
    with open(path, newline="") as fh:
        return list(csv.reader(fh))


@pytest.mark.slow
def test_evaluate_end_to_end(tmp_path, capsys):
    out = tmp_path / "ev"
    rc = main(["evaluate", "--policy", "nn-ntsmc", "--observer", "adaptive", "--scenario",
               "full", "--episodes", "2", "--seed", "5", "--out", str(out), "--render", *TINY])
    assert rc == 0
    printed = capsys.readouterr().out
    assert "nn-ntsmc on full" in printed and "RMSE (rad)" in printed
    rows = _read_csv(out / "results.csv")
    assert tuple(rows[0]) == CSV_COLUMNS
    assert [r[2] for r in rows[1:]] == ["5", "6"]
    data = json.loads((out / "results.json").read_text())
    assert data["summary"]["episodes"] == 2
    for name in ("tracking.png", "error.png", "torques.png", "estimation.png"):
        assert (out / name).stat().st_size > 1000
    from PIL import Image

    with Image.open(out / "episode.gif") as gif:
        assert gif.n_frames >= 5 and gif.size == (320, 240)


@pytest.fixture(scope="module")
def tiny_checkpoint(tmp_path_factory):
    """A PPO checkpoint from ``ntsmc-gym train`` with a few hundred steps (tiny rollouts)."""
    out = tmp_path_factory.mktemp("train")
    rc = main(["train", "--algo", "ppo", "--timesteps", "200", "--out", str(out),
               "--episode-seconds", "0.1", "--eval-freq", "0", "--checkpoint-freq", "0",
               "--hyperparam", "n_steps=64", "--hyperparam", "batch_size=64",
               "--hyperparam", "n_epochs=1", "--no-progress"])
    assert rc == 0
    assert (out / "model.pt").is_file() and (out / "model_obs_stats.json").is_file()
    assert (out / "model.json").is_file()
    cfg = json.loads((out / "train_config.json").read_text())
    assert cfg["config"]["algo"] == "ppo" and cfg["timesteps"] >= 200
    assert cfg["config"]["observer"] == "adaptive" and cfg["config"]["scenario"] == "full"
    assert list((out / "tb").iterdir())  # TensorBoard logs
    return out / "model.pt"


@pytest.mark.slow
def test_compare_end_to_end_with_checkpoint(tmp_path, tiny_checkpoint, capsys):
    out = tmp_path / "cmp"
    rc = main(["compare", "--scenarios", "nominal,full", "--policies",
               f"pd,nn-ntsmc,{tiny_checkpoint}", "--episodes", "1", "--out", str(out), *TINY])
    assert rc == 0
    rows = _read_csv(out / "results.csv")
    assert tuple(rows[0]) == CSV_COLUMNS
    assert len(rows) == 1 + 3 * 2
    assert {(r[0], r[1]) for r in rows[1:]} == {(p, s) for p in ("pd", "nn-ntsmc", "model")
                                                 for s in ("nominal", "full")}
    # real RMSEs (a non-finite error would be the sentinel pi): the controllers track to
    # about a centiradian in 0.2 s, the untrained model does worse but stays below a radian
    rmse = {(r[0], r[1]): float(r[3]) for r in rows[1:]}
    assert all(0 < v < 1.0 for v in rmse.values())
    assert all(rmse[("pd", s)] < 0.05 and rmse[("nn-ntsmc", s)] < 0.05 for s in ("nominal", "full"))
    report = (out / "report.md").read_text()
    assert "ntsmc-gym compare" in report  # the command that produced it
    assert "## Scenario `full`" in report and "**model** against **nn-ntsmc**" in report
    # every table row of the report carries the numbers of results.csv
    pd_full = next(r for r in rows[1:] if r[0] == "pd" and r[1] == "full")
    assert f"{float(pd_full[3]):.3g} ± 0" in report
    assert "Paired tracking-RMSE ratios to nn-ntsmc" in report
    assert {"terminated", "steps", "chattering_norm", "rmse_steady"} <= set(rows[0])
    for png in ("comparison.png", "pareto.png", "full_tracking.png", "nominal_error.png"):
        assert (out / png).is_file()


@pytest.mark.parametrize("argv, message", [
    (["evaluate", "--policy", "nope", "--out", "X"], "unknown policy 'nope'"),
    (["evaluate", "--policy", "pd", "--scenario", "windy", "--out", "X"], "unknown scenario"),
    (["evaluate", "--policy", "missing.zip", "--out", "X"], "does not exist"),
    (["compare", "--policies", "pd,nope", "--episodes", "1", "--out", "X"], "unknown policy"),
    (["compare", "--scenarios", "full,windy", "--policies", "pd", "--out", "X"],
     "unknown scenario"),
    (["evaluate", "--policy", "pd", "--observer", "magic", "--out", "X"], "unknown observer"),
    (["train", "--algo", "ppo", "--timesteps", "10", "--out", "X", "--scenario", "windy"],
     "unknown scenario"),
])
def test_bad_input_exits_2_without_traceback(argv, message, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not (tmp_path / "X").exists()


def test_corrupt_checkpoint_exits_2(tmp_path, capsys):
    bad = tmp_path / "broken.zip"
    bad.write_bytes(b"\x00" * 100)
    assert main(["evaluate", "--policy", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "not a valid SB3 .zip" in capsys.readouterr().err


def test_argparse_errors_exit_2():
    with pytest.raises(SystemExit) as exc:
        main(["evaluate", "--policy", "pd", "--episodes", "0"])
    assert exc.value.code == 2


def test_tune_ukf_tiny_budget(tmp_path, capsys):
    """The file's contents in detail: tests/test_output_files.py::test_tune_ukf_file_contents."""
    out = tmp_path / "tuned.json"
    rc = main(["tune-ukf", "--budget", "4", "--episode-seconds", "0.2", "--episode-seeds", "0",
               "--no-progress", "--out", str(out)])
    assert rc == 0
    data = json.loads(out.read_text())
    q, r = np.array(data["Q_diag"]), np.array(data["R_diag"])
    assert q.shape == (12,) and r.shape == (6,) and np.all(q > 0) and np.all(r > 0)
    assert data["seeds"] == [0] and data["nfev"] == 4 and 0 < data["cost"] < 1
    assert f"best rmse cost {data['cost']:.6g}" in capsys.readouterr().out
