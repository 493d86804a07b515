"""The compiled generation: solving tasks, reproducibility, seeds, devices, memory and input errors."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from evojax_rl import policies, solvers, tasks
from evojax_rl.evolve import evolve, make_chunk, make_generation


@pytest.fixture(scope="module")
def cartpole():
    return tasks.make("cartpole")


def small_policy():
    return policies.mlp(hidden_sizes=(16,), head=policies.argmax())


@pytest.mark.parametrize("solver", [solvers.openai_es(64, sigma=0.2, learning_rate=0.1),
                                    solvers.cma_es(64, sigma=0.5)], ids=["openai_es", "cma_es"])
def test_solves_cartpole(cartpole, solver):
    """CartPole-v1 balance: mean return >= 475 over 100 fresh episodes of the deployed centre."""
    result = evolve(cartpole, small_policy(), solver, generations=40, seed=0, eval_every=20, eval_episodes=100)
    final = result.evaluations[-1]
    assert float(final["mean"]) >= 475, [float(e["mean"]) for e in result.evaluations]
    assert result.history["max_return"].shape == (40,)
    assert np.all(np.diff(result.history["best_fitness"]) >= 0)
    assert result.env_steps == int(result.history["env_steps"].sum())


@pytest.fixture(scope="module")
def sweep_all_at_once(cartpole):
    solver = solvers.openai_es(16, sigma=0.1)
    return evolve(cartpole, small_policy(), solver, generations=4, seeds=[3, 4, 5], eval_every=2, eval_episodes=4)


def test_same_seed_is_bitwise_identical_and_seeds_vmap(cartpole, sweep_all_at_once):
    solver = solvers.openai_es(16, sigma=0.1)
    runs = [evolve(cartpole, small_policy(), solver, generations=4, seed=s, eval_every=2, eval_episodes=4)
            for s in (3, 3, 4)]
    for field in ("max_return", "mean_return", "best_fitness", "env_steps"):
        np.testing.assert_array_equal(runs[0].history[field], runs[1].history[field])
    assert not np.array_equal(runs[0].history["mean_return"], runs[2].history["mean_return"])
    swept = sweep_all_at_once
    assert swept.history["mean_return"].shape == (3, 4)
    # vmapped seeds equal the separate runs (up to float reassociation in the batched program)
    np.testing.assert_allclose(swept.history["mean_return"][0], runs[0].history["mean_return"], rtol=1e-4)
    np.testing.assert_allclose(swept.history["mean_return"][1], runs[2].history["mean_return"], rtol=1e-4)


def test_seed_groups_equal_the_all_seeds_program(cartpole, sweep_all_at_once):
    """3 seeds in groups of 2 (the last group padded) give the metrics, evaluations and final state of the
    3-seed program."""
    grouped = evolve(cartpole, small_policy(), solvers.openai_es(16, sigma=0.1), generations=4, seeds=[3, 4, 5],
                     eval_every=2, eval_episodes=4, seeds_per_call=2)
    assert sweep_all_at_once.seeds_per_call == 3 and grouped.seeds_per_call == 2
    for field in ("mean_return", "max_return", "best_fitness", "env_steps"):
        assert grouped.history[field].shape == (3, 4)
        np.testing.assert_allclose(grouped.history[field], sweep_all_at_once.history[field], rtol=1e-5)
    for a, b in zip(grouped.evaluations, sweep_all_at_once.evaluations):
        np.testing.assert_allclose(a["mean"], b["mean"], rtol=1e-5)
    np.testing.assert_allclose(np.asarray(grouped.carry.generation), [4, 4, 4])
    for a, b in zip(jax.tree_util.tree_leaves(grouped.center), jax.tree_util.tree_leaves(sweep_all_at_once.center)):
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-6)


def test_sweep_falls_back_to_groups_when_memory_is_short(cartpole, sweep_all_at_once, monkeypatch):
    """With less free memory than the 3-seed program needs, the sweep runs in smaller groups by itself."""
    from evojax_rl import memory

    needs = {}
    real = memory.program_bytes

    def recording(compiled):
        needs.setdefault("bytes", real(compiled))
        return real(compiled)

    monkeypatch.setattr(memory, "program_bytes", recording)
    monkeypatch.setattr(memory, "free_bytes",
                        lambda device=None: int(needs.get("bytes", 10**12) * 0.6 / memory.HEADROOM))
    result = evolve(cartpole, small_policy(), solvers.openai_es(16, sigma=0.1), generations=4, seeds=[3, 4, 5],
                    eval_every=2, eval_episodes=4)
    assert needs["bytes"] > 0
    assert result.seeds_per_call == 1    # 60 % of the 3-seed footprint: one seed per call
    np.testing.assert_allclose(result.history["mean_return"], sweep_all_at_once.history["mean_return"], rtol=1e-5)


def test_seed_groups_halve_after_a_runtime_out_of_memory(cartpole, sweep_all_at_once, monkeypatch):
    evolve_module = sys.modules["evojax_rl.evolve"]   # the package attribute of that name is the function

    real_make_chunk = evolve_module.make_chunk

    def failing_for_three(step, generations, *, seeds=None, on_generation=None):
        chunk = real_make_chunk(step, generations, seeds=seeds, on_generation=on_generation)
        if seeds != 3:
            return chunk

        class OutOfMemory:
            def lower(self, *args):
                return chunk.lower(*args)

            def __call__(self, *args):
                raise jax.errors.JaxRuntimeError("RESOURCE_EXHAUSTED: Out of memory while trying to allocate")

        return OutOfMemory()

    monkeypatch.setattr(evolve_module, "make_chunk", failing_for_three)
    monkeypatch.setattr(evolve_module, "_executable_first", lambda executable, jitted: jitted)
    result = evolve(cartpole, small_policy(), solvers.openai_es(16, sigma=0.1), generations=4, seeds=[3, 4, 5],
                    eval_every=2, eval_episodes=4)
    assert result.seeds_per_call == 1     # 3 failed, halved to 1
    np.testing.assert_allclose(result.history["mean_return"], sweep_all_at_once.history["mean_return"], rtol=1e-5)


def test_on_generation_reports_every_generation_while_the_chunk_runs(cartpole, sweep_all_at_once):
    seen = []
    result = evolve(cartpole, small_policy(), solvers.openai_es(16, sigma=0.1), generations=4, seeds=[3, 4, 5],
                    eval_every=2, eval_episodes=4, on_generation=seen.append,
                    callback=lambda report: seen.append({"chunk": report["generation"]}))
    chunk_marks = [i for i, item in enumerate(seen) if isinstance(item, dict)]
    assert [seen[i] for i in chunk_marks] == [{"chunk": 2}, {"chunk": 4}]
    assert chunk_marks[0] == 2               # 2 generations, each with its 3 seeds, before the first chunk returned
    live = [item for item in seen if not isinstance(item, dict)]
    assert all(m.mean_return.shape == (3,) for m in live)     # one call per generation, every seed in it
    assert [m.generation.tolist() for m in live] == [[0] * 3, [1] * 3, [2] * 3, [3] * 3]
    np.testing.assert_allclose(np.stack([m.mean_return for m in live], axis=1),
                               sweep_all_at_once.history["mean_return"], rtol=1e-5)
    np.testing.assert_allclose(result.history["mean_return"], sweep_all_at_once.history["mean_return"], rtol=1e-5)


def test_seeds_per_call_is_checked(cartpole):
    with pytest.raises(ValueError, match=r"seeds_per_call must be an int >= 1 \(or absent for automatic\), got 0"):
        evolve(cartpole, small_policy(), solvers.openai_es(16, sigma=0.1), generations=2, seeds=[1, 2],
               seeds_per_call=0)


def test_chunks_continue_exactly(cartpole):
    """Two chunks of 3 generations give the metrics of one chunk of 6 (keys come from the generation index)."""
    init, step = make_generation(cartpole, small_policy(), solvers.cma_es(16, sigma=0.5))
    key = jax.random.PRNGKey(0)
    carry = init(key)
    _, whole = make_chunk(step, 6)(carry, key)
    first_carry, first = make_chunk(step, 3)(carry, key)
    _, second = make_chunk(step, 3)(first_carry, key)
    np.testing.assert_array_equal(np.concatenate([first.mean_return, second.mean_return]), whole.mean_return)


def test_observation_statistics_are_merged_over_every_alive_step(cartpole):
    init, step = make_generation(cartpole, small_policy(), solvers.openai_es(8, sigma=0.1))
    key = jax.random.PRNGKey(1)
    carry, metrics = jax.jit(step)(init(key), key)
    assert float(carry.obs_stats.count) == float(metrics.env_steps)
    carry2, metrics2 = jax.jit(step)(carry, jax.random.fold_in(key, 1))
    assert float(carry2.obs_stats.count) == float(metrics.env_steps + metrics2.env_steps)
    frozen_init, frozen_step = make_generation(cartpole, small_policy(), solvers.openai_es(8, sigma=0.1),
                                               normalize_obs=False)
    carry3, _ = jax.jit(frozen_step)(frozen_init(key), key)
    assert float(carry3.obs_stats.count) == 0


def test_early_exit_skips_dead_steps(cartpole):
    """A random-ish first generation on CartPole ends within tens of steps: early exit computes far fewer."""
    solver = solvers.openai_es(32, sigma=0.1)
    early = evolve(cartpole, small_policy(), solver, generations=1, seed=0)
    fixed = evolve(cartpole, small_policy(), solver, generations=1, seed=0, early_exit=False)
    np.testing.assert_array_equal(early.history["mean_return"], fixed.history["mean_return"])
    assert float(fixed.history["steps_simulated"][0]) == 32 * 500
    assert float(early.history["steps_simulated"][0]) * 4 < float(fixed.history["steps_simulated"][0])


def test_generation_memory_does_not_grow_with_episode_length(cartpole):
    def temp_bytes(length):
        init, step = make_generation(cartpole, small_policy(), solvers.openai_es(16, sigma=0.1),
                                     episode_length=length, early_exit=False)
        carry = init(jax.random.PRNGKey(0))
        analysis = jax.jit(step).lower(carry, jax.random.PRNGKey(0)).compile().memory_analysis()
        return analysis.temp_size_in_bytes

    assert temp_bytes(1000) == temp_bytes(100)


def test_episodes_per_candidate_and_common_random_numbers(cartpole):
    init, step = make_generation(cartpole, small_policy(), solvers.openai_es(8, sigma=0.1),
                                 episodes_per_candidate=3, common_random_numbers=True)
    key = jax.random.PRNGKey(2)
    carry, metrics = jax.jit(step)(init(key), key)
    assert float(metrics.steps_simulated) % (8 * 3) == 0
    assert 0 < int(metrics.env_steps) <= 8 * 3 * 500


def test_survival_bonus_reaches_the_solver_and_spares_the_returns(cartpole):
    """CartPole pays 1 per alive step, so with survival_bonus=1 every candidate's fitness is 0 while its return
    is its length: the solver sees the shifted fitness, the metrics' returns stay the task's."""
    metrics = []
    for bonus in (0.0, 1.0):
        init, step = make_generation(cartpole, small_policy(), solvers.openai_es(8, sigma=0.1), survival_bonus=bonus)
        key = jax.random.PRNGKey(4)
        metrics.append(jax.jit(step)(init(key), key)[1])
    plain, shifted = metrics
    assert float(plain.max_return) > 1 and float(plain.max_fitness) == float(plain.max_return)
    assert float(shifted.max_fitness) == 0.0 and float(shifted.mean_fitness) == 0.0
    assert float(shifted.max_return) == float(plain.max_return)     # same keys, same episodes


def test_bad_input_fails_before_compilation(cartpole):
    with pytest.raises(ValueError, match="pop_size 6 must be divisible by the number of devices"):
        fake = type("FakeMesh", (), {"size": 4})()
        make_generation(cartpole, small_policy(), solvers.openai_es(6), mesh=fake)
    with pytest.raises(ValueError, match="fitness must be one of"):
        make_generation(cartpole, small_policy(), solvers.openai_es(8), fitness="rewards")
    with pytest.raises(ValueError, match="episodes_per_candidate must be an int >= 1, got 0"):
        make_generation(cartpole, small_policy(), solvers.openai_es(8), episodes_per_candidate=0)
    with pytest.raises(TypeError, match="policy must be an evojax_rl Policy"):
        make_generation(cartpole, "mlp", solvers.openai_es(8))
    with pytest.raises(ValueError, match=r"task 'cartpole' takes a discrete action .* but policy 'mlp' returns "
                                         r"float32\[2\]; use a discrete head"):
        make_generation(cartpole, policies.mlp(hidden_sizes=(4,)), solvers.openai_es(8))
    with pytest.raises(ValueError, match=r"task 'pendulum' takes a float action of shape \(1,\), but policy"):
        make_generation(tasks.make("pendulum"), small_policy(), solvers.openai_es(8))
    with pytest.raises(ValueError, match="unknown brax environment 'antt'.*did you mean 'ant'"):
        tasks.brax("antt")
    with pytest.raises(ValueError, match=r"backend must be one of \('mjx', 'spring', 'positional', "
                                         r"'generalized'\), got 'mjxx'; did you mean 'mjx'"):
        tasks.brax("ant", backend="mjxx")
    with pytest.raises(ValueError, match="unknown task 'cartpol'.*did you mean 'cartpole'"):
        tasks.make("cartpol")


SHARDED = textwrap.dedent("""
    import os, json, sys
    os.environ["XLA_FLAGS"] = os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=4"
    import jax, numpy as np
    from evojax_rl import policies, solvers, tasks
    from evojax_rl.evolve import device_mesh, evolve
    sys.path.insert(0, TESTS_DIR)
    from test_evolve import SHARDED_RUNS, state_leaves
    assert len(jax.devices()) == 4
    task = tasks.make("pendulum")
    policy = policies.mlp(hidden_sizes=(16,))
    out = {}
    for name, solver, generations in SHARDED_RUNS:
        result = evolve(task, policy, solver, generations=generations, seed=0)
        out[name] = {k: np.asarray(v).tolist() for k, v in result.history.items()}
        out[name]["state"] = [np.ravel(leaf).tolist() for leaf in state_leaves(result)]
    # The carry keeps one placement from call to call, so the chunk compiles once (not again on call 2).
    from evojax_rl.evolve import make_chunk, make_generation
    init, step = make_generation(task, policy, solvers.openai_es(16, sigma=0.1))
    chunk, key = make_chunk(step, 1), jax.random.PRNGKey(0)
    carry = jax.jit(init)(key)
    for _ in range(3):
        carry, _ = chunk(carry, key)
    out["chunk_compilations"] = chunk._cache_size()
    # Each device runs its own episodes' loops: no collective inside any loop of the program (the early exit's
    # "every episode done" looked at the whole batch, an all-reduce per chunk of steps); the control, a loop
    # whose condition does look at a sharded batch, shows the count sees one where there is one.
    from hlo_loops import collectives_in_loops
    from jax.sharding import NamedSharding, PartitionSpec
    out["loop_collectives"] = collectives_in_loops(chunk.lower(carry, key).compile().as_text())
    def control(x):
        x = jax.lax.with_sharding_constraint(x, NamedSharding(device_mesh(), PartitionSpec("population")))
        return jax.lax.while_loop(lambda v: jax.numpy.any(v < 10), lambda v: v + 1, x)
    control_program = jax.jit(control).lower(jax.numpy.zeros(16)).compile().as_text()
    out["control_loop_collectives"] = collectives_in_loops(control_program)
    # The rollout in blocks of 8 episodes, 2 per device.
    result = evolve(task, policy, solvers.openai_es(16, sigma=0.1), generations=3, seed=0, block_size=8)
    out["openai_es_blocks"] = {k: np.asarray(v).tolist() for k, v in result.history.items()}
    # Streamed: each device works through its 8 episodes with 2 of the 8 slots.
    result = evolve(task, policy, solvers.openai_es(16, sigma=0.1), generations=3, seed=0, rollout_mode="stream",
                    slots=8)
    out["openai_es_stream"] = {k: np.asarray(v).tolist() for k, v in result.history.items()}
    try:
        make_generation(task, policy, solvers.openai_es(16, sigma=0.1), block_size=2)
    except ValueError as error:
        out["block_error"] = str(error)
    print(json.dumps(out))
