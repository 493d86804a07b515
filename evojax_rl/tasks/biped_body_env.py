"""The BipedalWalker environment with learnable legs (see :mod:`evojax_rl.tasks.biped_body`), registered with
Gymnasium as ``BipedalWalkerBody-v3`` and ``BipedalWalkerHardcoreBody-v3`` (the stock ids' time limits and
thresholds) when this module is imported."""

from __future__ import annotations

from typing import Any

import numpy as np

from evojax_rl.tasks.biped_body import BIPED_IDS, FIELDS, SEGMENTS


def _environment_class():
    """The environment class, built on first use: importing this module (to register the ids) needs neither
    Box2D nor Gymnasium's Box2D module."""
    global BipedalWalkerBody
    if BipedalWalkerBody is not None:
        return BipedalWalkerBody
    import Box2D
    import gymnasium
    from Box2D.b2 import fixtureDef, polygonShape, revoluteJointDef
    from gymnasium.envs.box2d import bipedal_walker as stock

    class _Lidar(Box2D.b2.rayCastCallback):
        """The first ground fixture along a ray (the stock walker's lidar)."""

        def ReportFixture(self, fixture, point, normal, fraction):
            if (fixture.filterData.categoryBits & 1) == 0:
                return -1
            self.p2, self.fraction = point, fraction
            return fraction

    def segment_fixture(width: float, length: float, like):
        return fixtureDef(shape=polygonShape(box=(width / 2, length / 2)), density=like.density,
                          restitution=like.restitution, categoryBits=like.filter.categoryBits,
                          maskBits=like.filter.maskBits)

    class Environment(stock.BipedalWalker):
        """BipedalWalker whose leg segments take ``reset(options={"body": scales [8]})`` (see the module)."""

        def __init__(self, render_mode: str | None = None, hardcore: bool = False):
            super().__init__(render_mode=render_mode, hardcore=hardcore)
            self.body_scales = np.ones(len(FIELDS))

        def reset(self, *, seed: int | None = None, options: dict | None = None):
            body = None if options is None else options.get("body")
            scales = np.ones(len(FIELDS)) if body is None else np.asarray(body, np.float64).reshape(-1)
            if scales.shape != (len(FIELDS),) or not np.all(np.isfinite(scales)) or np.any(scales <= 0):
                raise ValueError(f"BipedalWalkerBody: options['body'] must be {len(FIELDS)} positive scale "
                                 f"factors ({', '.join(FIELDS)}), got {body!r}")
            self.body_scales = scales
            gymnasium.Env.reset(self, seed=seed)          # seeds np_random, as the stock reset does first
            self._destroy()
            # A fresh world: Box2D's world keeps state across bodies destroyed and made again (its broad-phase
            # tree), so an episode in a reused world depends on the episodes before it. In a fresh one it is a
            # function of the seed and the body, as a new stock environment's first episode.
            self.world = Box2D.b2World()
            self.world.contactListener_bug_workaround = stock.ContactDetector(self)
            self.world.contactListener = self.world.contactListener_bug_workaround
            self.game_over, self.prev_shaping, self.scroll, self.lidar_render = False, None, 0.0, 0
            self._generate_terrain(self.hardcore)
            self._generate_clouds()
            # (length, width) per segment in world units, stock sizes times the scale factors
            stock_widths = {"thigh": stock.LEG_W, "shin": 0.8 * stock.LEG_W}
            sizes = {segment: (stock.LEG_H * scales[2 * k], stock_widths[segment.split("_")[1]] * scales[2 * k + 1])
                     for k, segment in enumerate(SEGMENTS)}
            reach = max(sizes[f"{side}_thigh"][0] + sizes[f"{side}_shin"][0] for side in ("left", "right"))
            init_x = stock.TERRAIN_STEP * stock.TERRAIN_STARTPAD / 2
            init_y = stock.TERRAIN_HEIGHT + reach
            self.hull_start = (init_x, init_y)        # where the hull started (before reset's first step)
            self.hull = self.world.CreateDynamicBody(position=(init_x, init_y), fixtures=stock.HULL_FD)
            self.hull.color1, self.hull.color2 = (127, 51, 229), (76, 76, 127)
            self.hull.ApplyForceToCenter(
                (self.np_random.uniform(-stock.INITIAL_RANDOM, stock.INITIAL_RANDOM), 0), True)
            self.legs, self.joints = [], []
            hip = stock.LEG_DOWN
            for side, tilt in (("left", -1), ("right", +1)):
                thigh_length, thigh_width = sizes[f"{side}_thigh"]
                shin_length, shin_width = sizes[f"{side}_shin"]
                colors = ((153 - tilt * 25, 76 - tilt * 25, 127 - tilt * 25),
                          (102 - tilt * 25, 51 - tilt * 25, 76 - tilt * 25))
                thigh = self.world.CreateDynamicBody(
                    position=(init_x, init_y - thigh_length / 2 - hip), angle=tilt * 0.05,
                    fixtures=segment_fixture(thigh_width, thigh_length, stock.LEG_FD))
                thigh.color1, thigh.color2 = colors
                self.legs.append(thigh)
                self.joints.append(self.world.CreateJoint(revoluteJointDef(
                    bodyA=self.hull, bodyB=thigh, localAnchorA=(0, hip), localAnchorB=(0, thigh_length / 2),
                    enableMotor=True, enableLimit=True, maxMotorTorque=stock.MOTORS_TORQUE, motorSpeed=tilt,
                    lowerAngle=-0.8, upperAngle=1.1)))
                shin = self.world.CreateDynamicBody(
                    position=(init_x, init_y - thigh_length - shin_length / 2 - hip), angle=tilt * 0.05,
                    fixtures=segment_fixture(shin_width, shin_length, stock.LOWER_FD))
                shin.color1, shin.color2 = colors
                shin.ground_contact = False
                self.legs.append(shin)
                self.joints.append(self.world.CreateJoint(revoluteJointDef(
                    bodyA=thigh, bodyB=shin, localAnchorA=(0, -thigh_length / 2), localAnchorB=(0, shin_length / 2),
                    enableMotor=True, enableLimit=True, maxMotorTorque=stock.MOTORS_TORQUE, motorSpeed=1,
                    lowerAngle=-1.6, upperAngle=-0.1)))
            self.drawlist = self.terrain + self.legs + [self.hull]
            self.lidar = [_Lidar() for _ in range(10)]
            if self.render_mode == "human":
                self.render()
            return self.step(np.zeros(4))[0], {}

    Environment.__name__ = Environment.__qualname__ = "BipedalWalkerBody"
    BipedalWalkerBody = Environment
    return Environment


BipedalWalkerBody: Any = None


def make(render_mode: str | None = None, hardcore: bool = False, **kwargs):
    """Gymnasium's entry point of the registered ids."""
    return _environment_class()(render_mode=render_mode, hardcore=hardcore, **kwargs)


def _register() -> None:
    import gymnasium

    for stock_id, body_id in BIPED_IDS.items():
        if body_id not in gymnasium.registry:
            spec = gymnasium.spec(stock_id)
            gymnasium.register(id=body_id, entry_point=f"{__name__}:make", max_episode_steps=spec.max_episode_steps,
                               reward_threshold=spec.reward_threshold, kwargs=dict(spec.kwargs))


_register()
