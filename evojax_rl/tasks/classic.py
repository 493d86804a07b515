"""Classic-control tasks in pure JAX: CartPole, cart-pole swing-up, Pendulum, Acrobot, MountainCarContinuous.

Each factory returns a :class:`~evojax_rl.tasks.base.Task` whose ``reset`` and ``step`` are pure, jit-able
and vmappable float32 functions (no Python control flow on traced values)::

    task = make("cartpole")
    state = task.reset(jax.random.PRNGKey(0))
    state = task.step(state, jnp.int32(1))

The dynamics are re-implemented from the equations of the Gymnasium environments (Towers et al., 2024,
``gymnasium/envs/classic_control``) and, for the swing-up, of EvoJAX's ``evojax/task/cartpole.py``
(Tang et al., 2022), itself the task of Gaier & Ha (2019). ``tests/test_classic.py`` checks them step by step
against Gymnasium.

Conventions shared by every task here (see :mod:`evojax_rl.tasks.base`):

- Continuous actions are float vectors of shape ``[1]`` in ``[-1, 1]``; values outside are clipped, and a
  task whose native range differs (Pendulum's torque) rescales inside ``step``. Discrete actions are int32
  scalars in ``[0, action_size)``.
- ``TaskState.env`` is a small NamedTuple of float32 scalars (the physics state).
- Time limits are not the task's business: ``episode_length`` is only the default the rollout truncates at.
- After ``done`` the protocol allows anything finite. These tasks freeze: the physics state and observation
  stay those of the terminal state, ``reward`` is 0 and ``done`` stays True. Freezing (rather than
  integrating on) is what guarantees that nothing overflows or turns NaN however long a masked rollout
  keeps stepping a terminated environment; the zero reward is Gymnasium's CartPole convention after
  termination.

Computation is float32 throughout (Gymnasium integrates in float64), so trajectories agree to float32
rounding, which chaotic systems (Acrobot, long Pendulum swings) amplify over time.
"""

from __future__ import annotations

import math
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp

from evojax_rl import checks
from evojax_rl.suggest import closest_hint

from evojax_rl.tasks.base import Task, TaskState

F32 = jnp.float32


# ---------------------------------------------------------------------------------------------------------
# Shared helpers
# ---------------------------------------------------------------------------------------------------------


def _check_episode_length(episode_length) -> int:
    return checks.positive_int(episode_length, "episode_length")


def _scalar_action(action: jax.Array) -> jax.Array:
    """The first (only) component of a continuous action, as float32, clipped to [-1, 1].

    Accepts shape ``[1]`` (the protocol) or a scalar, so that hand-written controllers need not wrap it.
    """
    return jnp.clip(jnp.reshape(jnp.asarray(action, F32), (-1,))[0], -1.0, 1.0)


def _raw_scalar_action(action: jax.Array) -> jax.Array:
    """The first component of a continuous action as float32, not clipped (MountainCar's reward uses it)."""
    return jnp.reshape(jnp.asarray(action, F32), (-1,))[0]


def _discrete_action(action: jax.Array) -> jax.Array:
    """A discrete action as an int32 scalar (accepts shape ``()`` or ``[1]``)."""
    return jnp.reshape(jnp.asarray(action), (-1,))[0].astype(jnp.int32)


def _advance(state: TaskState, env, obs: jax.Array, reward: jax.Array, terminated: jax.Array) -> TaskState:
    """The next TaskState, frozen once the episode has terminated (see the module docstring)."""
    was_done = state.done
    env = jax.tree_util.tree_map(lambda old, new: jnp.where(was_done, old, new), state.env, env)
    obs = jnp.where(was_done, state.obs, obs.astype(F32))
    reward = jnp.where(was_done, F32(0.0), jnp.asarray(reward, F32))
    done = jnp.logical_or(was_done, terminated)
    return TaskState(env=env, obs=obs, reward=reward, done=done)


