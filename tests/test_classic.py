"""Classic-control tasks (evojax_rl.tasks.classic) against their references.

Gymnasium (a test-only dependency) is the oracle for CartPole-v1, Pendulum-v1, Acrobot-v1 and
MountainCarContinuous-v0: both sides start from the same state (ours copied into Gymnasium's
``env.unwrapped.state``, or Gymnasium's reset state copied into our TaskState), take the same fixed-seed
actions, and must agree on observation, reward and termination at every step. Gymnasium integrates in
float64, we in float32, so agreement is to float32 rounding; where a system is chaotic (Acrobot swinging
hard, Pendulum spinning) that rounding grows exponentially along a trajectory, so open-loop comparisons are
tight for the first steps only, and one-step comparisons (re-synchronised to Gymnasium's state before every
step) check the rest tightly.

The swing-up is checked against EvoJAX's own functions when ``evojax`` is importable (it is not a
dependency: e.g. ``pip download evojax --no-deps`` and put the unpacked wheel on PYTHONPATH), and by hand
otherwise.

Every task's step is compiled once per module (the ``compiled`` fixture) and shared by the tests.
"""

from __future__ import annotations

import math
import warnings
from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from evojax_rl.tasks import classic
from evojax_rl.tasks.base import Task, TaskState

gym = pytest.importorskip("gymnasium")

NAMES = tuple(classic.CLASSIC_TASKS)
GYM_IDS = {
    "cartpole": "CartPole-v1",
    "pendulum": "Pendulum-v1",
    "acrobot": "Acrobot-v1",
    "mountain_car_continuous": "MountainCarContinuous-v0",
}
STATE_TYPES = {
    "cartpole": classic.CartPoleState,
    "cartpole_swingup": classic.SwingUpState,
    "pendulum": classic.PendulumState,
    "acrobot": classic.AcrobotState,
    "mountain_car_continuous": classic.MountainCarState,
}
# Gymnasium's native action = ours * scale (only Pendulum's torque range differs from [-1, 1]).
GYM_ACTION_SCALE = {"pendulum": 2.0, "mountain_car_continuous": 1.0}
RTOL = ATOL = 1e-4


@pytest.fixture(scope="module")
def compiled():
    """name -> task plus its reset/step compiled once, single and vmapped."""
    out = {}
    for name in NAMES:
        task = classic.make(name)
        out[name] = SimpleNamespace(
            task=task,
            reset=jax.jit(task.reset),
            step=jax.jit(task.step),
            vreset=jax.jit(jax.vmap(task.reset)),
            vstep=jax.jit(jax.vmap(task.step)),
        )
    return out


# ---------------------------------------------------------------------------------------------------------
# Helpers
# ---------------------------------------------------------------------------------------------------------


def make_gym(name):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        env = gym.make(GYM_IDS[name]).unwrapped
    env.reset(seed=0)
    return env


def set_gym_state(env, ts: TaskState):
    """Gymnasium's env takes our state (float32 values, held as float64 as Gymnasium's own steps do)."""
    env.state = np.array([float(v) for v in ts.env], dtype=np.float64)
    if hasattr(env, "steps_beyond_terminated"):
        env.steps_beyond_terminated = None  # CartPole: a fresh episode


def from_gym(name, env, obs) -> TaskState:
    """Our TaskState holding Gymnasium's current state (rounded to float32)."""
    state = STATE_TYPES[name](*(jnp.float32(v) for v in np.asarray(env.state, np.float64)))
    return TaskState(state, jnp.asarray(obs, jnp.float32), jnp.float32(0.0), jnp.bool_(False))


def actions(name, count, seed):
    rng = np.random.default_rng(seed)
    task = classic.make(name)
    if task.discrete:
        return rng.integers(task.action_size, size=count)
    return rng.uniform(-1.0, 1.0, size=(count, task.action_size)).astype(np.float32)


def ours_action(name, a):
    return jnp.int32(a) if classic.make(name).discrete else jnp.asarray(a, jnp.float32)


def gym_action(name, a):
    if classic.make(name).discrete:
        return int(a)
    return (np.asarray(a, np.float32) * GYM_ACTION_SCALE[name]).astype(np.float32)


