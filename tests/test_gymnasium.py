"""Gymnasium environments as host tasks (evojax_rl.tasks.gymnasium).

The reference is our own JAX rollout: on CartPole, whose JAX dynamics tests/test_classic.py checks step by step
against Gymnasium's CartPole-v1, the host rollout on Gymnasium's environment must give the same fitness for the
same policy, keys and statistics. Our JAX task is made to start from the states Gymnasium's resets draw for the
seeds the host rollout derives from the reset keys; everything else (policy, observation normalisation,
masks, fitness variants, survival bonus) is the code under test on both sides.

Worker processes are started once per module (module-scoped tasks) and the populations are small.
"""

from __future__ import annotations

import functools
import json
import os
import pathlib
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

# The test environments (gym_envs.py beside this file) are made by "gym_envs:<id>" in the workers as well.
sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))

from evojax_rl import evolve, normalize, policies, rundir, runner, solvers, tasks  # noqa: E402
from evojax_rl.evolve import ROLE_RESET, HostStep, make_generation  # noqa: E402
from evojax_rl.rollout import FITNESS_VARIANTS, RolloutConfig, make_rollout  # noqa: E402
from evojax_rl.tasks import classic  # noqa: E402
from evojax_rl.tasks.base import Task, TaskState  # noqa: E402
from evojax_rl.tasks.gymnasium import WorkerError  # noqa: E402
from run_metrics import metrics as metric_lines  # noqa: E402

POLICY = policies.mlp((8,), head=policies.argmax())


@pytest.fixture(scope="module")
def host():
    """CartPole-v1 on 2 worker processes, 3 environments each (fewer slots than episodes: slots get reused)."""
    task = tasks.gymnasium("CartPole-v1", num_envs=6, workers=2)
    yield task
    task.host_rollout.close()


@pytest.fixture(scope="module")
def local():
    """CartPole-v1 in this process (workers=1: SyncVectorEnv), 4 environments."""
    task = tasks.gymnasium("CartPole-v1", num_envs=4, workers=1)
    yield task
    task.host_rollout.close()


def gymnasium_start(seed: int) -> np.ndarray:
    env = gym.make("CartPole-v1").unwrapped
    env.reset(seed=int(seed))
    return np.asarray(env.state, np.float32)


def episode_seeds(reset_keys) -> np.ndarray:
    """The seeds the host rollout resets with: 32 random bits of each reset key (the module's contract)."""
    return np.asarray(jax.vmap(lambda key: jax.random.bits(key, (), jnp.uint32))(reset_keys)).astype(np.int64)


def jax_cartpole_from(reset_keys) -> Task:
    """Our JAX CartPole, whose reset of key k starts where Gymnasium's reset with k's seed starts."""
    base = classic.cartpole()
    starts = jnp.asarray(np.stack([gymnasium_start(s) for s in episode_seeds(reset_keys)]))
    keys = jnp.asarray(reset_keys)

    def reset(key):
        row = jnp.argmax(jnp.all(keys == key, axis=-1))
        state = classic.CartPoleState(*starts[row])
        return TaskState(state, starts[row], jnp.float32(0.0), jnp.bool_(False))

    return base._replace(reset=reset)


@functools.partial(jax.jit, static_argnums=0)
def _batch(count, seed):
    params = jax.vmap(lambda key: POLICY.init(key, 4, 2))(jax.random.split(jax.random.PRNGKey(seed), count))
    # Larger weights than the init's: some policies balance for a while, others fall at once.
    params = jax.tree_util.tree_map(lambda leaf: 3.0 * leaf, params)
    reset_keys = jax.random.split(jax.random.PRNGKey(seed + 1), count)
    policy_keys = jax.random.split(jax.random.PRNGKey(seed + 2), count)
    return params, reset_keys, policy_keys


def batch(count, seed=0):
    """``count`` parameter sets and their reset and policy keys (one compiled program per count, instead of an
    eager op-by-op init whose every operation compiles for every count)."""
    return _batch(count, seed)


