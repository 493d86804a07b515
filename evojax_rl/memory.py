"""Device memory: how much a compiled program needs and how much the device has free.

Used by :func:`evojax_rl.evolve.evolve` to decide whether a seed sweep fits in one vmapped program or must run
in groups of seeds one after the other (the same compiled program for every group).
"""

from __future__ import annotations

import os

import jax

# Fraction of the free memory a program may plan to use: XLA's estimate leaves out the allocator's
# fragmentation and the buffers other programs (the evaluation, the carry itself) hold at the same time.
HEADROOM = 0.8


def program_bytes(compiled) -> int | None:
    """Peak bytes of a compiled program from XLA's memory analysis: arguments + outputs + temporaries,
    minus outputs aliased to arguments. ``None`` where the backend reports no analysis."""
    try:
        analysis = compiled.memory_analysis()
    except (AttributeError, NotImplementedError, jax.errors.JaxRuntimeError):
        return None
    if analysis is None:
        return None
    return int(analysis.argument_size_in_bytes + analysis.output_size_in_bytes + analysis.temp_size_in_bytes
               - analysis.alias_size_in_bytes)


def _host_available_bytes() -> int | None:
    try:
        with open("/proc/meminfo") as file:
            for line in file:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def free_bytes(device=None) -> int | None:
    """Free memory of ``device`` (default: the first device) in bytes, ``None`` if unknown.

    Accelerators: the allocator's limit minus what is in use (``device.memory_stats()``); CPU: the host's
    available memory (``MemAvailable``)."""
    device = jax.devices()[0] if device is None else device
    stats = None
    try:
        stats = device.memory_stats()
    except (AttributeError, NotImplementedError, jax.errors.JaxRuntimeError):
        pass
    if stats and "bytes_limit" in stats:
        return int(stats["bytes_limit"]) - int(stats.get("bytes_in_use", 0))
    if device.platform == "cpu":
        return _host_available_bytes()
    return None


def is_out_of_memory(error: BaseException) -> bool:
    """Whether ``error`` is XLA running out of device memory at run time."""
    text = str(error)
    return isinstance(error, jax.errors.JaxRuntimeError) and (
        "RESOURCE_EXHAUSTED" in text or "out of memory" in text.lower())
