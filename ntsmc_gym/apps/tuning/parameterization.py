"""The UKF tuning's decision vector: log10 diagonals of Q and R shared within joint groups.

Two filters can be tuned (``filter``): ``"ukf"``, state ``[q, dq]`` (kinds ``Q_q``, ``Q_dq``,
``R_q`` [, ``R_dq``]), and ``"augmented"``, state ``[q, dq, d]`` with ``d`` the joint-torque
disturbance (:class:`~ntsmc_gym.wrappers.AugmentedUKFObservation`), which adds the kind
``d_std``: log10 of the random-walk std of ``d`` per control step *as a fraction of each
joint's torque limit* (so one number fits joints of very different sizes; Q_d = (10^θ τ_max)²).

Entries are shared within *joint groups* (``groups="arm"``, the default): for a 6-joint arm the
three large base joints (1-3) form one group and the wrist joints (4-6) another, because the
two groups have inertias an order of magnitude apart and therefore very different model-error
(process-noise) levels, while joints within a group are alike. ``groups="joint"`` tunes every
joint separately (3n or 4n numbers), ``groups="one"`` shares each kind over all joints (3 or 4
numbers). The measurement noise of the ``noise`` scenario is drawn per joint *per episode*, so
per-joint R cannot be learned from a few episodes anyway.

>>> p = CovarianceParameterization(6)
>>> p.dim, p.names[0]
(6, 'log10 Q_q[0,1,2]')
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from ntsmc_gym.spec import ArmTaskSpec

__all__ = ["DEFAULT_LOG10_BOUNDS", "FILTERS", "GROUPINGS", "CovarianceParameterization"]

#: named joint groupings (an explicit tuple of joint-index tuples is accepted too)
GROUPINGS = ("arm", "joint", "one")

#: default log10 search ranges: Q_q (rad^2), Q_dq ((rad/s)^2), R_q (rad^2), R_dq ((rad/s)^2)
DEFAULT_LOG10_BOUNDS = {
    "Q_q": (-14.0, -4.0),
    "Q_dq": (-10.0, 0.0),
    "R_q": (-9.0, -3.0),
    "R_dq": (-6.0, 0.0),
    "d_std": (-6.0, -1.0),
}
#: filters the tuner can tune
FILTERS = ("ukf", "augmented")


@dataclass(frozen=True)
class CovarianceParameterization:
    """Maps a decision vector (log10 values shared within joint groups) to Q and R diagonals.

    Args:
        n: number of joints.
        measures_velocity: R covers velocities too (``2 n`` entries instead of ``n``).
        groups: ``"arm"`` (joints 1-3 and 4..n; one group if n <= 3), ``"joint"``, ``"one"``,
            or an explicit list of joint-index lists covering every joint exactly once.
        log10_bounds: search range per kind (keys ``Q_q``, ``Q_dq``, ``R_q``, ``R_dq``,
            ``d_std``).
        filter: ``"ukf"`` or ``"augmented"`` (module docstring).
        torque_limits: (n,) N·m, needed by ``"augmented"`` (the scale of ``d_std``).
    """

    n: int
    measures_velocity: bool = False
    groups: str | tuple[tuple[int, ...], ...] = "arm"
    log10_bounds: dict[str, tuple[float, float]] = field(
        default_factory=lambda: dict(DEFAULT_LOG10_BOUNDS)
    )
    filter: str = "ukf"
    torque_limits: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if int(self.n) != self.n or self.n < 1:
            raise ValueError(f"n={self.n!r} must be a positive integer")
        if self.filter not in FILTERS:
            raise ValueError(f"filter={self.filter!r}: expected one of {list(FILTERS)}")
        if self.filter == "augmented":
            lim = np.asarray(self.torque_limits if self.torque_limits is not None else [],
                             dtype=float)
            if lim.shape != (self.n,) or not np.all(np.isfinite(lim) & (lim > 0)):
                raise ValueError(f"filter='augmented' needs torque_limits: {self.n} positive "
                                 f"numbers, got {self.torque_limits!r}")
        self.group_indices()  # validates

    @classmethod
    def for_spec(cls, spec: ArmTaskSpec, groups: str | tuple[tuple[int, ...], ...] = "arm",
                 filter: str = "ukf") -> CovarianceParameterization:
        """The parameterization of the ``filter`` on an env with contract ``spec``."""
        return cls(int(spec.n_joints), bool(spec.measures_velocity), groups, filter=filter,
                   torque_limits=tuple(float(v) for v in spec.torque_limits))

    def group_indices(self) -> list[list[int]]:
        """Joint indices of each group."""
        n, g = self.n, self.groups
        if g == "arm":
            return [list(range(n))] if n <= 3 else [[0, 1, 2], list(range(3, n))]
        if g == "joint":
            return [[j] for j in range(n)]
        if g == "one":
            return [list(range(n))]
        if isinstance(g, str):
            raise ValueError(f"groups={g!r}: expected 'arm', 'joint', 'one' or index lists")
        out = [sorted(int(j) for j in grp) for grp in g]
        flat = sorted(j for grp in out for j in grp)
        if flat != list(range(n)):
            raise ValueError(f"groups={g!r} must cover joints 0..{n - 1} exactly once")
        return out

    @property
    def kinds(self) -> list[str]:
        d = ["d_std"] if self.filter == "augmented" else []
        return ["Q_q", "Q_dq", *d, "R_q"] + (["R_dq"] if self.measures_velocity else [])

    @property
    def names(self) -> list[str]:
        """Human-readable name of each decision variable, e.g. ``log10 Q_q[0,1,2]``."""
        return [
            f"log10 {k}[{','.join(map(str, grp))}]"
            for k in self.kinds
            for grp in self.group_indices()
        ]

    @property
    def dim(self) -> int:
        return len(self.kinds) * len(self.group_indices())

    def bounds(self) -> list[tuple[float, float]]:
        """Search box of the decision vector."""
        out = []
        for k in self.kinds:
            lo, hi = self.log10_bounds[k]
            if not lo < hi:
                raise ValueError(f"log10_bounds[{k!r}] = {(lo, hi)}: need low < high")
            out += [(float(lo), float(hi))] * len(self.group_indices())
        return out

    def to_diagonals(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Decision vector (dim,) -> (Q_diag (2n,) or (3n,) augmented, R_diag (n,) or (2n,))."""
        theta = np.asarray(theta, dtype=float).reshape(-1)
        if theta.shape != (self.dim,):
            raise ValueError(f"decision vector must have shape ({self.dim},), got {theta.shape}")
        groups = self.group_indices()
        per_kind = {}
        for k_i, k in enumerate(self.kinds):
            v = np.empty(self.n)
            for g_i, grp in enumerate(groups):
                v[grp] = 10.0 ** theta[k_i * len(groups) + g_i]
            per_kind[k] = v
        q_parts = [per_kind["Q_q"], per_kind["Q_dq"]]
        if self.filter == "augmented":
            q_parts.append((per_kind["d_std"] * np.asarray(self.torque_limits)) ** 2)
        q_diag = np.concatenate(q_parts)
        r_parts = [per_kind["R_q"]] + ([per_kind["R_dq"]] if self.measures_velocity else [])
        return q_diag, np.concatenate(r_parts)

    def from_diagonals(self, q_diag: np.ndarray, r_diag: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`to_diagonals` (group means of log10 values)."""
        q_diag, r_diag = np.asarray(q_diag, float), np.asarray(r_diag, float)
        n = self.n
        per_kind = {"Q_q": q_diag[:n], "Q_dq": q_diag[n : 2 * n], "R_q": r_diag[:n]}
        if self.filter == "augmented":
            per_kind["d_std"] = np.sqrt(q_diag[2 * n :]) / np.asarray(self.torque_limits)
        if self.measures_velocity:
            per_kind["R_dq"] = r_diag[n:]
        return np.array(
            [
                np.mean(np.log10(per_kind[k][grp]))
                for k in self.kinds
                for grp in self.group_indices()
            ]
        )
