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