def _initial(env, obs: jax.Array) -> TaskState:
    return TaskState(env=env, obs=obs.astype(F32), reward=jnp.zeros((), F32), done=jnp.zeros((), bool))


# ---------------------------------------------------------------------------------------------------------
# CartPole-v1
# ---------------------------------------------------------------------------------------------------------


class CartPoleState(NamedTuple):
    x: jax.Array          # cart position [m]
    x_dot: jax.Array      # cart velocity [m/s]
    theta: jax.Array      # pole angle from upright [rad], positive clockwise (the pole leans right)
    theta_dot: jax.Array  # pole angular velocity [rad/s]


CARTPOLE = dict(
    gravity=9.8,
    masscart=1.0,
    masspole=0.1,
    half_length=0.5,  # Gymnasium's ``length`` is half the pole's length
    force_mag=10.0,
    tau=0.02,
    theta_threshold=12 * 2 * math.pi / 360,  # 12 degrees
    x_threshold=2.4,
)


def _cartpole_obs(s: CartPoleState) -> jax.Array:
    return jnp.stack([s.x, s.x_dot, s.theta, s.theta_dot])


def cartpole(episode_length: int = 500) -> Task:
    """CartPole-v1: balance a pole on a cart by pushing the cart left or right.

    Barto, Sutton & Anderson (1983), "Neuronlike adaptive elements that can solve difficult learning control
    problems", with the equations and constants of Gymnasium's ``CartPoleEnv`` (frictionless, explicit Euler,
    ``tau = 0.02`` s).

    - Observation ``[4]``: cart position, cart velocity, pole angle (rad, 0 upright), pole angular velocity.
    - Action: int32 in {0, 1}: 0 pushes the cart left with force 10 N, 1 pushes it right (any value other
      than 1 pushes left, as Gymnasium's ``force_mag if action == 1 else -force_mag``).
    - Reward: +1 for every step, including the terminating one (Gymnasium's default reward).
    - Termination: ``|x| > 2.4`` or ``|theta| > 12`` degrees, tested on the state after the step.
    - Reset: all four state variables uniform in ``[-0.05, 0.05)``.
    - Default episode length: 500 (the v1 time limit).
    """
    episode_length = _check_episode_length(episode_length)
    c = CARTPOLE
    total_mass = c["masspole"] + c["masscart"]
    polemass_length = c["masspole"] * c["half_length"]

    def reset(key: jax.Array) -> TaskState:
        s = jax.random.uniform(key, (4,), F32, minval=-0.05, maxval=0.05)
        env = CartPoleState(*s)
        return _initial(env, _cartpole_obs(env))

    def step(state: TaskState, action: jax.Array) -> TaskState:
        s = state.env
        force = jnp.where(_discrete_action(action) == 1, F32(c["force_mag"]), F32(-c["force_mag"]))
        cos, sin = jnp.cos(s.theta), jnp.sin(s.theta)
        # Equations of motion of the cart-pole (Barto et al. 1983, as in Gymnasium): the pole's angular
        # acceleration first, then the cart's, which depends on it through the reaction at the hinge.
        temp = (force + polemass_length * s.theta_dot**2 * sin) / total_mass
        theta_acc = (c["gravity"] * sin - cos * temp) / (
            c["half_length"] * (4.0 / 3.0 - c["masspole"] * cos**2 / total_mass)
        )
        x_acc = temp - polemass_length * theta_acc * cos / total_mass
        # Explicit Euler (Gymnasium's default ``kinematics_integrator="euler"``): positions advance with the
        # old velocities.
        tau = c["tau"]
        new = CartPoleState(
            x=s.x + tau * s.x_dot,
            x_dot=s.x_dot + tau * x_acc,
            theta=s.theta + tau * s.theta_dot,
            theta_dot=s.theta_dot + tau * theta_acc,
        )
        terminated = (jnp.abs(new.x) > c["x_threshold"]) | (jnp.abs(new.theta) > c["theta_threshold"])
        return _advance(state, new, _cartpole_obs(new), F32(1.0), terminated)

    return Task("cartpole", reset, step, obs_size=4, action_size=2, discrete=True, episode_length=episode_length)


