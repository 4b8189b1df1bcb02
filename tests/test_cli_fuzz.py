"""Hostile command lines: every subcommand, its own flags, values at the edges.

Each case calls ``ntsmc_gym.apps.cli.main(argv)`` in this process with flags read from the
subcommand's argparse parser (``ntsmc-gym bench NAME``: from that benchmark's parser) and
values drawn from edge cases (NaN, infinities, -0, 1e308, huge integers, negative numbers,
odd strings, an existing file, a directory, a missing path, malformed JSON). A case must end
with exit code 0, 2 or 130 and no traceback on stderr. Every case that passes validation does
real work, kept tiny by options appended after the random ones (argparse keeps the last
value, but checks every one): one episode of 0.02 s, budgets of 4, one worker, the local
backend, outputs in a temporary directory. Figures are built but neither laid out nor
rendered (``Figure.savefig`` writes an empty file; the plots have their own tests), which
keeps the whole run near a minute on two cores. Seeded (``derandomize``): the same cases every run.
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import functools
import io
import itertools
import traceback
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ntsmc_gym.apps.cli import build_parser, main
from ntsmc_gym.apps.commands._common import Ranged

pytestmark = pytest.mark.slow

#: cases per subcommand (at least 500 in all)
CASES = {"evaluate": 70, "compare": 60, "train": 60, "export-baseline": 50, "tune-ukf": 60,
         "tune-policy": 60, "compare-estimators": 70, "bench": 80, "sweep": 60, "list": 10}

NUMBERS = ["nan", "NaN", "inf", "-inf", "-0", "0", "1", "2", "3", "4", "-5", "0.5", "0.02",
           "1e308", "-1e308", "1e-308", "1e9", "100000000", "9" * 40, "-" + "9" * 25,
           "2147483648", "0x10", "1_000", "1e", "+7", "٣"]
WORDS = ["", " ", "x", "abc", "é∞", "-", "=", ",", "a=b", "0-2", "5-1", "0,0", "1,1",
         "0-1000000000", "nominal", "nominal,nominal", "full", "noise", "pd", "pd,pd", "ctc",
         "nn-ntsmc", "ppo", "sac", "adaptive", "fd", "none", "oracle", "mcss", "de", "tuned",
         "default", "gamma=abc", "gamma=0.99", "gamma=2", "n_steps=1", "batch_size=-3",
         "policy_kwargs={\"net_arch\":[100000]}", "e_scale=0", "e_scale=x",
         "action_rate_weight=1e308", "learning_starts=0", "ent_coef=auto_x", "env", "ukf",
         "loop", "optim", "policies", "classic", "bbob", "tasks", "--help", "-h", "--nope"]
FILES = ["file.txt", "bad.json", "deep.json", "junk.zip", "dir", "missing/none.json",
         "missing.urdf", "gains_dir", "dir/", "/dev/null"]


# ------------------------------------------------------------------ the parsers' own flags
def _capture_parser(run, argv: list[str]) -> argparse.ArgumentParser:
    """The parser a benchmark's ``main`` builds: its ``parse_args`` is intercepted."""
    class Captured(Exception):
        pass

    seen: list[argparse.ArgumentParser] = []
    original = argparse.ArgumentParser.parse_args

    def grab(self, *args, **kwargs):
        seen.append(self)
        raise Captured

    argparse.ArgumentParser.parse_args = grab
    try:
        with contextlib.suppress(Captured):
            run(argv)
    finally:
        argparse.ArgumentParser.parse_args = original
    return seen[-1]


def _flags(parser: argparse.ArgumentParser) -> list[tuple[str, argparse.Action]]:
    """Every ``--long`` option but ``--help`` (which only prints and exits 0)."""
    return [(opt, a) for a in parser._actions for opt in a.option_strings
            if opt.startswith("--") and not isinstance(a, argparse._HelpAction)]


@functools.cache
def _bench_parsers() -> dict[str, argparse.ArgumentParser]:
    import importlib

    from ntsmc_gym.apps import bench

    out = {}
    for name in bench.BENCHMARKS:
        module = importlib.import_module(f"ntsmc_gym.apps.bench.{name}")
        out[name] = _capture_parser(module.main, [])
    from ntsmc_gym.apps.bench import bbob_cli, optim_tasks, optim_ukf

    out["optim ukf"] = _capture_parser(optim_ukf.ukf_main, [])
    out["optim tasks"] = optim_tasks.build_parser()
    out["optim bbob"] = bbob_cli.build_parser()
    return out


@functools.cache
def _subparsers() -> dict[str, argparse.ArgumentParser]:
    parser, _ = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


def _bench_prefix(name: str) -> list[str]:
    """``"optim ukf"`` -> ``["optim", "--suite", "ukf"]``: the argv of a captured parser."""
    head, _, suite = name.partition(" ")
    return [head, *(["--suite", suite] if suite else [])]


