"""The episode-streaming rollout: every episode as in the batch rollout, fewer steps simulated, on 1 and 4 devices."""

from __future__ import annotations

import heapq
import json
import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from evojax_rl import normalize, policies, solvers, streaming, tasks
from evojax_rl.evolve import evolve
from evojax_rl.policies.base import Policy
from evojax_rl.rollout import RolloutConfig, make_rollout
from evojax_rl.tasks.base import Task, TaskState

from conftest import FAST_COMPILE_FLAGS

HORIZON = 9


def scripted_task():
    """Episode i lasts ``limit`` steps (drawn from its reset key, 1..8, or the horizon 9 when 8 is drawn: then
    the time limit ends it); step t pays action[0] * (t + 1); the observation is [t, 2t + 1]."""

    def reset(key):
        limit = jax.random.randint(key, (), 1, 9)
        limit = jnp.where(limit == 8, 100, limit)
        env = (jnp.zeros((), jnp.int32), limit)
        return TaskState(env=env, obs=jnp.array([0.0, 1.0]), reward=jnp.zeros(()), done=jnp.zeros((), bool))

    def step(state, action):
        t, limit = state.env
        t = t + 1
        obs = jnp.stack([t, 2 * t + 1]).astype(jnp.float32)
        return TaskState(env=(t, limit), obs=obs, reward=action[0] * t, done=t >= limit)

    return Task("scripted", reset, step, obs_size=2, action_size=1, discrete=False, episode_length=HORIZON)


def noisy_policy():
    """Action = params["a"] + a uniform draw from the step's key: the return depends on every key drawn."""

    def apply(params, obs, carry, key):
        return params["a"] + jax.random.uniform(key, (1,)) + 0.0 * obs[:1], carry

    return Policy("noisy", init=lambda key, o, a: {"a": jnp.ones(a)}, initial_carry=lambda params: (),
                  apply=apply)


def reference_steps(lengths, sizes, chunk=1):
    """Slot-steps a stream of pool ``sizes`` (largest first) computes for episodes of ``lengths`` in queue order,
    its loop condition checked every ``chunk`` steps: a plain-Python model of the pool, its refills and its
    shrinking."""
    queue, steps = list(lengths), 0
    pool = [queue.pop(0) for _ in range(min(sizes[0], len(queue)))]     # steps left in each busy slot's episode
    for index, size in enumerate(sizes):
        smaller = sizes[index + 1] if index + 1 < len(sizes) else None
        while pool and (smaller is None or queue or len(pool) > smaller):
            for _ in range(chunk):
                steps += size
                pool = [left - 1 for left in pool]
                ended = pool.count(0)
                pool = [left for left in pool if left > 0] + [queue.pop(0) for _ in range(min(ended, len(queue)))]
    return steps


def scripted_inputs(count=24):
    keys = jax.random.split(jax.random.PRNGKey(7), count)
    params = {"a": jnp.linspace(-1.0, 2.0, count)[:, None]}
    return params, keys, jax.random.split(jax.random.PRNGKey(8), count)