# ---------------------------------------------------------------------------------------------------------
# Cart-pole swing-up (EvoJAX / WANN)
# ---------------------------------------------------------------------------------------------------------


class SwingUpState(NamedTuple):
    x: jax.Array          # cart position [m]
    x_dot: jax.Array      # cart velocity [m/s]
    theta: jax.Array      # pole angle [rad]: 0 upright, pi hanging down
    theta_dot: jax.Array  # pole angular velocity [rad/s]


SWINGUP = dict(
    gravity=9.82,
    cart_mass=0.5,
    pole_mass=0.5,
    pole_length=0.6,
    friction=0.1,
    force_scaling=10.0,
    dt=0.01,
    x_limit=2.4,
    init_std=0.2,
)


def _swingup_obs(s: SwingUpState) -> jax.Array:
    # cos/sin rather than the raw angle: the angle is unbounded once the pole spins, its encoding is not.
    return jnp.stack([s.x, s.x_dot, jnp.cos(s.theta), jnp.sin(s.theta), s.theta_dot])


def cartpole_swingup(episode_length: int = 1000) -> Task:
    """Cart-pole swing-up: swing a hanging pole up and balance it, without running off the track.

    The task of Gaier & Ha (2019), "Weight Agnostic Neural Networks", as implemented by EvoJAX
    (``evojax/task/cartpole.py``, ``CartPoleSwingUp(harder=False)``; Tang et al. 2022): cart 0.5 kg,
    pole 0.5 kg and 0.6 m, gravity 9.82, friction 0.1 on the cart, force ``10 * action``, explicit Euler with
    ``dt = 0.01`` s.

    - Observation ``[5]``: ``[x, x_dot, cos(theta), sin(theta), theta_dot]`` with cart position ``x`` [m],
      cart velocity, pole angle ``theta`` (0 upright, pi hanging down) and its angular velocity.
    - Action ``[1]`` in ``[-1, 1]`` (clipped): the force on the cart, scaled by 10 N.
    - Reward, on the state after the step: ``(cos(theta) + 1) / 2 * cos(x / 2.4 * pi / 2)``, in ``[0, 1]``:
      1 with the pole upright over the track's centre, 0 hanging or at the track's ends. The terminating
      step is rewarded too (as EvoJAX).
    - Termination: ``|x| > 2.4`` (the cart leaves the track). EvoJAX also ends the episode at its
      ``max_steps``; here that truncation is the rollout's, at ``episode_length``.
    - Reset: ``[x, x_dot, theta, theta_dot] = [0, 0, pi, 0] + 0.2 * N(0, I)``: hanging, slightly perturbed.
    - Default episode length: 1000 (EvoJAX's ``max_steps``).
    """
    episode_length = _check_episode_length(episode_length)
    c = SWINGUP
    mc, mp, length, g, fr = c["cart_mass"], c["pole_mass"], c["pole_length"], c["gravity"], c["friction"]
    total_m = mc + mp
    m_p_l = mp * length

    def reset(key: jax.Array) -> TaskState:
        s = jax.random.normal(key, (4,), F32) * c["init_std"] + jnp.array([0.0, 0.0, jnp.pi, 0.0], F32)
        env = SwingUpState(*s)
        return _initial(env, _swingup_obs(env))

    def step(state: TaskState, action: jax.Array) -> TaskState:
        s = state.env
        force = _scalar_action(action) * c["force_scaling"]
        sin, cos = jnp.sin(s.theta), jnp.cos(s.theta)
        # A uniform rod of length l (centre of mass at l/2, inertia m l^2 / 3 about the hinge) on a cart with
        # viscous friction. The rod's equation, theta_acc = 3 / (2 l) (g sin + x_acc cos), substituted into the
        # cart's gives these closed forms (EvoJAX's ``update_state``); the factors 4 and 6 clear the 3/4 and
        # 3/2 of that substitution. Signs: a positive force accelerates the upright pole towards positive theta.
        den = 4 * total_m - 3 * mp * cos**2
        x_acc = (-2 * m_p_l * s.theta_dot**2 * sin + 3 * mp * g * sin * cos + 4 * (force - fr * s.x_dot)) / den
        theta_acc = (
            -3 * m_p_l * s.theta_dot**2 * sin * cos + 6 * total_m * g * sin + 6 * (force - fr * s.x_dot) * cos
        ) / (length * den)
        dt = c["dt"]
        new = SwingUpState(
            x=s.x + s.x_dot * dt,
            x_dot=s.x_dot + x_acc * dt,
            theta=s.theta + s.theta_dot * dt,
            theta_dot=s.theta_dot + theta_acc * dt,
        )
        reward = (jnp.cos(new.theta) + 1.0) / 2.0 * jnp.cos(new.x / c["x_limit"] * (jnp.pi / 2.0))
        terminated = jnp.abs(new.x) > c["x_limit"]
        return _advance(state, new, _swingup_obs(new), reward, terminated)

    return Task(
        "cartpole_swingup", reset, step, obs_size=5, action_size=1, discrete=False, episode_length=episode_length
    )


