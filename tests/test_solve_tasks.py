"""OpenAI-ES and CMA-ES solve Pendulum and brax inverted_pendulum on CPU (slow: minutes each; CI skips).

Run with ``python -m pytest -m slow tests/test_solve_tasks.py``. CartPole, the fast case, is in
tests/test_evolve.py and runs by default. The thresholds are the issue's: Pendulum-v1 mean return >= -200 and
inverted_pendulum >= 950, each over 100 fresh episodes of the deployed centre (20 for inverted_pendulum,
whose episodes are deterministic up to the reset noise).
"""

from __future__ import annotations

import numpy as np
import pytest

from evojax_rl import policies, solvers, tasks
from evojax_rl.evolve import evolve

pytestmark = pytest.mark.slow

PENDULUM = {
    # Pendulum's reset state is random: several episodes per candidate average the noise. Observation
    # normalisation is off: Pendulum's observations are already O(1), and normalising them slowed both solvers.
    # (solver, episodes per candidate, hidden units): full CMA-ES learns faster on the smaller network.
    "openai_es": (solvers.openai_es(256, sigma=0.1, learning_rate=0.05), 4, 32),
    "cma_es": (solvers.cma_es(64, sigma=1.0), 8, 8),
}


@pytest.mark.parametrize("name", list(PENDULUM))
def test_solves_pendulum(name):
    solver, episodes, hidden = PENDULUM[name]
    result = evolve(tasks.make("pendulum"), policies.mlp(hidden_sizes=(hidden,)), solver, generations=300, seed=0,
                    eval_every=100, eval_episodes=100, episodes_per_candidate=episodes, normalize_obs=False)
    assert float(result.evaluations[-1]["mean"]) >= -200, [float(e["mean"]) for e in result.evaluations]


INVERTED_PENDULUM = {
    "openai_es": (solvers.openai_es(32, sigma=0.2, learning_rate=0.1), 40),
    "cma_es": (solvers.cma_es(32, sigma=0.5), 20),
}


@pytest.mark.parametrize("name", list(INVERTED_PENDULUM))
def test_solves_brax_inverted_pendulum(name):
    solver, generations = INVERTED_PENDULUM[name]
    task = tasks.brax("inverted_pendulum", backend="mjx", episode_length=1000)
    result = evolve(task, policies.mlp(hidden_sizes=(16,)), solver, generations=generations, seed=0,
                    eval_every=generations, eval_episodes=20)
    assert float(result.evaluations[-1]["mean"]) >= 950, [float(e["mean"]) for e in result.evaluations]
    assert np.all(np.isfinite(result.history["mean_return"]))


def test_default_main_job_solves_inverted_pendulum_in_every_seed(tmp_path):
    # `evojax-rl` with no flags (evojax_rl.config.MAIN_JOB): the README promises a balanced pendulum, so the
    # default must not hinge on one lucky seed. Seeds 0-9 vmapped (float-level different from ten separate
    # runs), and the single seed-0 run that the Quickstart's command performs.
    import json

    from evojax_rl import config, runner

    sweep_dir = str(tmp_path / "sweep")
    runner.train({**config.MAIN_JOB, "seeds": list(range(10))}, sweep_dir, log=lambda line: None)
    with open(f"{sweep_dir}/summary.json") as file:
        finals = json.load(file)["eval_mean"]
    assert min(finals) >= 950, finals
    single = runner.train(config.MAIN_JOB, None, log=lambda line: None)
    assert float(single.evaluations[-1]["mean"]) >= 950, [float(e["mean"]) for e in single.evaluations]
