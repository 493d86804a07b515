"""Bodies in the genome (evojax_rl.tasks.bodies): the scaled model is the one MuJoCo's compiler would build,
longer legs start higher, vmapped bodies equal per-body runs (spring and MJX), the genome stays in its bounds,
bad specs are refused naming the field, evolve and the CLI co-design a body, randomisation draws per episode.

Each compiled program is built once per module (short episodes, tiny populations): hopper on spring for most,
one MJX rollout."""

from __future__ import annotations

import json
import os
import xml.etree.ElementTree as ElementTree

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from evojax_rl import config, normalize, policies, solvers, tasks
from evojax_rl.evolve import evolve
from evojax_rl.rollout import initial_params, make_rollout
from evojax_rl.tasks import bodies

SPEC = {"length:thigh_geom": (0.5, 1.5), "length:leg_geom": (0.5, 1.5), "radius:foot_geom": (0.5, 2.0),
        "gear:thigh_joint": (0.5, 2.0), "mass:torso": (0.5, 2.0)}
LENGTH = 20     # steps per episode: enough for bodies to part ways, short to compile and run


@pytest.fixture(scope="module")
def hopper():
    """The hopper (spring) with the spec above: the task and its resolved body."""
    from brax import envs
    task = tasks.brax("hopper", backend="spring", episode_length=LENGTH, body=SPEC)
    body = bodies.make_body(envs.get_environment("hopper", backend="spring").sys, bodies.body_spec(SPEC), "hopper")
    return task, body


@pytest.fixture(scope="module")
def fields(hopper):
    return jax.jit(hopper[1].fields)


def _genome(body, scales):
    """The genome whose scales are ``scales`` (the sigmoid's inverse)."""
    low, high = jnp.asarray(body.low), jnp.asarray(body.high)
    inside = (jnp.asarray(scales, jnp.float32) - low) / (high - low)
    return jnp.log(inside / (1 - inside))


def test_longer_legs_start_the_torso_higher_with_the_same_ground_clearance(hopper, fields):
    task, body = hopper
    reset = jax.jit(task.genome.reset)
    key = jax.random.PRNGKey(3)
    heights, lowest = [], []
    for legs in (0.75, 1.0, 1.4):
        scales = np.array([legs, legs, 1.0, 1.0, 1.0], np.float32)
        state = reset(_genome(body, scales), key)
        heights.append(float(state.obs[0]))          # hopper's first observation: the torso's height
        lowest.append(float(bodies.lowest(body.system(fields(scales)))))
    # the thigh (0.45 m) and the leg (0.5 m) both grow by the factor: the torso rises by their growth
    assert heights[0] < heights[1] < heights[2]
    np.testing.assert_allclose(heights[2] - heights[1], 0.4 * 0.95, atol=1e-4)
    np.testing.assert_allclose(heights[1] - heights[0], 0.25 * 0.95, atol=1e-4)
    np.testing.assert_allclose(lowest, lowest[1], atol=1e-5)


def test_scaled_model_is_what_mujocos_compiler_builds_from_the_scaled_xml(hopper, fields):
    """A thigh 1.3x as long and a foot 1.5x as thick: sizes, positions, mass, centre of mass and inertia equal
    those MuJoCo computes from the edited XML (the root's lift aside: this one checks the limbs)."""
    import mujoco
    from etils import epath

    _, body = hopper
    scales = np.array([1.3, 1.0, 1.5, 1.0, 1.0], np.float32)
    got = jax.tree_util.tree_map(np.asarray, fields(scales))
    root = ElementTree.fromstring((epath.resource_path("brax") / "envs/assets/hopper.xml").read_text())
    thigh_geom = root.find(".//geom[@name='thigh_geom']")
    thigh_geom.set("size", "0.05 0.2925")
    thigh_geom.set("pos", "0 0 -0.2925")
    root.find(".//body[@name='leg']").set("pos", "0 0 -0.835")
    root.find(".//geom[@name='foot_geom']").set("size", "0.09 0.195")
    model = mujoco.MjModel.from_xml_string(ElementTree.tostring(root, encoding="unicode"))
    np.testing.assert_allclose(got["geom_size"][1:], model.geom_size[1:], rtol=1e-6)
    np.testing.assert_allclose(got["geom_pos"], model.geom_pos, atol=1e-6)
    np.testing.assert_allclose(got["body_pos"][2:], model.body_pos[2:], atol=1e-6)
    np.testing.assert_allclose(got["body_mass"], model.body_mass, rtol=1e-5)
    np.testing.assert_allclose(got["body_ipos"], model.body_ipos, atol=1e-6)
    np.testing.assert_allclose(got["body_inertia"], model.body_inertia, rtol=1e-4)
    np.testing.assert_allclose(got["body_subtreemass"], model.body_subtreemass, rtol=1e-5)
    np.testing.assert_allclose(got["geom_rbound"][1:], model.geom_rbound[1:], rtol=1e-5)


