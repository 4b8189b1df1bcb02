"""Every benchmark runs with its smallest settings and prints figure, baseline and ratio
(no timing assertions: the machines are shared); the ``bench`` subcommand lists and
dispatches."""

from __future__ import annotations

import argparse
import json
import re

import pytest

from ntsmc_gym.apps import bench
from ntsmc_gym.apps.errors import UserError

RATIO = re.compile(r"^ratio: +.+ = (\d[\d.e+-]*)", re.MULTILINE)

SMALLEST = {
    "env": ["--steps", "5", "--repeats", "1"],
    "ukf": ["--steps", "3", "--repeats", "1"],
    "optim": ["--budget", "60", "--seeds", "1", "--dims", "2", "--functions", "sphere",
              "--n-agents", "10"],
    "policies": ["--steps", "3", "--repeats", "1", "--seeds", "0", "--seconds", "0.02"],
    "loop": ["--steps", "3", "--repeats", "1", "--no-augmented"],
}


def _command(argv: list[str]) -> int:
    from ntsmc_gym.apps.commands import bench as bench_cmd

    p = argparse.ArgumentParser()
    bench_cmd.add_arguments(p)
    return bench_cmd.run(p.parse_args(argv))


def test_every_benchmark_has_smallest_settings():
    assert set(SMALLEST) == set(bench.BENCHMARKS)


@pytest.mark.parametrize("name", list(SMALLEST))
def test_bench_prints_figure_baseline_and_ratio(name, capsys):
    if name == "ukf":
        pytest.importorskip("filterpy")
    assert _command([name, *SMALLEST[name]]) == 0
    out = capsys.readouterr().out
    assert re.search(r"^figure: +.+ = \d", out, re.MULTILINE), out
    assert re.search(r"^baseline: +.+ = \d.*measured in the same run", out, re.MULTILINE), out
    m = RATIO.search(out)
    assert m and float(m.group(1)) > 0, out


def test_bench_json_carries_the_measurements(capsys):
    pytest.importorskip("filterpy")
    assert bench.run("ukf", [*SMALLEST["ukf"], "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["state_dim"] == 12 and out["sigma_points"] == 25
    assert out["max_abs_estimate_difference"] < 1e-9  # same equations as filterpy
    assert out["speedup_vs_filterpy"] == pytest.approx(
        out["filterpy_us_per_step"] / out["ours_us_per_step"], rel=0.05)


def test_bench_policies_json_covers_every_controller(capsys):
    from ntsmc_gym.policies import available_policies

    assert bench.run("policies", [*SMALLEST["policies"], "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out["timing"]["policies"]) == set(available_policies())
    table = out["table_full_adaptive_ukf"]["metrics"]
    assert set(table) == set(available_policies())
    assert all(m["rmse_mrad"][0] > 0 for m in table.values())


def test_bench_optim_writes_its_table(tmp_path, capsys):
    out = tmp_path / "table.md"
    assert bench.run("optim", [*SMALLEST["optim"], "--out", str(out)]) == 0
    text = out.read_text()
    assert "| sphere | 2 |" in text and "MCSS/CSS" in text
    assert text in capsys.readouterr().out


def test_bench_lists_and_rejects_unknown_names(capsys):
    assert _command([]) == 0
    listing = capsys.readouterr().out
    assert all(name in listing for name in bench.BENCHMARKS)
    with pytest.raises(UserError, match="unknown benchmark 'nope'"):
        _command(["nope"])


def test_bench_bad_options(capsys):
    with pytest.raises(UserError, match="unknown robot"):
        bench.run("env", ["--robot", "r2d2", "--steps", "1"])
    with pytest.raises(SystemExit) as exc:  # the benchmark's own argparse
        bench.run("optim", ["--budget", "10", "--n-agents", "20"])
    assert exc.value.code == 2
    with pytest.raises(SystemExit):
        bench.run("optim", ["--out", str(__file__) + "/x"])
