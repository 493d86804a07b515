"""World Models (evojax_rl.world_models) end to end on the pixel CartPole with tiny V and M.

One pipeline run (the ``run`` fixture, ~20 s on the 2-core CPU) collects random episodes into shards, trains V
and M, evolves C inside the dream and scores it in the real environment; the tests read its outputs and check
the pieces against hand computations: the paper's parameter counts, the mixture likelihood at a temperature, the
masked teacher-forced loss, the dream as a vmappable Task, the agent's compiled real-environment rollout
against a step-by-step Python loop, and the shards' resume and refusal.
"""

from __future__ import annotations

import math
import os
import shutil

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from evojax_rl import normalize, solvers
from evojax_rl.policies import heads
from evojax_rl.evolve import ROLE_RESET, evolve, make_evaluation
from evojax_rl.tasks import classic
from evojax_rl.tasks.base import Task, TaskState
from evojax_rl.world_models import (agent, controller, dream_task, mdnrnn, mixture_nll, parameter_count,
                                    pixel_cartpole, sample_mixture, train_vae, vae)
from evojax_rl.world_models import pipeline
from evojax_rl.world_models.mdnrnn import Mixture, Sequences
from evojax_rl.world_models.pixel_cartpole import render

EPISODE_LENGTH = 40
CONFIG = pipeline.WorldModelsConfig(
    env="pixel_cartpole", episode_length=EPISODE_LENGTH, collect_episodes=8, episodes_per_shard=4,
    latent_size=4, vae_width=0.125, vae_epochs=2, vae_batch_size=16, vae_learning_rate=3e-3,
    hidden_size=16, num_mixtures=3, predict_done=True, mdnrnn_epochs=30, mdnrnn_batch_size=8,
    mdnrnn_learning_rate=1e-2, head="argmax", train_in="dream", pop_size=16, sigma=0.5, generations=6,
    episodes_per_candidate=4, eval_episodes=8)


def count(tree) -> int:
    return sum(int(np.prod(leaf.shape)) for leaf in jax.tree_util.tree_leaves(tree))


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """The whole pipeline, once: the run directory and its real task."""
    run_dir = str(tmp_path_factory.mktemp("world_models") / "run")
    lines = []
    task = pixel_cartpole(EPISODE_LENGTH)
    pipeline.run(run_dir, CONFIG, log=lines.append, task=task)
    return run_dir, task, lines


@pytest.fixture(scope="module")
def trained(run):
    run_dir, task, _ = run
    vae_model, vae_params = pipeline.trained_vae(run_dir, CONFIG, task)
    m_model, m_params = pipeline.trained_mdnrnn(run_dir, CONFIG, task)
    sequences = pipeline.load_sequences(os.path.join(run_dir, "latents.npz"))
    return vae_model, vae_params, m_model, m_params, sequences


def read_json(path):
    import json
    with open(path) as file:
        return json.load(file)


# ---------------------------------------------------------------------------------------------------------
# Sizes: the paper's parameter counts (Ha & Schmidhuber 2018, section 3.2 and 4.3's tables)
# ---------------------------------------------------------------------------------------------------------


def test_parameter_counts_are_the_papers():
    key = jax.random.PRNGKey(0)
    assert count(jax.eval_shape(vae(32).init, key)) == 4_348_547         # CarRacing's V
    assert count(jax.eval_shape(vae(64).init, key)) == 4_446_915         # Doom's V
    car_m = mdnrnn(32, 3, hidden_size=256)
    doom_m = mdnrnn(64, 2, discrete=True, hidden_size=512, predict_done=True)
    assert count(jax.eval_shape(car_m.init, key)) == 422_368
    assert count(jax.eval_shape(doom_m.init, key)) == 1_678_785
    assert parameter_count(32, 256, 3) == 867
    c = controller(32, 256, 3)
    assert count(c.init(key, 32 + 256, 3)) == 867
    assert parameter_count(32, 256, 3, use_hidden=False) == 32 * 3 + 3
    assert parameter_count(32, 256, 3, head="svo") == 288 + 1


def test_training_reports_every_adam_step_and_the_cli_draws_a_bar_per_stage():
    import io

    from rich.console import Console

    from evojax_rl.progress import StageBars
    frames = np.random.default_rng(0).integers(0, 255, size=(8, 64, 64, 3), dtype=np.uint8)
    steps = []
    train_vae(vae(4, width=0.125), frames, jax.random.PRNGKey(0), epochs=2, batch_size=4,
              on_batch=lambda epoch, done, batches: steps.append((epoch, done, batches)))
    assert steps == [(0, 1, 2), (0, 2, 2), (1, 1, 2), (1, 2, 2)]
    on_batch = pipeline._batches(lambda *report: reported.append(report), "train-vae", 2)
    reported = []
    for step in steps:
        on_batch(*step)
    assert reported == [("train-vae", 1, 4), ("train-vae", 2, 4), ("train-vae", 3, 4), ("train-vae", 4, 4)]
    assert pipeline._batches(None, "train-vae", 2) is None
    screen = io.StringIO()
    with StageBars(Console(file=screen, force_terminal=True, width=100)) as bars:
        bars.update("train-vae", 3, 4)
        bars.print("train-vae: epoch 0: loss 1.0")
    drawn = screen.getvalue()
    assert "train-vae" in drawn and "3/4" in drawn and "Adam steps" in drawn and "epoch 0: loss 1.0" in drawn
    plain = StageBars(Console(file=io.StringIO(), force_terminal=False))
    with plain as bars:
        bars.update("train-vae", 3, 4)      # nothing to draw off a terminal
    assert plain.progress is None and not plain.tasks


def test_vae_shapes_and_width():
    model = vae(8, width=0.125)
    params = model.init(jax.random.PRNGKey(0))
    kernels = [params["params"][f"encoder_{i}"]["kernel"].shape[-1] for i in range(4)]
    assert kernels == [4, 8, 16, 32]
    mean, log_var = jax.eval_shape(model.encode, params, jnp.zeros((2, 3, 64, 64, 3)))
    assert mean.shape == log_var.shape == (2, 3, 8)
    assert jax.eval_shape(model.decode, params, mean).shape == (2, 3, 64, 64, 3)
    out = model.decode(params, jnp.ones((8,)))       # one latent, no leading axis
    assert out.shape == (64, 64, 3) and bool(jnp.all((out > 0) & (out < 1)))
    with pytest.raises(ValueError, match="width must be a finite number > 0"):
        vae(8, width=0)