def test_gear_and_mass_fields_scale_brax_and_mujoco_copies_alike(hopper, fields):
    _, body = hopper
    scales = np.array([1.0, 1.0, 1.0, 1.5, 2.0], np.float32)
    system = body.system(fields(scales))
    np.testing.assert_allclose(np.asarray(system.actuator_gear[:, 0]), [300.0, 200.0, 200.0], rtol=1e-6)
    np.testing.assert_allclose(np.asarray(system.actuator.gear), [300.0, 200.0, 200.0], rtol=1e-6)
    default = body.system(fields(np.ones(5, np.float32)))
    np.testing.assert_allclose(np.asarray(system.body_mass[1]), 2 * np.asarray(default.body_mass[1]), rtol=1e-6)
    np.testing.assert_allclose(np.asarray(system.link.inertia.mass[0]), 2 * np.asarray(default.link.inertia.mass[0]),
                               rtol=1e-6)
    np.testing.assert_allclose(np.asarray(system.link.inertia.i[0]), 2 * np.asarray(default.link.inertia.i[0]),
                               rtol=1e-6)


def test_the_genome_maps_into_the_bounds_and_starts_at_the_default_body(hopper):
    _, body = hopper
    np.testing.assert_allclose(np.asarray(body.scales(body.initial())), np.ones(5), atol=1e-6)
    for extreme in (-1e4, -30.0, 0.0, 30.0, 1e4):
        scales = np.asarray(body.scales(jnp.full(5, extreme)))
        assert np.all(scales >= body.low) and np.all(scales <= body.high), (extreme, scales)
    # 1 outside the bounds (or at their edge): the start moves into their inner 90 %
    from brax import envs
    sys = envs.get_environment("hopper", backend="spring").sys
    above = bodies.make_body(sys, bodies.body_spec({"length:thigh_geom": (1.2, 2.0), "length:leg_geom": (1.0, 2.0)}))
    np.testing.assert_allclose(np.asarray(above.scales(above.initial())), [1.24, 1.05], rtol=1e-5)