# Observation statistics as after a few generations (count >= 2: the normalisation applies), and rewards'.
OBS_NORM = normalize.RunningStats(jnp.float32(500.0), jnp.asarray([0.01, -0.02, 0.003, 0.01], jnp.float32),
                                  jnp.asarray([5.0, 40.0, 1.0, 60.0], jnp.float32))
REWARD_NORM = normalize.RunningStats(jnp.float32(500.0), jnp.float32(0.9), jnp.float32(45.0))


@pytest.mark.parametrize("fitness", FITNESS_VARIANTS)
def test_same_fitness_as_the_jax_rollout_on_cartpole(host, fitness):
    params, reset_keys, policy_keys = batch(16)
    settings = dict(fitness=fitness, survival_bonus=0.0 if fitness == "standardized" else 0.5, episode_length=100)
    if fitness == "discounted":
        settings["discount"] = 0.95
    ours = jax.jit(make_rollout(jax_cartpole_from(reset_keys), POLICY, RolloutConfig(**settings)))(
        params, reset_keys, policy_keys, OBS_NORM, REWARD_NORM)
    theirs = make_rollout(host, POLICY, RolloutConfig(**settings))(params, reset_keys, policy_keys, OBS_NORM,
                                                                 REWARD_NORM)
    lengths = np.asarray(ours.length)
    assert lengths.max() == 100 and len(set(lengths.tolist())) > 4, lengths  # varied, and one at the time limit
    np.testing.assert_array_equal(np.asarray(theirs.length), lengths)
    np.testing.assert_array_equal(np.asarray(theirs.total_return), np.asarray(ours.total_return))
    np.testing.assert_allclose(np.asarray(theirs.fitness), np.asarray(ours.fitness), rtol=1e-6, atol=1e-5)
    for mine, reference in ((theirs.obs_stats, ours.obs_stats), (theirs.reward_stats, ours.reward_stats)):
        assert float(mine.count) == float(reference.count) == lengths.sum()
        np.testing.assert_allclose(np.asarray(mine.mean), np.asarray(reference.mean), rtol=1e-4, atol=1e-5)
        np.testing.assert_allclose(np.asarray(mine.m2), np.asarray(reference.m2), rtol=1e-3, atol=1e-3)
    # Finished episodes are not stepped: the host simulates exactly the alive steps.
    assert float(theirs.steps_simulated) == lengths.sum()


def test_results_do_not_depend_on_num_envs_or_workers(host, local):
    params, reset_keys, policy_keys = batch(16, seed=5)   # (16: the programs of the test above)
    runs = [make_rollout(task, POLICY)(params, reset_keys, policy_keys, OBS_NORM, REWARD_NORM)
            for task in (host, local)]
    for field in ("total_return", "fitness", "length"):
        np.testing.assert_array_equal(np.asarray(getattr(runs[0], field)), np.asarray(getattr(runs[1], field)))
    np.testing.assert_array_equal(np.asarray(runs[0].obs_stats.mean), np.asarray(runs[1].obs_stats.mean))


def test_a_generation_is_compiled_ask_host_episodes_compiled_tell(host):
    init, step = make_generation(host, POLICY, solvers.openai_es(8), episode_length=50)
    assert isinstance(step, HostStep)
    carry = jax.jit(init)(jax.random.PRNGKey(0))
    carry, metrics = step(carry, jax.random.PRNGKey(1))
    assert int(carry.generation) == 1 and 0 < float(metrics.mean_return) <= 50
    assert float(carry.obs_stats.count) == int(metrics.env_steps) == float(metrics.steps_simulated)


