"""The apps survive faults: bad paths and seeds fail at once, Ctrl-C ends promptly with 130,
outputs are written as whole sets, internal errors keep their traceback."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import pytest

from ntsmc_gym.apps import jobs
from ntsmc_gym.apps.cli import main
from ntsmc_gym.apps.outputs import (
    MARKER,
    STAGING_MARKER,
    OutputSet,
    atomic_write_json,
    check_output_path,
    is_output_set,
)

TINY = ["--episodes", "1", "--episode-seconds", "0.1"]


# ------------------------------------------------------------------ output paths
@pytest.mark.parametrize("bad", ["file", "/proc/x", "foreign"])
def test_bad_output_path_fails_at_once_with_exit_2(bad, tmp_path, capsys, monkeypatch):
    if bad == "file":
        out = tmp_path / "a_file"
        out.write_text("not a directory")
    elif bad == "foreign":
        out = tmp_path / "mine"
        out.mkdir()
        (out / "thesis.tex").write_text("precious")
    else:
        out = Path(bad)
    ran = []
    monkeypatch.setattr("ntsmc_gym.apps.evaluation.runs.run_tasks",
                        lambda *a, **k: ran.append(1) or [])
    t0 = time.perf_counter()
    assert main(["evaluate", "--policy", "pd", "--out", str(out), *TINY]) == 2
    assert time.perf_counter() - t0 < 10
    err = capsys.readouterr().err
    assert err.startswith("ntsmc-gym: error:") and "Traceback" not in err
    assert str(out) in err
    assert not ran  # no episode ran
    if bad == "foreign":
        assert (out / "thesis.tex").read_text() == "precious"


@pytest.mark.parametrize("argv", [
    ["evaluate", "--policy", "pd", "--seed", "-5"],
    ["compare", "--seed", "-1"],
    ["compare", "--seed", "x"],
])
def test_bad_seed_is_an_argparse_error(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "--seed" in err and "Traceback" not in err


def test_internal_errors_keep_their_traceback(tmp_path, monkeypatch):
    def broken(*args, **kwargs):
        raise ValueError("a bug deep inside")

    monkeypatch.setattr("ntsmc_gym.apps.evaluation.runs.run_tasks", broken)
    with pytest.raises(ValueError, match="a bug deep inside"):
        main(["evaluate", "--policy", "pd", "--out", str(tmp_path / "o"), *TINY])
    assert not (tmp_path / "o").exists()


def test_check_output_path_kinds(tmp_path):
    (tmp_path / "f").write_text("x")
    with pytest.raises(ValueError, match="not a directory"):
        check_output_path(tmp_path / "f")
    with pytest.raises(ValueError, match="is a directory"):
        check_output_path(tmp_path, kind="file")
    with pytest.raises(ValueError, match="not a directory"):
        check_output_path(tmp_path / "f" / "sub" / "x.json", kind="file")
    assert check_output_path(tmp_path / "new" / "deep") == (tmp_path / "new" / "deep")


# ------------------------------------------------------------------ output sets
@pytest.mark.parametrize("decoy", ["results.json", MARKER])
def test_a_results_json_or_forged_marker_does_not_make_a_directory_replaceable(
        decoy, tmp_path, capsys):
    """The data-loss bug: a directory holding a results.json (or a marker file that this
    package did not write) beside a user's work was replaced whole."""
    out = tmp_path / "P"
    out.mkdir()
    (out / decoy).write_text("{}")
    (out / "thesis.tex").write_text("work")
    rc = main(["evaluate", "--policy", "pd", "--observer", "fd", "--scenario", "nominal",
               *TINY, "--out", str(out)])
    assert rc == 2
    assert "not empty" in capsys.readouterr().err
    assert (out / "thesis.tex").read_text() == "work"
    assert sorted(p.name for p in out.iterdir()) == sorted([decoy, "thesis.tex"])
    assert [p.name for p in tmp_path.iterdir()] == ["P"]  # nothing left behind


def test_marker_names_the_command_and_is_recognised(tmp_path):
    out = tmp_path / "run"
    with OutputSet(out, command="compare") as staging:
        (staging / "a.txt").write_text("1")
    import json
    assert json.loads((out / MARKER).read_text())["command"] == "compare"
    assert is_output_set(out)
    (out / MARKER).write_text("an ntsmc-gym output set, replaced whole by each run\n")
    assert is_output_set(out)  # sets written before the marker named the command
    (out / MARKER).write_text('{"command": "compare"}')
    assert not is_output_set(out)
    with pytest.raises(ValueError, match="needs the name"):
        OutputSet(tmp_path / "x", command="")