def test_bodies_vmapped_equal_per_body_runs_and_differ_from_each_other(hopper):
    task, body = hopper
    policy = policies.mlp(hidden_sizes=(4,), head=policies.continuous())
    params = initial_params(task, policy, jax.random.PRNGKey(0))
    run = jax.jit(make_rollout(task, policy, normalize_obs=False, early_exit=False))
    scales = np.array([[1.0, 1.0, 1.0, 1.0, 1.0], [1.4, 0.6, 1.8, 0.7, 1.5], [0.6, 1.4, 0.6, 1.9, 0.6]], np.float32)
    count = len(scales)
    batch = {"policy": jax.tree_util.tree_map(lambda leaf: jnp.broadcast_to(leaf, (count, *leaf.shape)),
                                              params["policy"]),
             "body": jax.vmap(lambda s: _genome(body, s))(jnp.asarray(scales))}
    reset_keys = jnp.stack([jax.random.PRNGKey(5)] * count)      # one start noise: only the bodies differ
    policy_keys = jax.random.split(jax.random.PRNGKey(6), count)
    stats = normalize.init((task.obs_size,)), normalize.init(())
    together = run(batch, reset_keys, policy_keys, *stats)
    returns = np.asarray(together.total_return)
    assert len(set(np.round(returns, 4))) == count, returns
    for index in range(count):
        alone = jax.tree_util.tree_map(lambda leaf: jnp.repeat(leaf[index:index + 1], count, axis=0), batch)
        single = run(alone, reset_keys, jnp.repeat(policy_keys[index:index + 1], count, axis=0), *stats)
        np.testing.assert_array_equal(np.asarray(single.total_return), returns[index])
    # the stream (rollout_mode "stream": a pool of slots refilled as episodes end) runs each its own body too
    stream = jax.jit(make_rollout(task, policy, normalize_obs=False, rollout_mode="stream", slots=2))
    np.testing.assert_allclose(np.asarray(stream(batch, reset_keys, policy_keys, *stats).total_return), returns,
                               rtol=1e-5)
    # the default body (all scales 1) steps as the environment's own body does
    plain = tasks.brax("hopper", backend="spring", episode_length=LENGTH)
    plain_run = jax.jit(make_rollout(plain, policy, normalize_obs=False, early_exit=False))
    own = plain_run(batch["policy"], reset_keys, policy_keys, *stats)
    np.testing.assert_allclose(np.asarray(own.total_return)[0], returns[0], rtol=1e-4)


def test_mjx_steps_each_candidates_own_body():
    """The issue's physics: on MJX, a batch of bodies equals each body run alone, and they differ."""
    task = tasks.brax("hopper", backend="mjx", episode_length=10, body="legs")
    policy = policies.linear(head=policies.continuous())
    params = initial_params(task, policy, jax.random.PRNGKey(0))
    run = jax.jit(make_rollout(task, policy, normalize_obs=False, early_exit=False))
    genomes = jnp.array([[0.0, 0.0, 0.0], [2.0, 2.0, 2.0], [-2.0, 1.0, -1.0]], jnp.float32)
    count = len(genomes)
    weights = jax.random.normal(jax.random.PRNGKey(1), (count,) + params["policy"]["w"].shape) * 0.3
    batch = {"policy": {"w": weights, "b": jnp.zeros((count,) + params["policy"]["b"].shape)}, "body": genomes}
    reset_keys = jax.random.split(jax.random.PRNGKey(2), count)
    policy_keys = jax.random.split(jax.random.PRNGKey(3), count)
    stats = normalize.init((task.obs_size,)), normalize.init(())
    together = run(batch, reset_keys, policy_keys, *stats)
    for index in range(count):
        pick = lambda leaf, i=index: jnp.repeat(leaf[i:i + 1], count, axis=0)  # noqa: E731
        single = run(jax.tree_util.tree_map(pick, batch), pick(reset_keys), pick(policy_keys), *stats)
        np.testing.assert_array_equal(np.asarray(single.total_return)[0], np.asarray(together.total_return)[index])
    # The torso starts higher on longer legs (sigmoid(2) > 0.5 of the range) and lower on shorter ones.
    shorter = jnp.full((1, 3), -2.0, jnp.float32)
    starts = jax.jit(jax.vmap(task.genome.reset))(jnp.concatenate([genomes[:2], shorter]), reset_keys).obs[:, 0]
    assert float(starts[1]) > float(starts[0]) + 0.05 and float(starts[0]) > float(starts[2]) + 0.05
    assert len(set(np.round(np.asarray(together.total_return), 4))) == count


