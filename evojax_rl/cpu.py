"""Use every CPU core: split the host CPU into several JAX devices, so the population shards over the cores.

JAX gives a CPU one device, and XLA runs a brax generation on it mostly one operation at a time; split into
one device per core, each core steps its share of the population (the sharding that
:func:`evojax_rl.evolve.make_generation` applies over any set of devices), which experiments/RESULTS.md
measures; more devices than cores are slower again. The results equal the one-device run up to float
reassociation.

The split must happen before JAX starts its backends, i.e. before the first JAX computation of the
process::

    import evojax_rl
    evojax_rl.cpu.split()          # as many CPU devices as usable cores; call right after the imports
    ...                            # evolve(...) now shards the population over them

``evojax-rl train --cpu-devices N`` (or ``auto``: the most cores that divide the population) does this
itself. On a machine with a GPU the split changes nothing: ``jax.devices()`` lists the GPUs.

Known deadlock (jax/jaxlib 0.10.2; jaxlib 0.11 runs the loop inline): JAX's batched LAPACK kernels on CPU
split a large batch into tasks on the intra-op thread pool and block until they finish. With several CPU
devices the device executions themselves occupy that pool, so when two devices reach such a kernel at once
nobody is left to run the tasks and the program hangs at 0 % CPU. MJX factorises with a batched Cholesky: ant
on MJX hung with 256 and 512 episodes per device, humanoid with 128 (gdb: both threads in
``lapack_spotrf_ffi`` -> ``ParallelBatchMap`` -> ``BlockingCounter::Wait``). So an MJX task traced for several
CPU devices routes MJX's ``cho_factor`` / ``cho_solve`` to a pure-JAX Cholesky
(:mod:`evojax_rl.tasks.cholesky`). Other batched LAPACK
calls are not rerouted: e.g. CMA-ES's eigendecomposition with many seeds vmapped may share the mechanism (not
seen, not checked). So the split stays opt-in.
"""

from __future__ import annotations

import os

import jax

__all__ = ["usable_cores", "devices_for", "split", "forced_by_xla_flags"]


def usable_cores() -> int:
    """Cores this process may run on (its CPU affinity where the OS reports one, else ``os.cpu_count()``)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # macOS, Windows
        return max(1, os.cpu_count() or 1)


def devices_for(pop_size: int, cores: int | None = None) -> int:
    """The most devices, at most ``cores`` (default: :func:`usable_cores`), that divide ``pop_size``.

    The population shards evenly or not at all, so pop 30 on 4 cores gives 3 devices and a prime pop gives 1.
    """
    if isinstance(pop_size, bool) or not isinstance(pop_size, int) or pop_size < 1:
        raise ValueError(f"pop_size must be an int >= 1, got {pop_size!r}")
    cores = usable_cores() if cores is None else cores
    if isinstance(cores, bool) or not isinstance(cores, int) or cores < 1:
        raise ValueError(f"cores must be an int >= 1, got {cores!r}")
    return max(count for count in range(1, min(cores, pop_size) + 1) if pop_size % count == 0)


def forced_by_xla_flags() -> bool:
    """True when ``XLA_FLAGS`` already sets ``--xla_force_host_platform_device_count`` (then it decides)."""
    return "xla_force_host_platform_device_count" in os.environ.get("XLA_FLAGS", "")


def split(devices: int | None = None) -> int:
    """Makes JAX's CPU platform ``devices`` devices (default: :func:`usable_cores`); returns the count.

    Must run before the first JAX computation of the process; afterwards raises ``RuntimeError`` saying so.
    Leaves the CPU alone (and returns the forced count) when ``XLA_FLAGS`` sets
    ``--xla_force_host_platform_device_count``. Every population run on the CPU afterwards must be divisible
    by the count (:func:`devices_for` picks one that divides a given population).
    """
    if forced_by_xla_flags():
        flag = [part for part in os.environ["XLA_FLAGS"].split() if "xla_force_host_platform_device_count" in part]
        return int(flag[-1].split("=", 1)[1])
    devices = usable_cores() if devices is None else devices
    if isinstance(devices, bool) or not isinstance(devices, int) or devices < 1:
        raise ValueError(f"devices must be an int >= 1, got {devices!r}")
    if jax.config.jax_num_cpu_devices == devices:
        return devices
    try:
        jax.config.update("jax_num_cpu_devices", devices)
    except RuntimeError:
        if len(jax.devices("cpu")) == devices:   # already so (e.g. split(1) after JAX started): nothing to do
            return devices
        raise RuntimeError(
            f"evojax_rl.cpu.split({devices}) must run before the first JAX computation of the process (JAX's "
            "backends are already running); call it right after the imports") from None
    return devices