def test_scripted_episodes_and_the_steps_counted():
    """Per-episode sums equal the batch rollout's; the stream computes exactly the slot-steps a Python model of
    the pool counts, for several pool sizes, with and without the shrinking tail."""
    task, policy = scripted_task(), noisy_policy()
    params, keys, policy_keys = scripted_inputs()
    rollout = RolloutConfig(normalize_obs=False, fitness="discounted", discount=0.9)
    batch = jax.jit(make_rollout(task, policy, rollout))(params, keys, policy_keys, normalize.init((2,)),
                                                         normalize.init(()))
    lengths = np.asarray(batch.length)
    assert lengths.max() == HORIZON and lengths.min() == 1 and len(set(lengths.tolist())) >= 6
    frozen = (jnp.zeros(2), jnp.ones(2), jnp.zeros(()))
    for slots, tail, chunk in ((5, 1, 1), (8, 2, 1), (5, 4, 3)):
        episodes = streaming.make_stream(task, policy, rollout.replace(rollout_mode="stream", slots=slots),
                                         tail_factor=tail, chunk_size=chunk)
        acc, steps = jax.jit(episodes)(params, keys, policy_keys, *frozen)
        np.testing.assert_array_equal(acc.length, lengths, err_msg=f"slots {slots}")
        np.testing.assert_array_equal(acc.total_return, batch.total_return, err_msg=f"slots {slots}")
        sizes = streaming.pool_sizes(slots, tail)
        assert float(steps) == reference_steps(lengths.tolist(), sizes, chunk), (slots, tail, chunk)
    # no shrinking: S slots for the makespan of greedy list scheduling in queue order
    free = [0] * 5
    for length in lengths.tolist():
        heapq.heappush(free, heapq.heappop(free) + length)
    assert reference_steps(lengths.tolist(), (5,)) == 5 * max(free)
    # through make_rollout: the EpisodeResult as the batch's, every field
    streamed = jax.jit(make_rollout(task, policy, rollout, rollout_mode="stream", slots=4))(
        params, keys, policy_keys, normalize.init((2,)), normalize.init(()))
    for name in ("total_return", "fitness", "length"):
        np.testing.assert_array_equal(getattr(streamed, name), getattr(batch, name), err_msg=name)
    for a, b in zip(streamed.obs_stats + streamed.reward_stats, batch.obs_stats + batch.reward_stats):
        np.testing.assert_array_equal(a, b)
    assert float(streamed.steps_simulated) == reference_steps(lengths.tolist(), streaming.pool_sizes(4),
                                                              streaming.CHUNK_SIZE)
    assert float(streamed.steps_simulated) < float(batch.steps_simulated) == 24 * HORIZON


def test_pool_sizes_and_default_slots():
    assert streaming.SMALLEST_POOL == 2
    assert streaming.pool_sizes(32, 4) == (32, 8, 2)
    assert streaming.pool_sizes(5, 2) == (5, 3, 2)
    assert streaming.pool_sizes(7, 1) == (7,)
    assert streaming.pool_sizes(1, 4) == (1,)
    assert streaming.default_slots(64) == 64 // streaming.SLOT_FACTOR
    assert streaming.default_slots(1) == 1


def compare_per_episode(task, policy, count, *, seed=0, slots=(None,), episode_length=None, roll_keys=False,
                        rtol=1e-6):
    """The batch and the stream rollouts of ``count`` episodes of random parameters (one set per episode),
    with frozen observation statistics; returns the batch result and the stream results.

    Lengths must be equal; returns, fitness and statistics equal to ``rtol``. With XLA's default flags these
    are bitwise equal (the 4-device subprocess below checks it); under this suite's cheap compile flags
    (tests/conftest.py) XLA rounds a pool's batch differently from the whole batch's, by ~1e-7 relative per
    step, which hopper's contacts amplify to ~6e-6 in the returns over 120 steps."""
    key = jax.random.PRNGKey(seed)
    params = jax.vmap(lambda k: policy.init(k, task.obs_size, task.action_size))(jax.random.split(key, count))
    reset_keys = jax.random.split(jax.random.fold_in(key, 1), count)
    policy_keys = jax.random.split(jax.random.fold_in(key, 2), count)
    if roll_keys:
        policy_keys = jnp.roll(policy_keys, 1, axis=0)
    # frozen statistics with a non-trivial shift and scale, so that normalisation and shifted sums are exercised
    obs_norm = normalize.RunningStats(jnp.float32(10.0), jnp.full(task.obs_size, 0.1), jnp.full(task.obs_size, 20.0))
    reward_norm = normalize.RunningStats(jnp.float32(10.0), jnp.float32(0.5), jnp.float32(5.0))
    rollout = RolloutConfig(episode_length=episode_length)
    args = (params, reset_keys, policy_keys, obs_norm, reward_norm)
    batch = jax.jit(make_rollout(task, policy, rollout))(*args)
    results = []
    for size in slots:
        stream = jax.jit(make_rollout(task, policy, rollout, rollout_mode="stream", slots=size))(*args)
        np.testing.assert_array_equal(stream.length, batch.length, err_msg=f"slots {size}")
        for name in ("total_return", "fitness"):
            np.testing.assert_allclose(getattr(stream, name), getattr(batch, name), rtol=rtol, atol=1e-6,
                                       err_msg=f"{name}, slots {size}")
        # M2 = sum (x - shift)^2 - (sum (x - shift))^2 / n cancels: its relative rounding is ~100x the sums'
        for a, b in zip(stream.obs_stats + stream.reward_stats, batch.obs_stats + batch.reward_stats):
            np.testing.assert_allclose(a, b, rtol=100 * rtol, atol=1e-5, err_msg=f"statistics, slots {size}")
        assert float(stream.steps_simulated) >= float(np.sum(batch.length))
        results.append(stream)
    return batch, results


