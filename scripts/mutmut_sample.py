"""Print a fixed random sample of mutmut mutant names, per mutated module (docs/testing.md).

Run from the repository root after mutmut has generated its mutants (``mutmut run`` creates
``mutants/``; ``mutmut print-time-estimates`` or an interrupted run is enough). For every
``mutants/ntsmc_gym/**/<module>.py.meta`` it draws ``--n`` names with a generator seeded by
``"<seed>:<meta path>"`` (all names if the module has fewer), keeps the first ``--take`` of
them, and prints them sorted, one per line, for ``mutmut run $(python scripts/...)``::

    python scripts/mutmut_sample.py --n 50 --only apps wrappers policies > sample1.txt
    python scripts/mutmut_sample.py --n 50 --take 25 --only filters optim > sample2.txt
    mutmut run --max-children 1 $(cat sample1.txt)
    mutmut run --max-children 1 $(cat sample2.txt)

``--pending`` prints only names mutmut has no result for yet (to resume an interrupted run).
"""

from __future__ import annotations

import argparse
import glob
import json
import random


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=50, help="names drawn per module")
    ap.add_argument("--take", type=int, default=None, help="keep the first TAKE of the draw")
    ap.add_argument("--seed", default="0")
    ap.add_argument("--only", nargs="*", default=None,
                    help="top-level subpackages of ntsmc_gym to sample (default: all)")
    ap.add_argument("--pending", action="store_true", help="only names without a result")
    ap.add_argument("--mutants-dir", default="mutants")
    args = ap.parse_args()
    out: list[str] = []
    for meta in sorted(glob.glob(f"{args.mutants_dir}/ntsmc_gym/**/*.py.meta", recursive=True)):
        top = meta[len(args.mutants_dir) + 1:].split("/")[1]
        if args.only is not None and top not in args.only:
            continue
        results = json.load(open(meta, encoding="utf-8"))["exit_code_by_key"]
        names = sorted(results)
        if not names:
            continue
        # the key is the meta path as given by the default --mutants-dir, so the draw is stable
        key = "mutants/" + meta[len(args.mutants_dir) + 1:]
        pick = names if len(names) <= args.n else random.Random(f"{args.seed}:{key}").sample(
            names, args.n)
        pick = pick[: args.take] if args.take is not None else pick
        out += sorted(n for n in pick if not args.pending or results[n] is None)
    print("\n".join(out))


if __name__ == "__main__":
    main()
