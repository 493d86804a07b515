"""Bodies in the genome: morphology co-design and body randomisation for brax tasks (Ha 2018).

Ha (2018), "Reinforcement learning for improving agent design" (arXiv:1810.03779), lets an agent learn its
body together with its policy: a biped whose leg lengths and widths are parameters of the candidate learnt
the hardcore course faster than the fixed body, and a policy trained across randomised bodies walked on bodies
it had not seen. A brax system (an ``mjx.Model``) is a pytree, so a population of bodies is one more vmapped
axis: each candidate's episode steps its own model.

A :class:`BodySpec` names the model fields a candidate controls, each as a scale factor of the default body's
value with bounds ``[low, high]``::

    spec = body_spec({"length:thigh_geom": (0.5, 1.5), "radius:foot_geom": (0.75, 1.25),
                      "gear:thigh_joint": (0.5, 2.0), "mass:torso": (0.5, 2.0)})
    task = tasks.brax("hopper", body=spec)                  # co-design: the body is in the genome
    task = tasks.brax("hopper", body=spec, randomize=True)  # one random body per episode

Field kinds (``KIND:TARGET``):

- ``length:<geom>`` (a capsule or cylinder): the limb stretches along its own axis, away from the anchor of
  its body's joint: its half-length, and the position along that axis of everything the body carries (its
  geoms' centres, its child bodies' joint anchors) relative to the anchor, scale by the factor. A longer thigh
  moves the knee and everything below it down by what the thigh grew, so the chain stays connected.
- ``radius:<geom>`` (a sphere, capsule or cylinder): its radius.
- ``gear:<joint>`` (or an actuator's name): the gear ratio of the actuator driving that joint (its torque per
  unit of action).
- ``mass:<body>``: the body's density: its mass and inertia scale by the factor.

Mass and inertia follow the geometry: a body's density is the default body's mass over its geoms' volume
(or, where the geoms have densities of their own, such as ant's massless feet, the one set of geom densities
that reproduces the body's mass, centre of mass and inertia), and its mass, centre of mass and inertia tensor
change by the change of its geoms' (each geom's mass, and inertia about the body's origin, in closed form:
MuJoCo's formulas). The principal frame is kept
where the new tensor is still diagonal in it (stretching a limb along its axis), else re-diagonalised. Also
kept consistent: subtree masses, geoms' bounding radii and boxes (collision culling). Left at the default
body's: ``dof_invweight0``/``body_invweight0`` (the constraint solver's regularisation scale, a numerical
setting computed once by MuJoCo's compiler) and ``actuator_acc0``.

The ground (``ground``): with ``"lift"`` (default) the root starts higher (or lower) by what the body's lowest
point moved, so every body starts with the default body's clearance above the floor: longer legs start with a
higher torso (the root body's position, or a free root's initial height). With ``"fixed"`` the root starts
where the default body's does, and bounds that put a geom below the floor at the reset pose, deeper than the
default body's lowest point (checked at the corners of the bounds), are refused.

Parameterisation: the genome holds one unconstrained value ``x`` per field; the scale is
``low + (high - low) * sigmoid(x)``. A sigmoid rather than a clip: a clip maps every ``x`` beyond a bound to
the bound, so the fitness is flat there and a solver's mean can drift far outside with nothing to pull it
back (a candidate near the bound would then need many generations to move again); the sigmoid is smooth,
strictly inside the bounds, and saturates softly towards them. Its slope at the centre is ``(high - low) / 4``
per unit of ``x``. The genome starts at the default body (scale 1, moved into the inner 90 % of the bounds
where 1 lies outside or at their edge: the sigmoid never reaches a bound).

Where it plugs in: the body is the task's part of the candidate (:class:`~evojax_rl.tasks.base.TaskGenome`):
the candidate's parameters are ``{"policy": ..., "body": x}`` (``x`` float32 ``[fields]``), the rollout resets
each episode from its candidate's body and the policy sees only its own part. ``evolve`` and the solvers see
one more pytree leaf. (A policy wrapper that splits the parameters would need the task wrapped in agreement
with it; the task declaring its own part is one argument, and the rollout is the one place that splits.)
:func:`evojax_rl.tasks.brax` takes the spec rather than a wrapper over any task taking
it: the body is the physics model, which only the brax task holds (a :class:`~evojax_rl.tasks.base.Task` is
its reset and step functions).

Bad specs fail when the task is built, before anything compiles, naming the field: an unknown kind or target
(listing the available ones), a target of the wrong type, ``low > high`` or a scale <= 0, a body whose inertia
is not its geoms' (an explicit ``<inertial>``: it could not follow), a geom through the floor at the reset
pose with ``ground="fixed"``, a torso that would start outside the environment's healthy height range (every
episode would end at once).
"""

from __future__ import annotations

import copy
import itertools
import math
from typing import Any, Callable, Mapping, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from evojax_rl.suggest import closest_hint
from evojax_rl.tasks import biped_body

KINDS = ("length", "radius", "gear", "mass")
GROUNDS = ("lift", "fixed")
# MuJoCo geom types (mjtGeom) whose volume and inertia have a closed form here.
PLANE, HFIELD, SPHERE, CAPSULE, ELLIPSOID, CYLINDER, BOX = 0, 1, 2, 3, 4, 5, 6
SOLIDS = (SPHERE, CAPSULE, ELLIPSOID, CYLINDER, BOX)
TYPE_NAMES = {PLANE: "plane", HFIELD: "hfield", SPHERE: "sphere", CAPSULE: "capsule", ELLIPSOID: "ellipsoid",
              CYLINDER: "cylinder", BOX: "box", 7: "mesh", 8: "sdf"}