def test_randomize_draws_a_body_per_episode_the_same_for_the_same_key():
    task = tasks.brax("hopper", backend="spring", episode_length=LENGTH, body="legs", randomize=True)
    assert task.genome is None       # nothing of the body is evolved: the candidate is the policy alone
    reset = jax.jit(jax.vmap(task.reset))
    keys = jax.random.split(jax.random.PRNGKey(0), 6)
    sizes = np.asarray(reset(keys).env.model["geom_size"][:, 2, 1])      # the thigh's half-length per episode
    again = np.asarray(reset(keys).env.model["geom_size"][:, 2, 1])
    np.testing.assert_array_equal(sizes, again)
    assert len(set(np.round(sizes, 5))) == 6
    assert np.all(sizes >= 0.225 * 0.5 - 1e-6) and np.all(sizes <= 0.225 * 1.5 + 1e-6)
    # pinned bounds: a held-out body, the same in every episode
    held_out = tasks.brax("hopper", backend="spring", episode_length=LENGTH, randomize=True,
                          body={"length:thigh_geom": (1.3, 1.3)})
    pinned = np.asarray(jax.jit(jax.vmap(held_out.reset))(keys).env.model["geom_size"][:, 2, 1])
    np.testing.assert_allclose(pinned, 0.225 * 1.3, rtol=1e-6)


@pytest.mark.parametrize("spec, message", [
    ({"length:thigh": (0.5, 1.5)}, r"body field 'length:thigh': no geom named 'thigh' in this model; length takes "
                                   r"one of torso_geom, thigh_geom, leg_geom, foot_geom.*did you mean 'thigh_geom'"),
    ({"size:thigh_geom": (0.5, 1.5)}, r"unknown kind 'size', choose one of length, radius, gear, mass"),
    ({"length:thigh_geom": (1.5, 0.5)}, r"body field 'length:thigh_geom': low 1.5 > high 0.5"),
    ({"radius:foot_geom": (0.0, 1.5)}, r"body field 'radius:foot_geom': scale factors must be > 0 .* a size of 0"),
    ({"length:floor": (0.5, 1.5)}, r"geom 'floor' belongs to the world"),
    ({"gear:rootx": (0.5, 1.5)}, r"no actuated joint or actuator named 'rootx'.*thigh_joint, leg_joint, foot_joint"),
    ({"mass:shin": (0.5, 1.5)}, r"no body named 'shin'.*torso, thigh, leg, foot"),
    ({"length:thigh_geom": "long"}, r"bounds must be two numbers"),
    ("arms", r"unknown body preset 'arms': choose one of legs"),
])
def test_bad_specs_fail_before_compiling_naming_the_field(spec, message):
    with pytest.raises(ValueError, match=message):
        tasks.brax("hopper", backend="spring", body=spec)


def test_a_leg_through_the_floor_is_refused_with_a_fixed_ground():
    spec = bodies.body_spec({"length:leg_geom": (0.8, 1.3)}, ground="fixed")
    with pytest.raises(ValueError, match=r"lowest geom .* below the floor at reset \(at length:leg_geom=1.3\), "
                                         r"with ground 'fixed'"):
        tasks.brax("hopper", backend="spring", body=spec)
    tasks.brax("hopper", backend="spring", body=bodies.body_spec({"length:leg_geom": (0.8, 1.0)}, ground="fixed"))
    with pytest.raises(ValueError, match="ground must be one of lift, fixed"):
        bodies.body_spec({"length:leg_geom": (0.8, 1.0)}, ground="float")
    with pytest.raises(ValueError, match="randomize=True draws a body per episode from a body spec: give body="):
        tasks.brax("hopper", backend="spring", randomize=True)
    with pytest.raises(ValueError, match="body preset 'legs' is defined for hopper, walker2d, ant, not for 'reacher'"):
        tasks.brax("reacher", backend="spring", body="legs")
    # walker2d's health check wants its torso above 0.8: both legs at half length would start it at 0.775 (one
    # short leg alone does not: the other one holds the torso up)
    with pytest.raises(ValueError, match=r"body bounds start walker2d's torso at height 0.775 \(at "
                                         r"length:thigh_geom=0.5, length:leg_geom=0.5, .*outside the environment's "
                                         r"healthy range \(0.8, 2\)"):
        tasks.brax("walker2d", backend="spring", body=bodies.preset("legs", "walker2d", low=0.5))
    tasks.brax("walker2d", backend="spring", body={"length:thigh_geom": (0.5, 1.0), "length:leg_geom": (0.5, 1.0)})