# ---------------------------------------------------------------------------------------------------------
# Pendulum-v1
# ---------------------------------------------------------------------------------------------------------


class PendulumState(NamedTuple):
    theta: jax.Array      # angle [rad], 0 upright, counter-clockwise positive; not wrapped (as Gymnasium)
    theta_dot: jax.Array  # angular velocity [rad/s], kept in [-8, 8]


PENDULUM = dict(max_speed=8.0, max_torque=2.0, dt=0.05, g=10.0, m=1.0, l=1.0)


def _angle_normalize(x: jax.Array) -> jax.Array:
    return jnp.mod(x + jnp.pi, 2 * jnp.pi) - jnp.pi


def _pendulum_obs(s: PendulumState) -> jax.Array:
    return jnp.stack([jnp.cos(s.theta), jnp.sin(s.theta), s.theta_dot])


def pendulum(episode_length: int = 200) -> Task:
    """Pendulum-v1: swing a torque-limited pendulum up and hold it upright.

    Gymnasium's ``PendulumEnv`` (g = 10, m = l = 1, dt = 0.05, semi-implicit Euler, speed clipped to 8).

    - Observation ``[3]``: ``[cos(theta), sin(theta), theta_dot]``, theta = 0 upright.
    - Action ``[1]`` in ``[-1, 1]`` (clipped), scaled to the torque ``u = 2 * action`` in [-2, 2] N m
      (Gymnasium's action is the torque itself).
    - Reward: ``-(theta^2 + 0.1 theta_dot^2 + 0.001 u^2)`` of the state *before* the step, with theta
      normalised to [-pi, pi) and the clipped torque (as Gymnasium); in [-16.27, 0].
    - Termination: never.
    - Reset: theta uniform in [-pi, pi), theta_dot uniform in [-1, 1).
    - Default episode length: 200 (the v1 time limit).
    """
    episode_length = _check_episode_length(episode_length)
    c = PENDULUM

    def reset(key: jax.Array) -> TaskState:
        high = jnp.array([jnp.pi, 1.0], F32)
        s = jax.random.uniform(key, (2,), F32, minval=-high, maxval=high)
        env = PendulumState(*s)
        return _initial(env, _pendulum_obs(env))

    def step(state: TaskState, action: jax.Array) -> TaskState:
        s = state.env
        u = _scalar_action(action) * c["max_torque"]
        cost = _angle_normalize(s.theta) ** 2 + 0.1 * s.theta_dot**2 + 0.001 * u**2
        # Rod pendulum, theta = 0 upright: theta_acc = 3 g / (2 l) sin(theta) + 3 u / (m l^2).
        theta_acc = 3 * c["g"] / (2 * c["l"]) * jnp.sin(s.theta) + 3.0 / (c["m"] * c["l"] ** 2) * u
        # Semi-implicit Euler, as Gymnasium: the new velocity (clipped) moves the angle.
        theta_dot = jnp.clip(s.theta_dot + theta_acc * c["dt"], -c["max_speed"], c["max_speed"])
        new = PendulumState(theta=s.theta + theta_dot * c["dt"], theta_dot=theta_dot)
        return _advance(state, new, _pendulum_obs(new), -cost, jnp.zeros((), bool))

    return Task("pendulum", reset, step, obs_size=3, action_size=1, discrete=False, episode_length=episode_length)


