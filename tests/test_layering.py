"""Architecture rules of docs/architecture.md, checked on the source text (``ast``, no imports).

(a) nothing in the core imports ``ntsmc_gym.apps``;
(b) ``ntsmc_gym.optim`` and ``ntsmc_gym.filters`` import only numpy, scipy, the standard
    library and their own package;
(c) wrappers and policies never access ``.unwrapped`` (they read the task spec and the spaces);
(d) no module of the package is over 500 lines;
(e) no text file of the repository refers to material outside it (the team's notes folder,
    its two note files, or absolute paths on the development machine).
"""

from __future__ import annotations

import ast
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "ntsmc_gym"
APPS = PACKAGE / "apps"
MAX_LINES = 500
#: packages that may import nothing but numpy, scipy, the standard library and themselves
NUMERIC_ONLY = ("optim", "filters")
NUMERIC_ALLOWED = {"numpy", "scipy"}
#: packages whose modules must not touch ``env.unwrapped``
SPEC_READERS = ("wrappers", "policies")
#: file types that are never text (skipped by the reference check)
BINARY_SUFFIXES = {".png", ".zip", ".pkl", ".gif", ".jpg", ".jpeg", ".npz", ".npy", ".pt",
                   ".pth", ".gz", ".tar", ".whl", ".pdf", ".so", ".pyc"}
# The patterns are assembled from pieces so that this file does not match them itself.
_NOTES = "ALGO" + "RITHMS" + r"\.md|" + "DES" + "IGN" + r"\.md"
_SHARED = r"\.\./" + "sha" + "red"
_ABSOLUTE = r"(?<![\w.~-])/(?:" + "wo" + "rk|ro" + "ot|ho" + r"me)(?![\w-])"
OUTSIDE_REFERENCE = re.compile(f"{_SHARED}|{_NOTES}|{_ABSOLUTE}")


# ------------------------------------------------------------------ helpers
def _package_modules() -> list[Path]:
    return sorted(p for p in PACKAGE.rglob("*.py") if "__pycache__" not in p.parts)