# ------------------------------------------------------------------ values and argv
def _valid(action: argparse.Action) -> list[str]:
    """Values the flag accepts, at its edges (the ends of a :class:`Ranged` range)."""
    if action.choices:
        return sorted(map(str, action.choices))
    if isinstance(action.type, Ranged):
        r = action.type
        ends = [r.hi] + ([] if r.lo_open else [r.lo])
        if r.cast is float:
            ends.append(r.lo + min(1e-3, (r.hi - r.lo) / 2) if r.lo_open else (r.lo + r.hi) / 2)
        return [repr(r.cast(v)) for v in ends]
    return []


def _value(draw, action: argparse.Action, root: Path) -> str:
    valid = _valid(action)
    if valid and draw(st.booleans()):
        return draw(st.sampled_from(valid))
    kind = draw(st.integers(0, 9))
    if kind == 0:
        return draw(st.text(max_size=12))
    if kind == 1:
        return str(draw(st.integers(-10**30, 10**30)))
    if kind == 2:
        return repr(draw(st.floats(allow_nan=True, allow_infinity=True)))
    if kind == 3:
        return str(draw(st.integers(0, 12)))
    pool = NUMBERS + WORDS + [str(root / f) if not f.startswith("/") else f for f in FILES]
    return draw(st.sampled_from(pool))


@st.composite
def _random_flags(draw, parser: argparse.ArgumentParser, root: Path) -> list[str]:
    flags = _flags(parser)
    argv: list[str] = []
    for _ in range(draw(st.integers(0, 4))):
        if not flags or draw(st.integers(0, 24)) == 0:
            argv.append(draw(st.sampled_from(["--nope", "-x", "--", "---"])))
            continue
        opt, action = draw(st.sampled_from(flags))
        argv.append(opt)
        if action.nargs == 0:
            continue
        count = draw(st.integers(1, 3)) if action.nargs in ("+", "*") else 1
        argv += [_value(draw, action, root) for _ in range(count)]
    return argv


def _has(argv: list[str], *opts: str) -> bool:
    return any(a in opts for a in argv)


def _tiny(command: str, argv: list[str], out: Path) -> list[str]:
    """Options appended after the random ones so that a valid case does tiny work."""
    env = ["--episode-seconds", "0.02", "--backend", "local"]
    if command == "evaluate":
        return (([] if _has(argv, "--policy") else ["--policy", "pd"])
                + env + ["--episodes", "1", "--workers", "1", "--out", str(out)])
    if command == "compare":
        return (([] if _has(argv, "--policies") else ["--policies", "pd"])
                + ([] if _has(argv, "--scenarios") else ["--scenarios", "nominal"])
                + env + ["--episodes", "1", "--workers", "1", "--out", str(out)])
    if command == "list":
        return []
    if command == "sweep":
        return (([] if _has(argv, "--knob") else ["--knob", "payload_mass"])
                + ([] if _has(argv, "--values") else ["--values", "0,2"])
                + ([] if _has(argv, "--policies") else ["--policies", "pd"])
                + ([] if _has(argv, "--scenario") else ["--scenario", "nominal"])
                + env + ["--episodes", "1", "--workers", "1", "--out", str(out)])
    if command == "train":
        algo = next((argv[i + 1] for i, a in enumerate(argv[:-1]) if a == "--algo"), "sac")
        tiny = {"ppo": ["n_steps=8", "batch_size=8", "n_epochs=1"],
                "sac": ["learning_starts=0", "buffer_size=64", "batch_size=8"],
                "td3": ["learning_starts=0", "buffer_size=64", "batch_size=8"]}.get(algo, [])
        given = {argv[i + 1].partition("=")[0] for i, a in enumerate(argv[:-1])
                 if a == "--hyperparam"}
        extra = [x for h in tiny if h.partition("=")[0] not in given for x in ("--hyperparam", h)]
        return (([] if _has(argv, "--algo") else ["--algo", "sac"]) + extra + env
                + ["--timesteps", "2", "--n-envs", "1", "--torch-threads", "1", "--no-progress",
                   "--out", str(out)]
                + ([] if _has(argv, "--eval-freq") else ["--eval-freq", "0"])
                + ([] if _has(argv, "--checkpoint-freq") else ["--checkpoint-freq", "0"])
                + (["--seeds", "0"] if _has(argv, "--seeds") else []))
    if command == "export-baseline":
        return [] if _has(argv, "--dest", "--table") else ["--dest", str(out)]
    if command == "tune-ukf":
        return env + ["--budget", "4", "--episode-seeds", "0", "--workers", "1",
                      "--no-progress", "--out", str(out) + ".json"]
    if command == "tune-policy":
        return (([] if _has(argv, "--policy") else ["--policy", "pd"]) + env
                + ["--budget", "4", "--episode-seeds", "0", "--workers", "1", "--no-progress",
                   "--out", str(out) + ".json"])
    if command == "compare-estimators":
        tiny = ["--episode-seconds", "0.02", "--episode-seeds", "0"]
        if _has(argv, "--closed-loop"):
            tiny += ["--workers", "1"]
            if not _has(argv, "--policies"):
                tiny += ["--policies", "pd"]
            if not _has(argv, "--scenarios", "--scenario"):
                tiny += ["--scenarios", "nominal"]
        return tiny
    return []


