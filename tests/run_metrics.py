"""The metric lines of a run directory, for the tests that compare runs."""

from __future__ import annotations

import os

from evojax_rl import rundir


def metrics(run_dir: str) -> list[dict]:
    """RUN_DIR's ``metrics.jsonl`` lines without ``wall_seconds``, the only field that depends on the machine's
    speed: what a resumed run must reproduce bit for bit."""
    lines = rundir.read_metrics(os.path.join(run_dir, "metrics.jsonl"))
    for line in lines:
        line.pop("wall_seconds")
    return lines
