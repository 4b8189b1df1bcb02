"""Provenance of output sets (``ntsmc_gym.apps.provenance``) and the packaging it rests on.

An output set records the package version, the library versions and Python, and the git
revision only when the package runs from its own checkout: an installed wheel inside an
unrelated git repository must not report that repository's commit (the slow test builds,
installs and runs a real wheel). The version has one source, ``ntsmc_gym.__version__``; the
distribution metadata, ``ntsmc-gym --version`` and CITATION.cff agree with it.
"""

from __future__ import annotations

import importlib.metadata
import json
import os
import platform
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import ntsmc_gym
from ntsmc_gym.apps import provenance as P

ROOT = Path(__file__).resolve().parents[1]
LIBRARY_DISTRIBUTIONS = {"gymnasium": "gymnasium", "pybullet": "pybullet", "pinocchio": "pin",
                         "torch": "torch", "stable-baselines3": "stable-baselines3",
                         "numpy": "numpy"}


def _env_without_git() -> dict[str, str]:
    return {k: v for k, v in os.environ.items() if not k.startswith("GIT_")}


def _git(cwd: Path, *args: str) -> str:
    return subprocess.run(["git", "-c", "user.name=t", "-c", "user.email=t@t", *args],
                          cwd=cwd, check=True, capture_output=True, text=True,
                          env=_env_without_git()).stdout.strip()


def _source_version() -> str:
    """The version in the source tree's ``ntsmc_gym/__init__.py`` (what pyproject reads)."""
    text = (ROOT / "ntsmc_gym" / "__init__.py").read_text(encoding="utf-8")
    return re.search(r'(?m)^__version__ = "([^"]+)"$', text).group(1)


def _running_from_the_source_tree() -> bool:
    return Path(ntsmc_gym.__file__).resolve().parent == ROOT / "ntsmc_gym"


# ------------------------------------------------------------------ the source tree
def test_source_tree_provenance_has_the_repository_revision_and_every_version():
    if not _running_from_the_source_tree() or not (ROOT / ".git").exists():
        pytest.skip("the tests do not run on a git checkout's own package")
    prov = P.provenance()
    assert prov["git_revision"] == _git(ROOT, "rev-parse", "HEAD")
    assert prov["git_dirty"] is bool(_git(ROOT, "status", "--porcelain", "--", "ntsmc_gym"))
    assert prov["package"] == "ntsmc-gym"
    assert prov["version"] == ntsmc_gym.__version__ == _source_version()
    assert prov["python"] == platform.python_version()
    assert prov["libraries"] == {k: importlib.metadata.version(d)
                                 for k, d in LIBRARY_DISTRIBUTIONS.items()}
    json.dumps(prov, allow_nan=False)  # goes into results.json as it is
    text = P.provenance_text(prov)
    assert text.startswith(f"ntsmc-gym {ntsmc_gym.__version__} (commit {prov['git_revision'][:12]}")
    assert all(f"{k} {v}" in text for k, v in prov["libraries"].items())


def test_one_version_everywhere(capsys):
    assert importlib.metadata.version("ntsmc-gym") == ntsmc_gym.__version__ == _source_version()
    pyproject = (ROOT / "pyproject.toml").read_text(encoding="utf-8")
    assert re.search(r'(?m)^dynamic = \["version"\]$', pyproject)
    assert re.search(r'(?m)^version = \{ attr = "ntsmc_gym.__version__" \}$', pyproject)
    cff = (ROOT / "CITATION.cff").read_text(encoding="utf-8")
    assert re.search(r"(?m)^version: (\S+)$", cff).group(1) == ntsmc_gym.__version__
    from ntsmc_gym.apps.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out == f"ntsmc-gym {ntsmc_gym.__version__}\n"


def test_packaging_files():
    for name in ("LICENSE", "CITATION.cff", "CHANGELOG.md", "ntsmc_gym/py.typed"):
        assert (ROOT / name).is_file(), name
    assert "Copyright (c) 2026 the ntsmc-gym authors" in (ROOT / "LICENSE").read_text()
    pyproject = (ROOT / "pyproject.toml").read_text(encoding="utf-8")
    assert '"py.typed"' in pyproject and 'license = "MIT"' in pyproject
    bench = re.search(r"(?m)^bench = \[(.*)\]$", pyproject).group(1)
    assert '"filterpy==2.0.0"' in bench  # `ntsmc-gym bench ukf` imports filterpy


