"""The README's and the docs pages' Python examples run as written (a user who copies one gets a working run)."""

from __future__ import annotations

import os
import pathlib
import re
import subprocess
import sys
import textwrap

ROOT = pathlib.Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
PAGES = sorted((ROOT / "docs").glob("*.md"))


def python_blocks(path: pathlib.Path = README):
    """Every python block of a page, dedented (blocks inside list items are indented)."""
    return [textwrap.dedent(block) for block in re.findall(r"```python\n(.*?)```", path.read_text(), flags=re.S)]


def test_cpu_split_example_runs_in_a_fresh_process():
    # The split has to come before any JAX computation, so it runs where a user would: a fresh process.
    (block,) = [block for path in (README, *PAGES) for block in python_blocks(path) if "cpu.split(" in block]
    env = {key: value for key, value in os.environ.items() if key != "XLA_FLAGS"}
    check = block + "\nimport jax\nassert len(jax.devices()) == evojax_rl.cpu.usable_cores()\n"
    done = subprocess.run([sys.executable, "-c", check], capture_output=True, text=True, env=env, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]


def test_readme_examples_run():
    blocks = [block for block in python_blocks() if "cpu.split(" not in block]
    assert len(blocks) >= 2
    namespace: dict = {}
    for block in blocks:      # later blocks may use names from earlier ones, as a reader would
        exec(compile(block, str(README), "exec"), namespace)
    # The solver example optimises 10-D Rosenbrock: after 600 generations CMA-ES is at its optimum.
    assert float(namespace["best_fitness"]) > -1e-6
    assert abs(float(namespace["deployed"][0]) - 1.0) < 1e-2
    # The physics example balances CartPole: its deployed centre scores the maximum 500 on fresh episodes.
    assert float(namespace["result"].evaluations[-1]["mean"]) >= 475


def test_docs_examples_run():
    """Each page's blocks run in order in a namespace of their own: a page does not lean on the README's names.
    A block that is one of the README's, word for word, ran above (each of those imports what it uses)."""
    in_readme = set(python_blocks())
    ran = 0
    for page in PAGES:
        namespace: dict = {}
        for block in python_blocks(page):
            if "cpu.split(" not in block and block not in in_readme:
                exec(compile(block, str(page), "exec"), namespace)
                ran += 1
    assert ran >= 3          # getting started's config, shaping, the Gymnasium host rollout
