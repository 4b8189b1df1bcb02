"""Mutation score per module from a finished ``mutmut run`` (reads ``mutants/**/*.py.meta``).

Usage: ``python scripts/mutmut_scores.py`` from the repository root, after ``mutmut run``.
Prints a Markdown table: per mutated module the number of mutants and of each verdict, and two
scores: ``killed / checked`` (a timeout counts as *not* killed: on a loaded machine mutmut's
timeouts were seen to be survivors, docs/testing.md) and mutmut's own ``(killed + timeout) /
checked``. "checked" leaves out mutants that were never run (no verdict yet).
"""

from __future__ import annotations

import collections
import glob
import json
import sys

#: mutmut 3 exit codes -> verdict (mutmut.stats.status_by_exit_code, restated so that this
#: script runs without importing mutmut)
VERDICT = {0: "survived", 1: "killed", 3: "killed", 2: "interrupted", 5: "no tests",
           33: "no tests", 34: "skipped", 35: "suspicious", 36: "timeout", 37: "type check",
           -24: "timeout", 24: "timeout", 152: "timeout", 255: "timeout", -11: "segfault",
           -9: "segfault"}


def scores(root: str = "mutants") -> list[tuple[str, collections.Counter]]:
    """``[(module path, Counter of verdicts)]`` for every mutated module under ``root``."""
    out = []
    for meta in sorted(glob.glob(f"{root}/ntsmc_gym/**/*.py.meta", recursive=True)):
        with open(meta, encoding="utf-8") as f:
            codes = json.load(f)["exit_code_by_key"]
        if not codes:
            continue
        c: collections.Counter = collections.Counter()
        for code in codes.values():
            c["not run" if code is None else VERDICT.get(code, "suspicious")] += 1
        out.append((meta[len(root) + 1:-len(".meta")], c))
    return out


def main() -> int:
    rows = scores()
    if not rows:
        print("no mutmut results under mutants/ (run `mutmut run` first)", file=sys.stderr)
        return 2
    print("| module | mutants | killed | timeout | survived | no tests | other / not run "
          "| score (timeouts not killed) | mutmut's score |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    total: collections.Counter = collections.Counter()
    for mod, c in rows:
        total.update(c)
        print(_row(f"`{mod.removeprefix('ntsmc_gym/')}`", c))
    print(_row("**all**", total))
    return 0


def _row(name: str, c: collections.Counter) -> str:
    n = sum(c.values())
    k, t, s, nt = c["killed"], c["timeout"], c["survived"], c["no tests"]
    other = n - k - t - s - nt
    checked = k + t + s + nt
    strict = 100.0 * k / checked if checked else float("nan")
    lenient = 100.0 * (k + t) / checked if checked else float("nan")
    return (f"| {name} | {n} | {k} | {t} | {s} | {nt} | {other} | {strict:.1f} % "
            f"| {lenient:.1f} % |")


if __name__ == "__main__":
    raise SystemExit(main())