LENGTH_TYPES, RADIUS_TYPES = (CAPSULE, CYLINDER), (SPHERE, CAPSULE, CYLINDER)
# The fixed-ground check tries every corner of the bounds up to this many fields (2**10 kinematics, vmapped);
# beyond, the all-low and all-high corners and each field's own extremes.
CORNER_FIELDS = 10
# Relative mismatch between MuJoCo's inertia of a body and its geoms' beyond which the body's inertia is taken
# to be given explicitly (an <inertial> element), which scaling its geoms could not keep consistent.
INERTIA_TOLERANCE = 1e-3
# Leg presets (`--body legs`): each leg geom's length, within [LEG_LOW, LEG_HIGH] of the default's (walker2d from
# 0.6: at 0.5 its torso would start at 0.775, below the 0.8 its health check asks for).
LEG_LOW, LEG_HIGH = 0.5, 1.5
LEG_LOWS = {"walker2d": 0.6}
PRESETS: dict[str, dict[str, tuple[str, ...]]] = {
    "legs": {
        "hopper": ("length:thigh_geom", "length:leg_geom", "length:foot_geom"),
        "walker2d": ("length:thigh_geom", "length:leg_geom", "length:foot_geom", "length:thigh_left_geom",
                     "length:leg_left_geom", "length:foot_left_geom"),
        "ant": ("length:left_leg_geom", "length:left_ankle_geom", "length:right_leg_geom",
                "length:right_ankle_geom", "length:back_leg_geom", "length:third_ankle_geom",
                "length:rightback_leg_geom", "length:fourth_ankle_geom"),
    },
}
PRESET_NAMES = tuple(PRESETS)


class BodySpec(NamedTuple):
    """Which model fields a candidate controls (see the module docstring). Build one with :func:`body_spec`.

    Attributes:
      fields: ``((name, low, high), ...)``: ``name`` is ``KIND:TARGET`` (e.g. ``"length:thigh_geom"``), the
        scale factor of the default body's value lies in ``[low, high]`` (0 < low <= high).
      ground: ``"lift"`` (default: every body starts with the default body's clearance above the floor) or
        ``"fixed"`` (the root starts where the default's does; bounds that sink a geom into the floor are
        refused).
    """

    fields: tuple[tuple[str, float, float], ...]
    ground: str = "lift"

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(name for name, _, _ in self.fields)

    @property
    def low(self) -> np.ndarray:
        return np.array([low for _, low, _ in self.fields], np.float32)

    @property
    def high(self) -> np.ndarray:
        return np.array([high for _, _, high in self.fields], np.float32)


def body_spec(fields: Mapping[str, tuple[float, float]], *, ground: str = "lift") -> BodySpec:
    """A :class:`BodySpec` from ``{"KIND:TARGET": (low, high)}``, checked (ValueError naming the field): the
    kind one of :data:`KINDS`, a target named, ``0 < low <= high`` and finite. Whether the targets exist is
    checked against the model when the task is built (:func:`evojax_rl.tasks.brax` with ``body=``)."""
    if isinstance(fields, BodySpec):
        return fields
    if not isinstance(fields, Mapping) or not fields:
        raise ValueError(f"body fields must be a non-empty mapping {{'KIND:TARGET': (low, high)}} with KIND one of "
                         f"{', '.join(KINDS)}, e.g. {{'length:thigh_geom': (0.5, 1.5)}}; got {fields!r}")
    if ground not in GROUNDS:
        raise ValueError(f"ground must be one of {', '.join(GROUNDS)}, got {ground!r}"
                         + closest_hint(str(ground), GROUNDS))
    checked = []
    for name, bounds in fields.items():
        kind, sep, target = str(name).partition(":")
        if not sep or not target:
            raise ValueError(f"body field {name!r} must be KIND:TARGET with KIND one of {', '.join(KINDS)} "
                             "(e.g. 'length:thigh_geom')")
        if kind not in KINDS:
            raise ValueError(f"body field {name!r}: unknown kind {kind!r}, choose one of {', '.join(KINDS)}"
                             + closest_hint(kind, KINDS))
        try:
            low, high = (float(bound) for bound in bounds)
        except (TypeError, ValueError):
            raise ValueError(f"body field {name!r}: bounds must be two numbers (low, high), got {bounds!r}") from None
        if not (math.isfinite(low) and math.isfinite(high)):
            raise ValueError(f"body field {name!r}: bounds must be finite, got ({low}, {high})")
        if low <= 0:
            raise ValueError(f"body field {name!r}: scale factors must be > 0 (a factor of 0 or below gives a "
                             f"{'size' if kind in ('length', 'radius') else kind} of 0 or below), got low {low}")
        if low > high:
            raise ValueError(f"body field {name!r}: low {low} > high {high}; give (low, high) with low <= high")
        checked.append((str(name), low, high))
    return BodySpec(tuple(checked), ground)


def preset(name: str, env: str, *, low: float | None = None, high: float = LEG_HIGH) -> BodySpec:
    """The preset spec ``name`` (one of :data:`PRESET_NAMES`) for brax environment ``env``: ``"legs"``, each leg
    geom's length in ``[low, high]`` (default [0.5, 1.5]; walker2d [0.6, 1.5], which keeps its torso inside
    its healthy range) for hopper, walker2d and ant."""
    if name not in PRESETS:
        raise ValueError(f"unknown body preset {name!r}: choose one of {', '.join(PRESET_NAMES)}"
                         + closest_hint(str(name), PRESET_NAMES))
    envs = PRESETS[name]
    if env not in envs:
        raise ValueError(f"body preset {name!r} is defined for {', '.join(envs)}, not for {env!r}")
    low = LEG_LOWS.get(env, LEG_LOW) if low is None else low
    return body_spec({field: (low, high) for field in envs[env]})