@pytest.mark.slow   # compiles walker2d and ant: kept out of the default suite's time
def test_presets_resolve_on_walker2d_and_ant():
    from brax import envs
    for name, count in (("walker2d", 6), ("ant", 8)):
        sys = envs.get_environment(name, backend="spring").sys
        body = bodies.make_body(sys, bodies.preset("legs", name), name)
        longer = jax.jit(body.fields)(np.full(count, 1.4, np.float32))
        default = jax.jit(body.fields)(np.ones(count, np.float32))
        # the lift keeps the clearance: a higher torso (walker2d's root position, ant's free-joint height)
        start = (lambda f: f["body_pos"][1, 2]) if name == "walker2d" else (lambda f: f["init_q"][2])
        assert float(start(longer)) > float(start(default)) + 0.1
        np.testing.assert_allclose(float(bodies.lowest(body.system(longer))),
                                   float(bodies.lowest(body.system(default))), atol=1e-5)


def test_evolve_codesigns_a_body_within_its_bounds(hopper):
    task, body = hopper
    policy = policies.linear(head=policies.continuous())
    solver = solvers.snes(pop_size=4, sigma=0.5)
    result = evolve(task, policy, solver, generations=2, eval_episodes=2, episodes_per_candidate=1)
    assert set(result.center) == {"policy", "body"}
    scales = np.asarray(body.scales(result.center["body"]))
    assert scales.shape == (5,)
    assert np.all(scales >= body.low) and np.all(scales <= body.high)
    assert not np.allclose(scales, 1.0)       # the body moved with the policy
    described = task.genome.describe(result.center["body"])
    assert list(described) == list(SPEC)
    # what the runner writes to body.json and prints: one dict per seed, a sweep's too
    from evojax_rl import runner
    prepared = runner.Prepared(None, task, policy, solver, None, None)
    state = result.carry.solver_state
    assert runner.task_genomes(prepared, state, sweep=False) == [described]
    two = jax.tree_util.tree_map(lambda leaf: jnp.stack([leaf, leaf]), state)
    assert runner.task_genomes(prepared, two, sweep=True) == [described, described]


def test_config_body_key_is_checked_naming_the_allowed_values():
    with pytest.raises(ValueError, match=r"body must be a body preset, one of legs, got 'leg'.*did you mean 'legs'"):
        config.resolve({"task": "hopper", "body": "leg"})
    with pytest.raises(ValueError, match=r"body 'legs' is defined for the brax tasks hopper, walker2d, ant and for "
                                         r"gymnasium:BipedalWalker-v3, gymnasium:BipedalWalkerHardcore-v3, got task "
                                         r"'cartpole'"):
        config.resolve({"task": "cartpole", "body": "legs"})
    with pytest.raises(ValueError, match="randomize_body draws bodies from a body preset: set body too"):
        config.resolve({"task": "hopper", "randomize_body": True})
    with pytest.raises(ValueError, match="smaller_body_bonus rewards a body smaller than a body preset: set body"):
        config.resolve({"task": "hopper", "smaller_body_bonus": True})
    with pytest.raises(ValueError, match="solver 'neat'"):
        config.resolve({"task": "hopper", "body": "legs", "solver": "neat"})
    resolved = config.resolve({"task": "hopper", "body": "legs"})
    assert config.identity(resolved)["keys"]["body"] == "legs"
    assert "body" not in config.identity(config.resolve({"task": "hopper"}))["keys"]   # old fingerprints kept


def test_cli_trains_a_body_resumes_and_reports_it(tmp_path, capsys):
    from evojax_rl import report
    from evojax_rl.cli import main

    out = str(tmp_path / "run")
    flags = ["--task", "hopper", "--backend", "spring", "--body", "legs", "--solver", "snes", "--pop-size", "4",
             "--policy", "linear", "--episode-length", str(LENGTH), "--eval-every", "1", "--eval-episodes", "2"]
    main(["train", *flags, "--generations", "1", "--out", out])
    first = json.load(open(os.path.join(out, "body.json")))
    assert first["generation"] == 1 and list(first["body"]) == list(bodies.PRESETS["legs"]["hopper"])
    main(["train", "--resume", out, "--generations", "2"])
    printed = capsys.readouterr().out
    assert "final body: length:thigh_geom" in printed
    final = json.load(open(os.path.join(out, "body.json")))
    assert final["generation"] == 2
    assert all(0.5 <= value <= 1.5 for value in final["body"].values())
    text = report.write_report([out], str(tmp_path / "report"), plots=False)
    main(["list"])
    assert ("bodies:   legs (hopper, walker2d, ant, gymnasium:BipedalWalker-v3, gymnasium:BipedalWalkerHardcore-v3)"
            in capsys.readouterr().out)
    assert "## Final bodies" in text and "hopper (spring), snes, seed 0, generation 2: length:thigh_geom" in text


