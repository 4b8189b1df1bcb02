"""``ntsmc-gym sweep``: the plan (knobs, multipliers, values), the breaking-point rule, the
output set, and its numbers against ``compare`` run at each value."""

from __future__ import annotations

import csv
import json

import pytest

from ntsmc_gym.apps.cli import main
from ntsmc_gym.apps.evaluation import EvalSettings, compare_command
from ntsmc_gym.apps.evaluation.sweep_plan import (
    MULTIPLIERS,
    SWEEP_COLUMNS,
    breaking_points,
    knob_overrides,
    plan_sweep,
)
from ntsmc_gym.apps.outputs import json_safe
from ntsmc_gym.envs.disturbances import DisturbanceConfig
from ntsmc_gym.envs.knobs import knob_rows
from ntsmc_gym.envs.noise import NoiseConfig
from ntsmc_gym.envs.scenarios import FLAT_KNOBS, ArmTrackingConfig

SECONDS = "0.3"


def _csv(path):
    with open(path, newline="") as fh:
        return list(csv.reader(fh))


# --------------------------------------------------------------------------- end to end
def test_sweep_writes_its_set_and_equals_compare_at_each_value(tmp_path, capsys, monkeypatch):
    out = tmp_path / "sw"
    argv = ["sweep", "--knob", "dist_scale", "--values", "0.5,1", "--policies", "pd,nn-ntsmc",
            "--scenario", "full", "--episodes", "2", "--seed", "3", "--episode-seconds",
            SECONDS, "--env", "payload_mass=2", "--no-progress", "--out", str(out)]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "breaking point (dist_scale)" in printed
    names = {p.name for p in out.iterdir()}
    assert {"results.csv", "results.json", "report.md", "breaking_points.csv",
            "robustness_rmse.png", "robustness_chattering.png",
            "robustness_early_ends.png"} <= names
    table = _csv(out / "results.csv")
    assert tuple(table[0]) == SWEEP_COLUMNS
    assert [(r[0], r[1], r[2], r[4]) for r in table[1:]] == [
        ("dist_scale", v, p, s) for v in ("0.5", "1") for p in ("pd", "nn-ntsmc")
        for s in ("3", "4")]
    data = json.loads((out / "results.json").read_text())
    assert data["knob"] == "dist_scale" and data["reference"] == "1"
    assert [v["label"] for v in data["values"]] == ["0.5", "1"]
    assert not any(v["added"] for v in data["values"])  # 1 was given
    assert data["seeds"] == [3, 4] and data["policies"] == ["pd", "nn-ntsmc"]
    assert set(data["summary"]) == {"0.5", "1"}
    assert set(data["summary"]["1"]["pd"]["rmse"]) >= {"mean", "lo", "hi", "n"}
    assert set(data["breaking_points"]) == {"pd", "nn-ntsmc"}
    report = (out / "report.md").read_text()
    assert "ntsmc-gym sweep --knob dist_scale" in report
    assert "## Breaking points" in report and "![robustness_rmse](robustness_rmse.png)" in report
    bp = _csv(out / "breaking_points.csv")
    assert bp[0][:3] == ["policy", "knob", "breaking_point"] and len(bp) == 3

    # compare at each value, its options written out by hand (full: 0.02 x tau_max each,
    # a -10 N tool force); 1 is the scenario itself, no options at all
    # (compare's plots are skipped: only its numbers are compared, and they cost most time)
    from ntsmc_gym.apps.evaluation import plots, runs

    monkeypatch.setattr(runs, "_plots_for", lambda *a, **k: [], raising=False)
    for name in ("plot_comparison", "plot_pareto"):
        monkeypatch.setattr(plots, name, lambda *a, **k: None, raising=False)
    by_hand = {"0.5": (("dist_sine", 0.01), ("dist_step", 0.01), ("dist_ou", 0.01),
                       ("ee_force", (0.0, 0.0, -5.0))),
               "1": ()}
    for label, options in by_hand.items():
        settings = EvalSettings(episode_seconds=float(SECONDS),
                                env_options=(("payload_mass", 2), *options))
        rows = compare_command(["pd", "nn-ntsmc"], ["full"], 2, 3, tmp_path / f"cmp{label}",
                               settings, quiet=True)
        expected = json.loads(json.dumps(json_safe(rows)))
        got = [dict(r) for r in data["rows"] if r["value"] == label]
        assert len(got) == len(expected) == 4
        for g, e in zip(got, expected, strict=True):
            assert g.pop("knob") == "dist_scale" and g.pop("value") == label
            g.pop("step_time_us"), e.pop("step_time_us")  # a timing
            assert g == e


