"""BipedalWalker with learnable legs (evojax_rl.tasks.biped_body): the stock body steps as Gymnasium's own
walker, longer segments start the hull higher with their fixtures resized, the host rollout gives every
episode its own body whichever slot runs it, bad bodies are refused naming the field, and the CLI co-designs
the legs and writes the body."""

from __future__ import annotations

import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from evojax_rl import config, normalize, policies, tasks
from evojax_rl.rollout import initial_params, make_rollout
from evojax_rl.tasks import biped_body

gymnasium = pytest.importorskip("gymnasium")
pytest.importorskip("Box2D", reason="the box2d extra (pip install 'evojax_rl[box2d]') runs BipedalWalker")

from evojax_rl.tasks import biped_body_env  # noqa: E402  (registers the ids; Box2D is there)

LENGTH = 40     # steps per episode: the bodies part ways, the walker has not fallen yet


@pytest.mark.parametrize("stock_id", list(biped_body.BIPED_IDS))
def test_the_stock_body_steps_as_gymnasiums_walker(stock_id):
    """Every episode of ours is a new stock environment's first episode (ours starts each in a fresh world)."""
    ours = gymnasium.make(biped_body.BIPED_IDS[stock_id])
    rng = np.random.default_rng(0)
    for seed, options in ((3, None), (4, {"body": np.ones(8)}), (3, {"body": np.ones(8)})):
        stock = gymnasium.make(stock_id)
        expected, _ = stock.reset(seed=seed)
        got, _ = ours.reset(seed=seed, options=options)
        np.testing.assert_array_equal(got, expected)
        for _ in range(30):
            action = rng.uniform(-1, 1, 4)
            a, b = stock.step(action), ours.step(action)
            np.testing.assert_array_equal(b[0], a[0])
            assert b[1:3] == a[1:3]
    assert ours.spec.max_episode_steps == stock.spec.max_episode_steps


def test_longer_segments_start_the_hull_higher_with_their_own_sizes():
    env = gymnasium.make("BipedalWalkerBody-v3").unwrapped
    heights = {}
    for name, scales in (("stock", np.ones(8)), ("long", np.full(8, 1.5)), ("short", np.full(8, 0.5))):
        env.reset(seed=0, options={"body": scales})
        heights[name] = env.hull_start[1]
    assert heights["long"] > heights["stock"] > heights["short"]
    # one leg longer: the hull starts as high as that leg needs; each segment's box is its own
    scales = np.array([1.6, 1.0, 1.0, 2.0, 1.0, 1.0, 1.0, 1.0])       # left thigh longer, left shin wider
    env.reset(seed=0, options={"body": scales})
    from gymnasium.envs.box2d import bipedal_walker as walker
    half = [np.max(np.abs(np.asarray(leg.fixtures[0].shape.vertices)), axis=0) for leg in env.legs]
    np.testing.assert_allclose(half[0], [walker.LEG_W / 2, 1.6 * walker.LEG_H / 2], rtol=1e-6)
    np.testing.assert_allclose(half[1], [2.0 * 0.8 * walker.LEG_W / 2, walker.LEG_H / 2], rtol=1e-6)
    np.testing.assert_allclose(half[2], [walker.LEG_W / 2, walker.LEG_H / 2], rtol=1e-6)
    assert isinstance(env, walker.BipedalWalker) and type(env) is biped_body_env.BipedalWalkerBody
    np.testing.assert_allclose(env.hull_start[1] - heights["stock"], 0.6 * walker.LEG_H, rtol=1e-6)
    np.testing.assert_allclose(heights["stock"], walker.TERRAIN_HEIGHT + 2 * walker.LEG_H, rtol=1e-12)
    with pytest.raises(ValueError, match=r"options\['body'\] must be 8 positive scale factors"):
        env.reset(seed=0, options={"body": [1.0, 2.0]})


@pytest.fixture(scope="module")
def walker():
    task = tasks.gymnasium("BipedalWalker-v3", body="legs", num_envs=2, workers=1)
    policy = policies.linear(head=policies.continuous())
    yield task, policy
    task.host_rollout.close()


def _batch(task, policy, genomes):
    params = initial_params(task, policy, jax.random.PRNGKey(0))
    count = len(genomes)
    weights = jax.random.normal(jax.random.PRNGKey(1), (count,) + params["policy"]["w"].shape) * 0.5
    return {"policy": {"w": weights, "b": jnp.zeros((count,) + params["policy"]["b"].shape)},
            "body": jnp.asarray(genomes, jnp.float32)}