def assert_step_matches(ts, obs, reward, terminated, where, atol=ATOL, rtol=RTOL):
    np.testing.assert_allclose(np.asarray(ts.obs), obs, rtol=rtol, atol=atol, err_msg=f"obs, {where}")
    np.testing.assert_allclose(float(ts.reward), reward, rtol=rtol, atol=atol, err_msg=f"reward, {where}")
    assert bool(ts.done) == bool(terminated), f"done {bool(ts.done)} vs terminated {terminated}, {where}"


# ---------------------------------------------------------------------------------------------------------
# Step by step against Gymnasium
# ---------------------------------------------------------------------------------------------------------


# Steps over which the open-loop trajectories are compared; every step is also compared one step at a time.
OPEN_LOOP_STEPS = {"cartpole": 300, "pendulum": 50, "acrobot": 300, "mountain_car_continuous": 300}


@pytest.mark.parametrize("start", ["ours", "gymnasium"])
@pytest.mark.parametrize("name", list(GYM_IDS))
def test_random_actions_match_gymnasium(compiled, name, start):
    """300 fixed random actions; at each termination both sides restart from a common state.

    ``start="ours"``: our reset state is copied into Gymnasium; ``"gymnasium"``: Gymnasium's reset state is
    copied into our TaskState. Each step is checked twice at RTOL/ATOL: open loop (our trajectory against
    Gymnasium's from the common start) and one step from Gymnasium's current state copied into ours. Random
    torques spin the pendulum chaotically: its open-loop float32/float64 difference grows from 1e-7 to the
    tolerance by step ~100 and beyond it later (on some seeds 1e-2 by step 200), so Pendulum's open loop is
    compared for 50 steps only. CartPole, Acrobot (random torques keep it near the bottom, where it is not
    chaotic) and MountainCar stay within the tolerance for all 300.
    """
    c = compiled[name]
    env = make_gym(name)
    acts = actions(name, 300, seed=1)
    keys = jax.random.split(jax.random.PRNGKey(7), 300)
    episode = 0

    def restart():
        if start == "ours":
            ts = c.reset(keys[episode])
            set_gym_state(env, ts)
            return ts, np.asarray(ts.obs)
        obs, _ = env.reset(seed=100 + episode)
        ts = from_gym(name, env, obs)
        np.testing.assert_allclose(np.asarray(ts.obs), obs, rtol=1e-6, atol=1e-6)
        return ts, obs

    ts, obs = restart()
    for i, a in enumerate(acts):
        synced = c.step(from_gym(name, env, obs), ours_action(name, a))
        obs, reward, terminated, _, _ = env.step(gym_action(name, a))
        ts = c.step(ts, ours_action(name, a))
        assert_step_matches(synced, obs, reward, terminated, f"one step at {i} (episode {episode})")
        if i < OPEN_LOOP_STEPS[name]:
            assert_step_matches(ts, obs, reward, terminated, f"open-loop step {i} (episode {episode})")
        if terminated:
            episode += 1
            ts, obs = restart()
    if name == "cartpole":
        assert episode >= 5  # random pushes topple the pole in ~10-40 steps: several terminations checked
    else:
        assert episode == 0


def test_cartpole_always_right_terminates_like_gymnasium(compiled):
    c = compiled["cartpole"]
    env = make_gym("cartpole")
    ts = c.reset(jax.random.PRNGKey(3))
    set_gym_state(env, ts)
    for i in range(100):
        obs, reward, terminated, _, _ = env.step(1)
        ts = c.step(ts, jnp.int32(1))
        assert_step_matches(ts, obs, reward, terminated, f"step {i}")
        if terminated:
            break
    assert terminated and bool(ts.done)
    assert 5 < i < 20, i  # the pole falls over within a dozen steps of constant pushing
    assert float(ts.reward) == 1.0  # the terminating step is rewarded, as Gymnasium
    # After termination: frozen, reward 0 (Gymnasium's reward after termination too), never NaN.
    terminal_obs = np.asarray(ts.obs)
    for _ in range(50):
        ts = c.step(ts, jnp.int32(1))
        assert bool(ts.done) and float(ts.reward) == 0.0
    np.testing.assert_array_equal(np.asarray(ts.obs), terminal_obs)