# --------------------------------------------------------------------------- the rule
def _rows(policy, per_value):
    """Synthetic rows: ``{label: [(rmse, terminated), ...]}``."""
    return [{"policy": policy, "value": v, "rmse": r, "terminated": t}
            for v, eps in per_value.items() for r, t in eps]


ORDER = ["0.5", "1", "2", "4", "8"]


def test_breaking_point_rule_on_synthetic_rows():
    ok = [(1.0, False), (1.0, False)]
    rows = (
        # RMSE: 10x its reference exactly at 4 (not above), 10.5x at 8
        _rows("rmse", {"0.5": ok, "1": ok, "2": [(3.0, False)] * 2, "4": [(10.0, False)] * 2,
                       "8": [(10.0, False), (11.0, False)]})
        # one early end at 2, although its RMSE stays small
        + _rows("early", {"0.5": ok, "1": ok, "2": [(1.0, False), (1.2, True)],
                          "4": ok, "8": ok})
        # never breaks
        + _rows("robust", {v: ok for v in ORDER})
        # breaks below its reference already
        + _rows("fragile", {"0.5": [(0.1, True)], "1": ok, "2": ok, "4": ok, "8": ok})
    )
    pts = breaking_points(rows, ORDER, "1", ["rmse", "early", "robust", "fragile"])
    assert pts["rmse"]["value"] == "8" and "10.5×" in pts["rmse"]["reason"]
    assert pts["rmse"]["reference_rmse"] == 1.0
    assert pts["early"]["value"] == "2" and pts["early"]["reason"] == "ended 1/2 episodes early"
    assert pts["robust"]["value"] is None
    assert pts["fragile"]["value"] == "0.5"
    # a smaller factor moves the RMSE breaking point down to 2 (3x > 2.5x)
    assert breaking_points(rows, ORDER, "1", ["rmse"], factor=2.5)["rmse"]["value"] == "2"
    with pytest.raises(ValueError, match="factor"):
        breaking_points(rows, ORDER, "1", ["rmse"], factor=0.0)


# --------------------------------------------------------------------------- the plan
def _amplitude_knobs(cls, prefixes):
    return {n for n, unit, _, _ in knob_rows(cls) if unit.startswith(prefixes)}


@pytest.mark.parametrize("multiplier, scenario, factor", [
    ("dist_scale", "full", 3.0), ("dist_scale", "disturbance", 0.25),
    ("noise_scale", "full", 2.0), ("noise_scale", "noise", 0.0),
])
def test_multipliers_scale_exactly_their_knobs(multiplier, scenario, factor):
    # the knobs a multiplier must cover, read from the sections' own units: torque and force
    # amplitudes; the position / velocity std ranges
    wanted = {"dist_scale": _amplitude_knobs(DisturbanceConfig, ("× τ_max", "N ")),
              "noise_scale": _amplitude_knobs(NoiseConfig, ("rad (std", "rad/s (std"))}
    assert set(MULTIPLIERS[multiplier]) == wanted[multiplier]
    base = ArmTrackingConfig.from_scenario(scenario).flat()
    scaled = ArmTrackingConfig.from_scenario(
        scenario, **knob_overrides(multiplier, factor, scenario)).flat()
    for name, v in base.items():
        if name in wanted[multiplier]:
            expect = (tuple(x * factor + 0.0 for x in v) if isinstance(v, tuple)
                      else v * factor)
            assert scaled[name] == pytest.approx(expect), name
        else:
            assert scaled[name] == v, name


def test_plan_values_sorted_reference_added_and_ranges():
    plan = plan_sweep("link_mass_scale", ["2", "1:1.5", "0.8"], "full")
    assert [v.label for v in plan.values] == ["0.8", "1:1.2", "1:1.5", "2"]
    assert plan.reference == "1:1.2" and [v.added for v in plan.values] == [
        False, True, False, False]
    assert dict(plan.values[0].overrides) == {"link_mass_scale": (0.8, 0.8)}  # v means (v, v)
    assert plan.values[2].x == pytest.approx(1.25)  # a range sits at its midpoint
    # the settings of a value carry its options to gym.make
    s = plan.settings_for(EvalSettings(env_options=(("payload_mass", 2.0),)), plan.values[3])
    assert dict(s.env_options) == {"payload_mass": 2.0, "link_mass_scale": (2.0, 2.0)}
    # the reference already given: nothing added
    plan = plan_sweep("payload_mass", ["0", "1", "4"], "full")
    assert plan.reference == "1" and not any(v.added for v in plan.values)


