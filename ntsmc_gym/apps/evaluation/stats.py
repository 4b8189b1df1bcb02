"""Statistics over seeds: mean ± sample std, and paired comparisons against a reference policy.

Every policy runs on the same seeds (same reference, noise, disturbances and plant), so two
policies are compared *per seed*: the paired ratio ``r_s = RMSE_p(s) / RMSE_ref(s)``. Its
summary is the geometric mean ``exp(mean_s log r_s)`` with a percentile bootstrap 95 %
confidence interval (seeds resampled with replacement, :data:`BOOTSTRAP_SAMPLES` resamples,
fixed generator seed, so a report is reproducible), and the two-sided Wilcoxon signed-rank
test on ``log r_s`` (scipy; needs at least 6 seeds to say anything at the 5 % level).

>>> out = paired_ratio([2.0, 2.2, 1.8, 2.1, 1.9, 2.0], [1.0, 1.0, 1.0, 1.0, 1.0, 1.0])
>>> round(out["ratio"], 2), out["lo"] < 2.0 < out["hi"], out["n"]
(2.0, True, 6)
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["BOOTSTRAP_SAMPLES", "mean_ci", "paired_ratio", "proportion_ci", "summarize"]

#: bootstrap resamples of the paired ratio's confidence interval
BOOTSTRAP_SAMPLES = 2000


def summarize(values: Sequence[float]) -> tuple[float, float, int]:
    """``(mean, sample std (ddof=1; 0 for one value), n)`` over the finite values; NaNs if none."""
    a = np.asarray([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    if a.size == 0:
        return float("nan"), float("nan"), 0
    std = float(a.std(ddof=1)) if a.size > 1 else 0.0
    return float(a.mean()), std, int(a.size)


def paired_ratio(values: Sequence[float], reference: Sequence[float], *,
                 samples: int = BOOTSTRAP_SAMPLES, seed: int = 0) -> dict[str, Any]:
    """Geometric-mean paired ratio ``values / reference`` with a bootstrap 95 % CI.

    Args:
        values, reference: one positive finite number per seed, in the same seed order.
        samples: bootstrap resamples. seed: the resampling generator's seed.

    Returns:
        ``{"ratio", "lo", "hi", "p_wilcoxon", "n"}``; NaNs where fewer than 2 valid pairs
        (``p_wilcoxon`` NaN below 6 pairs or when every ratio is 1).
    """
    a = np.asarray(values, dtype=float)
    b = np.asarray(reference, dtype=float)
    if a.shape != b.shape or a.ndim != 1:
        raise ValueError(f"values and reference must be 1-D of equal length, got {a.shape} "
                         f"and {b.shape}")
    ok = np.isfinite(a) & np.isfinite(b) & (a > 0) & (b > 0)
    logs = np.log(a[ok] / b[ok])
    n = int(logs.size)
    nan = float("nan")
    if n < 2:
        return {"ratio": float(np.exp(logs.mean())) if n else nan, "lo": nan, "hi": nan,
                "p_wilcoxon": nan, "n": n}
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, n, size=(int(samples), n))
    boot = np.exp(logs[idx].mean(axis=1))
    lo, hi = np.percentile(boot, [2.5, 97.5])
    p = nan
    if n >= 6 and np.any(logs != 0):
        from scipy.stats import wilcoxon

        p = float(wilcoxon(logs).pvalue)
    return {"ratio": float(np.exp(logs.mean())), "lo": float(lo), "hi": float(hi),
            "p_wilcoxon": p, "n": n}


def mean_ci(values: Sequence[float], level: float = 0.95) -> tuple[float, float, float, int]:
    """``(mean, lo, hi, n)``: Student-t confidence interval of the mean over the finite
    values (``lo``/``hi`` NaN below 2 values; all NaN and ``n`` 0 if none).

    >>> m, lo, hi, n = mean_ci([1.0, 2.0, 3.0])
    >>> m, round(lo, 3), round(hi, 3), n
    (2.0, -0.484, 4.484, 3)
    """
    if not 0.0 < level < 1.0:
        raise ValueError(f"level must be in (0, 1), got {level!r}")
    m, s, n = summarize(values)
    if n < 2:
        return m, float("nan"), float("nan"), n
    from scipy.stats import t

    half = float(t.ppf(0.5 + level / 2, n - 1)) * s / math.sqrt(n)
    return m, m - half, m + half, n


def proportion_ci(k: int, n: int, level: float = 0.95) -> tuple[float, float, float]:
    """``(k / n, lo, hi)``: the Wilson score interval of a proportion (NaNs if ``n`` is 0).

    >>> p, lo, hi = proportion_ci(0, 3)
    >>> p, lo, round(hi, 3)
    (0.0, 0.0, 0.561)
    """
    if not 0.0 < level < 1.0:
        raise ValueError(f"level must be in (0, 1), got {level!r}")
    if isinstance(k, bool) or isinstance(n, bool) or not 0 <= k <= n:
        raise ValueError(f"need integers 0 <= k <= n, got k={k!r}, n={n!r}")
    if n == 0:
        return float("nan"), float("nan"), float("nan")
    from scipy.stats import norm

    z = float(norm.ppf(0.5 + level / 2))
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return p, max(0.0, centre - half), min(1.0, centre + half)