def test_every_episode_runs_its_own_body_whichever_slot_takes_it(walker):
    task, policy = walker
    assert task.genome.name == "body" and task.genome.init(None).shape == (8,)
    genomes = np.array([np.zeros(8), np.full(8, 2.0), np.full(8, -2.0), np.linspace(-2, 2, 8), np.zeros(8)])
    batch = _batch(task, policy, genomes)
    count = len(genomes)
    reset_keys = jnp.stack([jax.random.PRNGKey(5)] * count)       # one terrain and push: only the bodies differ
    policy_keys = jax.random.split(jax.random.PRNGKey(6), count)
    stats = normalize.init((task.obs_size,)), normalize.init(())
    run = make_rollout(task, policy, normalize_obs=False, episode_length=LENGTH)
    together = np.asarray(run(batch, reset_keys, policy_keys, *stats).total_return)   # 2 slots for 5 episodes
    assert len(set(np.round(together[:4], 4))) == 4, together
    for index in range(count):
        alone = jax.tree_util.tree_map(lambda leaf: leaf[index:index + 1], batch)
        single = run(alone, reset_keys[index:index + 1], policy_keys[index:index + 1], *stats)
        assert float(single.total_return[0]) == together[index]
    # the stock genome (0: scale 1 in the preset's bounds) is the stock walker's episode with the same policy
    plain = tasks.gymnasium("BipedalWalker-v3", num_envs=1, workers=1)
    try:
        stock = make_rollout(plain, policy, normalize_obs=False, episode_length=LENGTH)(
            batch["policy"], reset_keys, policy_keys, *stats)
    finally:
        plain.host_rollout.close()
    assert float(stock.total_return[0]) == together[0]
    assert float(stock.total_return[1]) != together[1]
    described = task.genome.describe(np.full(8, 2.0))
    assert list(described) == list(biped_body.FIELDS)
    np.testing.assert_allclose(described["length:left_thigh"], 0.25 + 1.5 / (1 + np.exp(-2.0)))


@pytest.mark.parametrize("body, message", [
    ("arms", r"unknown biped body preset 'arms': choose one of legs"),
    ({"length:left_leg": (0.5, 1.5)}, r"biped body field 'length:left_leg': choose among length:left_thigh, .*"
                                      r"did you mean 'length:left_thigh'"),
    ({"width:right_shin": (1.5, 0.5)}, r"biped body field 'width:right_shin': bounds must satisfy 0 < low <= high"),
    ({"width:right_shin": "wide"}, r"biped body field 'width:right_shin': bounds must be two numbers"),
    ({}, r"a biped body is a preset \(legs\) or a dict"),
])
def test_bad_bodies_are_refused_naming_the_field(body, message):
    with pytest.raises(ValueError, match=message):
        tasks.gymnasium("BipedalWalker-v3", body=body, workers=1)


def test_a_body_on_another_environment_is_refused():
    with pytest.raises(ValueError, match=r"body= is defined for the Gymnasium ids BipedalWalker-v3, "
                                         r"BipedalWalkerHardcore-v3 .*not for 'CartPole-v1'"):
        tasks.gymnasium("CartPole-v1", body="legs", workers=1)
    with pytest.raises(ValueError, match="randomize_body is for the brax bodies; gymnasium:BipedalWalker-v3's"):
        config.resolve({"task": "gymnasium:BipedalWalker-v3", "body": "legs", "randomize_body": True})
    names, low, high = biped_body.body_bounds({"length:right_shin": (0.5, 1.5), "length:left_thigh": (1, 2)})
    assert names == ("length:left_thigh", "length:right_shin")       # FIELDS order
    np.testing.assert_array_equal(biped_body.all_fields(names, [1.5, 0.7]), [1.5, 1, 1, 1, 1, 1, 0.7, 1])
    np.testing.assert_allclose(biped_body.scale_factors(biped_body.initial_genome(low, high), low, high),
                               [1.05, 1.0], rtol=1e-6)    # kept 5 % inside bounds that exclude the stock size


def test_cli_co_designs_the_legs_and_writes_the_body(tmp_path, capsys):
    from evojax_rl.cli import main

    out = str(tmp_path / "run")
    main(["train", "--task", "gymnasium:BipedalWalker-v3", "--body", "legs", "--solver", "snes", "--pop-size", "4",
          "--policy", "linear", "--episode-length", "20", "--generations", "2", "--eval-every", "1",
          "--eval-episodes", "2", "--workers", "1", "--num-envs", "4", "--sigma", "0.5", "--out", out])
    written = json.load(open(os.path.join(out, "body.json")))
    assert written["generation"] == 2 and list(written["body"]) == list(biped_body.FIELDS)
    assert all(0.25 <= value <= 1.75 for value in written["body"].values())
    assert not all(value == 1.0 for value in written["body"].values())
    assert "final body: length:left_thigh" in capsys.readouterr().out