def test_provenance_sits_at_the_bottom_of_the_apps():
    import ast

    tree = ast.parse(Path(P.__file__).read_text(encoding="utf-8"))
    names = [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
    names += [("." * n.level) + (n.module or "") for n in ast.walk(tree)
              if isinstance(n, ast.ImportFrom)]
    assert not [m for m in names if m.startswith((".", "ntsmc_gym.apps"))], names


# ------------------------------------------------------------------ foreign checkouts
def _commit_all(repo: Path) -> str:
    _git(repo, "add", "-A")
    _git(repo, "commit", "-q", "-m", "x")
    return _git(repo, "rev-parse", "HEAD")


def _fake_package(where: Path) -> Path:
    pkg = where / "ntsmc_gym"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text('__version__ = "0.0.0"\n')
    return pkg


def test_revision_only_from_a_checkout_of_this_project(tmp_path, monkeypatch):
    # a checkout of this project: the revision and whether ntsmc_gym/ has changes
    own = tmp_path / "own"
    pkg = _fake_package(own)
    (own / "pyproject.toml").write_text('[project]\nname = "ntsmc-gym"\n')
    _git(own, "init", "-q")
    head = _commit_all(own)
    assert P.source_checkout(pkg) == own.resolve()
    assert P.source_revision(pkg) == (head, False)
    (pkg / "new.py").write_text("x = 1\n")
    assert P.source_revision(pkg) == (head, True)

    # somebody else's repository holding an installed copy (a --target dir, a .venv)
    foreign = tmp_path / "foreign"
    (foreign / "site").mkdir(parents=True)
    site_pkg = _fake_package(foreign / "site")
    (foreign / "pyproject.toml").write_text('[project]\nname = "other"\n')
    _git(foreign, "init", "-q")
    _commit_all(foreign)
    assert P.source_checkout(site_pkg) is None and P.source_revision(site_pkg) is None
    # ... also when the copy sits at that repository's top
    top_pkg = foreign / "ntsmc_gym"
    shutil.copytree(site_pkg, top_pkg)
    _commit_all(foreign)
    assert P.source_checkout(top_pkg) is None  # its pyproject names another project
    # the caller's GIT_DIR (a git hook, say) does not redirect the question
    monkeypatch.setenv("GIT_DIR", str(foreign / ".git"))
    assert P.source_revision(pkg) == (head, True)
    monkeypatch.delenv("GIT_DIR")

    # a checkout of this project whose package directory is not tracked there
    untracked = tmp_path / "untracked"
    untracked.mkdir()
    (untracked / "pyproject.toml").write_text('[project]\nname = "ntsmc-gym"\n')
    _git(untracked, "init", "-q")
    _commit_all(untracked)
    assert P.source_checkout(_fake_package(untracked)) is None

    # no checkout at all
    assert P.source_revision(_fake_package(tmp_path / "plain")) is None
    assert P.revision_text({"git_revision": None}) == "installed package (no source revision)"


# ------------------------------------------------------------------ the output sets
def test_results_and_report_carry_the_provenance_and_link_only_their_own_files(
        tmp_path, monkeypatch):
    from ntsmc_gym.apps.evaluation import EvalSettings, plots, runs
    from ntsmc_gym.apps.evaluation.report import markdown_report

    def fake_plots(traces, staging, prefix, *args, **kwargs):  # the files only: fast
        (staging / f"{prefix}tracking.png").write_bytes(b"png")
        return [f"{prefix}tracking.png"]

    monkeypatch.setattr(runs, "_plots_for", fake_plots)
    monkeypatch.setattr(plots, "plot_joint_rmse",
                        lambda rows, path, *a, **k: Path(path).write_bytes(b"png"))
    out = tmp_path / "ev"
    settings = EvalSettings(episode_seconds=0.1)
    rows = runs.evaluate_command("pd", "nominal", 1, 0, out, settings, quiet=True)
    data = json.loads((out / "results.json").read_text())
    expected = P.provenance()
    assert data["provenance"] == expected
    assert set(expected["libraries"]) == set(LIBRARY_DISTRIBUTIONS)
    report = (out / "report.md").read_text()
    assert f"- Software: {P.provenance_text(expected)}." in report

    # a report's links resolve inside its output set (a wheel user has no docs/ or README);
    # the RL-baseline line names its doc as text
    rl_rows = [{**r, "policy": "ppo"} for r in rows]
    texts = [report, markdown_report(rl_rows, ["ppo"], ["nominal"], settings, [0], "cmd", 1.0,
                                     {"nominal": ["tracking.png"]}, 1, expected)]
    assert "baselines.md in the ntsmc-gym documentation" in texts[1]
    for text in texts:
        for target in re.findall(r"\]\(([^)\s]+)", text):
            assert "/" not in target and not target.startswith("#"), target
        assert "../" not in text and "README" not in text
    for target in re.findall(r"\]\(([^)\s]+)", report):
        assert (out / target).is_file(), target


# ------------------------------------------------------------------ a real wheel
def _copy_source(dst: Path) -> None:
    """The files a fresh clone has (tracked, plus new ones not ignored), so the build does not
    write build/ or stale copies into the working tree, nor pick up its build/ leftovers."""
    try:
        out = subprocess.run(["git", "ls-files", "-z", "--cached", "--others",
                              "--exclude-standard"], cwd=ROOT, check=True,
                             capture_output=True, env=_env_without_git()).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("the repository root is not a git checkout")
    for name in filter(None, out.decode("utf-8").split("\0")):
        src = ROOT / name
        if src.is_file():
            (dst / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dst / name)


@pytest.mark.slow
def test_installed_wheel_inside_a_foreign_repository_reports_no_foreign_commit(tmp_path):
    try:
        setuptools = importlib.metadata.version("setuptools")
    except importlib.metadata.PackageNotFoundError:
        pytest.skip("setuptools is not installed (needed to build without isolation)")
    if int(setuptools.split(".")[0]) < 77:
        pytest.skip(f"setuptools {setuptools} < 77 (the build-system requirement)")
    src, wheels = tmp_path / "src", tmp_path / "wheels"
    src.mkdir()
    _copy_source(src)
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q"]
    subprocess.run([*pip, "wheel", "--no-deps", "--no-build-isolation", "--no-index",
                    "-w", str(wheels), str(src)], check=True, capture_output=True)
    (wheel,) = wheels.glob("ntsmc_gym-*.whl")
    assert wheel.name.startswith(f"ntsmc_gym-{_source_version()}-")
    import zipfile

    names = set(zipfile.ZipFile(wheel).namelist())
    assert "ntsmc_gym/py.typed" in names and "ntsmc_gym/apps/provenance.py" in names
    assert any(n.endswith(".dist-info/licenses/LICENSE") for n in names)

    # somebody else's git repository, with a commit, holding the installed package
    foreign = tmp_path / "project"
    foreign.mkdir()
    _git(foreign, "init", "-q")
    (foreign / "pyproject.toml").write_text('[project]\nname = "someone-else"\n')
    foreign_head = _commit_all(foreign)
    site = foreign / "site"
    subprocess.run([*pip, "install", "--no-deps", "--no-index", "--target", str(site),
                    str(wheel)], check=True, capture_output=True)
    code = ("import importlib.metadata, json, ntsmc_gym\n"
            "from ntsmc_gym.apps.provenance import provenance, provenance_text\n"
            "p = provenance()\n"
            "print(json.dumps({'file': ntsmc_gym.__file__, 'provenance': p,\n"
            "                  'text': provenance_text(p),\n"
            "                  'metadata': importlib.metadata.version('ntsmc-gym')}))\n")
    env = {**_env_without_git(), "PYTHONPATH": str(site)}
    res = subprocess.run([sys.executable, "-c", code], cwd=foreign, env=env, check=True,
                         capture_output=True, text=True)
    got = json.loads(res.stdout)
    assert Path(got["file"]).resolve().is_relative_to(site.resolve())  # the wheel, not ours
    prov = got["provenance"]
    assert prov["version"] == got["metadata"] == _source_version()
    assert prov.get("git_revision") is None and prov.get("git_dirty") is None
    assert foreign_head not in res.stdout and foreign_head[:7] not in got["text"]
    assert "installed package (no source revision)" in got["text"]
    assert all(prov["libraries"][k] == importlib.metadata.version(d)
               for k, d in LIBRARY_DISTRIBUTIONS.items())
    version = subprocess.run([sys.executable, "-m", "ntsmc_gym.apps.cli", "--version"],
                             cwd=foreign, env=env, capture_output=True, text=True)
    assert (version.returncode, version.stdout) == (0, f"ntsmc-gym {_source_version()}\n")
