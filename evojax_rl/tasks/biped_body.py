"""BipedalWalker with learnable legs: Gymnasium's BipedalWalker(-Hardcore)-v3 whose four leg segments take
their sizes from the episode's body (Ha 2018, "Reinforcement Learning for Improving Agent Design": each leg
segment's length and width within 25-175 % of the original design, learnt with the policy).

This module holds the body's fields, bounds and genome (no Gymnasium import);
:mod:`evojax_rl.tasks.biped_body_env` the environment, which reads the body from
``reset(options={"body": scales})``: eight scale factors, :data:`FIELDS` in order, of the stock segments'
sizes (upper leg 8 x 34, lower leg 6.4 x 34, in the environment's pixels). With every factor 1 (or no
body) an episode is the stock environment's, step for step: the terrain, the clouds and the initial push
draw the same random numbers in the same order, and the stock joints' motors and limits are kept. The hull
starts as high above the terrain as the longer leg needs (the stock start is exactly the two default
segments' lengths), so no leg starts in the ground.

:func:`evojax_rl.tasks.gymnasium` builds it for ``body=``: the host task then carries each episode's scale
factors to its worker with the reset (one more column block in its command rows), and the candidate's
parameters are ``{"policy": ..., "body": x}`` as for the brax bodies (:mod:`evojax_rl.tasks.bodies`): a
scale factor is ``low + (high - low) * sigmoid(x)``, so a solver's step never leaves the bounds.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

from evojax_rl.suggest import closest_hint

SEGMENTS = ("left_thigh", "left_shin", "right_thigh", "right_shin")
FIELDS = tuple(f"{kind}:{segment}" for segment in SEGMENTS for kind in ("length", "width"))
# The source's design space: every segment's length and width within 25-175 % of the stock walker's.
PRESETS = {"legs": {field: (0.25, 1.75) for field in FIELDS}}
BIPED_IDS = {"BipedalWalker-v3": "BipedalWalkerBody-v3", "BipedalWalkerHardcore-v3": "BipedalWalkerHardcoreBody-v3"}
TASK_NAMES = tuple(f"gymnasium:{env_id}" for env_id in BIPED_IDS)    # the run configs' task names
# gymnasium.make imports the environment's module first (it registers these ids), in every worker too
MODULE_ID = "evojax_rl.tasks.biped_body_env:{}"


def body_bounds(body) -> tuple[tuple[str, ...], np.ndarray, np.ndarray]:
    """``(names, low, high)`` of a biped body, the fields it evolves in :data:`FIELDS` order: the preset
    ``"legs"`` (all eight) or ``{field: (low, high)}`` over :data:`FIELDS` (the fields left out keep the stock
    size). Raises ValueError naming the field or the preset."""
    if isinstance(body, str):
        if body not in PRESETS:
            raise ValueError(f"unknown biped body preset {body!r}: choose one of {', '.join(PRESETS)}"
                             f"{closest_hint(body, PRESETS)}")
        body = PRESETS[body]
    if not isinstance(body, Mapping) or not body:
        raise ValueError(f"a biped body is a preset ({', '.join(PRESETS)}) or a dict of {{field: (low, high)}} "
                         f"over {', '.join(FIELDS)}; got {body!r}")
    for field in body:
        if field not in FIELDS:
            raise ValueError(f"biped body field {field!r}: choose among {', '.join(FIELDS)}"
                             f"{closest_hint(str(field), FIELDS)}")
    names = tuple(field for field in FIELDS if field in body)
    low, high = np.ones(len(names)), np.ones(len(names))
    for index, field in enumerate(names):
        bounds = body[field]
        try:
            low[index], high[index] = (float(value) for value in bounds)
        except (TypeError, ValueError):
            raise ValueError(f"biped body field {field!r}: bounds must be two numbers (low, high), got "
                             f"{bounds!r}") from None
        if not 0 < low[index] <= high[index]:
            raise ValueError(f"biped body field {field!r}: bounds must satisfy 0 < low <= high (scale factors of "
                             f"the stock size), got ({low[index]:g}, {high[index]:g})")
    return names, low, high


def all_fields(names: tuple[str, ...], scales) -> np.ndarray:
    """Scale factors ``[..., len(names)]`` of the fields ``names`` as all eight :data:`FIELDS` ``[..., 8]``
    (1 for the others): what the environment's reset takes."""
    scales = np.asarray(scales, np.float64)
    out = np.ones(scales.shape[:-1] + (len(FIELDS),))
    out[..., [FIELDS.index(name) for name in names]] = scales
    return out


def scale_factors(genome, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """The scale factors of genomes ``[..., fields]`` (host arrays): ``low + (high - low) * sigmoid(x)``."""
    genome = np.asarray(genome, np.float64)
    return low + (high - low) / (1.0 + np.exp(-genome))


def initial_genome(low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """The genome ``[fields]`` of the stock body (scale 1) under ``low + (high - low) * sigmoid(x)``, kept 5 %
    inside bounds that exclude 1, float32 (the brax bodies' start too)."""
    span = high - low
    inside = np.where(span > 0, (1.0 - low) / np.where(span > 0, span, 1.0), 0.5)
    inside = np.clip(inside, 0.05, 0.95)
    return np.log(inside / (1.0 - inside)).astype(np.float32)