# ----------------------------------------------------------------------------------------------------------------
# The body model: the scaled model fields as a pure function of the scale factors.

class Body(NamedTuple):
    """A spec resolved against one model (:func:`make_body`): pure functions of the genome and the scales.

    Attributes:
      names: the spec's field names; ``low``, ``high``: float32 [fields] bounds.
      initial: ``initial() -> x`` float32 [fields]: the genome of the default body (see the module docstring).
      scales: ``scales(x) -> s`` float32 [fields] in [low, high]: ``low + (high - low) * sigmoid(x)``.
      sample: ``sample(key) -> s``: uniform scale factors in [low, high] (body randomisation).
      fields: ``fields(s) -> dict`` of the model arrays that the body changes (positions, sizes, masses,
        inertias, gears, the initial pose): a small pytree to carry in the episode's state.
      system: ``system(fields) -> System``: the default system with those arrays in (no computation: cheap to
        redo at every step).
      size: ``size(fields) -> ()``: the total volume of the geoms the spec's ``length`` and ``radius`` fields
        name (0 where it names none), for a cost on body size.
    """

    names: tuple[str, ...]
    low: np.ndarray
    high: np.ndarray
    initial: Callable[[], jax.Array]
    scales: Callable[[jax.Array], jax.Array]
    sample: Callable[[jax.Array], jax.Array]
    fields: Callable[[jax.Array], dict]
    system: Callable[[dict], Any]
    size: Callable[[dict], jax.Array]


def _name(model, kind: int, index: int) -> str | None:
    import mujoco
    return mujoco.mj_id2name(model, kind, index)


def _quat_to_mat_np(quat) -> np.ndarray:
    w, x, y, z = np.asarray(quat, np.float64)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def _quat_to_mat(quat: jax.Array) -> jax.Array:
    """[..., 4] (w, x, y, z) -> [..., 3, 3]."""
    w, x, y, z = (quat[..., i] for i in range(4))
    rows = [[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]]
    return jnp.stack([jnp.stack(row, axis=-1) for row in rows], axis=-2)


def _mat_to_quat(matrix: jax.Array) -> jax.Array:
    """A rotation matrix [..., 3, 3] -> its unit quaternion (w, x, y, z): the largest of the four candidate
    components is computed from the diagonal and the others from it (Shepperd's method: no division by a
    small number)."""
    r = matrix
    m00, m11, m22 = r[..., 0, 0], r[..., 1, 1], r[..., 2, 2]
    candidates = jnp.stack([1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22], -1)
    big = 0.5 * jnp.sqrt(jnp.maximum(jnp.max(candidates, axis=-1), 1e-12))
    quarter = 0.25 / big
    d21, d02, d10 = r[..., 2, 1] - r[..., 1, 2], r[..., 0, 2] - r[..., 2, 0], r[..., 1, 0] - r[..., 0, 1]
    s01, s02, s12 = r[..., 0, 1] + r[..., 1, 0], r[..., 0, 2] + r[..., 2, 0], r[..., 1, 2] + r[..., 2, 1]
    options = jnp.stack([
        jnp.stack([big, d21 * quarter, d02 * quarter, d10 * quarter], -1),
        jnp.stack([d21 * quarter, big, s01 * quarter, s02 * quarter], -1),
        jnp.stack([d02 * quarter, s01 * quarter, big, s12 * quarter], -1),
        jnp.stack([d10 * quarter, s02 * quarter, s12 * quarter, big], -1),
    ], -2)
    chosen = jnp.take_along_axis(options, jnp.argmax(candidates, axis=-1)[..., None, None], axis=-2)[..., 0, :]
    chosen = chosen * jnp.where(chosen[..., :1] < 0, -1.0, 1.0)     # w >= 0: one of the two equal quaternions
    return chosen / jnp.linalg.norm(chosen, axis=-1, keepdims=True)


def geom_volume_inertia(types, sizes, xp=jnp):
    """Volume [G] and principal inertia per unit density [G, 3] (in the geom's frame) of geoms of MuJoCo
    ``types`` [G] (static) and ``sizes`` [G, 3], MuJoCo's closed forms; 0 for types without one (plane, mesh)."""
    types = np.asarray(types)
    r, second, third = sizes[:, 0], sizes[:, 1], sizes[:, 2]
    pi = math.pi
    ball = 4.0 / 3.0 * pi * r**3
    # capsule: a cylinder of height 2 * half-length and two hemispheres (MuJoCo's mjCGeom inertia)
    height = 2.0 * second
    tube = pi * r**2 * height
    capsule_side = tube * (r**2 / 4 + height**2 / 12) + ball * (2 * r**2 / 5 + height**2 / 4 + 3 * height * r / 8)
    capsule_axis = tube * r**2 / 2 + ball * 2 * r**2 / 5
    ellipsoid = 4.0 / 3.0 * pi * r * second * third
    box = 8.0 * r * second * third
    zeros = xp.zeros_like(r)
    volume = xp.where(types == SPHERE, ball, xp.where(types == CAPSULE, tube + ball, xp.where(
        types == ELLIPSOID, ellipsoid, xp.where(types == CYLINDER, tube, xp.where(types == BOX, box, zeros)))))

    def per_axis(sphere, capsule, ell, cylinder, cuboid):
        return xp.where(types == SPHERE, sphere, xp.where(types == CAPSULE, capsule, xp.where(
            types == ELLIPSOID, ell, xp.where(types == CYLINDER, cylinder, xp.where(types == BOX, cuboid, zeros)))))

    sphere_i = ball * 2 * r**2 / 5
    cylinder_side, cylinder_axis = tube * (3 * r**2 + height**2) / 12, tube * r**2 / 2
    inertia = xp.stack([
        per_axis(sphere_i, capsule_side, ellipsoid * (second**2 + third**2) / 5, cylinder_side,
                 box * (second**2 + third**2) / 3),
        per_axis(sphere_i, capsule_side, ellipsoid * (r**2 + third**2) / 5, cylinder_side,
                 box * (r**2 + third**2) / 3),
        per_axis(sphere_i, capsule_axis, ellipsoid * (r**2 + second**2) / 5, cylinder_axis,
                 box * (r**2 + second**2) / 3),
    ], axis=-1)
    return volume, inertia