# ---------------------------------------------------------------------------------------------------------
# Acrobot-v1
# ---------------------------------------------------------------------------------------------------------


class AcrobotState(NamedTuple):
    theta1: jax.Array   # angle of the first link from hanging down [rad], wrapped to [-pi, pi]
    theta2: jax.Array   # angle of the second link relative to the first [rad], wrapped to [-pi, pi]
    dtheta1: jax.Array  # [rad/s], bounded to +-4 pi
    dtheta2: jax.Array  # [rad/s], bounded to +-9 pi


ACROBOT = dict(
    dt=0.2,
    link_length_1=1.0,
    link_mass_1=1.0,
    link_mass_2=1.0,
    link_com_pos_1=0.5,
    link_com_pos_2=0.5,
    link_moi=1.0,
    g=9.8,
    max_vel_1=4 * math.pi,
    max_vel_2=9 * math.pi,
)


def _acrobot_derivs(y: jax.Array, torque: jax.Array) -> jax.Array:
    """Time derivative of ``[theta1, theta2, dtheta1, dtheta2]`` under a constant ``torque``: the book dynamics
    (Sutton & Barto 1998, *Reinforcement Learning: An Introduction*, section 11.3 "Acrobot"; Gymnasium's
    ``_dsdt`` with ``book_or_nips="book"``)."""
    c = ACROBOT
    m1, m2 = c["link_mass_1"], c["link_mass_2"]
    l1, lc1, lc2 = c["link_length_1"], c["link_com_pos_1"], c["link_com_pos_2"]
    i1 = i2 = c["link_moi"]
    g = c["g"]
    theta1, theta2, dtheta1, dtheta2 = y[0], y[1], y[2], y[3]
    d1 = m1 * lc1**2 + m2 * (l1**2 + lc2**2 + 2 * l1 * lc2 * jnp.cos(theta2)) + i1 + i2
    d2 = m2 * (lc2**2 + l1 * lc2 * jnp.cos(theta2)) + i2
    # cos(a - pi/2) in the book's equations is sin(a); gravity acts from the hanging-down reference.
    phi2 = m2 * lc2 * g * jnp.sin(theta1 + theta2)
    phi1 = (
        -m2 * l1 * lc2 * dtheta2**2 * jnp.sin(theta2)
        - 2 * m2 * l1 * lc2 * dtheta2 * dtheta1 * jnp.sin(theta2)
        + (m1 * lc1 + m2 * l1) * g * jnp.sin(theta1)
        + phi2
    )
    # The book's second-joint equation (it has the dtheta1^2 term the NIPS paper omits).
    ddtheta2 = (torque + d2 / d1 * phi1 - m2 * l1 * lc2 * dtheta1**2 * jnp.sin(theta2) - phi2) / (
        m2 * lc2**2 + i2 - d2**2 / d1
    )
    ddtheta1 = -(d2 * ddtheta2 + phi1) / d1
    return jnp.stack([dtheta1, dtheta2, ddtheta1, ddtheta2])


def _wrap(x: jax.Array, low: float, high: float) -> jax.Array:
    """Gymnasium's ``wrap``: add or subtract whole periods until ``low <= x <= high`` (a loop there; here the
    number of periods is computed, so the result is the same and the cost constant)."""
    period = high - low
    x = jnp.where(x > high, x - period * jnp.ceil((x - high) / period), x)
    return jnp.where(x < low, x + period * jnp.ceil((low - x) / period), x)