def test_stale_staging_of_a_killed_run_is_removed_by_the_next_run(tmp_path):
    out = tmp_path / "run"
    dead = subprocess.Popen(["true"])
    dead.wait()  # a pid that has ended
    stale = tmp_path / ".run.staging-abc123"
    stale.mkdir()
    (stale / STAGING_MARKER).write_text(f'{{"pid": {dead.pid}}}')
    (stale / "half.csv").write_text("x")
    live = tmp_path / ".run.staging-live"  # a run still going (this process)
    live.mkdir()
    (live / STAGING_MARKER).write_text(f'{{"pid": {os.getpid()}}}')
    foreign = tmp_path / ".run.staging-notours"  # no marker: never touched
    foreign.mkdir()
    with OutputSet(out, command="test") as staging:
        (staging / "a.txt").write_text("1")
    left = sorted(p.name for p in tmp_path.iterdir())
    assert left == sorted(["run", ".run.staging-live", ".run.staging-notours"])
    assert not (out / STAGING_MARKER).exists()


def test_output_set_replaces_whole_and_discards_on_error(tmp_path):
    out = tmp_path / "run"
    with OutputSet(out, command="test") as staging:
        (staging / "old.png").write_text("1")
    assert (out / "old.png").is_file() and (out / MARKER).is_file()
    with pytest.raises(KeyboardInterrupt), OutputSet(out, command="test") as staging:
        (staging / "half.csv").write_text("2")
        raise KeyboardInterrupt
    assert sorted(p.name for p in out.iterdir()) == sorted([MARKER, "old.png"])
    with OutputSet(out, command="test") as staging:
        (staging / "new.png").write_text("3")
    assert sorted(p.name for p in out.iterdir()) == sorted([MARKER, "new.png"])  # no stale
    assert [p.name for p in tmp_path.iterdir()] == ["run"]  # no staging left over


@pytest.mark.slow
def test_rerun_into_old_directory_leaves_no_stale_files(tmp_path, capsys):
    out = tmp_path / "ev"
    assert main(["evaluate", "--policy", "pd", "--observer", "fd", "--scenario", "nominal",
                 "--out", str(out), *TINY]) == 0
    (out / "stale_plot.png").write_bytes(b"old")
    assert main(["evaluate", "--policy", "pd", "--observer", "fd", "--scenario", "nominal",
                 "--out", str(out), *TINY]) == 0
    names = {p.name for p in out.iterdir()}
    assert "stale_plot.png" not in names
    assert {"report.md", "results.csv", "results.json"} <= names  # evaluate writes a report


def test_atomic_json_is_strict(tmp_path):
    path = atomic_write_json(tmp_path / "x.json", {"a": float("nan"), "b": [float("inf")]})
    text = path.read_text()
    assert "NaN" not in text and "Infinity" not in text
    import json

    assert json.loads(text) == {"a": None, "b": [None]}


# ------------------------------------------------------------------ jobs
def _fail_on_three(x: int) -> int:
    if x == 3:
        raise RuntimeError("job 3 failed")
    return x * x


def test_run_jobs_ordered_and_first_error_propagates():
    assert jobs.run_jobs(_fail_on_three, [0, 1, 2], workers=2) == [0, 1, 4]
    with pytest.raises(RuntimeError, match="job 3 failed"):
        jobs.run_jobs(_fail_on_three, [1, 2, 3, 4], workers=2)
    with pytest.raises(ValueError, match="workers must be a positive integer, got 0"):
        jobs.run_jobs(_fail_on_three, [1], workers=0)


# ------------------------------------------------------------------ Ctrl-C
@pytest.mark.slow
@pytest.mark.parametrize("delay", [3.0, 8.0])
def test_ctrl_c_ends_compare_with_130_promptly(delay, tmp_path, cli_command):
    """SIGINT to the whole process group (what a terminal's Ctrl-C does) while episodes run in
    two worker processes: exit 130 within 15 s, and either no output set or a complete one."""
    out = tmp_path / "cmp"
    cmd = cli_command
    proc = subprocess.Popen([*cmd, "compare", "--policies", "pd,nn-ntsmc,ctc",
                             "--scenarios", "full,noise", "--episodes", "4", "--workers", "2",
                             "--out", str(out)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True)
    time.sleep(delay)
    t0 = time.perf_counter()
    os.killpg(proc.pid, signal.SIGINT)
    try:
        _, err = proc.communicate(timeout=15)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        pytest.fail("compare did not end within 15 s of Ctrl-C")
    assert time.perf_counter() - t0 < 15
    assert proc.returncode == 130, err.decode()[-2000:]
    assert "Traceback" not in err.decode()
    if out.exists():  # only a complete set may exist
        assert {"report.md", "results.csv", "results.json", MARKER} <= {
            p.name for p in out.iterdir()}
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_output_set_has_the_usual_permissions(tmp_path):
    out = tmp_path / "perm"
    with OutputSet(out, command="test") as staging:
        atomic_write_json(staging / "a.json", {"x": 1})
    mask = os.umask(0)
    os.umask(mask)
    assert (out.stat().st_mode & 0o777) == (0o777 & ~mask)
    assert ((out / "a.json").stat().st_mode & 0o777) == (0o666 & ~mask)