@pytest.mark.slow
def test_evolve_gives_the_jax_paths_numbers_on_cartpole(host):
    """Whole generations: the same solver, seed and keys on our JAX CartPole and on Gymnasium's give the same
    returns generation after generation (the JAX side starts from Gymnasium's states for the same seeds)."""
    solver = solvers.openai_es(8, sigma=0.5)
    settings = dict(generations=2, seed=4, eval_every=2, eval_episodes=1, episode_length=100)
    hosted = evolve(host, POLICY, solver, **settings)
    run_key = jax.random.PRNGKey(4)
    keys = jnp.concatenate([jax.random.split(jax.random.fold_in(jax.random.fold_in(run_key, g), ROLE_RESET), 8)
                            for g in range(2)])
    ours = evolve(jax_cartpole_from(keys), POLICY, solver, **settings)
    for field in ("mean_return", "max_return", "min_return", "mean_length", "env_steps"):
        np.testing.assert_array_equal(hosted.history[field], ours.history[field], err_msg=field)
    assert hosted.env_steps == ours.env_steps > 0


def test_episode_seeds_derive_from_run_seed_generation_candidate_and_episode():
    """SeedEcho pays each episode's reset seed (mod 2**20): the returns show which seed every episode got."""
    task = tasks.gymnasium("gym_envs:SeedEcho-v0", num_envs=3, workers=1)
    pop, episodes, seed = 4, 2, 7
    result = evolve(task, POLICY, solvers.simple_ga(pop), generations=2, seed=seed, episodes_per_candidate=episodes,
                    normalize_obs=False, eval_every=2, eval_episodes=2)
    for g in range(2):
        key = jax.random.fold_in(jax.random.fold_in(jax.random.PRNGKey(seed), g), ROLE_RESET)
        expected = episode_seeds(jax.random.split(key, pop * episodes)) % 2**20
        per_candidate = expected.reshape(pop, episodes).mean(axis=1)
        assert result.history["max_return"][g] == per_candidate.max()
        assert result.history["min_return"][g] == per_candidate.min()
    # Common random numbers: every candidate of a generation gets the same episodes_per_candidate seeds.
    shared = evolve(task, POLICY, solvers.simple_ga(pop), generations=1, seed=seed, episodes_per_candidate=episodes,
                    normalize_obs=False, common_random_numbers=True, eval_episodes=2)
    assert shared.history["max_return"][0] == shared.history["min_return"][0]
    task.host_rollout.close()


def test_discrete_observations_are_one_hot_and_actions_offset_by_start():
    task = tasks.gymnasium("gym_envs:OneHot-v0", num_envs=2, workers=1)
    assert (task.obs_size, task.action_size, task.discrete, task.episode_length) == (3, 3, True, 4)
    linear = policies.linear(head=policies.argmax())
    params = linear.init(jax.random.PRNGKey(0), 3, 3)
    # Always action index 2 (the env's action 7) after every observation: the return is 4 x 7.
    params = jax.tree_util.tree_map(jnp.zeros_like, params)
    params = jax.tree_util.tree_map(lambda leaf: leaf.at[..., 2].set(1.0) if leaf.shape[-1] == 3 else leaf, params)
    stacked = jax.tree_util.tree_map(lambda leaf: jnp.stack([leaf, leaf]), params)
    keys = jax.random.split(jax.random.PRNGKey(1), 2)
    result = make_rollout(task, linear, normalize_obs=False)(stacked, keys, keys, normalize.init((3,)),
                                                            normalize.init(()))
    np.testing.assert_array_equal(np.asarray(result.total_return), [28.0, 28.0])
    # The one-hot observations: after the reset 0, then the last action's index 2 three times.
    np.testing.assert_allclose(np.asarray(result.obs_stats.mean), [0.25, 0.0, 0.75])
    task.host_rollout.close()


def test_box_actions_map_from_minus_one_one_onto_the_bounds():
    from evojax_rl.tasks.gymnasium import env_action, spaces_of

    box = gym.spaces.Box(np.array([-2.0, 0.0, -np.inf]), np.array([2.0, 10.0, np.inf]), dtype=np.float32)
    space = spaces_of("test", gym.spaces.Box(-1, 1, (2,)), box)
    assert (space.action_size, space.discrete) == (3, False)
    np.testing.assert_allclose(env_action(space, np.array([-1.0, 0.5, 3.0])), [-2.0, 7.5, 3.0])
    np.testing.assert_allclose(env_action(space, np.array([1.5, -4.0, -3.0])), [2.0, 0.0, -3.0])   # clipped, not inf