def _extent_below(types, sizes, rotation, xp=jnp):
    """How far each geom reaches below its centre [G] (world z), for rotations [G, 3, 3]; 0 for planes/meshes."""
    types = np.asarray(types)
    column = rotation[:, 2, :]              # the world z row: how each local axis points up
    r, second, third = sizes[:, 0], sizes[:, 1], sizes[:, 2]
    axis_up = xp.abs(column[:, 2])
    sideways = xp.sqrt(xp.maximum(0.0, 1.0 - axis_up**2))
    capsule = second * axis_up + r
    cylinder = second * axis_up + r * sideways
    ellipsoid = xp.sqrt((column[:, 0] * r) ** 2 + (column[:, 1] * second) ** 2 + (column[:, 2] * third) ** 2)
    box = xp.abs(column[:, 0]) * r + xp.abs(column[:, 1]) * second + xp.abs(column[:, 2]) * third
    zeros = xp.zeros_like(r)
    return xp.where(types == SPHERE, r, xp.where(types == CAPSULE, capsule, xp.where(
        types == ELLIPSOID, ellipsoid, xp.where(types == CYLINDER, cylinder, xp.where(types == BOX, box, zeros)))))


def _available(kind: str, model) -> list[str]:
    """The targets a kind accepts in ``model``, for messages."""
    if kind in ("length", "radius"):
        types = LENGTH_TYPES if kind == "length" else RADIUS_TYPES
        return [n for g in range(model.ngeom) if model.geom_bodyid[g] != 0 and model.geom_type[g] in types
                and (n := _name(model, 5, g))]
    if kind == "gear":
        return [n for a in range(model.nu) if (n := _joint_of(model, a))]
    return [n for b in range(1, model.nbody) if (n := _name(model, 1, b))]


def _joint_of(model, actuator: int) -> str | None:
    import mujoco
    if model.actuator_trntype[actuator] != mujoco.mjtTrn.mjTRN_JOINT:
        return None
    return _name(model, 3, int(model.actuator_trnid[actuator, 0]))


def _unknown(name: str, kind: str, target: str, model, what: str) -> ValueError:
    names = _available(kind, model)
    return ValueError(f"body field {name!r}: no {what} named {target!r} in this model; {kind} takes one of "
                      f"{', '.join(names) if names else '(none in this model)'}" + closest_hint(target, names))


def _anchor(model, body: int) -> np.ndarray:
    """Where a body turns about, in its own frame: its first joint's anchor (the origin if it has none)."""
    if model.body_jntnum[body] == 0:
        return np.zeros(3)
    return np.asarray(model.jnt_pos[model.body_jntadr[body]], np.float64)