def test_mountain_car_reaches_goal_like_gymnasium(compiled):
    """Bang-bang control along the velocity (computed on Gymnasium's state, applied to both) climbs out."""
    c = compiled["mountain_car_continuous"]
    env = make_gym("mountain_car_continuous")
    ts = c.reset(jax.random.PRNGKey(5))
    set_gym_state(env, ts)
    for i in range(999):
        a = np.array([1.0 if env.state[1] >= 0 else -1.0], np.float32)
        obs, reward, terminated, _, _ = env.step(a)
        ts = c.step(ts, jnp.asarray(a))
        assert_step_matches(ts, obs, reward, terminated, f"step {i}")
        if terminated:
            break
    assert terminated and bool(ts.done)
    np.testing.assert_allclose(float(ts.reward), 100.0 - 0.1, rtol=1e-6)
    assert float(ts.obs[0]) >= 0.45


def test_mountain_car_penalises_raw_action_like_gymnasium(compiled):
    """Out-of-range actions push like +-1 but are penalised as given (Gymnasium's ``action[0] ** 2``)."""
    c = compiled["mountain_car_continuous"]
    env = make_gym("mountain_car_continuous")
    ts = c.reset(jax.random.PRNGKey(6))
    set_gym_state(env, ts)
    for i, a in enumerate([3.0, -2.0, 1.5, -7.0]):
        obs, reward, terminated, _, _ = env.step(np.array([a], np.float32))
        ts = c.step(ts, jnp.array([a], jnp.float32))
        assert_step_matches(ts, obs, reward, terminated, f"step {i}")


def test_acrobot_swinging_matches_gymnasium(compiled):
    """Energy pumping (torque along dth1 + dth2) swings the acrobot up to the line in ~100 steps.

    The swinging acrobot is chaotic: the float32/float64 difference grows from 1e-7 to ~1e-2 within ~100
    steps. So the open-loop trajectories are compared at RTOL/ATOL for the first 50 steps only (errors there
    are below 1e-6), and every step, termination included, is compared one step at a time from Gymnasium's
    state copied into ours.
    """
    c = compiled["acrobot"]
    env = make_gym("acrobot")
    ts = c.reset(jax.random.PRNGKey(1))
    set_gym_state(env, ts)
    obs = env._get_ob()
    for i in range(500):
        a = 2 if env.state[2] + env.state[3] > 0 else 0
        synced = c.step(from_gym("acrobot", env, obs), jnp.int32(a))  # one step from Gymnasium's state
        obs, reward, terminated, _, _ = env.step(a)
        ts = c.step(ts, jnp.int32(a))  # open loop from the common start
        assert_step_matches(synced, obs, reward, terminated, f"one step at {i}")
        if i < 50:
            assert_step_matches(ts, obs, reward, terminated, f"open-loop step {i}")
        if terminated:
            break
    assert terminated and bool(synced.done) and float(synced.reward) == 0.0
    assert i >= 50
    # Termination means the tip is above the line (the Gymnasium condition, evaluated on our state).
    th1, th2 = float(synced.env.theta1), float(synced.env.theta2)
    assert -math.cos(th1) - math.cos(th1 + th2) > 1.0


def test_acrobot_wraps_and_bounds_like_gymnasium(compiled):
    """Start states beyond the angle range and near the speed bounds: wrapping and clipping as Gymnasium."""
    c = compiled["acrobot"]
    env = make_gym("acrobot")
    rng = np.random.default_rng(2)
    for k in range(20):
        s = np.array([rng.uniform(-3.1, 3.1), rng.uniform(-3.1, 3.1), rng.uniform(-12, 12), rng.uniform(-28, 28)])
        env.state = s.astype(np.float32).astype(np.float64)
        a = int(rng.integers(3))
        ts = c.step(from_gym("acrobot", env, env._get_ob()), jnp.int32(a))
        obs, reward, terminated, _, _ = env.step(a)
        assert_step_matches(ts, obs, reward, terminated, f"case {k}")
        assert -math.pi <= float(ts.env.theta1) <= math.pi and -math.pi <= float(ts.env.theta2) <= math.pi
        assert abs(float(ts.env.dtheta1)) <= 4 * math.pi + 1e-6 and abs(float(ts.env.dtheta2)) <= 9 * math.pi + 1e-5
        np.testing.assert_allclose([float(v) for v in ts.env], env.state, rtol=1e-4, atol=1e-4)


