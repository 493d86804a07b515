"""Small Gymnasium environments for tests/test_gymnasium.py, registered on import.

They are made by id with this module's name in front (``"gym_envs:SeedEcho-v0"``), so that Gymnasium imports
the module, and registers them, in every worker process too.
"""

from __future__ import annotations

import multiprocessing
import os
import tempfile

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.envs.classic_control.cartpole import CartPoleEnv



def die_marker() -> str:
    """The file whose existence stops DyingCartPole from dying (it creates it just before it dies), one per main
    process (a worker's parent): the test that runs it removes or creates it."""
    parent = multiprocessing.parent_process()
    pid = parent.pid if parent is not None else os.getpid()
    return os.path.join(tempfile.gettempdir(), f"evojax_rl-dying-cartpole-{pid}")


class SeedEcho(gymnasium.Env):
    """One step per episode; the reward is the reset seed modulo 2**20 (exact in float32), the observation 0."""

    observation_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
    action_space = spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.seed_value = -1 if seed is None else int(seed)
        return np.zeros(1, np.float32), {}

    def step(self, action):
        return np.zeros(1, np.float32), float(self.seed_value % 2**20), True, False, {}


class DyingCartPole(CartPoleEnv):
    """CartPole-v1 whose worker process dies (os._exit(3)) at its 150th step unless :func:`die_marker` exists;
    it creates that file first, so it dies once."""

    steps = 0

    def step(self, action):
        DyingCartPole.steps += 1
        if DyingCartPole.steps >= 150 and not os.path.exists(marker := die_marker()):
            open(marker, "w").close()
            os._exit(3)
        return super().step(action)


class Raising(CartPoleEnv):
    """CartPole-v1 that raises at its 5th step."""

    steps = 0

    def step(self, action):
        Raising.steps += 1
        if Raising.steps >= 5:
            raise FloatingPointError("the physics blew up on purpose")
        return super().step(action)


class DictObservation(SeedEcho):
    observation_space = spaces.Dict({"position": spaces.Box(-1.0, 1.0, (2,))})


class ImageObservation(SeedEcho):
    observation_space = spaces.Box(0, 255, (16, 16, 3), np.uint8)


class MultiBinaryAction(SeedEcho):
    action_space = spaces.MultiBinary(3)


class OneHot(gymnasium.Env):
    """A Discrete observation (the last action taken, 0 after reset) and a Discrete action starting at 5: the
    reward is the action received, so a policy's return shows both conversions."""

    observation_space = spaces.Discrete(3)
    action_space = spaces.Discrete(3, start=5)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return 0, {}

    def step(self, action):
        assert action in (5, 6, 7), action
        return int(action) - 5, float(action), False, False, {}


for _name, _entry, _steps in [("SeedEcho-v0", SeedEcho, 5), ("DyingCartPole-v0", DyingCartPole, 500),
                              ("Raising-v0", Raising, 500), ("DictObservation-v0", DictObservation, 5),
                              ("ImageObservation-v0", ImageObservation, 5),
                              ("MultiBinaryAction-v0", MultiBinaryAction, 5), ("OneHot-v0", OneHot, 4)]:
    if _name not in gymnasium.registry:
        gymnasium.register(_name, entry_point=_entry, max_episode_steps=_steps)