def make_body(sys, spec: BodySpec, env_name: str = "the model") -> Body:
    """Resolves ``spec`` against the brax system ``sys`` (its ``mj_model``): every target checked, the linear
    maps from scale factors to positions and the masks of sizes, gears and densities precomputed (host numpy);
    the returned :class:`Body`'s functions are pure and vmappable. Raises ValueError naming the field."""
    import mujoco

    spec = body_spec(spec) if not isinstance(spec, BodySpec) else spec
    model = sys.mj_model
    if model is None:
        raise ValueError(f"a body needs the brax system's MuJoCo model (sys.mj_model) of {env_name}; it has none")
    names = spec.names
    if len(set(names)) != len(names):
        duplicate = next(n for n in names if names.count(n) > 1)
        raise ValueError(f"body field {duplicate!r} is given twice")
    count, ngeom, nbody = len(names), model.ngeom, model.nbody
    geom_pos0 = np.asarray(model.geom_pos, np.float64)
    body_pos0 = np.asarray(model.body_pos, np.float64)
    geom_move = np.zeros((count, ngeom, 3))        # d geom_pos / d scale, per field
    body_move = np.zeros((count, nbody, 3))        # d body_pos / d scale, per field
    size_mask = np.zeros((count, ngeom, 3))        # which sizes a field scales
    gear_mask = np.zeros((count, model.nu))
    density_mask = np.zeros((count, nbody))
    shaped = set()                                 # bodies whose geoms change: their inertia must be the geoms'
    sized = set()                                  # the geoms whose sizes change
    for k, (name, _, _) in enumerate(spec.fields):
        kind, _, target = name.partition(":")
        if kind in ("length", "radius"):
            geom = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, target)
            if geom < 0:
                raise _unknown(name, kind, target, model, "geom")
            body, geom_type = int(model.geom_bodyid[geom]), int(model.geom_type[geom])
            if body == 0:
                raise ValueError(f"body field {name!r}: geom {target!r} belongs to the world (the floor or the "
                                 f"scenery), not to the agent's body; {kind} takes one of "
                                 f"{', '.join(_available(kind, model))}")
            allowed = LENGTH_TYPES if kind == "length" else RADIUS_TYPES
            if geom_type not in allowed:
                raise ValueError(f"body field {name!r}: geom {target!r} is a {TYPE_NAMES.get(geom_type, geom_type)}; "
                                 f"{kind} applies to {' and '.join(TYPE_NAMES[t] for t in allowed)} geoms: "
                                 f"{', '.join(_available(kind, model))}")
            shaped.add(body)
            sized.add(geom)
            if kind == "radius":
                size_mask[k, geom, 0] = 1.0
                continue
            size_mask[k, geom, 1] = 1.0
            anchor = _anchor(model, body)
            axis = _quat_to_mat_np(model.geom_quat[geom])[:, 2]
            for other in range(model.body_geomadr[body], model.body_geomadr[body] + model.body_geomnum[body]):
                geom_move[k, other] = np.dot(geom_pos0[other] - anchor, axis) * axis
            for child in range(1, nbody):
                if model.body_parentid[child] == body:
                    joint = _quat_to_mat_np(model.body_quat[child]) @ _anchor(model, child)
                    body_move[k, child] = np.dot(body_pos0[child] + joint - anchor, axis) * axis
        elif kind == "gear":
            actuators = [a for a in range(model.nu)
                         if _joint_of(model, a) == target or _name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, a) == target]
            if not actuators:
                raise _unknown(name, kind, target, model, "actuated joint or actuator")
            gear_mask[k, actuators] = 1.0
        else:
            body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, target)
            if body <= 0:
                raise _unknown(name, kind, target, model, "body")
            density_mask[k, body] = 1.0

    types = np.asarray(model.geom_type)
    geom_body = np.asarray(model.geom_bodyid)
    size0 = np.asarray(model.geom_size, np.float64)
    volume0, unit_inertia0 = geom_volume_inertia(types, size0, xp=np)
    body_volume = np.zeros(nbody)
    np.add.at(body_volume, geom_body, volume0)
    mass0 = np.asarray(model.body_mass, np.float64)
    density = np.where(body_volume > 0, mass0 / np.where(body_volume > 0, body_volume, 1.0), 0.0)
    geom_density = density[geom_body]           # uniform per body unless its mass properties say otherwise
    geom_rot = np.stack([_quat_to_mat_np(q) for q in model.geom_quat])
    inertial_rot = np.stack([_quat_to_mat_np(q) for q in model.body_iquat])
    ipos0 = np.asarray(model.body_ipos, np.float64)
    inertia0 = np.asarray(model.body_inertia, np.float64)
    # Each body's inertia tensor about its own origin, in its frame (MuJoCo's, from the principal form).
    about_origin0 = np.einsum("bij,bj,bkj->bik", inertial_rot, inertia0, inertial_rot) + mass0[:, None, None] * (
        np.einsum("bi,bi->b", ipos0, ipos0)[:, None, None] * np.eye(3) - np.einsum("bi,bj->bij", ipos0, ipos0))
    for body in sorted(shaped):
        own = [g for g in range(model.body_geomadr[body], model.body_geomadr[body] + model.body_geomnum[body])]
        label = _name(model, mujoco.mjtObj.mjOBJ_BODY, body) or f"#{body}"
        unsupported = [g for g in own if types[g] not in SOLIDS]
        if unsupported:
            raise ValueError(f"body field(s) on body {label!r}: its geom "
                             f"{_name(model, mujoco.mjtObj.mjOBJ_GEOM, unsupported[0])!r} is a "
                             f"{TYPE_NAMES.get(int(types[unsupported[0]]), '?')}, whose mass the body could not "
                             "keep consistent; choose geoms of bodies made of spheres, capsules, ellipsoids, "
                             "cylinders and boxes")
        # Each geom's mass, first moment and inertia about the body's origin per unit density, as one column of
        # [mass, moment (3), tensor (6)]: the body's are a combination of them with the geoms' densities.
        columns = []
        for g in own:
            tensor = geom_rot[g] @ np.diag(unit_inertia0[g]) @ geom_rot[g].T + volume0[g] * (
                geom_pos0[g] @ geom_pos0[g] * np.eye(3) - np.outer(geom_pos0[g], geom_pos0[g]))
            columns.append(np.concatenate([[volume0[g]], volume0[g] * geom_pos0[g], tensor[np.triu_indices(3)]]))
        columns = np.stack(columns, axis=1)
        target = np.concatenate([[mass0[body]], mass0[body] * ipos0[body], about_origin0[body][np.triu_indices(3)]])
        scale = np.maximum(np.abs(target), 1e-9 * np.max(np.abs(target)))

        def mismatch(rho):
            return float(np.max(np.abs(columns @ rho - target) / scale))

        uniform = np.full(len(own), density[body])
        rho = uniform
        if mismatch(uniform) > INERTIA_TOLERANCE:
            # Geoms of their own densities (ant's feet are massless spheres): the one combination, if any,
            # that reproduces the body's mass properties.
            rho = np.linalg.lstsq(columns / scale[:, None], target / scale, rcond=None)[0]
            if mismatch(rho) > INERTIA_TOLERANCE or np.any(rho < -1e-6 * np.max(np.abs(rho))):
                raise ValueError(f"body field(s) on body {label!r}: its inertia is not its geoms' (relative "
                                 f"difference {mismatch(uniform):.2g}: an explicit <inertial>?), so it could not "
                                 "follow their sizes")
        geom_density[own] = np.maximum(rho, 0.0)

    subtree = np.zeros((nbody, nbody))              # subtree[i, j]: body j is in body i's subtree
    for body in range(nbody):
        walk = body
        while True:
            subtree[walk, body] = 1.0
            if walk == 0:
                break
            walk = int(model.body_parentid[walk])
    roots = [b for b in range(1, nbody) if model.body_parentid[b] == 0 and model.body_jntnum[b] > 0]
    free_root = len(roots) == 1 and model.jnt_type[model.body_jntadr[roots[0]]] == mujoco.mjtJoint.mjJNT_FREE
    if spec.ground == "lift" and len(roots) != 1:
        raise ValueError(f"ground 'lift' moves the body's one root (a body with joints on the world): {env_name} "
                         f"has {len(roots)}; use ground 'fixed'")
    root = roots[0] if roots else 0
    root_height = int(model.jnt_qposadr[model.body_jntadr[root]]) + 2 if free_root else None
    brax_actuators = np.array([a for a in range(model.nu) if model.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT],
                              np.int32)
    free_links = np.array([t == "f" for t in sys.link_types])

    low, high = spec.low, spec.high
    span = high - low
    f32 = lambda array: jnp.asarray(np.asarray(array), jnp.float32)   # noqa: E731
    consts = dict(geom_move=f32(geom_move), body_move=f32(body_move), size_mask=f32(size_mask),
                  gear_mask=f32(gear_mask), density_mask=f32(density_mask), density=f32(geom_density),
                  geom_rot=f32(geom_rot), inertial_rot=f32(inertial_rot), about_origin0=f32(about_origin0),
                  subtree=f32(subtree))
    base = {key: jnp.asarray(getattr(sys, key)) for key in (
        "body_pos", "body_ipos", "body_iquat", "body_mass", "body_inertia", "body_subtreemass", "geom_size",
        "geom_pos", "geom_rbound", "geom_aabb", "actuator_gear", "init_q")}

    # The default body's lowest point, a constant: on the host once, not traced into every program's reset.
    default_lowest = np.float32(_host_heights(model, {key: np.asarray(value) for key, value in base.items()})[0])

    def initial() -> jax.Array:
        return jnp.asarray(biped_body.initial_genome(low, high))

    def scales(genome: jax.Array) -> jax.Array:
        return jnp.asarray(low) + jnp.asarray(span) * jax.nn.sigmoid(jnp.asarray(genome, jnp.float32))

    def sample(key: jax.Array) -> jax.Array:
        return jax.random.uniform(key, (count,), jnp.float32, jnp.asarray(low), jnp.asarray(high))

    def factor(scale, mask):
        """prod_k (1 + (s_k - 1) mask_k): each field's factor where its mask is 1."""
        return jnp.prod(1.0 + (scale - 1.0).reshape((count,) + (1,) * (mask.ndim - 1)) * mask, axis=0)

    def mass_terms(size, position):
        """Per body: mass [B], first moment [B, 3], inertia about the origin [B, 3, 3] of its geoms."""
        volume, unit = geom_volume_inertia(types, size)
        rho = consts["density"]
        mass = rho * volume
        rot = consts["geom_rot"]
        local = jnp.einsum("gij,gj,gkj->gik", rot, rho[:, None] * unit, rot)
        shift = mass[:, None, None] * (jnp.sum(position**2, -1)[:, None, None] * jnp.eye(3)
                                       - position[:, :, None] * position[:, None, :])
        segment = lambda values: jax.ops.segment_sum(values, geom_body, num_segments=nbody)  # noqa: E731
        return segment(mass), segment(mass[:, None] * position), segment(local + shift)

    def fields(scale: jax.Array) -> dict:
        scale = jnp.asarray(scale, jnp.float32)
        grown = scale - 1.0
        geom_pos = base["geom_pos"] + jnp.einsum("k,kgc->gc", grown, consts["geom_move"])
        body_pos = base["body_pos"] + jnp.einsum("k,kbc->bc", grown, consts["body_move"])
        size_factor = factor(scale, consts["size_mask"])
        geom_size = base["geom_size"] * size_factor
        # Mass properties: the default body's, changed by the change of its geoms' (exactly the default's at 1).
        mass_new, moment_new, origin_new = mass_terms(geom_size, geom_pos)
        mass_old, moment_old, origin_old = mass_terms(base["geom_size"], base["geom_pos"])
        mass0_, ipos0_ = base["body_mass"], base["body_ipos"]
        mass = mass0_ + (mass_new - mass_old)
        moment = mass0_[:, None] * ipos0_ + (moment_new - moment_old)
        com = jnp.where(mass[:, None] > 0, moment / jnp.where(mass > 0, mass, 1.0)[:, None], ipos0_)
        about_origin = consts["about_origin0"] + (origin_new - origin_old)
        about_com = about_origin - mass[:, None, None] * (jnp.sum(com**2, -1)[:, None, None] * jnp.eye(3)
                                                          - com[:, :, None] * com[:, None, :])
        density_factor = factor(scale, consts["density_mask"])
        mass, about_com = mass * density_factor, about_com * density_factor[:, None, None]
        # Principal axes: the default body's where the tensor is still diagonal in them, else re-diagonalised.
        rot0 = consts["inertial_rot"]
        in_old_frame = jnp.einsum("bji,bjk,bkl->bil", rot0, about_com, rot0)
        diagonal = jnp.diagonal(in_old_frame, axis1=-2, axis2=-1)
        off = jnp.max(jnp.abs(in_old_frame - diagonal[:, :, None] * jnp.eye(3)), axis=(-2, -1))
        keep = off <= 1e-5 * jnp.maximum(jnp.sum(jnp.abs(diagonal), -1), 1e-12)
        values, vectors = jnp.linalg.eigh(about_com)
        vectors = vectors * jnp.where(jnp.linalg.det(vectors) < 0, -1.0, 1.0)[:, None, None]
        body_inertia = jnp.where(keep[:, None], diagonal, values)
        body_iquat = jnp.where(keep[:, None], base["body_iquat"], _mat_to_quat(vectors))
        subtree_mass = base["body_subtreemass"] + consts["subtree"] @ (mass - mass0_)
        # Bounding radius and box (broad-phase culling) follow the sizes: the default's times the ratio.
        rbound = base["geom_rbound"] * _rbound(geom_size) / jnp.where(
            _rbound(base["geom_size"]) > 0, _rbound(base["geom_size"]), 1.0)
        rbound = jnp.where(_rbound(base["geom_size"]) > 0, rbound, base["geom_rbound"])
        half = _half_extent(geom_size)
        half0 = _half_extent(base["geom_size"])
        aabb = base["geom_aabb"].at[:, 3:].multiply(jnp.where(half0 > 0, half / jnp.where(half0 > 0, half0, 1.0), 1.0))
        gear = base["actuator_gear"].at[:, 0].multiply(factor(scale, consts["gear_mask"]))
        out = dict(body_pos=body_pos, body_ipos=com, body_iquat=body_iquat, body_mass=mass,
                   body_inertia=body_inertia, body_subtreemass=subtree_mass, geom_size=geom_size, geom_pos=geom_pos,
                   geom_rbound=rbound, geom_aabb=aabb, actuator_gear=gear, init_q=base["init_q"])
        if spec.ground == "lift":
            drop = default_lowest - lowest(system(out))
            if free_root:
                out["init_q"] = out["init_q"].at[root_height].add(drop)
            else:
                out["body_pos"] = out["body_pos"].at[root, 2].add(drop)
        return out

    def _rbound(size):
        r, second = size[:, 0], size[:, 1]
        return jnp.where(types == SPHERE, r, jnp.where(types == CAPSULE, r + second, jnp.where(
            types == CYLINDER, jnp.sqrt(r**2 + second**2), 0.0)))

    def _half_extent(size):
        r, second = size[:, 0], size[:, 1]
        radius = jnp.where(np.isin(types, RADIUS_TYPES), r, 0.0)
        along = jnp.where(types == SPHERE, r, jnp.where(types == CAPSULE, r + second, jnp.where(
            types == CYLINDER, second, 0.0)))
        return jnp.stack([radius, radius, along], axis=-1)

    def system(changed: dict):
        """The default system with ``changed`` (a :func:`fields` dict) in: brax's copies too (its links'
        transforms and inertias, its actuators' gears), which the spring, positional and generalized pipelines
        read instead of MuJoCo's."""
        from brax.base import Transform

        updated = sys.replace(**changed)
        link = updated.link
        pos = jnp.where(jnp.asarray(free_links)[:, None], link.transform.pos, changed["body_pos"][1:])
        inertia = link.inertia.replace(
            transform=Transform(pos=changed["body_ipos"][1:], rot=changed["body_iquat"][1:]),
            i=jax.vmap(jnp.diag)(changed["body_inertia"][1:]), mass=changed["body_mass"][1:])
        link = link.replace(transform=link.transform.replace(pos=pos), inertia=inertia)
        actuator = updated.actuator.replace(gear=changed["actuator_gear"][brax_actuators, 0])
        return updated.replace(link=link, actuator=actuator)

    sized_mask = np.isin(np.arange(ngeom), sorted(sized))

    def size(changed: dict) -> jax.Array:
        volume, _ = geom_volume_inertia(types, changed["geom_size"])
        return jnp.sum(jnp.where(jnp.asarray(sized_mask), volume, 0.0))

    return Body(names=names, low=low, high=high, initial=initial, scales=scales, sample=sample, fields=fields,
                system=system, size=size)