# ---------------------------------------------------------------------------------------------------------
# C: heads
# ---------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("head", ["continuous", "argmax", "softmax", "svo"])
def test_controller_heads_give_valid_actions(head):
    latent, hidden, actions = 3, 5, 3
    c = controller(latent, hidden, actions, head=head)
    params = jax.tree_util.tree_map(lambda leaf: jax.random.normal(jax.random.PRNGKey(1), leaf.shape),
                                    c.init(jax.random.PRNGKey(0), latent + hidden, actions))
    obs = jax.random.normal(jax.random.PRNGKey(2), (64, latent + hidden))
    keys = jax.random.split(jax.random.PRNGKey(3), 64)
    act = jax.vmap(lambda o, k: c.apply(params, o, (), k)[0])(obs, keys)
    raw = np.asarray(obs) @ np.asarray(params["w"]) + np.asarray(params["b"])
    if head == "continuous":
        assert act.shape == (64, actions) and act.dtype == jnp.float32
        np.testing.assert_allclose(np.asarray(act), np.tanh(raw), rtol=1e-5, atol=1e-6)
        return
    assert act.shape == (64,) and act.dtype == jnp.int32
    assert bool(jnp.all((act >= 0) & (act < actions)))
    if head == "argmax":
        np.testing.assert_array_equal(np.asarray(act), raw.argmax(axis=1))
    elif head == "svo":
        assert params["w"].shape == (latent + hidden, 1)
        expected = np.clip(np.floor((np.tanh(raw[:, 0]) + 1) / 2 * actions), 0, actions - 1)
        np.testing.assert_array_equal(np.asarray(act), expected)
    else:   # sampled: one observation, many keys, the softmax's frequencies
        many = jax.vmap(lambda k: c.apply(params, obs[0], (), k)[0])(jax.random.split(jax.random.PRNGKey(4), 4000))
        probs = np.exp(raw[0] - raw[0].max())
        probs /= probs.sum()
        np.testing.assert_allclose(np.bincount(np.asarray(many), minlength=actions) / 4000, probs, atol=0.03)


def test_controller_reads_only_z_without_hidden():
    c = controller(2, 3, 2, head="argmax", use_hidden=False)
    params = c.init(jax.random.PRNGKey(0), 5, 2)
    assert params["w"].shape == (2, 2)
    params = {"w": jnp.array([[1.0, 0.0], [0.0, 1.0]]), "b": jnp.zeros(2)}
    # h (the last three entries) would pick action 0 if it were read; z picks 1
    assert int(c.apply(params, jnp.array([0.0, 1.0, 9.0, 9.0, 9.0]), (), None)[0]) == 1
    with pytest.raises(ValueError, match=r"head must be one of \('continuous', 'softmax', 'argmax', 'svo'\)"):
        controller(2, 3, 2, head="svm")
    with pytest.raises(ValueError, match="observation must be \\[z, h\\] of latent_size \\+ hidden_size = 5"):
        c.init(jax.random.PRNGKey(0), 4, 2)


# ---------------------------------------------------------------------------------------------------------
# M: the mixture, its temperature, the teacher-forced loss
# ---------------------------------------------------------------------------------------------------------


def test_mixture_nll_matches_hand_computation():
    logits = np.array([[0.3, -0.5], [1.2, 0.1]])           # [latent 2, K 2]
    mean = np.array([[0.0, 1.0], [-0.5, 2.0]])
    log_sigma = np.array([[-0.2, 0.4], [0.1, -0.3]])
    target = np.array([0.4, 1.1])
    tau = 0.7
    got = mixture_nll(Mixture(*map(jnp.asarray, (logits, mean, log_sigma)), jnp.zeros(())), jnp.asarray(target), tau)
    expected = []
    for d in range(2):
        weights = np.exp(logits[d] / tau) / np.exp(logits[d] / tau).sum()
        sigma = np.exp(log_sigma[d]) * math.sqrt(tau)
        density = np.exp(-0.5 * ((target[d] - mean[d]) / sigma) ** 2) / (sigma * math.sqrt(2 * math.pi))
        expected.append(-math.log(float(np.sum(weights * density))))
    np.testing.assert_allclose(np.asarray(got), expected, rtol=1e-6)
    # the first dimension written out: weights softmax([0.3, -0.5] / 0.7) = (0.758204, 0.241796), sigmas
    # exp([-0.2, 0.4]) sqrt(0.7) = (0.684999, 1.248150), densities at 0.4 (0.491106, 0.284750):
    # -log(0.758204 * 0.491106 + 0.241796 * 0.284750) = 0.818234
    assert float(got[0]) == pytest.approx(0.818234, abs=2e-6)


def test_temperature_scales_the_spread():
    one = Mixture(jnp.zeros((1, 1)), jnp.full((1, 1), 2.0), jnp.full((1, 1), math.log(0.5)), jnp.zeros(()))
    keys = jax.random.split(jax.random.PRNGKey(0), 20000)
    spread = {tau: float(np.std(np.asarray(jax.vmap(lambda k, t=tau: sample_mixture(one, k, t))(keys))))
              for tau in (0.25, 1.0, 1.5)}
    for tau, value in spread.items():   # sigma * sqrt(tau), to sampling error (~0.5 %)
        assert value == pytest.approx(0.5 * math.sqrt(tau), rel=0.03)
    # two components: a cold sample picks the heavier one, a warm one both
    two = Mixture(jnp.array([[1.0, 0.0]]), jnp.array([[-3.0, 3.0]]), jnp.full((1, 2), math.log(0.1)), jnp.zeros(()))
    cold = np.asarray(jax.vmap(lambda k: sample_mixture(two, k, 0.05))(keys[:2000]))
    warm = np.asarray(jax.vmap(lambda k: sample_mixture(two, k, 1.0))(keys[:2000]))
    assert np.mean(cold < 0) > 0.99
    assert np.mean(warm < 0) == pytest.approx(math.e / (1 + math.e), abs=0.04)


