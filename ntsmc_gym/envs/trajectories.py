"""Reference trajectories ``t -> (q_d, dq_d, ddq_d)`` (rad, rad/s, rad/s²), each shape (n,).

``sample(times)`` evaluates a whole block of times at once, (k,) -> three (k, n) arrays; the
environment uses it to precompute the reference of the coming control steps.

Built per episode from the environment's random generator, always inside the joint limits
(minus a margin) so that a perfect tracker never terminates an episode.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ntsmc_gym.envs.knobs import check_fields, choice, documented, knob, number, per_joint, span

Reference = Callable[[float], tuple[np.ndarray, np.ndarray, np.ndarray]]


@dataclass
class MultiSineReference:
    """``q_d = c + Σ_k A_k sin(2π f_k t + φ_k)`` per joint; ``amplitude``, ``frequency`` (Hz)
    and ``phase`` have shape (n, k). The plain sine reference is the case k = 1."""

    center: np.ndarray
    amplitude: np.ndarray
    frequency: np.ndarray
    phase: np.ndarray

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        q, dq, ddq = self.sample(np.array([t], dtype=float))
        return q[0], dq[0], ddq[0]

    def sample(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        t = np.asarray(times, dtype=float)[:, None, None]
        w = 2.0 * np.pi * self.frequency
        arg = w * t + self.phase
        s, c = np.sin(arg), np.cos(arg)
        return (
            self.center + (self.amplitude * s).sum(axis=2),
            (self.amplitude * w * c).sum(axis=2),
            (-self.amplitude * w * w * s).sum(axis=2),
        )


@dataclass
class MinJerkReference:
    """Rest-to-rest minimum-jerk (quintic) segments through via points ``(k+1, n)``,
    each lasting ``segment_seconds``; holds the last point afterwards."""

    via_points: np.ndarray
    segment_seconds: float

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        k = self.via_points.shape[0] - 1
        seg = min(int(t // self.segment_seconds), k)
        if seg >= k:
            n = self.via_points.shape[1]
            return self.via_points[-1].copy(), np.zeros(n), np.zeros(n)
        T = self.segment_seconds
        tau = (t - seg * T) / T
        start, delta = self.via_points[seg], self.via_points[seg + 1] - self.via_points[seg]
        s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
        ds = (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / T
        dds = (60 * tau - 180 * tau**2 + 120 * tau**3) / T**2
        return start + delta * s, delta * ds, delta * dds

    def sample(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        out = [self(float(t)) for t in np.asarray(times, dtype=float)]
        return tuple(np.array([o[i] for o in out]) for i in range(3))


_PARTS = ("q_d", "dq_d", "ddq_d")


def _reference_error(t: float, n: int, what: str) -> ValueError:
    return ValueError(f"trajectory: the reference callable returned {what} at t={t:g} s; "
                      f"expected (q_d, dq_d, ddq_d), three arrays of {n} finite numbers (rad, "
                      "rad/s, rad/s²)")


def _checked_point(value: object, t: float, n: int) -> tuple[np.ndarray, ...]:
    """One callable's output at ``t`` as three (n,) float arrays; ``ValueError`` naming the
    ``trajectory`` knob, the time and what is wrong."""
    if isinstance(value, str | bytes) or not hasattr(value, "__len__") or len(value) != 3:
        raise _reference_error(t, n, f"{type(value).__name__} {value!r:.80}")
    out = []
    for part, v in zip(_PARTS, value, strict=True):
        try:
            arr = np.asarray(v, dtype=float)
        except (TypeError, ValueError, OverflowError):
            raise _reference_error(t, n, f"{part} = {v!r:.80}, not numbers") from None
        if arr.shape != (n,):
            raise _reference_error(t, n, f"{part} of shape {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise _reference_error(t, n, f"a non-finite {part} = {arr.tolist()}")
        out.append(arr)
    return tuple(out)


def sample_reference(
    reference: Reference, times: np.ndarray, n: int | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Evaluate any reference on a block of times: (k,) -> (q_d, dq_d, ddq_d), each (k, n).

    With ``n`` (the joint count) a user callable's every output is checked: three arrays of
    shape (n,), finite (``ValueError`` naming the ``trajectory`` knob and the time).
    """
    if hasattr(reference, "sample"):
        return reference.sample(times)
    out = []
    for t in np.asarray(times, dtype=float):
        value = reference(float(t))
        if n is not None:
            out.append(_checked_point(value, float(t), n))
            continue
        q, dq, ddq = value
        out.append((np.asarray(q, dtype=float), np.asarray(dq, dtype=float),
                    np.asarray(ddq, dtype=float)))
    return tuple(np.array([o[i] for o in out]) for i in range(3))


