"""Collectives inside the loops of a compiled XLA program (its HLO text), for the tests of sharded programs."""

from __future__ import annotations

import re

COLLECTIVES = ("all-reduce", "all-gather", "reduce-scatter", "all-to-all", "collective-permute")
_HEADER = re.compile(r"^(?:ENTRY )?(%[\w.\-]+) ")
_LOOP = re.compile(r"\bwhile\(.*?condition=(%[\w.\-]+), body=(%[\w.\-]+)")
_CALLED = re.compile(r"(?:to_apply|calls|body|condition|branch_computations|true_computation|false_computation)="
                     r"\{?((?:%[\w.\-]+(?:, )?)+)\}?")


def collectives_in_loops(hlo: str) -> int:
    """How many collective instructions run inside a while loop (its condition, its body, or anything they
    call), over every loop of the compiled program ``hlo`` (``jax.jit(f).lower(...).compile().as_text()``)."""
    computations, name = {}, None
    for line in hlo.splitlines():
        header = _HEADER.match(line)
        if header and line.rstrip().endswith("{"):
            name = header.group(1)
            computations[name] = []
        elif name is not None:
            computations[name].append(line)
    inside, waiting = set(), [name for loop in _LOOP.finditer(hlo) for name in loop.groups()]
    while waiting:
        current = waiting.pop()
        if current in inside or current not in computations:
            continue
        inside.add(current)
        for line in computations[current]:
            for called in _CALLED.finditer(line):
                waiting += [part.strip() for part in called.group(1).split(",")]
    return sum(1 for current in inside for line in computations[current]
               if any(f" {op}(" in line or f" {op}-start(" in line for op in COLLECTIVES))