def test_replays_draw_the_episodes_own_body(hopper, tmp_path):
    """render: the HTML page and the video's MjModel carry the candidate's body, not the default one."""
    from evojax_rl import render

    task, body = hopper
    policy = policies.linear(head=policies.continuous())
    params = initial_params(task, policy, jax.random.PRNGKey(0))
    scales = np.array([1.4, 1.0, 1.5, 1.0, 1.0], np.float32)
    params["body"] = _genome(body, scales)
    states, steps, _ = render.record_episode(task, policy, params, normalize.init((task.obs_size,)),
                                             jax.random.PRNGKey(1), episode_length=4)
    drawn = {}

    def frames(mj_model, qpos, **_):
        drawn["model"] = mj_model
        return np.zeros((len(qpos), 8, 8, 3), np.uint8)

    render.brax_video("hopper", "spring", states, steps, str(tmp_path / "replay.gif"), frames=frames)
    np.testing.assert_allclose(drawn["model"].geom_size[2, 1], 0.225 * 1.4, rtol=1e-5)   # the thigh
    np.testing.assert_allclose(drawn["model"].geom_size[4, 0], 0.06 * 1.5, rtol=1e-5)    # the foot
    # the page's system (compressed inside it) is the default one with the episode's fields in
    assert render.brax_html("hopper", "spring", states).startswith("<!DOCTYPE html>")
    np.testing.assert_allclose(bodies.episode_body(states.env)["geom_size"][2, 1], 0.225 * 1.4, rtol=1e-5)


@pytest.mark.slow   # two more hopper rollouts to compile: kept out of the default suite's time
def test_smaller_body_bonus_scales_rewards_by_the_sources_utility():
    """Ha 2018's smaller-legs variant: rewards times 1 + log(default limb volume / the candidate's)."""
    task = tasks.brax("hopper", backend="spring", episode_length=LENGTH, body={"radius:thigh_geom": (0.5, 1.5)},
                      smaller_body_bonus=True)
    plain = tasks.brax("hopper", backend="spring", episode_length=LENGTH, body={"radius:thigh_geom": (0.5, 1.5)})
    thin = jnp.array([-1.0], jnp.float32)     # a thinner thigh
    key, action = jax.random.PRNGKey(0), jnp.zeros(3)

    @jax.jit
    def rewards(x):
        return (task.step(task.genome.reset(x, key), action).reward,
                plain.step(plain.genome.reset(x, key), action).reward)

    assert task.evaluation.step is not task.step         # the deployed centre is scored on the plain rewards
    scaled, reward = (float(value) for value in rewards(thin))
    radius = 0.5 + jax.nn.sigmoid(-1.0)           # the thigh's radius factor
    r, h = 0.05, 0.225
    volume = lambda r: np.pi * r**2 * 2 * h + 4 / 3 * np.pi * r**3  # noqa: E731
    np.testing.assert_allclose(scaled, reward * (1 + np.log(volume(r) / volume(r * float(radius)))), rtol=1e-5)
    with pytest.raises(ValueError, match="smaller_body_bonus rewards a body smaller than the default one: give body="):
        tasks.brax("hopper", backend="spring", smaller_body_bonus=True)
    with pytest.raises(ValueError, match="the spec names none \\(gear:thigh_joint\\)"):
        tasks.brax("hopper", backend="spring", body={"gear:thigh_joint": (0.5, 2.0)}, smaller_body_bonus=True)
