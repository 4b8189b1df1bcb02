"""Write ``tests/data/puma560_corke.json``: Corke's PUMA 560 mass matrix and gravity torques.

The reference values of ``tests/test_robots.py`` come from Peter Corke's Robotics Toolbox for
Python (``roboticstoolbox-python``, model ``models.DH.Puma560``: Armstrong, Khatib & Burdick
1986 parameters, motor inertia ``Jm`` and gear ratio ``G`` per joint). The tests do not need
the toolbox: they read the stored file. To regenerate it (in any environment with the
toolbox; it is not a dependency of ntsmc-gym)::

    pip install roboticstoolbox-python
    python scripts/make_puma560_reference.py            # writes tests/data/puma560_corke.json

Stored per configuration ``q`` (rad): ``inertia`` = ``Puma560().inertia(q)`` (kg·m², it
carries the reflected rotor inertia ``Jm·G²`` on the diagonal), ``inertia_no_rotor`` = the
same with every ``Jm`` set to 0, and ``gravity`` = ``gravload(q)`` (N·m, g = 9.81 m/s²).
Configurations: Corke's named poses ``qz, qr, qs, qn`` and 16 drawn uniformly inside
``qlim`` with NumPy seed 560.
"""

from __future__ import annotations

import argparse
import copy
import json
from pathlib import Path

import numpy as np

OUT = Path(__file__).resolve().parent.parent / "tests" / "data" / "puma560_corke.json"


def main(argv: list[str] | None = None) -> int:
    """Compute the reference values and write them as JSON; returns 0."""
    import roboticstoolbox as rtb

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=OUT, help=f"output file ({OUT.name})")
    args = parser.parse_args(argv)

    robot = rtb.models.DH.Puma560()
    no_rotor = copy.deepcopy(robot)
    for link in no_rotor.links:
        link.Jm = 0.0
    rng = np.random.default_rng(560)
    lo, hi = robot.qlim[0], robot.qlim[1]
    named = [("qz", robot.qz), ("qr", robot.qr), ("qs", robot.qs), ("qn", robot.qn)]
    configs = named + [(f"random{k}", rng.uniform(lo, hi)) for k in range(16)]
    rows = []
    for name, q in configs:
        q = np.asarray(q, dtype=float)
        rows.append({
            "name": name,
            "q": q.tolist(),
            "inertia": np.asarray(robot.inertia(q), dtype=float).tolist(),
            "inertia_no_rotor": np.asarray(no_rotor.inertia(q), dtype=float).tolist(),
            "gravity": np.asarray(robot.gravload(q), dtype=float).tolist(),
        })
    doc = {
        "source": "roboticstoolbox-python models.DH.Puma560 (Corke; Armstrong, Khatib & "
                  "Burdick 1986), inertia(q) with and without Jm, gravload(q)",
        "generator": "scripts/make_puma560_reference.py",
        "toolbox_version": getattr(rtb, "__version__", "unknown"),
        "gravity_m_s2": 9.81,
        "Jm": [float(lk.Jm) for lk in robot.links],
        "G": [float(lk.G) for lk in robot.links],
        "configurations": rows,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {args.out} ({len(rows)} configurations)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
