"""The common ending of every benchmark's output: figure, baseline, ratio."""

from __future__ import annotations

import json
import math
from typing import Any

from ntsmc_gym.apps.outputs import json_safe

__all__ = ["emit", "fmt", "summary"]


def fmt(value: float) -> str:
    """Four significant digits (``inf``/``nan`` spelled out)."""
    return f"{value:.4g}" if math.isfinite(value) else str(value)


def summary(figure: str, figure_value: float, baseline: str, baseline_value: float,
            unit: str, ratio_label: str, ratio: float, note: str = "") -> str:
    """Three lines::

        figure:   <what> = <value> <unit>
        baseline: <what> = <value> <unit>   (measured in the same run)
        ratio:    <label> = <ratio>  <note>
    """
    u = f" {unit}" if unit else ""
    lines = [f"figure:   {figure} = {fmt(figure_value)}{u}",
             f"baseline: {baseline} = {fmt(baseline_value)}{u} (measured in the same run)",
             f"ratio:    {ratio_label} = {fmt(ratio)}" + (f"  {note}" if note else "")]
    return "\n".join(lines)


def emit(result: dict[str, Any], text: str, as_json: bool) -> None:
    """Print ``result`` as JSON (``as_json``) or the human-readable ``text``."""
    if as_json:
        print(json.dumps(json_safe(result), indent=2, allow_nan=False))
    else:
        print(text)
