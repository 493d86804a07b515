"""NEAT through the ordinary evolve(): the population of genomes runs in the existing rollout unchanged."""

import numpy as np
import pytest

import evojax_rl
from evojax_rl import policies, solvers, tasks

SETTINGS = dict(elitism=2, species_elitism=2, max_stagnation=20, conn_delete_prob=0.05, node_delete_prob=0.05,
                node_add_prob=0.2, conn_add_prob=0.3)


@pytest.mark.slow
def test_neat_balances_cartpole_for_500_steps():
    task = tasks.make("cartpole")               # 500 steps, discrete actions
    policy = policies.neat_network(task.obs_size, task.action_size, 16, 40, head="argmax")
    solver = solvers.neat(150, task.obs_size, task.action_size, max_nodes=16, max_conns=40, **SETTINGS)
    result = evojax_rl.evolve(task, policy, solver, generations=20, seed=0, eval_every=20, eval_episodes=100)
    # The champion of the last generation on 100 fresh episodes.
    assert float(result.evaluations[-1]["mean"]) >= 475
    assert np.asarray(result.history["max_return"])[-1] == 500
