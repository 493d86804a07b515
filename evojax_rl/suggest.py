"""The "did you mean" hint that every name-checking error in the library appends."""

from __future__ import annotations

import difflib
from typing import Any, Iterable


def closest_hint(value: Any, allowed: Iterable[Any], *, cutoff: float = 0.6) -> str:
    """``"; did you mean 'x'?"`` for the allowed name closest to ``value``, or ``""`` if none is close."""
    close = difflib.get_close_matches(str(value), [str(a) for a in allowed], n=1, cutoff=cutoff)
    return f"; did you mean {close[0]!r}?" if close else ""