def test_pendulum_reward_uses_clipped_torque_and_previous_state(compiled):
    c = compiled["pendulum"]
    env = make_gym("pendulum")
    for k, (theta, theta_dot, a) in enumerate([(3.0, 0.5, 1.7), (-7.0, -8.0, -5.0), (0.1, 2.0, 0.25)]):
        env.state = np.array([theta, theta_dot], np.float64)
        ts = from_gym("pendulum", env, env._get_obs())
        ts = c.step(ts, jnp.array([a], jnp.float32))
        obs, reward, terminated, _, _ = env.step(np.array([2.0 * a], np.float32))
        assert_step_matches(ts, obs, reward, terminated, f"case {k}")
        u = 2.0 * min(max(a, -1.0), 1.0)
        th = (theta + math.pi) % (2 * math.pi) - math.pi
        np.testing.assert_allclose(float(ts.reward), -(th**2 + 0.1 * theta_dot**2 + 0.001 * u**2), rtol=1e-5)


# ---------------------------------------------------------------------------------------------------------
# Batched rollouts: reset distributions, vmap/jit against a Python loop, long masked rollouts
# ---------------------------------------------------------------------------------------------------------


ROLLOUT_ENVS, ROLLOUT_STEPS = 512, 400
ROLLOUT_KEY = jax.random.PRNGKey(0)


def random_batch_actions(task, key, shape, spread=1.0):
    if task.discrete:
        return jax.random.randint(key, shape, 0, task.action_size, dtype=jnp.int32)
    return jax.random.uniform(key, (*shape, task.action_size), jnp.float32, -spread, spread)


@pytest.fixture(scope="module")
def rollouts():
    """name -> (reset keys, start states, actions, states after each step) for 512 environments x 400 steps.

    One compiled program per task (vmapped reset, then a lax.scan of the vmapped step) serves the reset
    distribution, vmap-versus-loop and long-rollout tests. Continuous actions are drawn in [-3, 3] so that
    clipping is exercised; 400 steps run well past termination for all CartPole episodes and about half
    the swing-up ones.
    """
    out = {}
    for name in NAMES:
        task = classic.make(name)

        @jax.jit
        def rollout(key, task=task):
            k_reset, k_act = jax.random.split(key)
            keys = jax.random.split(k_reset, ROLLOUT_ENVS)
            start = jax.vmap(task.reset)(keys)
            acts = random_batch_actions(task, k_act, (ROLLOUT_STEPS, ROLLOUT_ENVS), spread=3.0)

            def body(state, action):
                state = jax.vmap(task.step)(state, action)
                return state, state

            return keys, start, acts, jax.lax.scan(body, start, acts)[1]

        out[name] = jax.tree_util.tree_map(np.asarray, rollout(ROLLOUT_KEY))
    return out


RESET_BOUNDS = {  # per state variable (low, high), Gymnasium's reset distributions
    "cartpole": [(-0.05, 0.05)] * 4,
    "pendulum": [(-math.pi, math.pi), (-1.0, 1.0)],
    "acrobot": [(-0.1, 0.1)] * 4,
    "mountain_car_continuous": [(-0.6, -0.4), (0.0, 0.0)],
}


@pytest.mark.parametrize("name", NAMES)
def test_reset_distribution(compiled, rollouts, name):
    c = compiled[name]
    keys, ts, _, _ = rollouts[name]
    n = ROLLOUT_ENVS
    states = np.stack(list(ts.env), axis=1)  # [n, state_dim]
    assert states.dtype == np.float32 and ts.obs.dtype == np.float32
    assert ts.obs.shape == (n, c.task.obs_size)
    assert ts.reward.dtype == np.float32 and not np.any(ts.reward)
    assert ts.done.dtype == np.bool_ and not np.any(ts.done)
    if name == "cartpole_swingup":
        # Hanging down, perturbed by N(0, 0.2^2) in every variable (EvoJAX's harder=False reset).
        np.testing.assert_allclose(states.mean(0), [0.0, 0.0, math.pi, 0.0], atol=0.04)
        np.testing.assert_allclose(states.std(0), [0.2] * 4, rtol=0.1)
        cos_theta = ts.obs[:, 2]
        assert cos_theta.mean() < -0.97 and np.median(cos_theta) < -0.98  # the pole hangs: cos(theta) ~ -1
    else:
        for j, (low, high) in enumerate(RESET_BOUNDS[name]):
            assert states[:, j].min() >= low and states[:, j].max() <= high, (j, low, high)
            if high > low:  # uniform: the samples fill the interval
                margin = 0.02 * (high - low)
                assert states[:, j].min() < low + margin and states[:, j].max() > high - margin, j
    # Different keys give different states; the same key the same state (single, unbatched reset).
    assert len(np.unique(states, axis=0)) == n
    again = c.reset(keys[3])
    np.testing.assert_array_equal([np.asarray(v) for v in again.env], states[3])
    np.testing.assert_array_equal(np.asarray(again.obs), ts.obs[3])