# ---------------------------------------------------------------------------------------------------------
# Bad input
# ---------------------------------------------------------------------------------------------------------


def test_unknown_id_names_gymnasiums_close_ids():
    with pytest.raises(ValueError, match=r"unknown Gymnasium id 'CartPol-v1'.*did you mean 'CartPole-v1'"):
        tasks.gymnasium("CartPol-v1")
    with pytest.raises(ValueError, match=r"unknown Gymnasium id 'LunarLandr-v3'.*'LunarLander-v3'"):
        tasks.make("gymnasium:LunarLandr-v3")


@pytest.mark.parametrize("env_id, message", [
    ("gym_envs:DictObservation-v0", r"observation space Dict\('position': Box.*which a policy cannot take"),
    ("gym_envs:ImageObservation-v0", r"observation space Box\(0, 255, \(16, 16, 3\), uint8\) \(an image"),
    ("gym_envs:MultiBinaryAction-v0", r"action space MultiBinary\(3\), which a policy cannot produce"),
])
def test_spaces_a_policy_cannot_take_fail_when_the_task_is_made(env_id, message):
    with pytest.raises(ValueError, match=message):
        tasks.gymnasium(env_id, workers=1)
    # ... and so before the first generation of a run, with the same message.
    with pytest.raises(ValueError, match=message):
        runner.prepare({"task": f"gymnasium:{env_id}"})


def test_num_envs_and_workers_are_checked():
    with pytest.raises(ValueError, match="num_envs 5 must be a multiple of workers 2"):
        tasks.gymnasium("CartPole-v1", num_envs=5, workers=2)
    with pytest.raises(ValueError, match=r"workers must be an int >= 1 .*got 0"):
        tasks.gymnasium("CartPole-v1", workers=0)
    with pytest.raises(ValueError, match="num_envs must be an int >= 1"):
        tasks.gymnasium("CartPole-v1", num_envs="8")
    assert tasks.gymnasium("CartPole-v1", num_envs=3).host_rollout.workers in (1, 3)   # a divisor, at most the cores
    with pytest.raises(TypeError, match="runs its episodes on the host"):
        tasks.gymnasium("CartPole-v1", workers=1).reset(jax.random.PRNGKey(0))


def test_an_exception_in_an_environment_ends_the_rollout_with_its_traceback():
    task = tasks.gymnasium("gym_envs:Raising-v0", num_envs=2, workers=2)
    params, reset_keys, policy_keys = batch(16)
    traceback = r"(?s)Raising-v0.*gym_envs.py.*FloatingPointError: the physics blew up on purpose"
    with pytest.raises(WorkerError, match=traceback):
        make_rollout(task, POLICY)(params, reset_keys, policy_keys, OBS_NORM, REWARD_NORM)
    task.host_rollout.close()




DYING = {"task": "gymnasium:gym_envs:DyingCartPole-v0", "solver": "openai_es", "pop_size": 8, "hidden": [8],
         "generations": 4, "eval_every": 1, "eval_episodes": 2, "episode_length": 40, "num_envs": 4, "workers": 2,
         "seed": 1}


def test_a_dying_worker_ends_the_rollout_naming_its_exit_code():
    import gym_envs

    marker = gym_envs.die_marker()
    if os.path.exists(marker):
        os.remove(marker)
    task = tasks.gymnasium("gym_envs:DyingCartPole-v0", num_envs=2, workers=2)
    params, reset_keys, policy_keys = batch(16)
    try:
        with pytest.raises(WorkerError, match=r"worker process \d of 'gym_envs:DyingCartPole-v0' died \(exit code 3\)"):
            make_rollout(task, POLICY)(params, reset_keys, policy_keys, OBS_NORM, REWARD_NORM)
        assert os.path.exists(marker)   # it died where it meant to
    finally:
        if os.path.exists(marker):
            os.remove(marker)
    assert task.host_rollout._envs is None   # closed; a later rollout starts new workers