def _core_modules() -> list[Path]:
    return [p for p in _package_modules() if APPS not in p.parents]


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imported_modules(path: Path) -> list[tuple[int, str]]:
    """Absolute names of every module ``path`` imports (anywhere, lazily or not), with the
    line; relative imports are resolved against the module's package. String arguments of
    ``importlib.import_module`` / ``__import__`` count as imports too."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: list[tuple[int, str]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            found.append((node.lineno, mod))
            # ``from pkg import sub`` may import the submodule pkg.sub
            found += [(node.lineno, f"{mod}.{alias.name}") for alias in node.names
                      if alias.name != "*"]
        elif isinstance(node, ast.Call):
            func = node.func
            fname = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")
            if (fname in ("import_module", "__import__") and node.args
                    and isinstance(node.args[0], ast.Constant)
                    and isinstance(node.args[0].value, str)):
                found.append((node.lineno, node.args[0].value))
    return found


def _rel(path: Path) -> str:
    return path.relative_to(ROOT).as_posix()


def _repository_files() -> list[Path]:
    """Tracked files plus new files not ignored (so that uncommitted work is checked too),
    as they are on disk now."""
    try:
        out = subprocess.run(
            ["git", "ls-files", "--cached", "--others", "--exclude-standard", "-z"],
            cwd=ROOT, check=True, capture_output=True,
        ).stdout
    except (OSError, subprocess.CalledProcessError) as exc:  # pragma: no cover
        pytest.skip(f"not a git checkout ({exc})")
    names = sorted({n for n in out.decode("utf-8").split("\0") if n})
    return [ROOT / n for n in names if (ROOT / n).is_file()]


# ------------------------------------------------------------------ (a)
def test_core_never_imports_apps():
    bad = [f"{_rel(p)}:{line}: imports {mod}"
           for p in _core_modules()
           for line, mod in _imported_modules(p)
           if mod == "ntsmc_gym.apps" or mod.startswith("ntsmc_gym.apps.")]
    assert not bad, "core modules import the applications layer:\n" + "\n".join(bad)


# ------------------------------------------------------------------ (b)
@pytest.mark.parametrize("package", NUMERIC_ONLY)
def test_numeric_packages_depend_on_numpy_scipy_only(package):
    own = f"ntsmc_gym.{package}"
    stdlib = set(sys.stdlib_module_names)
    bad = []
    for path in sorted((PACKAGE / package).rglob("*.py")):
        for line, mod in _imported_modules(path):
            top = mod.split(".")[0]
            if mod == own or mod.startswith(own + "."):
                continue
            if top in stdlib or top in NUMERIC_ALLOWED:
                continue
            bad.append(f"{_rel(path)}:{line}: imports {mod}")
    assert not bad, (f"{own} may import only numpy, scipy, the standard library and itself:\n"
                     + "\n".join(bad))


# ------------------------------------------------------------------ (c)
@pytest.mark.parametrize("package", SPEC_READERS)
def test_wrappers_and_policies_never_use_unwrapped(package):
    bad = []
    for path in sorted((PACKAGE / package).rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and node.attr == "unwrapped":
                bad.append(f"{_rel(path)}:{node.lineno}: .unwrapped")
            elif (isinstance(node, ast.Call) and getattr(node.func, "id", "") == "getattr"
                  and len(node.args) >= 2 and isinstance(node.args[1], ast.Constant)
                  and node.args[1].value == "unwrapped"):
                bad.append(f"{_rel(path)}:{node.lineno}: getattr(..., 'unwrapped')")
    assert not bad, ("wrappers and policies must read only the task spec and the spaces:\n"
                     + "\n".join(bad))


# ------------------------------------------------------------------ (d)
def test_no_module_over_500_lines():
    bad = []
    for path in _package_modules():
        with path.open(encoding="utf-8") as fh:
            n = sum(1 for _ in fh)
        if n > MAX_LINES:
            bad.append(f"{_rel(path)}: {n} lines")
    assert not bad, f"modules over {MAX_LINES} lines (split them):\n" + "\n".join(bad)


# ------------------------------------------------------------------ (e)
def test_no_reference_outside_the_repository():
    bad = []
    for path in _repository_files():
        if path.suffix.lower() in BINARY_SUFFIXES:
            continue
        data = path.read_bytes()
        if b"\0" in data[:8192]:
            continue  # binary content under another name
        text = data.decode("utf-8", errors="replace")
        for lineno, line in enumerate(text.splitlines(), start=1):
            for hit in sorted({m.group(0) for m in OUTSIDE_REFERENCE.finditer(line)}):
                bad.append(f"{_rel(path)}:{lineno}: {hit!r} in {line.strip()[:90]!r}")
    assert not bad, ("files refer to material outside the repository (point to docs/ "
                     "instead, or use a relative path):\n" + "\n".join(bad))


def test_reference_pattern_itself():
    """The pattern catches what it should and spares relative paths and URLs."""
    hits = ["see ../" + "shared/x", "ALGO" + "RITHMS.md", "DES" + "IGN.md",
            '"/' + 'work/main/cli.py"', "--out /" + "root/x", "/" + "home/u/arm.urdf"]
    misses = ["docs/algorithms.md", "runs/sac", "https://example.org/" + "work/x",
              "src/" + "home/x", "/" + "workspace", "/nonexistent/arm.urdf"]
    assert all(OUTSIDE_REFERENCE.search(s) for s in hits)
    assert not any(OUTSIDE_REFERENCE.search(s) for s in misses)


# ------------------------------------------------------------------ (f)
def _module_index() -> dict[str, Path]:
    return {_module_name(p): p for p in _package_modules()}


def _ancestors(name: str) -> list[str]:
    parts = name.split(".")
    return [".".join(parts[:i]) for i in range(1, len(parts))]


def import_graph(prefix: str = "ntsmc_gym.apps") -> dict[str, set[str]]:
    """Module -> the package modules it imports (at module level or inside functions),
    restricted to ``prefix``. Importing ``a.b.c`` also runs the packages ``a`` and ``a.b``;
    a module's own enclosing packages are already being imported and add no edge."""
    index = _module_index()
    graph: dict[str, set[str]] = {}
    for name, path in index.items():
        if not name.startswith(prefix):
            continue
        own = set(_ancestors(name))
        edges: set[str] = set()
        for _, mod in _imported_modules(path):
            while mod and mod not in index:
                mod = mod.rpartition(".")[0]
            if not mod:
                continue
            for target in [*_ancestors(mod), mod]:
                if target != name and target not in own and target.startswith(prefix):
                    edges.add(target)
        graph[name] = edges
    return graph