@pytest.fixture(scope="module")
def cartpole():
    return tasks.make("cartpole")


def test_cartpole_every_episode_as_in_the_batch(cartpole):
    policy = policies.mlp(hidden_sizes=(8,), head=policies.argmax())
    batch, (default, four) = compare_per_episode(cartpole, policy, 32, slots=(None, 4), episode_length=200)
    lengths = np.asarray(batch.length)
    assert lengths.min() < 20 and len(set(lengths.tolist())) > 5
    # the batch steps every episode until the longest ends; the stream's pool steps fewer
    assert float(batch.steps_simulated) >= 32 * lengths.max()
    for stream in (default, four):
        assert float(stream.steps_simulated) < float(batch.steps_simulated)


def test_recurrent_stochastic_policy_gets_the_same_keys(cartpole):
    """A GRU with a sampling head: each action depends on the episode's carry and on its step's key, so every
    episode matches the batch's only if the stream resets the carry and counts the episode's own steps."""
    policy = policies.make("gru", hidden_size=4, head=policies.softmax_sample())
    batch, (stream,) = compare_per_episode(cartpole, policy, 16, seed=3, slots=(4,), episode_length=100)
    assert len(set(np.asarray(batch.length).tolist())) > 3
    # the keys matter here: the same episodes with another episode's policy keys end otherwise
    other, _ = compare_per_episode(cartpole, policy, 16, seed=3, slots=(), episode_length=100, roll_keys=True)
    assert not np.array_equal(other.length, batch.length)


def test_hopper_spring_every_episode_as_in_the_batch():
    """Brax hopper (spring): random MLPs, some falling within tens of steps, others running to the 120-step limit."""
    task = tasks.brax("hopper", backend="spring", episode_length=120)
    policy = policies.mlp(hidden_sizes=(8,))
    batch, (stream,) = compare_per_episode(task, policy, 16, seed=1, slots=(4,), rtol=3e-5)
    lengths = np.asarray(batch.length)
    assert len(set(lengths.tolist())) > 3, lengths
    assert float(stream.steps_simulated) < float(batch.steps_simulated)


def test_evolve_stream_gives_the_batch_metrics(cartpole):
    policy = policies.mlp(hidden_sizes=(8,), head=policies.argmax())
    runs = [evolve(cartpole, policy, solvers.openai_es(16, sigma=0.2, learning_rate=0.1), generations=4, seed=1,
                   eval_episodes=4, episode_length=200, episodes_per_candidate=2, **mode)
            for mode in ({}, {"rollout_mode": "stream"})]
    batch, stream = runs
    for field in ("mean_return", "max_return", "min_return", "mean_fitness", "best_fitness", "mean_length",
                  "env_steps"):
        np.testing.assert_allclose(stream.history[field], batch.history[field], rtol=1e-6, err_msg=field)
    np.testing.assert_allclose(stream.evaluations[-1]["mean"], batch.evaluations[-1]["mean"], rtol=1e-6)
    assert np.all(stream.history["steps_simulated"] >= stream.history["env_steps"])
    assert np.all(stream.history["steps_simulated"] <= batch.history["steps_simulated"])
    assert np.sum(stream.history["steps_simulated"]) < np.sum(batch.history["steps_simulated"])


