"""Soak: a long ``compare`` keeps its memory flat (no per-episode or per-batch growth)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

SCRIPT = r"""
import json, resource, sys
import ntsmc_gym.apps.evaluation.runs as runs
from ntsmc_gym.apps.cli import main

marks = {}

def recorder(label):
    def progress(done, total):
        if done >= 50 and "at_50" not in marks:
            marks["at_50"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        marks["done"] = done
    return progress

runs._progress = recorder  # the compare command's progress bar, replaced by a probe
rc = main(["compare", "--policies", "pd", "--scenarios", "full", "--episodes", "500",
           "--episode-seconds", "0.02", "--observer", "adaptive", "--workers", "1",
           "--out", sys.argv[1]])
marks["peak_end"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
marks["rc"] = rc
print(json.dumps(marks))
"""


@pytest.mark.slow
def test_peak_memory_of_a_500_episode_compare_stays_within_1_2x_of_episode_50(tmp_path):
    out = subprocess.run([sys.executable, "-c", SCRIPT, str(tmp_path / "soak")],
                         capture_output=True, text=True, timeout=600, check=True)
    marks = json.loads(out.stdout.strip().splitlines()[-1])
    assert marks["rc"] == 0 and marks["done"] == 500
    assert marks["peak_end"] <= 1.2 * marks["at_50"], marks