def import_circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_import_circles_in_the_apps():
    circles = import_circles(import_graph())
    assert not circles, ("import circles in ntsmc_gym.apps (module-level and function-level "
                         "imports; move the shared part below both):\n"
                         + "\n".join(" <-> ".join(c) for c in circles))


def test_the_circle_finder_finds_a_circle():
    assert import_circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert import_circles({"a": {"b"}, "b": set()}) == []


# ------------------------------------------------------------------ (g)
#: the package's own modules that import torch, SB3 or matplotlib when loaded: the only own
#: modules imported inside functions (so that loading a command costs only what it uses)
LAZY_OWN = {"ntsmc_gym.apps.evaluation.plots": "matplotlib",
            "ntsmc_gym.apps.training.vec_adapter": "stable_baselines3",
            "ntsmc_gym.apps.training.callbacks": "stable_baselines3"}
#: imports inside functions in the apps, all third-party packages that are slow to import
#: (torch, SB3, matplotlib, SciPy's submodules, Ray, ...) or optional, and :data:`LAZY_OWN`
MAX_FUNCTION_IMPORTS = 52


def _function_imports(path: Path) -> list[tuple[int, str]]:
    """``(line, absolute module)`` of every import inside a function of ``path``."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            for sub in ast.walk(node):
                if isinstance(sub, ast.Import):
                    out.add((sub.lineno, sub.names[0].name))
                elif isinstance(sub, ast.ImportFrom):
                    mod = sub.module or ""
                    if sub.level:
                        base = package.split(".")
                        base = base[: len(base) - (sub.level - 1)]
                        mod = ".".join(base + ([sub.module] if sub.module else []))
                        if not sub.module:  # ``from . import x``: the submodule x
                            mod = f"{mod}.{sub.names[0].name}"
                    out.add((sub.lineno, mod))
    return sorted(out)


def test_imports_inside_functions_are_few_and_third_party():
    found = [(p, line, mod) for p in _package_modules() if APPS in p.parents
             for line, mod in _function_imports(p)]
    own = [f"{_rel(p)}:{line}: {mod}" for p, line, mod in found
           if mod.startswith("ntsmc_gym") and mod not in LAZY_OWN]
    assert not own, ("import the package's own modules at the top of the module (a circle "
                     "is fixed by moving code, not by a late import):\n" + "\n".join(own))
    assert len(found) <= MAX_FUNCTION_IMPORTS, f"{len(found)} imports inside functions"


@pytest.mark.parametrize("module, heavy", sorted(LAZY_OWN.items()))
def test_lazily_imported_own_modules_are_really_heavy(module, heavy):
    path = _module_index()[module]
    tree = ast.parse(path.read_text(encoding="utf-8"))
    top = {a.name.split(".")[0] for n in tree.body if isinstance(n, ast.Import)
           for a in n.names}
    top |= {(n.module or "").split(".")[0] for n in tree.body if isinstance(n, ast.ImportFrom)}
    assert heavy in top, f"{module} no longer imports {heavy} at load: import it at the top"
