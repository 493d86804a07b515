"""Replays of a deployed policy: an HTML page for brax tasks (brax.io.html), a GIF for classic control.

A replay records one episode's states, which the training rollout never does (it streams): this runs
outside the compiled generation, once, for a person to look at.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from evojax_rl import normalize
from evojax_rl.policies.base import Policy
from evojax_rl.rollout import RolloutConfig, policy_observation, rollout_config
from evojax_rl.tasks.base import Task

CLASSIC_DRAWN = ("cartpole", "cartpole_swingup", "pendulum", "acrobot", "mountain_car_continuous")


def record_episode(task: Task, policy: Policy, params, obs_stats: normalize.RunningStats, key: jax.Array,
                   rollout: RolloutConfig | None = None, **fields):
    """Runs one episode and returns ``(states [T+1] stacked TaskStates, episode length, return)``.

    ``rollout`` (and ``fields``, :class:`~evojax_rl.rollout.RolloutConfig` fields) gives the episode length
    and the observation normalisation, as in training: the policy sees what the rollout would show it."""
    rollout = rollout_config(rollout, **fields)
    length = rollout.length(task)
    shift, scale = normalize.standardizer(obs_stats)

    @jax.jit
    def run(key):
        reset_key, policy_key = jax.random.split(key)
        state = task.reset(reset_key)

        def step(carry, t):
            state, policy_carry, done = carry
            obs = policy_observation(state.obs, shift, scale, rollout)
            action, policy_carry = policy.apply(params, obs, policy_carry, jax.random.fold_in(policy_key, t))
            new_state = task.step(state, action)
            reward = jnp.where(done, 0.0, new_state.reward)
            return (new_state, policy_carry, done | new_state.done), (new_state, reward, done)

        _, (states, rewards, was_done) = jax.lax.scan(
            step, (state, policy.initial_carry(params), jnp.zeros((), bool)), jnp.arange(length))
        first = jax.tree_util.tree_map(lambda leaf: leaf[None], state)
        states = jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a, b]), first, states)
        return states, jnp.sum(~was_done), jnp.sum(rewards)

    states, steps, total = run(key)
    return states, int(steps), float(total)


def brax_html(env_name: str, backend: str, states) -> str:
    """The brax viewer page for the recorded states (it loads brax's viewer script from its CDN)."""
    from brax import envs
    from brax.io import html

    env = envs.get_environment(env_name, backend=backend)
    count = jax.tree_util.tree_leaves(states.env.pipeline_state)[0].shape[0]
    pipeline = [jax.tree_util.tree_map(lambda leaf, i=i: leaf[i], states.env.pipeline_state) for i in range(count)]
    return html.render(env.sys.tree_replace({"opt.timestep": env.dt}), pipeline)


def _positions(name: str, env) -> list[tuple[np.ndarray, np.ndarray]]:
    """Line segments (xs, ys) that draw one classic-control state."""
    if name in ("cartpole", "cartpole_swingup"):
        x, theta = float(env.x), float(env.theta)
        pole = 1.0 if name == "cartpole" else 0.6
        cart = (np.array([x - 0.25, x + 0.25, x + 0.25, x - 0.25, x - 0.25]), np.array([-0.1, -0.1, 0.1, 0.1, -0.1]))
        return [cart, (np.array([x, x + pole * math.sin(theta)]), np.array([0.0, pole * math.cos(theta)]))]
    if name == "pendulum":
        theta = float(env.theta)
        return [(np.array([0.0, -math.sin(theta)]), np.array([0.0, math.cos(theta)]))]
    if name == "acrobot":
        t1, t2 = float(env.theta1), float(env.theta2)
        p1 = (math.sin(t1), -math.cos(t1))
        p2 = (p1[0] + math.sin(t1 + t2), p1[1] - math.cos(t1 + t2))
        return [(np.array([0.0, p1[0], p2[0]]), np.array([0.0, p1[1], p2[1]]))]
    position = float(env.position)
    return [(np.array([position]), np.array([0.45 * math.sin(3 * position) + 0.55]))]


def classic_gif(name: str, states, steps: int, path: str, *, every: int = 2) -> None:
    """Draws the recorded classic-control episode into an animated GIF at ``path``."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.animation import FuncAnimation, PillowWriter

    if name not in CLASSIC_DRAWN:
        raise ValueError(f"no drawing for task {name!r}; classic tasks drawn: {', '.join(CLASSIC_DRAWN)}")
    frames = list(range(0, steps + 1, every))
    figure, axis = plt.subplots(figsize=(5, 3.5))
    limits = {"cartpole": ((-2.6, 2.6), (-0.3, 1.3)), "cartpole_swingup": ((-2.6, 2.6), (-0.8, 0.8)),
              "pendulum": ((-1.2, 1.2), (-1.2, 1.2)), "acrobot": ((-2.2, 2.2), (-2.2, 2.2)),
              "mountain_car_continuous": ((-1.25, 0.65), (-0.05, 1.1))}[name]

    def draw(frame):
        axis.clear()
        axis.set_xlim(*limits[0])
        axis.set_ylim(*limits[1])
        axis.set_aspect("equal")
        if name == "mountain_car_continuous":
            xs = np.linspace(-1.2, 0.6, 100)
            axis.plot(xs, 0.45 * np.sin(3 * xs) + 0.55, color="grey")
        env = jax.tree_util.tree_map(lambda leaf: leaf[frame], states.env)
        for xs, ys in _positions(name, env):
            axis.plot(xs, ys, marker="o", linewidth=3)
        axis.set_title(f"{name}: step {frame}")

    animation = FuncAnimation(figure, draw, frames=frames)
    animation.save(path, writer=PillowWriter(fps=25))
    plt.close(figure)