@pytest.mark.slow
def test_a_dying_worker_ends_the_run_and_keeps_the_last_checkpoint(tmp_path):
    """The worker dies (os._exit) after a chunk or more: the run stops with a WorkerError naming the exit code,
    the last chunk's checkpoint stays loadable, and the resumed run (the environment dies only once) ends with
    exactly the metrics of a run that never failed."""
    import gym_envs

    marker = gym_envs.die_marker()
    open(marker, "w").close()                 # the reference run: the environment never dies
    reference = str(tmp_path / "reference")
    runner.train(DYING, reference, log=lambda line: None)
    os.remove(marker)
    run_dir = str(tmp_path / "run")
    try:
        with pytest.raises(WorkerError, match=r"worker process \d of 'gym_envs:DyingCartPole-v0' died \(exit code 3\)"):
            runner.train(DYING, run_dir, log=lambda line: None)
        assert os.path.exists(marker)
        prepared = runner.prepare(rundir.read_record(run_dir)["config"])
        carry, meta = runner.load_carry(run_dir, prepared)
        assert 1 <= meta["generation"] < 4 and int(carry.generation) == meta["generation"]
        runner.train(None, run_dir, resume=True, log=lambda line: None)
    finally:
        if os.path.exists(marker):
            os.remove(marker)
    assert metric_lines(run_dir) == metric_lines(reference)


def test_cli_train_resume_eval_and_report_on_a_gymnasium_id(tmp_path, capsys):
    from evojax_rl import cli

    # The generation of test_a_generation_is_compiled_ask_host_episodes_compiled_tell (OpenAI-ES pop 8, POLICY,
    # 50-step episodes): its compiled tell is read from the persistent cache.
    args = ["train", "--task", "gymnasium:CartPole-v1", "--solver", "openai_es", "--pop-size", "8", "--hidden", "8",
            "--eval-every", "1", "--eval-episodes", "3", "--episode-length", "50", "--workers", "1",
            "--num-envs", "4", "--seed", "2"]
    whole, part = str(tmp_path / "whole"), str(tmp_path / "part")
    assert cli.main([*args, "--generations", "2", "--out", whole]) == 0
    assert cli.main([*args, "--generations", "1", "--out", part]) == 0
    assert cli.main(["train", "--resume", part, "--generations", "2"]) == 0
    out = capsys.readouterr().out
    assert "evojax_rl train: gymnasium:CartPole-v1, openai_es pop 8, MLP (8,), 2 generations, seed 2" in out
    assert metric_lines(part) == metric_lines(whole)
    with open(os.path.join(whole, "config.json")) as file:
        record = json.load(file)
    assert record["config"]["workers"] == 1 and record["versions"]["gymnasium"] == gym.__version__
    assert cli.main(["eval", whole, "--episodes", "5"]) == 0
    with open(os.path.join(whole, "eval.json")) as file:
        scored = json.load(file)
    assert scored["episodes"] == 5 and 1 <= scored["mean"] <= 50
    assert cli.main(["report", whole, "--out", str(tmp_path / "report")]) == 0
    assert "gymnasium:CartPole-v1" in (tmp_path / "report" / "report.md").read_text()
    with pytest.raises(SystemExit, match="workers applies to gymnasium:\\* tasks only"):
        cli.main(["train", "--task", "cartpole", "--workers", "2"])


def test_lunar_lander_runs_with_the_box2d_extra():
    pytest.importorskip("Box2D", reason='LunarLander needs the box2d extra: pip install ".[box2d]"')
    task = tasks.gymnasium("LunarLander-v3", num_envs=4, workers=1)
    assert (task.obs_size, task.action_size, task.discrete, task.episode_length) == (8, 4, True, 1000)
    policy = policies.mlp((8,), head=policies.argmax())
    params = jax.jit(jax.vmap(lambda key: policy.init(key, 8, 4)))(jax.random.split(jax.random.PRNGKey(0), 6))
    keys = jax.random.split(jax.random.PRNGKey(1), 6)
    result = make_rollout(task, policy, episode_length=300)(params, keys, keys, normalize.init((8,)),
                                                            normalize.init(()))
    # Random policies crash or hover: every episode ends with a finite return, some before the time limit.
    assert np.isfinite(np.asarray(result.total_return)).all() and int(np.min(result.length)) < 300
    task.host_rollout.close()
    continuous = tasks.gymnasium("LunarLander-v3", continuous=True, workers=1)
    assert (continuous.obs_size, continuous.action_size, continuous.discrete) == (8, 2, False)