def reset_kinematics(system):
    """MuJoCo's kinematics (an ``mjx.Data``: bodies' and geoms' world positions and rotations) of ``system`` at
    its initial pose ``init_q``, computed from the model's own (scaled) fields."""
    from mujoco import mjx

    data = mjx.make_data(system).replace(qpos=jnp.asarray(system.init_q))
    return mjx.kinematics(system, data)


def reset_pose(system):
    """World positions [G, 3] and rotations [G, 3, 3] of ``system``'s geoms at its initial pose."""
    data = reset_kinematics(system)
    return data.geom_xpos, data.geom_xmat


def lowest(system, data=None) -> jax.Array:
    """The lowest point (world z) of the agent's geoms (the world's own, the floor, left out) at the initial
    pose: a scalar. ``data``: :func:`reset_kinematics` of ``system``, where already computed."""
    data = reset_kinematics(system) if data is None else data
    types = np.asarray(system.mj_model.geom_type)
    agent = (np.asarray(system.mj_model.geom_bodyid) != 0) & np.isin(types, SOLIDS)
    bottoms = data.geom_xpos[:, 2] - _extent_below(types, jnp.asarray(system.geom_size), data.geom_xmat)
    return jnp.min(jnp.where(jnp.asarray(agent), bottoms, jnp.inf))


