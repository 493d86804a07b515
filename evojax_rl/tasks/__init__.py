"""Tasks: environments as pure functions (see :mod:`evojax_rl.tasks.base`).

- classic control in pure JAX (:mod:`evojax_rl.tasks.classic`): ``cartpole``, ``cartpole_swingup``,
  ``pendulum``, ``acrobot``, ``mountain_car_continuous``;
- every brax environment on every backend (:func:`evojax_rl.tasks.brax`);
- benchmark functions as one-step tasks (:func:`evojax_rl.tasks.function_task`);
- gymnax environments, when gymnax is installed (:func:`evojax_rl.tasks.gymnax`).

``make(name, **kwargs)`` resolves a classic name, ``"brax:<env>"`` or a bare brax name (``"ant"``), or
``"function:<name>"``.
"""

from __future__ import annotations

from evojax_rl.suggest import closest_hint


from evojax_rl.tasks import classic
from evojax_rl.tasks.base import Task, TaskState
from evojax_rl.tasks.brax import BACKENDS, ENVIRONMENTS as BRAX_ENVIRONMENTS, brax
from evojax_rl.tasks.function import function_task
from evojax_rl.tasks.gymnax_adapter import gymnax

from evojax_rl import functions as _functions


def names() -> tuple[str, ...]:
    """Every name :func:`make` accepts."""
    return (*classic.NAMES, *BRAX_ENVIRONMENTS, *(f"function:{n}" for n in _functions.NAMES))


def make(name: str, **kwargs) -> Task:
    """Builds the task registered under ``name`` with its keyword arguments.

    Classic tasks take ``episode_length``; brax tasks ``backend``, ``episode_length`` and environment
    keyword arguments; function tasks ``dimension``, ``shift`` and ``rotation``.
    """
    if not isinstance(name, str):
        raise TypeError(f"task name must be a string, got {name!r}")
    if name in classic.NAMES:
        return classic.make(name, **kwargs)
    if name.startswith("function:"):
        return function_task(name.split(":", 1)[1], **kwargs)
    brax_name = name.split(":", 1)[1] if name.startswith("brax:") else name
    if brax_name in BRAX_ENVIRONMENTS:
        return brax(brax_name, **kwargs)
    raise ValueError(f"unknown task {name!r}: choose one of {', '.join(names())}{closest_hint(name, names())}")


__all__ = ["Task", "TaskState", "make", "names", "brax", "function_task", "gymnax", "classic", "BACKENDS",
           "BRAX_ENVIRONMENTS"]