@pytest.mark.parametrize("name", NAMES)
def test_vmap_jit_match_python_loop(compiled, rollouts, name):
    """The batched, scanned rollout equals stepping 64 environments one by one with the single jitted step."""
    c = compiled[name]
    _, start, acts, states = rollouts[name]
    n, steps = 64, 3
    for i in range(n):
        single = jax.tree_util.tree_map(lambda x: x[i], start)
        for t in range(steps):
            single = c.step(single, acts[t, i])
            want = jax.tree_util.tree_map(lambda x: x[t, i], states)
            for got, ref in zip(jax.tree_util.tree_leaves(single), jax.tree_util.tree_leaves(want)):
                np.testing.assert_allclose(np.asarray(got), ref, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("name", NAMES)
def test_long_masked_rollout_stays_finite(rollouts, name):
    """Stepping past termination, with out-of-range actions, never produces NaN or inf; done is sticky and
    the environment frozen, with reward 0, after it."""
    task = classic.make(name)
    _, start, _, states = rollouts[name]
    obs, reward, done = states.obs, states.reward, states.done
    n = ROLLOUT_ENVS
    assert obs.shape == (ROLLOUT_STEPS, n, task.obs_size) and reward.shape == done.shape == (ROLLOUT_STEPS, n)
    assert obs.dtype == np.float32 and reward.dtype == np.float32 and done.dtype == np.bool_
    assert np.all(np.isfinite(obs)) and np.all(np.isfinite(reward))
    for leaf in states.env:
        assert leaf.dtype == np.float32 and np.all(np.isfinite(leaf))
    assert np.all(done[1:] >= done[:-1])  # once done, done for good
    after = np.concatenate([np.zeros((1, n), bool), done[:-1]])  # steps taken from an already-done state
    assert np.all(reward[after] == 0.0)
    previous_obs = np.concatenate([start.obs[None], obs[:-1]])
    np.testing.assert_array_equal(obs[after], previous_obs[after])  # frozen
    if name in ("cartpole", "cartpole_swingup"):
        assert done[-1].mean() > 0.25, done[-1].mean()  # random pushes end many episodes: the frozen tail ran
    if name == "pendulum":
        assert not done.any()


# ---------------------------------------------------------------------------------------------------------
# Registry and errors
# ---------------------------------------------------------------------------------------------------------


def test_registry_and_metadata():
    expected = {
        "cartpole": (4, 2, True, 500),
        "cartpole_swingup": (5, 1, False, 1000),
        "pendulum": (3, 1, False, 200),
        "acrobot": (6, 3, True, 500),
        "mountain_car_continuous": (2, 1, False, 999),
    }
    assert set(classic.CLASSIC_TASKS) == set(expected)
    for name, (obs_size, action_size, discrete, episode_length) in expected.items():
        task = classic.make(name)
        assert isinstance(task, Task) and task.name == name
        assert (task.obs_size, task.action_size, task.discrete, task.episode_length) == (
            obs_size, action_size, discrete, episode_length,
        )
        assert classic.make(name, episode_length=7).episode_length == 7
        assert classic.CLASSIC_TASKS[name](episode_length=np.int64(9)).episode_length == 9


def test_unknown_name_suggests_closest():
    with pytest.raises(ValueError, match="cartpole_swingup") as info:
        classic.make("cartpole_swing")
    message = str(info.value)
    assert "did you mean 'cartpole_swingup'" in message
    for name in NAMES:
        assert name in message  # the allowed names are listed
    with pytest.raises(ValueError, match="did you mean 'acrobot'"):
        classic.make("acrobat")
    with pytest.raises(ValueError, match="unknown classic task 'zzzz'"):
        classic.make("zzzz")


@pytest.mark.parametrize("bad", [0, -5, 1.5, 200.0, True, "200", None])
@pytest.mark.parametrize("name", NAMES)
def test_bad_episode_length(name, bad):
    with pytest.raises(ValueError, match="episode_length"):
        classic.make(name, episode_length=bad)


def test_unknown_keyword_is_a_type_error():
    with pytest.raises(TypeError):
        classic.make("cartpole", length=10)


# ---------------------------------------------------------------------------------------------------------
# Cart-pole swing-up: EvoJAX when importable, by hand always
# ---------------------------------------------------------------------------------------------------------


def test_swingup_matches_evojax(compiled):
    """Our step against EvoJAX's ``update_state`` / ``get_reward`` / ``out_of_screen`` along random actions."""
    ej = pytest.importorskip("evojax.task.cartpole")
    c = compiled["cartpole_swingup"]
    key = jax.random.PRNGKey(0)
    # Same key, same initial state: both draw N(0, 0.2^2) around [0, 0, pi, 0].
    ts = c.reset(key)
    np.testing.assert_allclose([float(v) for v in ts.env], np.asarray(ej.get_init_state_easy(key)), rtol=1e-6)
    ref_state = jnp.stack(list(ts.env))
    acts = jax.random.uniform(jax.random.PRNGKey(1), (300, 1), jnp.float32, -1.0, 1.0)
    for i in range(300):
        ref_state = ej.update_state(action=acts[i], state=ref_state)
        ts = c.step(ts, acts[i])
        np.testing.assert_allclose(np.asarray(ts.obs), np.asarray(ej.get_obs(ref_state)), rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(float(ts.reward), float(ej.get_reward(ref_state)), rtol=1e-5, atol=1e-5)
        assert bool(ts.done) == bool(ej.out_of_screen(ref_state)), i
        if bool(ts.done):
            break


def test_swingup_by_hand(compiled):
    c = compiled["cartpole_swingup"]
    S = classic.SwingUpState

    def state(x, x_dot, theta, theta_dot):
        env = S(*(jnp.float32(v) for v in (x, x_dot, theta, theta_dot)))
        return TaskState(env, jnp.zeros(5, jnp.float32), jnp.float32(0.0), jnp.bool_(False))

    # Hanging exactly down at rest, pushed right with full force (10 N). With c = cos(pi) = -1, s = 0:
    # x_acc = 4 F / (4 (mc + mp) - 3 mp) = 40 / 2.5 = 16, theta_acc = 6 F c / (l (4 (mc + mp) - 3 mp))
    # = -60 / 1.5 = -40. Euler with dt 0.01 moves the positions with the old (zero) velocities.
    ts = c.step(state(0.0, 0.0, math.pi, 0.0), jnp.array([1.0], jnp.float32))
    np.testing.assert_allclose([float(v) for v in ts.env], [0.0, 0.16, math.pi, -0.4], atol=1e-5)
    np.testing.assert_allclose(np.asarray(ts.obs), [0.0, 0.16, -1.0, 0.0, -0.4], atol=1e-5)
    assert float(ts.reward) == pytest.approx(0.0, abs=1e-6)  # hanging: (cos + 1) / 2 = 0
    # Out-of-range actions are clipped to [-1, 1].
    ts2 = c.step(state(0.0, 0.0, math.pi, 0.0), jnp.array([5.0], jnp.float32))
    np.testing.assert_allclose(np.asarray(ts2.obs), np.asarray(ts.obs), atol=1e-7)

    # Reward (cos(theta) + 1) / 2 * cos(x / 2.4 * pi / 2) on the state after the step; zero action and zero
    # velocities leave x and theta unchanged for one Euler step.
    for x, theta in [(0.0, 0.0), (1.2, 0.0), (0.0, math.pi / 2), (-0.6, 1.0), (2.3, 0.3)]:
        ts = c.step(state(x, 0.0, theta, 0.0), jnp.array([0.0], jnp.float32))
        want = (math.cos(theta) + 1) / 2 * math.cos(x / 2.4 * math.pi / 2)
        assert float(ts.reward) == pytest.approx(want, abs=1e-6), (x, theta)
        assert not bool(ts.done)
    assert float(c.step(state(0.0, 0.0, 0.0, 0.0), jnp.zeros(1)).reward) == pytest.approx(1.0)

    # Leaving the track (|x| > 2.4) terminates, on either side; that step is still rewarded (~0 there).
    for x_dot in (1.0, -1.0):
        ts = c.step(state(2.395 * x_dot, x_dot, 0.0, 0.0), jnp.zeros(1))
        assert bool(ts.done) and abs(float(ts.obs[0])) > 2.4
        assert abs(float(ts.reward)) < 0.01