def test_memory_does_not_grow_with_episode_length():
    task, policy = scripted_task(), noisy_policy()
    params, keys, policy_keys = scripted_inputs()

    def temp_bytes(length):
        rollout = make_rollout(task, policy, episode_length=length, rollout_mode="stream", slots=4)
        compiled = jax.jit(rollout).lower(params, keys, policy_keys, normalize.init((2,)),
                                          normalize.init(())).compile()
        analysis = compiled.memory_analysis()
        return analysis.temp_size_in_bytes + analysis.output_size_in_bytes

    assert temp_bytes(1000) == temp_bytes(100)


def test_settings_are_checked_before_tracing():
    task, policy = scripted_task(), noisy_policy()
    with pytest.raises(ValueError, match=r"rollout_mode must be one of \('batch', 'stream'\), got 'strem'; did you "
                                         r"mean 'stream'"):
        RolloutConfig(rollout_mode="strem")
    with pytest.raises(ValueError, match=r"slots must be an int >= 1 \(or absent for half of the episodes\), "
                                         r"got 0"):
        RolloutConfig(rollout_mode="stream", slots=0)
    with pytest.raises(ValueError, match=r"^slots applies to rollout_mode 'stream' only, got slots 8 with "
                                         r"rollout_mode 'batch'; set rollout_mode 'stream' or drop slots$"):
        make_rollout(task, policy, slots=8)
    with pytest.raises(ValueError, match=r"^block_size and rollout_mode 'stream' exclude each other: the stream "
                                         r"steps its slots environments at once already; drop block_size"):
        make_rollout(task, policy, rollout_mode="stream", block_size=4)
    with pytest.raises(ValueError, match=r"^rollout_mode 'stream' ends when its last episode does; early_exit "
                                         r"false asks for the fixed-length scan"):
        make_rollout(task, policy, rollout_mode="stream", early_exit=False)
    host = task._replace(name="on_the_host", host_rollout=lambda policy, rollout: None)
    with pytest.raises(ValueError, match=r"^rollout_mode 'stream' is for JAX tasks; task 'on_the_host' runs its "
                                         r"episodes on the host"):
        make_rollout(host, policy, rollout_mode="stream")
    # the evaluation of a streamed run is a batch (slots concern the training population)
    from evojax_rl.evolve import make_evaluation
    make_evaluation(task, policy, episodes=3, rollout=RolloutConfig(rollout_mode="stream", slots=2))


def test_config_names_the_flags():
    from evojax_rl import config
    with pytest.raises(ValueError, match=r"^--slots applies to --rollout-mode 'stream' only"):
        config.resolve({"task": "cartpole", "slots": 4}, names=config.Names(flags=("slots", "rollout_mode")))
    resolved = config.resolve({"task": "cartpole", "rollout_mode": "stream", "slots": 4})
    assert (resolved.rollout.rollout_mode, resolved.rollout.slots) == ("stream", 4)
    with pytest.raises(ValueError, match=r"^rollout_mode is for JAX rollouts; a gymnasium task streams its "
                                         r"episodes .*: drop rollout_mode$"):
        config.resolve({"task": "gymnasium:CartPole-v1", "rollout_mode": "stream"})


SHARDED = textwrap.dedent("""
    import os, json, sys
    os.environ["XLA_FLAGS"] = os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=4"
    import jax, numpy as np
    sys.path.insert(0, TESTS_DIR)
    from test_streaming import sharded_case
    from evojax_rl.evolve import device_mesh, make_generation
    from evojax_rl import policies, solvers, tasks
    assert len(jax.devices()) == 4
    out = {}
    stream, batch = sharded_case(device_mesh(), None), sharded_case(None, None, batch=True)
    out["bitwise"] = {name: bool(np.array_equal(getattr(stream, name), getattr(batch, name)))
                      for name in ("total_return", "fitness", "length")}
    # the statistics sum over the episodes, which the sharded program adds per device first: reassociated
    pairs = zip(stream.obs_stats + stream.reward_stats, batch.obs_stats + batch.reward_stats)
    out["statistics_rel"] = max(float(np.max(np.abs(a - b) / np.maximum(np.abs(b), 1e-3))) for a, b in pairs)
    out["stream"] = {name: np.asarray(getattr(stream, name)).tolist()
                     for name in ("total_return", "fitness", "length", "steps_simulated")}
    out["shares"] = [float(sharded_case(None, None, device_share=k).steps_simulated) for k in range(4)]
    try:
        make_generation(tasks.make("cartpole"), policies.mlp(hidden_sizes=(4,), head=policies.argmax()),
                        solvers.openai_es(8), rollout_mode="stream", slots=6)
    except ValueError as error:
        out["error"] = str(error)
    print(json.dumps(out))
""").replace("TESTS_DIR", repr(os.path.dirname(os.path.abspath(__file__))))


