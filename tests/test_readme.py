"""The README's Python examples run as written (a user who copies one gets a working run)."""

from __future__ import annotations

import pathlib
import re

README = pathlib.Path(__file__).resolve().parents[1] / "README.md"


def python_blocks():
    return re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)


def test_readme_examples_run():
    blocks = python_blocks()
    assert len(blocks) >= 2
    namespace: dict = {}
    for block in blocks:      # later blocks may use names from earlier ones, as a reader would
        exec(compile(block, str(README), "exec"), namespace)
    # The solver example optimises 10-D Rosenbrock: after 600 generations CMA-ES is at its optimum.
    assert float(namespace["best_fitness"]) > -1e-6
    assert abs(float(namespace["deployed"][0]) - 1.0) < 1e-2
    # The physics example balances CartPole: its deployed centre scores the maximum 500 on fresh episodes.
    assert float(namespace["result"].evaluations[-1]["mean"]) >= 475
