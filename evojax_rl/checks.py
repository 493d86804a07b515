"""Argument validation shared by every layer: plain functions on static (Python) values, run before tracing.

Each check returns the value in its canonical type or raises ``ValueError`` whose message names the argument
(``name``: a Python argument, a config key or a command-line flag, whichever the caller's user typed) and
what is allowed. ``bool`` is never accepted where a number is asked for (``True`` is an ``int`` in Python,
but a config that says ``pop_size = true`` is a mistake).

:func:`setting` declares one field of a configuration dataclass (a run's or a rollout's) with its help text
and its check, so that keys, defaults, help, validation and the command-line flags derive from one line.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from typing import Any, Callable, Iterable

from evojax_rl.suggest import closest_hint

Check = Callable[[Any, str], Any]


def integer(value, name: str, *, minimum: int | None = None, optional: bool = False, absent: str = "") -> int | None:
    """``value`` as an int (``None`` passes when ``optional``); else ``"{name} must be an int >= {minimum}"``.

    ``absent`` says what ``None`` means, for the message of an optional value (e.g. ``"automatic"``)."""
    if value is None and optional:
        return None
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or (minimum is not None
                                                                            and value < minimum):
        bound = "" if minimum is None else f" >= {minimum}"
        note = f" (or absent for {absent})" if optional and absent else (" or None" if optional else "")
        raise ValueError(f"{name} must be an int{bound}{note}, got {value!r}")
    return int(value)


def positive_int(value, name: str) -> int:
    """``value`` as an int if it is one and >= 1; else ``"{name} must be a positive int"`` (sizes and counts of
    the lower layers: observation and action sizes, hidden units, episode lengths)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 1:
        raise ValueError(f"{name} must be a positive int, got {value!r}")
    return int(value)


def number(value, name: str, *, low: float | None = None, high: float | None = None, include_low: bool = True,
           include_high: bool = True, optional: bool = False, absent: str = "", what: str = "") -> float | None:
    """``value`` as a finite float within the bounds given (``None`` passes when ``optional``).

    The message reads ``"{name} must be a finite number{what}..."``; ``what`` explains the value in words,
    ``absent`` what ``None`` means for an optional value."""
    if value is None and optional:
        return None
    ok = not isinstance(value, bool) and isinstance(value, numbers.Real) and math.isfinite(value)
    if ok:
        ok = ((low is None or (value >= low if include_low else value > low))
              and (high is None or (value <= high if include_high else value < high)))
    if not ok:
        if low is not None and high is not None:
            interval = ("[" if include_low else "(") + f"{low:g}, {high:g}" + ("]" if include_high else ")")
            raise ValueError(f"{name} must lie in {interval}{what}, got {value!r}")
        bound = ""
        if low is not None:
            bound = f" {'>=' if include_low else '>'} {low:g}"
        elif high is not None:
            bound = f" {'<=' if include_high else '<'} {high:g}"
        note = f" (or absent for {absent})" if optional and absent else (" or None" if optional else "")
        raise ValueError(f"{name} must be a finite number{bound}{what}{note}, got {value!r}")
    return float(value)


def boolean(value, name: str, *, optional: bool = False, absent: str = "") -> bool | None:
    """``value`` if it is ``True`` or ``False`` (or ``None`` when ``optional``); else ``"{name} must be true or
    false"``, with what absence means when ``absent`` says it."""
    if isinstance(value, bool) or (optional and value is None):
        return value
    raise ValueError(f"{name} must be true or false{f' (or absent for {absent})' if absent else ''}, got {value!r}")


def choice(value, name: str, allowed: Iterable[str], *, cutoff: float = 0.6) -> str:
    """``value`` if it is one of ``allowed``; else the allowed names and the closest one."""
    allowed = tuple(allowed)
    if isinstance(value, str) and value in allowed:
        return value
    raise ValueError(f"{name} must be one of {allowed}, got {value!r}{closest_hint(value, allowed, cutoff=cutoff)}")


def int_list(value, name: str, *, minimum: int = 1) -> tuple[int, ...]:
    """A list (or tuple) of ints >= ``minimum`` as a tuple; a bare int is a list of one."""
    if isinstance(value, numbers.Integral) and not isinstance(value, bool):
        value = [value]
    if not isinstance(value, (list, tuple)) or not all(
            isinstance(v, numbers.Integral) and not isinstance(v, bool) and v >= minimum for v in value):
        kind = "positive ints" if minimum == 1 else f"ints >= {minimum}"
        raise ValueError(f"{name} must be a list of {kind}, got {value!r}")
    return tuple(int(v) for v in value)


def setting(default: Any, help: str, check: Check | None = None, *, identity: bool = True,
            flag: str | None = None) -> Any:
    """A configuration dataclass field: its default, its ``--help`` text and its check.

    Args:
      default: the value when the key is absent (a list or dict default is copied for each instance).
      help: one line for ``--help`` and the docs; the CLI appends the default.
      check: ``check(value, name) -> value``, e.g. ``lambda v, n: integer(v, n, minimum=1)``; it runs on every
        value from Python, a config file or a flag, with ``name`` the key or the flag the user wrote.
      identity: whether the key decides a run's numbers (and so its checkpoint fingerprint); memory and
        length settings (seeds per call, the generation total) do not.
      flag: the command-line flag's spelling when it is not ``--`` plus the key with dashes; ``""`` for a key
        with no flag (a table such as ``solver_options``, set with ``--set``).
    """
    metadata = {"help": help, "check": check, "identity": identity, "flag": flag}
    if isinstance(default, (list, dict)):
        return dataclasses.field(default_factory=lambda: type(default)(default), metadata=metadata)
    return dataclasses.field(default=default, metadata=metadata)


def check_fields(instance) -> None:
    """Runs every field's check on a (frozen) configuration dataclass, naming the field; stores the results."""
    for field in dataclasses.fields(instance):
        check = field.metadata.get("check")
        if check is not None:
            object.__setattr__(instance, field.name, check(getattr(instance, field.name), field.name))