def test_sequence_loss_is_the_masked_mean_of_the_step_by_step_nll():
    model = mdnrnn(2, 3, discrete=True, hidden_size=4, num_mixtures=2, predict_done=True)
    params = model.init(jax.random.PRNGKey(0))
    rng = np.random.RandomState(0)
    z = rng.randn(2, 4, 2).astype(np.float32)
    actions = rng.randint(0, 3, (2, 3)).astype(np.int32)
    dones = np.array([[False, False, True], [False, True, False]])
    mask = np.array([[True, True, True], [True, True, False]])   # the second episode is padded at its end
    loss, (z_nll, done_bce) = model.sequence_loss(params, jnp.asarray(z), jnp.asarray(actions), jnp.asarray(dones),
                                                  jnp.asarray(mask))
    nll, bce = [], []
    step_nll = jax.jit(lambda carry, z, action, target: (lambda out: (out[0], out[1], jnp.mean(mixture_nll(
        out[1], target))))(model.step(params, carry, z, action)))
    for episode in range(2):
        carry = model.initial_carry()
        for step in range(3):
            carry, mixture, value = step_nll(carry, z[episode, step], actions[episode, step], z[episode, step + 1])
            if mask[episode, step]:
                nll.append(float(value))
                p = 1 / (1 + math.exp(-float(mixture.done_logit)))
                bce.append(-math.log(p) if dones[episode, step] else -math.log(1 - p))
    assert float(z_nll) == pytest.approx(np.mean(nll), rel=1e-5)
    assert float(done_bce) == pytest.approx(np.mean(bce), rel=1e-5)
    assert float(loss) == pytest.approx(np.mean(nll) + np.mean(bce), rel=1e-5)


# ---------------------------------------------------------------------------------------------------------
# The pixel task
# ---------------------------------------------------------------------------------------------------------


def test_pixel_cartpole_draws_the_state_and_keeps_the_dynamics():
    state = classic.CartPoleState(*map(jnp.float32, (1.2, 0.0, 0.2, 0.0)))
    frame = np.asarray(render(state))
    blue = np.all(np.abs(frame - np.array([0.1, 0.2, 0.8])) < 1e-6, axis=-1)
    red = np.all(np.abs(frame - np.array([0.85, 0.2, 0.1])) < 1e-6, axis=-1)
    cart_col = np.nonzero(blue)[1].mean() - 0.5 + 0.5
    assert cart_col + 0.5 == pytest.approx(32 + 26 * 1.2 / 2.4, abs=0.6)
    assert np.nonzero(red)[1].mean() > cart_col + 1      # theta > 0 leans right
    assert np.nonzero(red)[0].min() < np.nonzero(blue)[0].min()   # the pole stands above the cart
    task, inner = pixel_cartpole(50), classic.cartpole(50)
    state, reference = task.reset(jax.random.PRNGKey(3)), inner.reset(jax.random.PRNGKey(3))
    step, inner_step = jax.jit(task.step), jax.jit(inner.step)
    for t in range(50):
        action = jnp.int32(t % 3 == 0)
        state, reference = step(state, action), inner_step(reference, action)
        assert (float(state.reward), bool(state.done)) == (float(reference.reward), bool(reference.done))
    assert state.obs.shape == (64 * 64 * 3,)
    np.testing.assert_array_equal(np.asarray(state.obs), np.asarray(render(reference.env)).reshape(-1))


# ---------------------------------------------------------------------------------------------------------
# Collect: shards written, resumed, refused
# ---------------------------------------------------------------------------------------------------------


def test_shards_hold_the_episodes(run):
    run_dir, _, lines = run
    paths = pipeline.shard_files(os.path.join(run_dir, "rollouts"))
    assert [os.path.basename(path) for path in paths] == ["shard-00000.npz", "shard-00001.npz"]
    episodes = pipeline.load_episodes(os.path.join(run_dir, "rollouts"))
    assert episodes.lengths.shape == (8,) and episodes.frames.dtype == np.uint8
    assert episodes.frames.shape[0] == int(episodes.lengths.sum()) + 8
    assert set(np.unique(episodes.actions)) <= {0, 1}
    # a random CartPole falls within 40 steps nearly always: those episodes end on their done step only
    ends = np.cumsum(episodes.lengths) - 1
    ended = episodes.lengths < EPISODE_LENGTH
    assert ended.sum() >= 6
    assert np.all(episodes.dones[ends[ended]]) and episodes.dones.sum() == ended.sum()
    assert sum("collect:" in line for line in lines) == 2