""").replace("TESTS_DIR", repr(os.path.dirname(os.path.abspath(__file__))))

# (name, solver, generations) run on 1 and on 4 devices. Pendulum's continuous actions and rewards carry the
# devices' float reassociation (~1e-7) into the returns at the same size; a discrete task can turn it into a
# different action, a different episode. CMA-ES is compared over one generation and the distribution it then
# tells: one update of the 81-D identity has rank at most 17 (16 candidates and the path), so most of C's
# eigenvalues stay equal, any rounding rotates the eigenbasis B inside that eigenspace, and the next samples
# B D z differ one by one (from the same distribution).
SHARDED_RUNS = [("openai_es", solvers.openai_es(16, sigma=0.1), 3), ("cma_es", solvers.cma_es(16, sigma=0.5), 1)]


def state_leaves(result):
    """What a run's end state must agree on across devices: the search distribution and the statistics."""
    state = result.carry.solver_state
    leaves = jax.tree_util.tree_leaves(result.center) + list(result.obs_stats)
    if hasattr(state, "covariance"):
        leaves += [state.covariance, state.sigma, state.path_sigma, state.path_c]
    return leaves


def test_four_device_sharded_run_matches_one_device(cartpole, tmp_path):
    env = dict(os.environ, XLA_FLAGS=" ".join(filter(None, [os.environ.get("XLA_FLAGS"),
                                                         "--xla_force_host_platform_device_count=4"])))
    done = subprocess.run([sys.executable, "-c", SHARDED], capture_output=True, text=True, env=env, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    sharded = json.loads(done.stdout.strip().splitlines()[-1])
    pendulum, policy = tasks.make("pendulum"), policies.mlp(hidden_sizes=(16,))
    for name, solver, generations in SHARDED_RUNS:
        single = evolve(pendulum, policy, solver, generations=generations, seed=0)
        for field in ("mean_return", "max_return", "best_fitness", "env_steps"):
            np.testing.assert_allclose(sharded[name][field], single.history[field], rtol=1e-5, err_msg=field)
            if name == "openai_es":
                np.testing.assert_allclose(sharded["openai_es_blocks"][field], single.history[field], rtol=1e-5,
                                           err_msg=f"{field}, blocks of 8")
                np.testing.assert_allclose(sharded["openai_es_stream"][field], single.history[field], rtol=1e-5,
                                           err_msg=f"{field}, streamed")
        for index, leaf in enumerate(state_leaves(single)):
            np.testing.assert_allclose(sharded[name]["state"][index], np.ravel(leaf), rtol=1e-4, atol=1e-6,
                                       err_msg=f"{name} end state, leaf {index}")
    assert sharded["chunk_compilations"] == 1
    assert (sharded["loop_collectives"], sharded["control_loop_collectives"]) == (0, 1)
    assert sharded["block_error"] == ("block_size 2 must be a multiple of the number of devices (4), so that "
                                      "every block is shared by all of them")
    with pytest.raises(ValueError, match=r"block_size 3 must divide the batch of 32 episodes \(pop_size 16 x "
                                         r"episodes_per_candidate 2\)"):
        make_generation(cartpole, small_policy(), solvers.openai_es(16, sigma=0.1), episodes_per_candidate=2,
                        block_size=3)


def test_benchmark_function_runs_through_the_same_machinery():
    """A one-step function task with the constant policy: evolve() optimises 5-D sphere like optimize()."""
    task = tasks.make("function:sphere", dimension=5)
    solver = solvers.cma_es(dimension=5, sigma=1.0)
    result = evolve(task, policies.constant(init_value=2.0), solver, generations=150, seed=0,
                    normalize_obs=False)
    assert -float(result.history["best_fitness"][-1]) < 1e-8
    np.testing.assert_allclose(result.center["action"], np.zeros(5), atol=1e-4)
    assert result.env_steps == 150 * solver.pop_size


def test_swimmer_runs_on_generalized_only_and_brax_fluid_takes_clip_a_min_on_this_jax():
    from evojax_rl.tasks.brax import fluid_compatibility
    with pytest.raises(ValueError, match=r"brax's 'swimmer' runs on backend 'generalized' only .*got backend 'mjx'"):
        tasks.brax("swimmer", backend="mjx")
    import brax.fluid as fluid

    fluid_compatibility()
    assert fluid_compatibility() is False                           # applied once
    x = jnp.array([-1.0, 1e-20, 2.0])
    np.testing.assert_array_equal(np.asarray(fluid.jp.clip(x, a_min=1e-12)), np.float32([1e-12, 1e-12, 2.0]))
    np.testing.assert_array_equal(np.asarray(fluid.jp.clip(x, None, 1.0)), np.float32([-1.0, 1e-20, 1.0]))
    assert fluid.jp.sqrt is jnp.sqrt                                 # the rest of jax.numpy as it is


@pytest.mark.slow
def test_swimmer_steps_on_the_generalized_pipeline():
    """brax 0.14.2's swimmer failed at its first step on jax 0.10 (``jnp.clip(a_min=)`` in brax.fluid)."""
    task = tasks.brax("swimmer", backend="generalized", episode_length=5)
    state = jax.jit(task.step)(jax.jit(task.reset)(jax.random.PRNGKey(0)), jnp.zeros(2))
    assert task.obs_size == 8 and task.action_size == 2 and np.all(np.isfinite(np.asarray(state.obs)))


def test_brax_observation_sizes_are_kept_per_constructor_arguments():
    """The observation size is traced once per environment, backend and constructor arguments: an argument that
    changes the observation gets its own size."""
    default = tasks.brax("hopper", backend="spring")
    with_x = tasks.brax("hopper", backend="spring", exclude_current_positions_from_observation=False)
    again = tasks.brax("hopper", backend="spring")
    assert (default.obs_size, with_x.obs_size, again.obs_size) == (11, 12, 11)


def test_a_broken_physics_install_names_the_installed_versions(monkeypatch):
    """A mismatched mujoco / mujoco-mjx pair (as a fresh install got on 2026-12-15) fails inside mujoco.mjx with
    an AttributeError that names neither package; tasks.brax says which versions are installed and what fits."""
    from importlib import metadata

    monkeypatch.setitem(sys.modules, "brax", None)     # `from brax import envs` now raises ImportError
    expected = ", ".join(f"{name} {metadata.version(name)}" for name in ("brax", "mujoco", "mujoco-mjx"))
    with pytest.raises(ImportError, match=r"brax could not be imported \(ModuleNotFoundError: import of brax "
                                          r"halted.*\); installed: ") as caught:
        tasks.brax("ant")
    message = str(caught.value)
    assert all(part in message for part in expected.split(", "))
    assert message.endswith("mujoco-mjx 3.17.0: pip install 'mujoco-mjx>=3.2,<4.1' 'mujoco==4.0.1'")