def floor_height(model) -> float | None:
    """The height of the world's highest plane (the floor), or None when it has none."""
    planes = [g for g in range(model.ngeom) if model.geom_bodyid[g] == 0 and model.geom_type[g] == PLANE]
    return max(float(model.geom_pos[g][2]) for g in planes) if planes else None


def corners(spec: BodySpec) -> np.ndarray:
    """The bodies a bounds check tries, float32 [C, fields]: every corner of the bounds up to
    :data:`CORNER_FIELDS` fields; beyond, the all-low and all-high corners and each field's own extremes."""
    count = len(spec.fields)
    low, high = spec.low, spec.high
    if count <= CORNER_FIELDS:
        return np.array(list(itertools.product(*zip(low, high))), np.float32)
    singles = []
    for k in range(count):
        for bound in (low, high):
            corner = np.ones(count, np.float32)
            corner[k] = bound[k]
            singles.append(corner)
    return np.stack([low, high, *singles]).astype(np.float32)


def _reset_heights(body: Body, model, scales: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The lowest point of the agent's geoms and the torso's height at the reset pose, [C] each, of the bodies
    ``scales`` [C, fields]: MuJoCo's own kinematics on the host (``mj_kinematics`` on the model with each body's
    fields written in), which costs microseconds where tracing and compiling ``mjx.kinematics`` cost seconds."""
    fields = jax.tree_util.tree_map(np.asarray, jax.jit(jax.vmap(body.fields))(jnp.asarray(scales)))
    heights = [_host_heights(model, {key: value[index] for key, value in fields.items()})
               for index in range(len(scales))]
    return np.array([h[0] for h in heights]), np.array([h[1] for h in heights])


def _host_heights(model, fields: Mapping[str, Any]) -> tuple[float, float]:
    """:func:`lowest` and the torso's height at the reset pose ``fields["init_q"]`` of one body (its model
    fields, host arrays), by MuJoCo's ``mj_kinematics`` on the host."""
    import mujoco

    scaled = mj_model_with(model, fields)
    data = mujoco.MjData(scaled)
    data.qpos[:] = np.asarray(fields["init_q"])
    mujoco.mj_kinematics(scaled, data)
    types = np.asarray(model.geom_type)
    agent = (np.asarray(model.geom_bodyid) != 0) & np.isin(types, SOLIDS)
    below = _extent_below(types, scaled.geom_size, data.geom_xmat.reshape(-1, 3, 3), xp=np)
    return float(np.min(np.where(agent, data.geom_xpos[:, 2] - below, np.inf))), float(data.xpos[1, 2])