def sharded_case(mesh, slots, *, device_share=None, batch=False):
    """The 4-device case: a GRU with a sampling head on cartpole, 32 episodes (150-step limit) sharded over
    ``mesh``'s devices; with ``device_share=k`` device k's 8 episodes alone, on one device, with ``slots / 4``
    slots; with ``batch`` the batch rollout of the 32 on one device."""
    from jax.sharding import NamedSharding, PartitionSpec

    task = tasks.make("cartpole")
    policy = policies.make("gru", hidden_size=4, head=policies.softmax_sample())
    key = jax.random.PRNGKey(5)
    params = jax.vmap(lambda k: policy.init(k, task.obs_size, task.action_size))(jax.random.split(key, 32))
    reset_keys = jax.random.split(jax.random.fold_in(key, 1), 32)
    policy_keys = jax.random.split(jax.random.fold_in(key, 2), 32)
    args = (params, reset_keys, policy_keys)
    if device_share is not None:
        args = jax.tree_util.tree_map(lambda leaf: leaf[8 * device_share:8 * device_share + 8], args)
        slots = None if slots is None else slots // 4
    elif mesh is not None:
        args = jax.device_put(args, NamedSharding(mesh, PartitionSpec("population")))
        slots = None if slots is None else slots // mesh.size
    mode = {} if batch else {"rollout_mode": "stream", "slots": slots}
    rollout = make_rollout(task, policy, episode_length=150, **mode)
    if mesh is not None:    # as make_generation runs it on a mesh: each device streams its own share
        from evojax_rl.evolve import per_device
        rollout = per_device(rollout, mesh)
    return jax.jit(rollout)(*args, normalize.init((task.obs_size,)), normalize.init(()))


def test_four_devices_stream_each_share():
    """On 4 forced CPU devices (XLA's default flags, not the suite's cheap ones) each device streams its 8
    episodes through its default pool of 4 slots (then 2): every episode's return and length bitwise as in the
    one-device batch rollout (the statistics, summed per device first, to reassociation), and the steps
    simulated the sum of the four shares' streams, each run alone on one device."""
    flags = (os.environ.get("XLA_FLAGS") or "").replace(FAST_COMPILE_FLAGS, "")
    env = dict(os.environ,
               XLA_FLAGS=" ".join(filter(None, [flags.strip(), "--xla_force_host_platform_device_count=4"])))
    done = subprocess.run([sys.executable, "-c", SHARDED], capture_output=True, text=True, env=env, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    sharded = json.loads(done.stdout.strip().splitlines()[-1])
    assert sharded["bitwise"] == {"total_return": True, "fitness": True, "length": True}
    assert sharded["statistics_rel"] < 1e-5
    assert sharded["stream"]["steps_simulated"] == sum(sharded["shares"])
    single = sharded_case(None, None, batch=True)     # this process: the suite's flags, one device
    assert len(set(np.asarray(single.length).tolist())) > 5
    np.testing.assert_array_equal(sharded["stream"]["length"], single.length)
    np.testing.assert_allclose(sharded["stream"]["total_return"], single.total_return, rtol=1e-6)
    assert sharded["stream"]["steps_simulated"] < float(single.steps_simulated)
    assert sharded["error"] == ("slots 6 must be a multiple of the number of devices (4): each device streams its "
                                "share of the episodes with slots / devices slots")