def _acrobot_obs(s: AcrobotState) -> jax.Array:
    return jnp.stack(
        [jnp.cos(s.theta1), jnp.sin(s.theta1), jnp.cos(s.theta2), jnp.sin(s.theta2), s.dtheta1, s.dtheta2]
    )


def acrobot(episode_length: int = 500) -> Task:
    """Acrobot-v1: swing the tip of a two-link chain, actuated at the middle joint only, above a line.

    Sutton (1996), "Generalization in reinforcement learning: successful examples using sparse coarse
    coding"; the dynamics of Sutton & Barto (1998), *Reinforcement Learning: An Introduction*, section 11.3
    (the "book" equations, which add a term the NIPS paper omits),
    as in Gymnasium's ``AcrobotEnv``: unit masses, lengths and moments of inertia, one RK4 step of
    ``dt = 0.2`` s with the torque held constant, angles wrapped to [-pi, pi] and velocities bounded to
    +-4 pi and +-9 pi afterwards.

    - Observation ``[6]``: ``[cos th1, sin th1, cos th2, sin th2, dth1, dth2]``; th1 = 0 is the first link
      hanging down, th2 is relative to the first link.
    - Action: int32 in {0, 1, 2}: torque -1, 0, +1 N m on the middle joint (clipped into range).
    - Reward: -1 per step, 0 on the terminating step.
    - Termination: the tip is higher than one link length above the pivot,
      ``-cos(th1) - cos(th1 + th2) > 1``.
    - Reset: all four state variables uniform in [-0.1, 0.1).
    - Default episode length: 500 (the v1 time limit).
    """
    episode_length = _check_episode_length(episode_length)
    c = ACROBOT

    def reset(key: jax.Array) -> TaskState:
        s = jax.random.uniform(key, (4,), F32, minval=-0.1, maxval=0.1)
        env = AcrobotState(*s)
        return _initial(env, _acrobot_obs(env))

    def step(state: TaskState, action: jax.Array) -> TaskState:
        s = state.env
        torque = jnp.clip(_discrete_action(action), 0, 2).astype(F32) - 1.0
        # Classic RK4 over one interval [0, dt], as Gymnasium's ``rk4(derivs, y0, [0, dt])``.
        y0 = jnp.stack(list(s))
        dt = c["dt"]
        k1 = _acrobot_derivs(y0, torque)
        k2 = _acrobot_derivs(y0 + dt / 2 * k1, torque)
        k3 = _acrobot_derivs(y0 + dt / 2 * k2, torque)
        k4 = _acrobot_derivs(y0 + dt * k3, torque)
        y = y0 + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        new = AcrobotState(
            theta1=_wrap(y[0], -jnp.pi, jnp.pi),
            theta2=_wrap(y[1], -jnp.pi, jnp.pi),
            dtheta1=jnp.clip(y[2], -c["max_vel_1"], c["max_vel_1"]),
            dtheta2=jnp.clip(y[3], -c["max_vel_2"], c["max_vel_2"]),
        )
        terminated = -jnp.cos(new.theta1) - jnp.cos(new.theta2 + new.theta1) > 1.0
        reward = jnp.where(terminated, F32(0.0), F32(-1.0))
        return _advance(state, new, _acrobot_obs(new), reward, terminated)

    return Task("acrobot", reset, step, obs_size=6, action_size=3, discrete=True, episode_length=episode_length)


# ---------------------------------------------------------------------------------------------------------
# MountainCarContinuous-v0
# ---------------------------------------------------------------------------------------------------------


class MountainCarState(NamedTuple):
    position: jax.Array  # [-1.2, 0.6]
    velocity: jax.Array  # [-0.07, 0.07]


MOUNTAIN_CAR = dict(
    min_position=-1.2,
    max_position=0.6,
    max_speed=0.07,
    goal_position=0.45,
    goal_velocity=0.0,
    power=0.0015,
)


def _mountain_car_obs(s: MountainCarState) -> jax.Array:
    return jnp.stack([s.position, s.velocity])