def check_bounds(body: Body, spec: BodySpec, model, env_name: str, healthy_z: tuple | None = None) -> None:
    """Refuses bounds whose bodies are invalid at the reset pose, trying :func:`corners` (MuJoCo's kinematics on
    the host, :func:`_reset_heights`), with a ValueError naming the fields' values at the worst corner:

    - with ``ground="fixed"``, a geom deeper below the floor than the default body's lowest point (ant's feet
      already start 6 mm into it);
    - with ``healthy_z`` (the environment's healthy range of the torso's height, e.g. walker2d's (0.8, 2.0)), a
      torso (the first body, whose height the environment checks) starting outside it: every episode of that
      body would end at its first step."""
    floor = floor_height(model)
    check_floor = spec.ground == "fixed" and floor is not None
    if not check_floor and healthy_z is None:
        return
    tried = corners(spec)
    bottoms, torso = _reset_heights(body, model, np.concatenate([tried, np.ones((1, len(spec.fields)), np.float32)]))
    default_bottom = float(bottoms[-1])
    bottoms, torso = bottoms[:-1], torso[:-1]

    def at(index):
        return ", ".join(f"{name}={value:g}" for name, value in zip(spec.names, tried[index]))

    if check_floor:
        deepest = min(floor, default_bottom)
        worst = int(np.argmin(bottoms))
        if bottoms[worst] < deepest - 1e-6:
            raise ValueError(f"body bounds put {env_name}'s lowest geom {floor - bottoms[worst]:.3g} below the floor "
                             f"at reset (at {at(worst)}), with ground 'fixed'; narrow the bounds of those fields or "
                             "use ground 'lift' (the root starts higher by what the body grew)")
    if healthy_z is not None:
        low_z, high_z = healthy_z
        for index in (int(np.argmin(torso)), int(np.argmax(torso))):
            if not low_z < torso[index] < high_z:
                raise ValueError(f"body bounds start {env_name}'s torso at height {torso[index]:.3g} (at {at(index)}), "
                                 f"outside the environment's healthy range ({low_z:g}, {high_z:g}): every episode of "
                                 "that body would end at its first step; narrow the bounds of those fields")


class BodyState(NamedTuple):
    """A brax task's state with a body (:func:`evojax_rl.tasks.brax` with ``body=``): the physics state and the
    episode's model fields (:meth:`Body.fields`), from which each step rebuilds its system."""

    physics: Any         # the brax State
    model: dict          # the body's model fields

    @property
    def pipeline_state(self):
        """The physics' pipeline state (what replays draw)."""
        return self.physics.pipeline_state


def mj_model_with(mj_model, fields: Mapping[str, Any]):
    """A copy of the ``mujoco.MjModel`` with one episode's body (:meth:`Body.fields`, unbatched host arrays)
    written in: what a replay draws (``init_q``, brax's, is left out: the replay's positions come with it)."""
    drawn = copy.deepcopy(mj_model)
    for key, value in fields.items():
        if key != "init_q":
            target = getattr(drawn, key)
            target[...] = np.asarray(value, np.float64).reshape(target.shape)
    return drawn


def episode_body(env_state) -> dict | None:
    """The body of a recorded episode (stacked states: its first state's fields, as host arrays), or None when
    the states are a plain brax task's."""
    if not isinstance(env_state, BodyState):
        return None
    return {key: np.asarray(value)[0] for key, value in env_state.model.items()}


def with_system(env, system):
    """A shallow copy of the brax environment ``env`` stepping ``system`` instead of its own (the shared
    environment is left as it is: nothing mutable is touched while tracing)."""
    copied = copy.copy(env)
    copied.sys = system
    return copied


def describe(names, scales) -> str:
    """``"length:thigh_geom 1.23, length:leg_geom 0.91"``: a body's scale factors, for logs and reports."""
    return ", ".join(f"{name} {float(value):.3g}" for name, value in zip(names, np.asarray(scales).reshape(-1)))