def test_a_box2d_episode_does_not_depend_on_the_episodes_its_slot_ran_before():
    """Box2D keeps state in a world across the bodies destroyed and made again, so the stock BipedalWalker's
    episode changed with its environment's history: each reset now starts a fresh world (gravity kept)."""
    pytest.importorskip("Box2D", reason='BipedalWalker needs the box2d extra: pip install ".[box2d]"')
    policy = policies.linear(head=policies.continuous())
    params = jax.jit(jax.vmap(lambda key: policy.init(key, 24, 4)))(jax.random.split(jax.random.PRNGKey(0), 6))
    params = jax.tree_util.tree_map(lambda leaf: leaf * 3.0, params)
    keys = jax.random.split(jax.random.PRNGKey(1), 6)
    stats = normalize.init((24,)), normalize.init(())
    returns = []
    for num_envs in (1, 6):     # one slot runs the six episodes one after another; six run one each
        task = tasks.gymnasium("BipedalWalker-v3", num_envs=num_envs, workers=1)
        try:
            returns.append(np.asarray(make_rollout(task, policy, episode_length=60)(params, keys, keys, *stats)
                                      .total_return))
        finally:
            task.host_rollout.close()
    np.testing.assert_array_equal(returns[0], returns[1])
    lander = tasks.gymnasium("LunarLander-v3", num_envs=1, workers=1)
    try:
        make_rollout(lander, policies.linear(head=policies.argmax()), episode_length=20)(
            jax.jit(jax.vmap(lambda key: policies.linear(head=policies.argmax()).init(key, 8, 4)))(keys[:2]),
            keys[:2], keys[:2], normalize.init((8,)), normalize.init(()))
        world = lander.host_rollout._envs.envs[0].envs[0].unwrapped.world
        assert tuple(world.gravity) == (0.0, -10.0)      # LunarLander's own gravity, kept in the fresh world
    finally:
        lander.host_rollout.close()


def test_env_options_reach_gymnasium_make_from_a_config_and_the_command_line(tmp_path):
    pytest.importorskip("Box2D", reason='LunarLander needs the box2d extra: pip install ".[box2d]"')
    base = {"task": "gymnasium:LunarLander-v3", "pop_size": 8, "workers": 1, "num_envs": 2}
    task, _, _ = runner.build(runner.resolve({**base, "env_options": {"continuous": True}}))
    assert (task.action_size, task.discrete) == (2, False)
    task.host_rollout.close()
    with pytest.raises(ValueError, match=r"^env_options for gymnasium:LunarLander-v3: LunarLander.__init__\(\) got "
                                         r"an unexpected keyword argument 'continous'"):
        runner.build(runner.resolve({**base, "env_options": {"continous": True}}))
    with pytest.raises(ValueError, match=r"^env_options applies to gymnasium:\* tasks only, got task 'cartpole'; "
                                         r"drop env_options$"):
        runner.resolve({"task": "cartpole", "env_options": {"continuous": True}})
    from evojax_rl import cli

    # --set env_options.NAME=VALUE; the run's config.json keeps it, and a resume rebuilds the same task
    run_dir = str(tmp_path / "run")
    assert cli.main(["train", "--task", "gymnasium:LunarLander-v3", "--set", "env_options.continuous=true",
                     "--pop-size", "4", "--workers", "1", "--num-envs", "2", "--episode-length", "10",
                     "--generations", "1", "--eval-episodes", "1", "--hidden", "4", "--out", run_dir]) == 0
    with open(os.path.join(run_dir, "config.json")) as file:
        assert json.load(file)["config"]["env_options"] == {"continuous": True}
