"""The apps registry: one table of names, agreeing with the core and the shipped files, and the
report grouped by it."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from ntsmc_gym.apps import registry as R
from ntsmc_gym.apps.commands import list_names
from ntsmc_gym.apps.evaluation.episodes import EvalSettings
from ntsmc_gym.apps.evaluation.findings import findings, group_policies, policy_family
from ntsmc_gym.apps.evaluation.report import markdown_report
from ntsmc_gym.apps.evaluation.summary import summary_table
from ntsmc_gym.apps.tuning.policy import SEARCH_SPACES, UNTUNABLE

ROOT = Path(__file__).resolve().parents[1]
COMMITTED = ROOT / "docs" / "report" / "results.json"


def test_registry_agrees_with_the_core_tables():
    assert R.disagreements() == []


@pytest.mark.parametrize("name", list(R.AGENTS))
def test_agent_entries_match_the_shipped_records(name):
    entry = R.AGENTS[name]
    record = json.loads((entry.directory / "model_agent.json").read_text())
    assert record["algo"] == entry.algo
    base = (record.get("residual") or {}).get("base")
    assert base == entry.base


def test_every_controller_is_tunable_or_says_why():
    for e in R.CONTROLLERS.entries():
        assert (e.name in SEARCH_SPACES) != (e.name in UNTUNABLE), e.name
        fields = {f for f in e.config_class.__dataclass_fields__}
        assert {g.field for g in e.search_space} <= fields, e.name


def test_unknown_names_raise_listing_the_known_ones():
    with pytest.raises(ValueError, match=r"unknown policy 'pdd'.*'pd'"):
        R.kind_of("pdd")
    with pytest.raises(ValueError, match=r"unknown observer 'adaptiv'"):
        R.OBSERVERS["adaptiv"]
    assert R.kind_of("runs/a/model.zip") == "checkpoint"
    assert policy_family("best_model") == "RL checkpoint"


def test_a_bad_entry_is_refused():
    with pytest.raises(ValueError, match="family"):
        R.ControllerEntry("x", "fancy", "x", untunable="none")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="not both"):
        R.ControllerEntry("x", "sliding", "x")
    with pytest.raises(ValueError, match="registered twice"):
        R.Registry("robot", (R.RobotEntry("a", "a"), R.RobotEntry("a", "b")))


def test_list_command_names_every_entry():
    text = "\n".join(list_names.lines())
    for table in (R.CONTROLLERS, R.AGENTS, R.OBSERVERS, R.SCENARIOS, R.ROBOTS):
        for name in table:
            assert re.search(rf"^\s+{re.escape(name)}\s", text, re.M), name


def _committed_rows_with_a_checkpoint() -> tuple[list[dict], list[str], list[str]]:
    data = json.loads(COMMITTED.read_text())
    rows = list(data["rows"])
    extra = [dict(r, policy="my_agent") for r in rows if r["policy"] == "ppo"]
    policies = list(data["policies"]) + ["my_agent"]
    return rows + extra, policies, list(data["scenarios"])


def test_the_report_groups_every_registered_kind():
    rows, policies, scenarios = _committed_rows_with_a_checkpoint()
    assert set(R.CONTROLLERS) | {"ppo", "sac", "td3", "ppo-residual"} <= set(policies)
    groups = group_policies(policies)
    assert groups["sanity"] == ["zero"]
    assert groups["ablation"] == ["nn-off"]
    assert set(groups["classical"]) == {"pd", "pid", "ctc"}
    assert set(groups["sliding"]) == {"smc", "sta", "ntsmc", "ntsmc-sat", "nn-ntsmc"}
    assert groups["pure RL"] == ["ppo", "sac", "td3"]
    assert set(groups["residual RL"]) == {"ppo-residual", "sac-residual", "td3-residual"}
    assert groups["RL checkpoint"] == ["my_agent"]

    summary = summary_table(rows, policies, scenarios)
    text = findings(summary, policies, scenarios, rows=rows)
    against = [s for s in text if "against **nn-ntsmc**" in s]
    written_up = {re.search(r"\*\*(.+?)\*\* against", s).group(1) for s in against}
    assert written_up == set(groups["pure RL"] + groups["residual RL"] + ["my_agent"])
    others = next(s for s in text if "of the other controllers relative" in s)
    for p in ("pd", "pid", "ctc", "smc", "sta", "ntsmc", "ntsmc-sat", "nn-off"):
        assert f"; {p} " in others or f": {p} " in others, p
    assert "zero " not in others and "ppo " not in others
    assert any(s.startswith("Ablation **nn-off**") for s in text)
    assert any(s.startswith("Sanity row **zero**") for s in text)
    assert not any("highest **zero**" in s or "lowest tracking RMSE **zero**" in s
                   for s in text)

    report = markdown_report(rows, policies, scenarios, EvalSettings(), [0, 1], "test", 1.0,
                             {}, 1)
    line = next(ln for ln in report.splitlines() if ln.startswith("- Policies by group"))
    assert "sanity (rows that bound the scale (doing nothing)): `zero`" in line
    assert "RL checkpoint: `my_agent`" in line


# ------------------------------------------------------------------ resolve once, on the CLI
TINY = ["--scenarios", "nominal", "--episodes", "1", "--episode-seconds", "0.1", "--workers",
        "1", "--no-progress"]


def test_an_agent_trained_on_another_robot_is_refused(tmp_path, capsys):
    from ntsmc_gym.apps.cli import main

    out = tmp_path / "mm"
    assert main(["compare", "--robot", "ur5", "--policies", "pd,ppo", *TINY,
                 "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "'ppo'" in err and "'puma560'" in err and "'ur5'" in err
    assert "--allow-agent-mismatch" in err and not out.exists()
    assert main(["compare", "--robot", "ur5", "--policies", "pd,ppo", *TINY,
                 "--allow-agent-mismatch", "--out", str(out)]) == 0
    assert "**Warning:** agent 'ppo' was trained on robot 'puma560'" in (
        out / "report.md").read_text()
    data = json.loads((out / "results.json").read_text())
    assert data["resolved"]["warnings"]


def test_env_options_reach_the_episodes_and_the_results(tmp_path, capsys):
    from ntsmc_gym.apps.cli import main

    out = tmp_path / "env"
    assert main(["compare", "--policies", "pd", *TINY, "--env", "dist_step=0.05",
                 "--env", "payload_mass=2", "--out", str(out)]) == 0
    data = json.loads((out / "results.json").read_text())
    assert data["settings"]["env_options"] == {"dist_step": 0.05, "payload_mass": 2}
    assert data["resolved"]["env"]["nominal"]["payload_mass"] == 2
    assert data["resolved"]["cells"][0]["gains_source"] == "default"
    report = (out / "report.md").read_text()
    assert "`dist_step=0.05`, `payload_mass=2`" in report
    # the knob changes the episode: a 2 kg payload moves pd's error on nominal
    plain = tmp_path / "plain"
    assert main(["compare", "--policies", "pd", *TINY, "--out", str(plain)]) == 0
    rmse = [json.loads((d / "results.json").read_text())["rows"][0]["rmse"]
            for d in (out, plain)]
    assert rmse[0] != rmse[1]


@pytest.mark.parametrize("option, message", [
    ("payload_mass=-1", "--env payload_mass=-1: payload_mass"),
    ("payload_mas=1", "unknown environment knob 'payload_mas'"),
    ("robot=ur5", "use --robot"),
    ("dist_step", "expected KNOB=VALUE"),
])
def test_a_bad_env_option_exits_2_naming_the_knob(tmp_path, capsys, option, message):
    from ntsmc_gym.apps.cli import main

    try:
        code = main(["compare", "--policies", "pd", *TINY, "--env", option,
                     "--out", str(tmp_path / "x")])
    except SystemExit as exc:  # argparse's own errors
        code = exc.code
    assert code == 2
    assert message in capsys.readouterr().err


def test_every_cell_is_resolved_once_in_the_parent(monkeypatch):
    from ntsmc_gym.apps.evaluation import resolved as RES
    from ntsmc_gym.apps.evaluation.episodes import EpisodeTask, EvalSettings

    settings = EvalSettings(episode_seconds=0.1)
    run = RES.resolve_run(["pd", "ppo"], ["nominal", "full"], [0, 1], settings)
    assert [(c.name, c.scenario) for c in run.cells] == [
        ("pd", "nominal"), ("ppo", "nominal"), ("pd", "full"), ("ppo", "full")]
    pd_full = run.cell("pd", "full")
    assert pd_full.gains_source == "puma560_full_pd.json" and pd_full.params
    ppo = run.cell("ppo", "nominal")
    assert ppo.kind == "agent" and len(ppo.sha256) == 64
    assert dict(ppo.trained_on) == {"robot": "puma560", "scenario": "full",
                                    "observer": "adaptive"}
    calls = []
    monkeypatch.setattr(RES, "resolve_policy", lambda *a: calls.append(a))
    task = EpisodeTask(pd_full, "full", 3, settings)
    assert task.policy is pd_full and calls == []
    with pytest.raises(ValueError, match="resolved for scenario 'full'"):
        EpisodeTask(pd_full, "nominal", 3, settings)


def test_the_readme_lists_the_csv_columns_there_are():
    from ntsmc_gym.apps.evaluation.files import CSV_COLUMNS

    text = " ".join((ROOT / "README.md").read_text().split())
    assert "columns `" + ", ".join(CSV_COLUMNS) + "`" in text