def mountain_car_continuous(episode_length: int = 999) -> Task:
    """MountainCarContinuous-v0: drive an underpowered car up the right hill by rocking it back and forth.

    Moore (1990), "Efficient memory-based learning for robot control"; the continuous version of Gymnasium's
    ``Continuous_MountainCarEnv`` (power 0.0015, gravity term ``0.0025 cos(3 x)``).

    - Observation ``[2]``: ``[position, velocity]``, position in [-1.2, 0.6], velocity in [-0.07, 0.07].
    - Action ``[1]`` in ``[-1, 1]``: the force (clipped into range for the dynamics).
    - Reward: ``-0.1 * action^2`` per step, plus 100 on the step that reaches the goal. As Gymnasium, the
      penalty uses the action as given, before clipping, so out-of-range outputs cost more than they push.
    - Termination: ``position >= 0.45`` with ``velocity >= 0`` (the goal on top of the right hill).
    - Dynamics: velocity += force * 0.0015 - 0.0025 cos(3 position), clipped; position += velocity, clipped;
      hitting the left wall stops the car (inelastic).
    - Reset: position uniform in [-0.6, -0.4), velocity 0.
    - Default episode length: 999 (the v0 time limit).
    """
    episode_length = _check_episode_length(episode_length)
    c = MOUNTAIN_CAR

    def reset(key: jax.Array) -> TaskState:
        position = jax.random.uniform(key, (), F32, minval=-0.6, maxval=-0.4)
        env = MountainCarState(position=position, velocity=jnp.zeros((), F32))
        return _initial(env, _mountain_car_obs(env))

    def step(state: TaskState, action: jax.Array) -> TaskState:
        s = state.env
        raw = _raw_scalar_action(action)
        force = jnp.clip(raw, -1.0, 1.0)
        velocity = s.velocity + force * c["power"] - 0.0025 * jnp.cos(3 * s.position)
        velocity = jnp.clip(velocity, -c["max_speed"], c["max_speed"])
        position = jnp.clip(s.position + velocity, c["min_position"], c["max_position"])
        # Inelastic collision with the left wall.
        velocity = jnp.where((position <= c["min_position"]) & (velocity < 0), F32(0.0), velocity)
        new = MountainCarState(position=position, velocity=velocity)
        terminated = (position >= c["goal_position"]) & (velocity >= c["goal_velocity"])
        reward = jnp.where(terminated, F32(100.0), F32(0.0)) - 0.1 * raw**2
        return _advance(state, new, _mountain_car_obs(new), reward, terminated)

    return Task(
        "mountain_car_continuous", reset, step, obs_size=2, action_size=1, discrete=False,
        episode_length=episode_length,
    )


# ---------------------------------------------------------------------------------------------------------
# Registry
# ---------------------------------------------------------------------------------------------------------


CLASSIC_TASKS: dict[str, Callable[..., Task]] = {
    "cartpole": cartpole,
    "cartpole_swingup": cartpole_swingup,
    "pendulum": pendulum,
    "acrobot": acrobot,
    "mountain_car_continuous": mountain_car_continuous,
}
NAMES = tuple(CLASSIC_TASKS)


def make(name: str, **kwargs) -> Task:
    """The classic task registered under ``name``, built with ``kwargs`` (e.g. ``episode_length=200``).

    Raises ValueError for an unknown name, listing the names and suggesting the closest one.
    """
    if name not in CLASSIC_TASKS:
        raise ValueError(f"unknown classic task {name!r}: choose one of {', '.join(NAMES)}{closest_hint(name, NAMES)}")
    return CLASSIC_TASKS[name](**kwargs)


__all__ = [
    "CLASSIC_TASKS",
    "NAMES",
    "make",
    "cartpole",
    "cartpole_swingup",
    "pendulum",
    "acrobot",
    "mountain_car_continuous",
    "CartPoleState",
    "SwingUpState",
    "PendulumState",
    "AcrobotState",
    "MountainCarState",
]