def test_measurement_delay_is_a_plain_knob():
    if "measurement_delay" not in FLAT_KNOBS:
        pytest.skip("measurement_delay is not a knob of ArmTrackingConfig yet")
    default = ArmTrackingConfig.from_scenario("full").flat()["measurement_delay"]
    plan = plan_sweep("measurement_delay", ["0"], "full")
    assert [v.value for v in plan.values if not v.added] == [
        ArmTrackingConfig.from_scenario("full", measurement_delay=0).flat()["measurement_delay"]]
    assert any(v.value == default for v in plan.values)


@pytest.mark.parametrize("knob, values, message", [
    ("windspeed", ["1"], "unknown knob 'windspeed'"),
    ("payload_mass", ["2", "-1"], "bad value '-1' for knob 'payload_mass'"),
    ("payload_mass", ["abc"], "bad value 'abc' for knob 'payload_mass': not a number"),
    ("payload_mass", ["1:2"], "a:b is for range knobs"),
    ("payload_mass", ["1", "1.0"], "values '1' and '1.0' of knob 'payload_mass' are the same"),
    ("dist_scale", ["-2"], "bad value '-2' for multiplier 'dist_scale'"),
    ("noise_scale", ["1000"], "bad value '1000' for knob 'noise_scale': noise_std"),
    ("ee_force", ["1"], "use the multiplier dist_scale"),
    ("trajectory", ["1"], "knob 'trajectory' cannot be swept"),
    ("robot", ["1"], "set by --robot"),
    ("payload_mass", [], "no values given for knob 'payload_mass'"),
])
def test_plan_refuses_bad_input_naming_it(knob, values, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(")):
        plan_sweep(knob, values, "full")


def test_multiplier_without_effect_is_refused():
    with pytest.raises(ValueError, match="changes nothing on scenario 'nominal'"):
        plan_sweep("dist_scale", ["2"], "nominal")


@pytest.mark.parametrize("extra, message", [
    (["--knob", "windspeed", "--values", "1,2"], "unknown knob 'windspeed'"),
    (["--knob", "payload_mass", "--values=-1,2"], "bad value '-1' for knob 'payload_mass'"),
    (["--knob", "payload_mass", "--values", "1,1.0"], "are the same"),
    (["--knob", "dist_scale", "--values", "1,2", "--policies", "pd,nope"], "unknown policy"),
    (["--knob", "dist_scale", "--values", "1,2", "--env", "dist_step=0.1"],
     "--env dist_step: this command sets 'dist_step'"),
    (["--knob", "payload_mass", "--values", "1,2", "--scenario", "windy"], "unknown scenario"),
])
def test_cli_bad_input_exits_2_naming_it(extra, message, tmp_path, capsys):
    out = tmp_path / "X"
    assert main(["sweep", *extra, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not out.exists()


@pytest.mark.parametrize("values, message", [
    ("", "expected a comma-separated list"), ("2,2", "'2' listed twice")])
def test_cli_empty_or_repeated_values_exit_2(values, message, tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["sweep", "--knob", "payload_mass", "--values", values, "--out",
              str(tmp_path / "X")])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "--values" in err and message in err


@pytest.mark.slow
def test_sweep_five_values_four_policies(tmp_path):
    out = tmp_path / "big"
    assert main(["sweep", "--knob", "dist_scale", "--values", "0.5,1,2,4,8", "--policies",
                 "pd,ctc,smc,nn-ntsmc", "--episodes", "3", "--episode-seconds", "0.5",
                 "--workers", "2", "--out", str(out)]) == 0
    assert len(_csv(out / "results.csv")) == 1 + 5 * 4 * 3
    for name in ("robustness_rmse.png", "robustness_chattering.png",
                 "robustness_early_ends.png"):
        assert (out / name).stat().st_size > 5000
    report = (out / "report.md").read_text()
    assert report.count("\n| 8 |") == 1 and "| nn-ntsmc |" in report
    assert len(_csv(out / "breaking_points.csv")) == 1 + 4


def test_docstring_examples():
    import doctest

    from ntsmc_gym.apps.evaluation import sweep_plan

    result = doctest.testmod(sweep_plan, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0


def test_plan_checks_each_value_with_the_base_options():
    # 750 Hz physics is not a multiple of the default 500 Hz control rate, but is of 250 Hz
    with pytest.raises(ValueError, match="bad value '750' for knob 'physics_freq'"):
        plan_sweep("physics_freq", ["750", "1000"], "full")
    plan = plan_sweep("physics_freq", ["750", "1000"], "full",
                      env_options=(("control_freq", 250),))
    assert [v.label for v in plan.values] == ["750", "1000"] and plan.reference == "1000"