BENCH_TINY = {
    "env": ["--steps", "2", "--repeats", "1"],
    "ukf": ["--steps", "2", "--repeats", "1", "--no-augmented"],
    "policies": ["--steps", "2", "--repeats", "1", "--seconds", "0.02", "--seeds", "0"],
    "loop": ["--steps", "1", "--repeats", "1", "--no-augmented", "--compare-seconds", "0",
             "--batch", "1"],
    "optim": ["--budget", "8", "--seeds", "1", "--dims", "2", "--functions", "sphere",
              "--methods", "mcss", "--n-agents", "4"],
    "optim ukf": ["--budget", "4", "--seeds", "1", "--episode-seeds", "0", "--episode-seconds",
                  "0.02", "--methods", "mcss", "--n-agents", "4"],
    "optim tasks": ["--tasks", "ukf", "--budgets", "10", "--seeds", "1", "--methods", "mcss",
                    "--ukf-seconds", "0.02", "--policy-seconds", "0.02", "--train-seeds",
                    "1000", "--policy-train-seeds", "1000", "--heldout-seeds", "9300",
                    "--workers", "1"],
    "optim bbob": ["--functions", "1", "--dims", "2", "--instances", "1", "--budgets", "2",
                   "--methods", "mcss", "--n-agents", "4"],
}


@st.composite
def _argv(draw, command: str, root: Path, counter: itertools.count) -> list[str]:
    out = root / "out" / f"{command}_{next(counter)}"
    if command == "bench":
        benches = _bench_parsers()
        name = draw(st.sampled_from([*benches, "nope", ""]))
        if name not in benches:
            return ["bench", *([name] if name else []), *draw(_random_flags(
                _subparsers()["bench"], root))]
        flags = draw(_random_flags(benches[name], root))
        outs = ["--out", str(out)] if _has(flags, "--out") else []
        return ["bench", *_bench_prefix(name), *flags, *BENCH_TINY[name], *outs]
    parser = _subparsers()[command]
    argv = [command]
    for action in [a for a in parser._actions if not a.option_strings]:  # positionals
        if draw(st.booleans()):
            argv.append(_value(draw, action, root))
    argv += draw(_random_flags(parser, root))
    return argv + _tiny(command, argv[1:], out)


# ------------------------------------------------------------------ the test
@pytest.fixture(scope="module")
def fuzz_root(tmp_path_factory) -> Path:
    """Files and directories the values point at, and the output root."""
    root = tmp_path_factory.mktemp("fuzz")
    (root / "file.txt").write_text("hello\n")
    (root / "bad.json").write_text("{not json")
    (root / "deep.json").write_text("[" * 100_000)
    (root / "junk.zip").write_bytes(b"\x00" * 64)
    (root / "dir").mkdir()
    (root / "gains_dir").mkdir()
    (root / "gains_dir" / "puma560_nominal_pd.json").write_text('{"format": 1}')
    (root / "out").mkdir()
    return root


@pytest.fixture(autouse=True)
def _no_png_rendering(monkeypatch):
    """Figures are built, neither laid out nor rendered (the plots' own tests do that)."""
    import matplotlib.figure

    def save(self, fname, *args, **kwargs):
        Path(fname).write_bytes(b"")

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", save)
    monkeypatch.setattr(matplotlib.figure.Figure, "tight_layout", lambda self, *a, **k: None)


def _run(argv: list[str]) -> tuple[int, str]:
    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        try:
            code = main(argv)
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
        except BaseException:  # anything else escaping main is a bug
            return -1, err.getvalue() + traceback.format_exc()
    return code, err.getvalue()


@pytest.mark.parametrize("command", list(CASES))
def test_hostile_command_lines_exit_cleanly(command, fuzz_root, monkeypatch):
    monkeypatch.chdir(fuzz_root)  # default outputs (tuned.json, results/...) land here
    counter = itertools.count()
    codes: collections.Counter = collections.Counter()

    @settings(max_examples=CASES[command], derandomize=True, deadline=None, database=None,
              suppress_health_check=list(HealthCheck))
    @given(argv=_argv(command, fuzz_root, counter))
    def case(argv: list[str]) -> None:
        code, err = _run(argv)
        codes[code] += 1
        assert code in (0, 2, 130) and "Traceback" not in err, (
            f"ntsmc-gym {' '.join(argv)!r} -> exit {code}\n{err[-3000:]}")

    case()
    print(f"{command}: {sum(codes.values())} cases, exit codes {dict(sorted(codes.items()))}")


def test_the_fuzz_covers_every_subcommand():
    assert set(CASES) == set(_subparsers())
    assert set(BENCH_TINY) == set(_bench_parsers())
    assert sum(CASES.values()) >= 500