def test_collect_resumes_and_refuses_a_truncated_shard(run, tmp_path):
    run_dir, task, _ = run
    directory = str(tmp_path / "rollouts")
    shutil.copytree(os.path.join(run_dir, "rollouts"), directory)
    settings = dict(episodes=8, episodes_per_shard=4, seed=CONFIG.seed, episode_length=EPISODE_LENGTH)
    report = pipeline.collect(task, directory, **settings)
    assert report.written == [] and len(report.kept) == 2
    # a missing shard is collected again, with the same numbers (its keys depend on the seed and its index)
    original = open(pipeline.shard_path(directory, 1), "rb").read()
    os.remove(pipeline.shard_path(directory, 1))
    with open(os.path.join(directory, ".tmp-interrupted"), "wb") as file:   # an interrupted write is no shard
        file.write(b"PK\x03")
    report = pipeline.collect(task, directory, **settings)
    assert report.written == [pipeline.shard_path(directory, 1)]
    np.testing.assert_array_equal(pipeline.read_shard(pipeline.shard_path(directory, 1)).frames,
                                  np.load(__import__("io").BytesIO(original))["frames"])
    bad = pipeline.shard_path(directory, 0)
    with open(bad, "r+b") as file:
        file.truncate(os.path.getsize(bad) // 2)
    for attempt in (lambda: pipeline.collect(task, directory, **settings), lambda: pipeline.load_episodes(directory)):
        with pytest.raises(pipeline.ShardError) as error:
            attempt()
        assert str(error.value).startswith(f"rollout shard {bad} is truncated or corrupt")
        assert "delete it and run collect again" in str(error.value)
    # more episodes per shard than a shard holds: refused, naming it
    os.remove(bad)
    pipeline.collect(task, directory, **settings)
    with pytest.raises(pipeline.ShardError, match="shard-00000.npz is of 4 episodes where 3 were asked for"):
        pipeline.collect(task, directory, **{**settings, "episodes_per_shard": 3})


# ---------------------------------------------------------------------------------------------------------
# Training
# ---------------------------------------------------------------------------------------------------------


def test_vae_and_mdnrnn_losses_decrease(run):
    run_dir = run[0]
    v = read_json(os.path.join(run_dir, "vae.json"))["history"]
    assert len(v["loss"]) == CONFIG.vae_epochs
    assert v["reconstruction"][-1] < 0.5 * v["reconstruction"][0]
    assert v["loss"][-1] < v["loss"][0]
    m = read_json(os.path.join(run_dir, "mdnrnn.json"))["history"]
    assert len(m["loss"]) == CONFIG.mdnrnn_epochs
    assert m["z_nll"][-1] < m["z_nll"][0] - 0.5
    assert m["done_bce"][-1] < m["done_bce"][0]


def test_latents_are_the_encoded_episodes(run, trained):
    vae_model, vae_params, _, _, sequences = trained
    episodes = pipeline.load_episodes(os.path.join(run[0], "rollouts"))
    first = episodes.lengths[0]
    mean, _ = vae_model.encode(vae_params, jnp.asarray(episodes.frames[:first + 1].astype(np.float32) / 255))
    np.testing.assert_allclose(sequences.mean[0, :first + 1], np.asarray(mean), rtol=1e-4, atol=1e-5)
    assert sequences.mask.sum() == episodes.lengths.sum()
    np.testing.assert_array_equal(sequences.mask.sum(axis=1), episodes.lengths)


# ---------------------------------------------------------------------------------------------------------
# The dream
# ---------------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def dream(trained):
    _, _, m_model, m_params, sequences = trained
    return dream_task(m_model, m_params, sequences.mean[:, 0], temperature=1.0, episode_length=EPISODE_LENGTH)


def test_dream_gif_shows_the_median_of_eight_dreamed_episodes(dream, trained, tmp_path):
    from PIL import Image

    from evojax_rl.render import episode_recorder
    from evojax_rl.world_models import pictures

    v_model, v_params = trained[0], trained[1]
    c = controller(4, 16, 2, head="argmax")
    params = c.init(jax.random.PRNGKey(3), 4 + 16, 2)
    key = jax.random.PRNGKey(5)
    record = episode_recorder(dream, c, normalize.init((dream.obs_size,)), normalize_obs=False)
    totals = sorted(float(record(params, jax.random.fold_in(key, i))[2]) for i in range(8))
    steps, total = pictures.dream_gif(v_model, v_params, dream, c, params, str(tmp_path / "d.gif"), key=key)
    assert total == totals[4] and steps == total          # the survival reward: 1 per dreamed step
    with Image.open(tmp_path / "d.gif") as gif:
        assert gif.n_frames == steps + 1
    single = pictures.dream_gif(v_model, v_params, dream, c, params, str(tmp_path / "one.gif"), key=key, candidates=1)
    assert single[1] == float(record(params, key)[2])


def test_dream_is_a_vmappable_task(dream, trained):
    m_model, sequences = trained[2], trained[4]
    assert isinstance(dream, Task) and dream.obs_size == 4 + 16 and dream.discrete and dream.action_size == 2
    keys = jax.random.split(jax.random.PRNGKey(0), 6)
    states = jax.vmap(dream.reset)(keys)
    assert isinstance(states, TaskState) and states.obs.shape == (6, 20) and states.obs.dtype == jnp.float32
    # every start latent is one of the collected first frames', the LSTM state zero
    starts = sequences.mean[:, 0]
    assert all(np.any(np.all(np.isclose(starts, z), axis=1)) for z in np.asarray(states.env.z))
    np.testing.assert_array_equal(np.asarray(states.obs[:, 4:]), 0.0)
    actions = jnp.array([0, 1, 0, 1, 1, 0], jnp.int32)
    step = jax.jit(jax.vmap(dream.step))
    batched = step(states, actions)
    for i in range(6):
        single = jax.jit(dream.step)(jax.tree_util.tree_map(lambda leaf: leaf[i], states), actions[i])
        for got, want in zip(jax.tree_util.tree_leaves(single), jax.tree_util.tree_leaves(batched)):
            np.testing.assert_allclose(np.asarray(got), np.asarray(want)[i], rtol=1e-5, atol=1e-6)
    assert batched.obs.shape == (6, 20) and batched.reward.dtype == jnp.float32 and batched.done.dtype == jnp.bool_
    np.testing.assert_array_equal(np.asarray(batched.reward), 1.0)
    # h in the observation is M's new LSTM state after reading [z, a]
    carry, _ = m_model.step(trained[3], m_model.initial_carry(), states.env.z[0], actions[0])
    np.testing.assert_allclose(np.asarray(batched.obs[0, 4:]), np.asarray(carry[1]), rtol=1e-5, atol=1e-6)


def test_dream_freezes_after_done_and_its_temperature_widens_it(trained):
    _, _, m_model, m_params, sequences = trained
    starts = sequences.mean[:, 0]
    spreads = []
    for tau in (0.1, 1.5):
        task = dream_task(m_model, m_params, starts[:1], temperature=tau, episode_length=10)
        states = jax.vmap(task.reset)(jax.random.split(jax.random.PRNGKey(5), 500))
        following = jax.vmap(task.step)(states, jnp.zeros(500, jnp.int32))
        spreads.append(float(np.std(np.asarray(following.env.z), axis=0).mean()))
    assert spreads[1] > 2 * spreads[0]
    task = dream_task(m_model, m_params, starts, episode_length=10)
    state = task.reset(jax.random.PRNGKey(0))
    state = state._replace(done=jnp.ones((), bool))
    after = task.step(state, jnp.int32(1))
    np.testing.assert_array_equal(np.asarray(after.obs), np.asarray(state.obs))
    assert float(after.reward) == 0.0 and bool(after.done)
    with pytest.raises(ValueError, match="temperature must be a finite number > 0"):
        dream_task(m_model, m_params, starts, temperature=0.0)
    with pytest.raises(ValueError, match=r"initial_latents must have shape \[N >= 1, latent_size=4\]"):
        dream_task(m_model, m_params, starts[:, :2])


def synthetic_sequences(episodes=96, steps=16, seed=0) -> Sequences:
    """Episodes in which the wrong action kills: action 1 is right when z[0] > 0, action 0 otherwise, and a
    wrong action ends the episode with probability 0.4 (a random policy lives ~5 steps, the right one forever).
    Latents are N(0, 1) noise, so only M's done head has something to learn, from [z, a]."""
    rng = np.random.RandomState(seed)
    mean = rng.randn(episodes, steps + 1, 4).astype(np.float32)
    actions = rng.randint(0, 2, (episodes, steps)).astype(np.int32)
    wrong = actions != (mean[:, :-1, 0] > 0)
    dies = wrong & (rng.rand(episodes, steps) < 0.4)
    first = np.where(dies.any(axis=1), dies.argmax(axis=1), steps)    # the step that kills, or none
    mask = np.arange(steps)[None] <= first[:, None]
    dones = dies & (np.arange(steps)[None] == first[:, None])
    return Sequences(mean, np.full_like(mean, -20.0), actions, dones, mask)


def test_evolving_in_the_dream_improves_the_dream_return():
    model = mdnrnn(4, 2, discrete=True, hidden_size=16, num_mixtures=2, predict_done=True)
    from evojax_rl.world_models import train_mdnrnn
    sequences = synthetic_sequences()
    fitted = train_mdnrnn(model, sequences, jax.random.PRNGKey(0), epochs=60, batch_size=32, learning_rate=1e-2)
    assert fitted.history["done_bce"][-1] < 0.7 * fitted.history["done_bce"][0]
    task = dream_task(model, fitted.params, sequences.mean[:, 0], episode_length=30)
    c = controller(4, 16, 2, head="argmax")
    result = evolve(task, c, solvers.cma_es(16, sigma=0.5), generations=10, episodes_per_candidate=8,
                    normalize_obs=False, seed=1)
    evaluate = jax.jit(make_evaluation(task, c, episodes=128, normalize_obs=False))
    stats = normalize.init((task.obs_size,))
    start = c.init(jax.random.PRNGKey(0), task.obs_size, 2)    # the zero controller CMA-ES starts from
    before = float(jnp.mean(evaluate(start, stats, jax.random.PRNGKey(7))))
    after = float(jnp.mean(evaluate(result.center, stats, jax.random.PRNGKey(7))))
    assert after > before + 5.0, (before, after)
    # the dream's lesson is the rule: the evolved centre acts on the sign of z[0]
    assert float(result.center["w"][0, 1] - result.center["w"][0, 0]) > 0


# ---------------------------------------------------------------------------------------------------------
# The agent in the real environment
# ---------------------------------------------------------------------------------------------------------


def test_agent_in_the_real_env_is_the_step_by_step_loop(run, trained):
    run_dir, task, _ = run
    vae_model, vae_params, m_model, m_params, _ = trained
    c = controller(4, 16, 2, head="argmax")
    policy = agent(vae_model, vae_params, m_model, m_params, c)
    params = pipeline.load_params(os.path.join(run_dir, "controller.msgpack"), c.init(jax.random.PRNGKey(0), 20, 2))
    key = jax.random.PRNGKey(11)
    # 8 episodes, as the pipeline's eval stage ran: the same program, read back from the compilation cache
    returns = pipeline.evaluate_real(task, policy, params, episodes=8, seed=11)
    reset_keys = jax.random.split(jax.random.fold_in(key, ROLE_RESET), 8)
    step, encode = jax.jit(task.step), jax.jit(vae_model.encode)
    m_step = jax.jit(m_model.step)
    for episode in range(3):    # the first three, stepped by hand
        state, carry, total = task.reset(reset_keys[episode]), m_model.initial_carry(), 0.0
        for _ in range(EPISODE_LENGTH):
            z = encode(vae_params, state.obs.reshape(64, 64, 3))[0]
            action = int(np.argmax(np.concatenate([z, carry[1]]) @ params["w"] + params["b"]))
            carry, _ = m_step(m_params, carry, z, jnp.int32(action))
            state = step(state, jnp.int32(action))
            total += float(state.reward)
            if bool(state.done):
                break
        assert returns[episode] == total


def test_the_authors_doom_controller_reads_z_h_and_c_without_bias(trained):
    """doomrnn/config.py of the authors' code: [z, h, c] -> one tanh unit, no bias (1,088 parameters for z 64 and
    an LSTM of 512); left below -1/3, none between, right above 1/3."""
    assert parameter_count(64, 512, 3, head="svo", use_cell=True, bias=False) == 1088
    assert count(controller(64, 512, 3, head="svo", use_cell=True, bias=False).init(
        jax.random.PRNGKey(0), 64 + 2 * 512, 3)) == 1088
    # The svo head's order: ViZDoom's wrapper numbers its actions none (0), right (1), left (2).
    doom_head = heads.single_value(3, (2, 0, 1))
    assert [int(doom_head.act(jnp.array([np.arctanh(v)]), None)) for v in (-0.9, -0.34, -0.3, 0.3, 0.34, 0.9)] \
        == [2, 2, 0, 0, 1, 1]
    vae_model, vae_params, m_model, m_params, sequences = trained
    dream = dream_task(m_model, m_params, sequences.mean[:, 0], use_cell=True, episode_length=5)
    assert dream.obs_size == 4 + 16 + 16
    state = dream.reset(jax.random.PRNGKey(3))
    after = dream.step(state, jnp.int32(1))
    (c, h) = after.env.carry
    np.testing.assert_array_equal(np.asarray(after.obs), np.concatenate([after.env.z, h, c]))
    assert float(np.abs(np.asarray(c)).max()) > 0 and not np.allclose(np.asarray(c), np.asarray(h))
    # The agent hands C the same [z, h, c]: one step against the hand-computed action.
    c_policy = controller(4, 16, 2, head="svo", use_cell=True, bias=False, svo_order=(1, 0))
    params = {"w": jax.random.normal(jax.random.PRNGKey(5), (36, 1))}
    policy = agent(vae_model, vae_params, m_model, m_params, c_policy, use_cell=True)
    assert set(policy.init(jax.random.PRNGKey(0), 64 * 64 * 3, 2)) == {"w"}
    frame = jnp.asarray(np.random.default_rng(0).random(64 * 64 * 3), jnp.float32)
    carry = m_model.step(m_params, m_model.initial_carry(), jnp.ones(4), jnp.int32(0))[0]
    action, _ = policy.apply(params, frame, carry, None)
    z = vae_model.encode(vae_params, frame.reshape(64, 64, 3))[0]
    value = np.tanh(float(np.concatenate([z, carry[1], carry[0]]) @ np.asarray(params["w"])[:, 0]))
    assert int(action) == (1 if value < 0 else 0)
    with pytest.raises(ValueError, match=r"use_cell=True reads \[z, h, c\] and needs use_hidden=True"):
        controller(4, 16, 2, use_cell=True, use_hidden=False)
    with pytest.raises(ValueError, match=r"observation must be \[z, h, c\] of latent_size \+ 2 x hidden_size = 36"):
        c_policy.init(jax.random.PRNGKey(0), 20, 2)
    with pytest.raises(ValueError, match=r"svo_order orders the svo head's intervals; head 'argmax' has none"):
        controller(4, 16, 2, head="argmax", svo_order=(1, 0))
    with pytest.raises(ValueError, match=r"order must be a permutation of 0..2 .*got \[2, 2, 1\]"):
        heads.single_value(3, (2, 2, 1))
    with pytest.raises(ValueError, match=r"use_cell = true reads \[z, h, c\] and needs use_hidden = true"):
        pipeline.WorldModelsConfig(use_cell=True, use_hidden=False)
    with pytest.raises(ValueError, match=r"svo_order must be a list of action numbers"):
        pipeline.WorldModelsConfig(svo_order="left")


def test_evolving_in_the_real_env_through_v_and_m(run, tmp_path):
    """CarRacing's recipe on the pixel task: C evolved on real episodes, each candidate acting through V and M
    inside the compiled generation (the agent Policy), then scored on fresh real episodes."""
    run_dir, task, _ = run
    config = pipeline.WorldModelsConfig(**{**CONFIG.to_dict(), "train_in": "real", "generations": 2, "pop_size": 4,
                                           "episodes_per_candidate": 2, "eval_episodes": 8})
    target = tmp_path / "real"
    shutil.copytree(os.path.join(run_dir, "rollouts"), target / "rollouts")
    for name in ("vae.msgpack", "latents.npz", "mdnrnn.msgpack"):
        shutil.copy(os.path.join(run_dir, name), target / name)
    lines = []
    pipeline.run(str(target), config, stages=("evolve", "eval"), task=task, log=lines.append)
    evolved = read_json(target / "evolve.json")
    assert evolved["train_in"] == "real" and len(evolved["history"]["mean_return"]) == 2
    assert all(1 <= value <= EPISODE_LENGTH for value in evolved["history"]["max_return"])
    real = read_json(target / "eval.json")
    assert real["episodes"] == 8 and all(1 <= value <= EPISODE_LENGTH for value in real["returns"])
    assert not (target / "dream.gif").exists() and any(line.startswith("eval: 8 real episodes") for line in lines)


class Interrupted(Exception):
    pass


def interrupt_at(text):
    def log(line):
        if text in line:
            raise Interrupted(line)
    return log


def test_interrupted_stages_continue_to_the_uninterrupted_models(run, tmp_path):
    """V and M checkpoint every epoch, the evolve stage every chunk: a stage stopped part-way and run again
    ends with the same bytes as the fixture's uninterrupted run, and its checkpoint is gone."""
    run_dir, task, _ = run
    target = tmp_path / "again"
    shutil.copytree(os.path.join(run_dir, "rollouts"), target / "rollouts")
    for stage, output, where in ((pipeline.stage_vae, "vae.msgpack", "epoch 0:"),
                                 (pipeline.stage_mdnrnn, "mdnrnn.msgpack", "epoch 10:"),
                                 (pipeline.stage_evolve, "controller.msgpack", "generation 3:")):
        with pytest.raises(Interrupted):
            stage(str(target), CONFIG, task, interrupt_at(where))
        assert (target / (output + ".partial")).exists() and not (target / output).exists()
        lines = []
        stage(str(target), CONFIG, task, lines.append)
        assert (target / output).read_bytes() == open(os.path.join(run_dir, output), "rb").read(), output
        assert not (target / (output + ".partial")).exists()
        assert not any(where in line for line in lines)       # the finished part did not run again
        assert stage is not pipeline.stage_evolve or "resuming after generation 3" in lines[0]
    resumed, uninterrupted = read_json(target / "evolve.json"), read_json(os.path.join(run_dir, "evolve.json"))
    assert resumed["history"] == uninterrupted["history"] and resumed["evaluations"] == uninterrupted["evaluations"]


def test_pipeline_outputs_and_resume(run, tmp_path):
    run_dir, task, lines = run
    evolved = read_json(os.path.join(run_dir, "evolve.json"))
    assert evolved["train_in"] == "dream" and len(evolved["history"]["max_return"]) == CONFIG.generations
    real = read_json(os.path.join(run_dir, "eval.json"))
    assert real["episodes"] == 8 and all(1 <= value <= EPISODE_LENGTH for value in real["returns"])
    assert real["mean"] == pytest.approx(np.mean(real["returns"]))
    # the pictures: 8 frames above V's reconstructions; the dreamed episode and a real one beside V's view
    from PIL import Image
    assert Image.open(os.path.join(run_dir, "vae_reconstructions.png")).size == (8 * 64 * 2, 2 * 64 * 2)
    drawn = {}
    for name in ("dream.gif", "real.gif"):
        with Image.open(os.path.join(run_dir, name)) as gif:
            drawn[name] = (gif.size, gif.n_frames)
    dreamed = next(line for line in lines if line.startswith("dream: dream.gif"))
    assert drawn["dream.gif"] == ((256, 256), int(dreamed.split(" of ")[1].split()[0]) + 1)
    assert drawn["real.gif"][0] == (512, 256) and 2 <= drawn["real.gif"][1] <= EPISODE_LENGTH + 1
    # every stage's output exists: a second run does nothing (and says nothing)
    stamps = {name: os.path.getmtime(os.path.join(run_dir, name)) for name in os.listdir(run_dir)}
    again = []
    pipeline.run(run_dir, log=again.append, task=task)
    assert again == [] and stamps == {name: os.path.getmtime(os.path.join(run_dir, name)) for name in stamps}
    with pytest.raises(ValueError, match="made with another config \\(keys temperature differ\\)"):
        pipeline.run(run_dir, pipeline.WorldModelsConfig(**{**CONFIG.to_dict(), "temperature": 1.3}), task=task)


def test_iterative_training_collects_with_c_retrains_m_on_all_episodes_and_resumes(run, tmp_path):
    """The paper's iterative procedure: iteration 2 collects with iteration 1's agent, trains M on both
    iterations' episodes from iteration 1's M, evolves and evaluates C again; a second call does nothing."""
    from evojax_rl.world_models import iterate

    run_dir, task, _ = run
    config = pipeline.WorldModelsConfig(**{**CONFIG.to_dict(), "iterations": 2, "mdnrnn_epochs": 3,
                                           "generations": 2, "collect_episodes": 4})
    target = tmp_path / "iterated"
    target.mkdir()
    for name in os.listdir(run_dir):      # iteration 1: the module's run (its config differs only in these keys)
        source = os.path.join(run_dir, name)
        (shutil.copytree if os.path.isdir(source) else shutil.copy)(source, target / name)
    pipeline._write_json(str(target / "config.json"), config.to_dict())
    lines = []
    pipeline.run(str(target), stages=("iterate",), task=task, log=lines.append)
    second = target / "iteration_2"
    assert len(pipeline.load_episodes(str(second / "rollouts")).lengths) == 4
    assert read_json(second / "mdnrnn.json")["episodes"] == CONFIG.collect_episodes + 4
    assert len(read_json(second / "mdnrnn.json")["history"]) == 3
    rows = read_json(target / "iterations.json")
    assert [row["iteration"] for row in rows] == [1, 2]
    assert rows[0]["mean"] == read_json(os.path.join(run_dir, "eval.json"))["mean"]
    assert rows[1]["mean"] == read_json(second / "eval.json")["mean"]
    assert [row["m_trained_on_episodes"] for row in rows] == [CONFIG.collect_episodes, CONFIG.collect_episodes + 4]
    assert any(line.startswith("iteration 2: collect:") for line in lines)
    # iteration 2's M starts from iteration 1's and its episodes come from iteration 1's agent (not random)
    acting = pipeline.real_agent(str(target), config, task)
    params = pipeline.load_params(str(target / "controller.msgpack"),
                                  acting.init(jax.random.PRNGKey(0), task.obs_size, task.action_size))
    expected = pipeline.collect(task, str(tmp_path / "again"), episodes=4, episodes_per_shard=4,
                                seed=config.seed + 2, policy=acting, params=params, episode_length=EPISODE_LENGTH)
    np.testing.assert_array_equal(pipeline.read_shard(expected.written[0]).actions,
                                  pipeline.load_episodes(str(second / "rollouts")).actions)
    stamps = {name: os.path.getmtime(second / name) for name in os.listdir(second)}
    again = []
    pipeline.run(str(target), stages=("iterate",), task=task, log=again.append)
    assert stamps == {name: os.path.getmtime(second / name) for name in stamps}
    assert all(line.startswith("iterate: iteration") for line in again)
    with pytest.raises(ValueError, match="iteration must be >= 2"):
        iterate.run_iteration(str(target), config, task, 1, print)
    os.remove(target / "eval.json")      # iterate needs iteration 1's evaluation: the error names the stage
    with pytest.raises(FileNotFoundError, match=r"eval.json does not exist: run the eval stage first"):
        pipeline.run(str(target), stages=("iterate",), task=task, log=again.append)


def test_config_refuses_bad_values_naming_them():
    with pytest.raises(ValueError, match=r"train_in must be one of \('dream', 'real'\), got 'sleep'"):
        pipeline.WorldModelsConfig(train_in="sleep")
    with pytest.raises(ValueError, match="unknown world models config key 'temprature'.*temperature"):
        pipeline.WorldModelsConfig.from_dict({"temprature": 1.0})
    with pytest.raises(ValueError, match="solver must be one of"):
        pipeline.WorldModelsConfig(solver="cmaes")
    with pytest.raises(ValueError, match=r"stage must be one of \('collect', 'train-vae'"):
        pipeline.run("unused", CONFIG, stages=("train",))


# ---------------------------------------------------------------------------------------------------------
# Gymnasium pixel environments
# ---------------------------------------------------------------------------------------------------------


def test_carracing_collect_through_the_host_task(tmp_path):
    pytest.importorskip("Box2D", reason='CarRacing-v3 needs Box2D: pip install "evojax_rl[worldmodels]"')
    from evojax_rl.world_models import frame_task

    task = frame_task("CarRacing-v3", workers=1, num_envs=1)
    assert task.obs_size == 64 * 64 * 3 and task.action_size == 3 and not task.discrete
    report = pipeline.collect(task, str(tmp_path / "one"), episodes=3, episodes_per_shard=3, episode_length=6)
    shard = pipeline.read_shard(report.written[0])
    np.testing.assert_array_equal(shard.lengths, [6, 6, 6])
    assert shard.frames.shape == (21, 64, 64, 3) and shard.actions.shape == (18, 3)
    assert np.all(np.abs(shard.actions) <= 1.0) and not shard.dones.any()
    assert shard.frames.std() > 10      # a picture (grass, track, car), not a blank frame
    # two slots share the three episodes out: the same shard, episode by episode (seeds follow the episode)
    two = frame_task("CarRacing-v3", workers=1, num_envs=2)
    again = pipeline.read_shard(pipeline.collect(two, str(tmp_path / "two"), episodes=3, episodes_per_shard=3,
                                                 episode_length=6).written[0])
    for field in pipeline.Episodes._fields:
        np.testing.assert_array_equal(getattr(again, field), getattr(shard, field))
    # the agent runs there through the same host rollout (tiny, untrained V and M)
    v, m = vae(4, 0.125), mdnrnn(4, 3, hidden_size=8)
    policy = agent(v, v.init(jax.random.PRNGKey(0)), m, m.init(jax.random.PRNGKey(1)), controller(4, 8, 3))
    params = policy.init(jax.random.PRNGKey(2), task.obs_size, 3)
    returns = pipeline.evaluate_real(task._replace(episode_length=5), policy, params, episodes=2, seed=0)
    assert returns.shape == (2,) and np.all(np.isfinite(returns))
    # A real episode to watch, stepped here: 6 frames (reset and 5 steps), each beside V's reconstruction.
    from PIL import Image

    from evojax_rl.world_models import pictures
    gif = str(tmp_path / "real.gif")
    steps, total = pictures.host_real_gif(v, v.init(jax.random.PRNGKey(0)), "CarRacing-v3", {}, policy, params, gif,
                                          seed=0, episode_length=5)
    assert steps == 5 and np.isfinite(total)
    with Image.open(gif) as image:
        assert image.size == (512, 256) and image.n_frames == 6


@pytest.mark.parametrize("env_id,package", [("VizdoomTakeCover-v1", "vizdoom"), ("ALE/Skiing-v5", "ale_py")])
def test_doom_and_skiing_collect_through_the_host_task(tmp_path, env_id, package):
    pytest.importorskip(package, reason=f'{env_id} needs {package}: pip install "evojax_rl[worldmodels]"')
    from evojax_rl.world_models import frame_task

    task = frame_task(env_id, workers=1, num_envs=2)
    # both ids have three discrete actions (ViZDoom's wrapper: one button at a time of left / right, or none)
    assert task.obs_size == 64 * 64 * 3 and task.action_size == 3 and task.discrete
    report = pipeline.collect(task, str(tmp_path / "run"), episodes=3, episodes_per_shard=3, episode_length=5)
    shard = pipeline.read_shard(report.written[0])
    np.testing.assert_array_equal(shard.lengths, [5, 5, 5])     # neither game ends in 5 steps
    assert shard.frames.shape == (18, 64, 64, 3) and shard.actions.shape == (15,)
    assert set(np.unique(shard.actions)) <= {0, 1, 2} and len(np.unique(shard.actions)) > 1   # random indices
    assert shard.frames.std() > 5 and not shard.dones.any()     # a picture, not a blank frame
    v, m = vae(4, 0.125), mdnrnn(4, 3, discrete=True, hidden_size=8)
    policy = agent(v, v.init(jax.random.PRNGKey(0)), m, m.init(jax.random.PRNGKey(1)),
                   controller(4, 8, 3, head="argmax"))
    params = policy.init(jax.random.PRNGKey(2), task.obs_size, 3)
    returns = pipeline.evaluate_real(task._replace(episode_length=4), policy, params, episodes=2, seed=0)
    assert returns.shape == (2,) and np.all(np.isfinite(returns))


def test_random_policy_row_on_doom():
    pytest.importorskip("vizdoom", reason='DoomTakeCover needs vizdoom: pip install "evojax_rl[worldmodels]"')
    from tests import experiment_scripts

    script = experiment_scripts.load("world_models")
    record = script.random_policy("doom", 2)
    # DoomTakeCover pays 1 per step survived, so the score is the episode's length; a random agent dies early
    assert record["mean"] == record["mean_length"] and 50 < record["mean"] < 2100
    assert record["episodes"] == 2 and record["source"] == "210 ± 108"
    assert script.random_policy("doom", 2) == record          # seeded: the same episodes again


@pytest.mark.parametrize("env_id,package", [("VizdoomTakeCover-v1", "vizdoom.gymnasium_wrapper"),
                                            ("ALE/Skiing-v5", "ale_py")])
def test_doom_and_skiing_name_the_extra(env_id, package, monkeypatch):
    import importlib

    from evojax_rl.world_models import frame_task

    real_import = importlib.import_module

    def missing(name, *args, **kwargs):
        if name == package:
            raise ImportError(f"No module named {package!r}")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(importlib, "import_module", missing)     # as where the extra is not installed
    refusal = rf'{env_id} needs the {package} package .*pip install "evojax_rl\[worldmodels\]"'
    with pytest.raises(ValueError, match=refusal):
        frame_task(env_id, workers=1, num_envs=1)


# ---------------------------------------------------------------------------------------------------------
# Command line
# ---------------------------------------------------------------------------------------------------------


def test_cli_stages(run, tmp_path, capsys):
    from evojax_rl import cli

    assert cli.WORLD_MODELS_STAGES == pipeline.STAGES
    run_dir = run[0]
    # a finished run: every stage is skipped, the results are printed
    assert cli.main(["worldmodels", "run", run_dir]) == 0
    out = capsys.readouterr().out
    real = read_json(os.path.join(run_dir, "eval.json"))
    assert f"C on 8 real episodes: {real['mean']:.2f} +- {real['std']:.2f}" in out and "collect:" not in out
    # a new run directory, one stage at a time: the file's keys, --set over them
    config_file = tmp_path / "wm.toml"
    config_file.write_text('env = "pixel_cartpole"\nepisode_length = 20\ncollect_episodes = 4\n'
                           "episodes_per_shard = 4\n")
    fresh = str(tmp_path / "fresh")
    assert cli.main(["worldmodels", "collect", fresh, "--config", str(config_file), "--set", "collect_episodes=2"]) == 0
    assert "2 episodes" in capsys.readouterr().out
    assert read_json(os.path.join(fresh, "config.json"))["collect_episodes"] == 2
    with pytest.raises(SystemExit, match=r"vae.msgpack does not exist: run the train-vae stage first"):
        cli.main(["worldmodels", "train-mdnrnn", fresh])
    with pytest.raises(SystemExit, match="made with another config \\(keys seed differ\\)"):
        cli.main(["worldmodels", "collect", fresh, "--config", str(config_file), "--set", "collect_episodes=2",
                  "--set", "seed=3"])
    with pytest.raises(SystemExit, match="unknown world models config key 'temprature'"):
        cli.main(["worldmodels", "run", str(tmp_path / "other"), "--set", "temprature=1.0"])
    with pytest.raises(SystemExit, match="head must be one of"):
        cli.main(["worldmodels", "run", str(tmp_path / "other"), "--set", "head=svm"])
    with pytest.raises(SystemExit):
        cli.main(["worldmodels", "trian", fresh])
    assert "invalid choice: 'trian' (choose from 'run', 'collect'" in capsys.readouterr().err


# ---------------------------------------------------------------------------------------------------------
# The table script
# ---------------------------------------------------------------------------------------------------------


def test_table_script_rows_sharing_and_refusals(run, tmp_path):
    from tests import experiment_scripts

    script = experiment_scripts.load("world_models")
    assert [label for label, _ in script.rows("carracing")] == ["V only", "V + M"]
    assert [overrides["temperature"] for _, overrides in script.rows("doom")] == [0.10, 0.50, 1.00, 1.15, 1.30]
    assert len(script.rows("skiing")) == 6
    doom = script.config_for("doom", "paper", {"temperature": 1.15})
    assert (doom.latent_size, doom.hidden_size, doom.predict_done, doom.train_in) == (64, 512, True, "dream")
    assert (doom.pop_size, doom.episodes_per_candidate, doom.eval_episodes) == (64, 16, 100)
    car = script.config_for("carracing", "smoke", {"use_hidden": False})
    assert car.env == "CarRacing-v3" and car.latent_size == 32 and car.hidden_size == 256 and not car.use_hidden
    # the second row of a table reuses the first row's data, V and M: the same files, linked
    target = str(tmp_path / "second")
    script.share(run[0], target)
    for name in ("vae.msgpack", "mdnrnn.msgpack", "latents.npz", "rollouts/shard-00000.npz"):
        assert os.path.samefile(os.path.join(run[0], name), os.path.join(target, name))
    assert not os.path.exists(os.path.join(target, "controller.msgpack"))
    for table, package in (("doom", "vizdoom"), ("skiing", "ale_py")):
        try:
            __import__(package)
        except ImportError:
            with pytest.raises(SystemExit, match=r'needs the .* package: pip install "evojax_rl\[worldmodels\]"'):
                script.main([table, "--out", str(tmp_path)])
    with pytest.raises(SystemExit, match=r"--rows \['tau 9'\] are not rows of the table; its rows are \['tau 0.10', "):
        script.run_table("doom", "smoke", str(tmp_path), only=["tau 9"])
    with pytest.raises(SystemExit):
        script.main(["all", "--rows", "tau 1.15"])
    record = {"table": "doom", "rows": [{"config": {"temperature": 1.15}, "virtual": [30.0, 2.0],
                                         "actual": [12.5, 1.25], "episodes": 4}]}
    assert "| 1.15 | 30.0 ± 2.0 | 12.5 ± 1.2 | not in the issue | 1092 ± 556 |" in script.markdown(record)
    # The report: the table, then each row's pictures linked from its run directory (the pixel run's here).
    text = script.report({**record, "budget": "smoke", "rows": [{**record["rows"][0], "row": "tau 1.15",
                                                                 "run_dir": run[0]}]}, str(tmp_path))
    assert text == (tmp_path / "doom.md").read_text() and "| 1.15 | 30.0 ± 2.0 |" in text
    links = [line.split("](")[1][:-1] for line in text.splitlines() if line.startswith("![")]
    assert [os.path.basename(link) for link in links] == ["vae_reconstructions.png", "dream.gif", "real.gif"]
    assert all(os.path.exists(os.path.join(tmp_path, link)) for link in links)
