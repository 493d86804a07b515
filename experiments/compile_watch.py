"""Which JAX traces and compilations happen inside a region of code: the guard of the benchmarks' timings.

A timing that contains a trace or a compilation measures the compiler, not a generation. A jitted function
retraces when its arguments' types change between calls (evosax's generation does on its second call: the
first call's output carry has strong dtypes where the initial carry had weak ones), and nothing in the
timed loop itself shows it. JAX reports every trace (``/jax/core/compile/jaxpr_trace_duration``) and every
backend compilation (``/jax/core/compile/backend_compile_duration``) through :mod:`jax.monitoring`; this
module listens to those events and hands them to whichever :func:`watch` is open::

    with watch() as seen:
        out = step(carry, key)
    if seen: ...                      # [(event, function name), ...] recorded inside the region

    with no_compile("ours, timed generation 2"):
        out = step(carry, key)        # raises CompiledInTimedRegion if anything traced or compiled

The listener is registered once per process, on the first :func:`watch`; outside any region it records
nothing.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import jax

TRACE_EVENT = "/jax/core/compile/jaxpr_trace_duration"
COMPILE_EVENT = "/jax/core/compile/backend_compile_duration"
EVENTS = (TRACE_EVENT, COMPILE_EVENT)

_open: list[list[tuple[str, str]]] = []   # the recording lists of the regions open now, innermost last
_registered = False


class CompiledInTimedRegion(RuntimeError):
    """A region that must not trace or compile did (its message names the region and the functions)."""


def _listener(event: str, duration: float, **kwargs) -> None:
    if event in EVENTS and _open:
        name = str(kwargs.get("fun_name", "?"))
        for seen in _open:
            seen.append((event.rsplit("/", 1)[-1], name))


def _register() -> None:
    global _registered
    if not _registered:
        jax.monitoring.register_event_duration_secs_listener(_listener)
        _registered = True


@contextlib.contextmanager
def watch() -> Iterator[list[tuple[str, str]]]:
    """Yields a list that fills with ``(event, function name)`` for every trace and compilation in the block.

    ``event`` is ``"jaxpr_trace_duration"`` or ``"backend_compile_duration"``. Regions may nest; each sees
    the events of its own span.
    """
    _register()
    seen: list[tuple[str, str]] = []
    _open.append(seen)
    try:
        yield seen
    finally:
        _open.remove(seen)


def describe(seen: list[tuple[str, str]]) -> str:
    """``"2 traces, 1 compilation: gen, jit(gen)"`` for a recorded list (empty string when nothing)."""
    if not seen:
        return ""
    traces = sum(event == TRACE_EVENT.rsplit("/", 1)[-1] for event, _ in seen)
    compiles = len(seen) - traces
    names = ", ".join(dict.fromkeys(name for _, name in seen))
    return (f"{traces} trace{'s' * (traces != 1)}, {compiles} compilation{'s' * (compiles != 1)}: {names}")


@contextlib.contextmanager
def no_compile(region: str) -> Iterator[list[tuple[str, str]]]:
    """Like :func:`watch`, then raises :class:`CompiledInTimedRegion` naming ``region`` if anything was
    traced or compiled inside (the block's own exception, if any, goes first)."""
    with watch() as seen:
        yield seen
    if seen:
        raise CompiledInTimedRegion(f"{region}: JAX traced or compiled inside the timed region "
                                    f"({describe(seen)}); the timing would include a compile")