TRAJECTORIES = ("sine", "multisine", "minjerk")


@documented
@dataclass(frozen=True)
class TrajectoryConfig:
    """Reference section of :class:`~ntsmc_gym.envs.ArmTrackingConfig`: how each episode's
    reference is drawn (inside the joint limits minus ``traj_margin``). Field names are the
    environment's keywords."""

    trajectory: str | Reference = knob(
        "sine", "-", "`sine`, `multisine`, `minjerk` or a callable t -> (q_d, dq_d, ddq_d)",
        choice(TRAJECTORIES, callable_ok=True))
    traj_amplitude: tuple[float, float] = knob(
        (0.2, 0.5), "rad (range)", "per-joint amplitude, drawn per episode (clipped to the "
        "limits)", span(0.0, None))
    traj_frequency: tuple[float, float] = knob(
        (0.1, 0.4), "Hz (range)", "per-joint frequency, drawn per episode (harmonics for "
        "`multisine`)", span(0.0, None))
    traj_margin: float = knob(
        0.15, "rad", "distance kept from the joint limits", number(0.0, None))
    traj_components: int = knob(
        3, "-", "sines per joint of `multisine`", number(1, 64, integer=True))
    traj_via_points: int = knob(
        4, "-", "random via points of `minjerk`", number(1, 1000, integer=True))
    traj_segment_seconds: float = knob(
        1.5, "s", "duration of each `minjerk` segment", number(0.0, None, lo_open=True))
    initial_error: float | tuple[float, ...] = knob(
        0.0, "rad (scalar or per joint)", "added to q_d(0) with a random sign per joint",
        per_joint)

    def __post_init__(self) -> None:
        check_fields(self)


def make_reference(
    config: TrajectoryConfig,
    home: np.ndarray,
    limits: np.ndarray,
    rng: np.random.Generator,
) -> Reference:
    """Draw one episode's reference around ``home`` (n,) inside ``limits`` (n, 2)."""
    if callable(config.trajectory):
        return config.trajectory
    n = home.shape[0]
    margin = config.traj_margin
    lo, hi = limits[:, 0] + margin, limits[:, 1] - margin
    room = np.maximum(np.minimum(home - lo, hi - home), 0.0)
    if config.trajectory == "sine":
        amp = np.minimum(rng.uniform(*config.traj_amplitude, size=n), room)
        freq = rng.uniform(*config.traj_frequency, size=n)
        phase = rng.uniform(0.0, 2 * np.pi, size=n)
        return MultiSineReference(home.copy(), amp[:, None], freq[:, None], phase[:, None])
    if config.trajectory == "multisine":
        k = config.traj_components
        amp = rng.uniform(*config.traj_amplitude, size=(n, k)) / k
        amp *= np.minimum(1.0, room / np.maximum(amp.sum(axis=1), 1e-12))[:, None]
        freq = rng.uniform(*config.traj_frequency, size=(n, k)) * np.arange(1, k + 1)
        phase = rng.uniform(0.0, 2 * np.pi, size=(n, k))
        return MultiSineReference(home.copy(), amp, freq, phase)
    if config.trajectory == "minjerk":
        span_ = np.minimum(config.traj_amplitude[1], room)
        offsets = rng.uniform(-1.0, 1.0, size=(config.traj_via_points, n)) * span_
        via = np.vstack([home, home + offsets])
        return MinJerkReference(via, config.traj_segment_seconds)
    raise ValueError(f"unknown trajectory {config.trajectory!r}: expected one of "
                     f"{list(TRAJECTORIES)} or a callable")
