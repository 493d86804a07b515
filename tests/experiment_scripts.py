"""The scripts of experiments/ as modules, loaded once per test process, for tests that call their ``main`` (or
a piece of it) in the test process instead of starting the script."""

from __future__ import annotations

import functools
import importlib.util
import pathlib

EXPERIMENTS = pathlib.Path(__file__).resolve().parents[1] / "experiments"


@functools.cache
def load(name: str):
    """``experiments/<name>.py`` as a module (the same module object on every call)."""
    spec = importlib.util.spec_from_file_location(name, EXPERIMENTS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
