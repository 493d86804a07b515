"""A task of your own on the command line: ``--task MODULE:CALLABLE`` (e.g. ``--task my_tasks:make_task``).

``MODULE`` is a dotted module path importable from the working directory or ``sys.path`` (the working
directory is searched first, also for the ``evojax-rl`` script, whose own ``sys.path`` lacks it); ``CALLABLE``
names a function (or any callable, dotted for an attribute of an attribute) in it that takes no arguments and
returns a :class:`~evojax_rl.tasks.base.Task`. The spec is what the run's config.json records, so a resumed
run, ``eval``, ``render`` and ``report`` import it again: keep the module where it can be found.
"""

from __future__ import annotations

import importlib
import os
import re
import sys

from evojax_rl.suggest import closest_hint
from evojax_rl.tasks.base import Task

# The families that own a prefix (tasks.make): ``gymnasium:CartPole-v1`` is never a module spec.
RESERVED_PREFIXES = ("brax", "function", "classification", "gymnasium", "gymnax")
_SPEC = re.compile(r"^[A-Za-z_]\w*(\.[A-Za-z_]\w*)*:[A-Za-z_]\w*(\.[A-Za-z_]\w*)*$")
EXAMPLE = "my_tasks:make_task"


def is_user_task(name: str) -> bool:
    """Whether a task name is a ``MODULE:CALLABLE`` spec (a dotted module, a colon, a dotted attribute; not
    one of the :data:`RESERVED_PREFIXES`)."""
    return isinstance(name, str) and bool(_SPEC.match(name)) and name.split(":", 1)[0] not in RESERVED_PREFIXES


def user_task(spec: str, **kwargs) -> Task:
    """The :class:`Task` that ``MODULE:CALLABLE`` returns, called with ``kwargs`` (none from the command line).

    Raises ValueError naming the spec when the module cannot be found (with a hint where the prefix looks like
    a mistyped task family, e.g. ``gymnasim:``), lacks the attribute, the attribute is not callable or what it
    returns is not a Task. An error raised inside the module or the callable propagates as it is.
    """
    if not is_user_task(spec):
        raise ValueError(f"task {spec!r}: a task of your own is MODULE:CALLABLE, e.g. {EXAMPLE!r} (a dotted module "
                         "importable from the working directory or sys.path, and a callable in it returning a Task)")
    module_name, attribute = spec.split(":", 1)
    module = _import(spec, module_name)
    found = module
    for part in attribute.split("."):
        if not hasattr(found, part):
            public = [name for name in dir(found) if not name.startswith("_")]
            raise ValueError(f"task {spec!r}: {module_name} has no attribute {attribute!r}"
                             f"{closest_hint(part, public)}") from None
        found = getattr(found, part)
    if not callable(found):
        raise ValueError(f"task {spec!r}: {module_name}.{attribute} is not callable (it is of type "
                         f"{type(found).__name__}); name a function that returns a Task")
    task = found(**kwargs)
    if not isinstance(task, Task):
        raise ValueError(f"task {spec!r}: {module_name}.{attribute}() returned an object of type "
                         f"{type(task).__name__}, not an evojax_rl.tasks.Task")
    return task


def _import(spec: str, module_name: str):
    """The module, searched in the working directory first."""
    here = os.getcwd()
    added = here not in sys.path and "" not in sys.path
    if added:
        sys.path.insert(0, here)
    importlib.invalidate_caches()   # a module written just now (or a new working directory) is found
    try:
        return importlib.import_module(module_name)
    except ModuleNotFoundError as error:
        missing = error.name or module_name
        if module_name != missing and not module_name.startswith(missing + "."):
            raise   # the module exists; something it imports does not: the user's own error, as it is
        rest = spec.split(":", 1)[1]   # gymnasim:CartPole-v1 (did you mean gymnasium:CartPole-v1?)
        raise ValueError(f"task {spec!r}: no module named {missing!r} in the working directory or on sys.path "
                         "(MODULE:CALLABLE names an importable module and a callable in it returning a Task)"
                         + closest_hint(spec, [f"{prefix}:{rest}" for prefix in RESERVED_PREFIXES])) from None
    finally:
        if added:
            sys.path.remove(here)
