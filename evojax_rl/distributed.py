"""Runs that span processes (and hosts): JAX's distributed runtime under :func:`evojax_rl.evolve` and the runner.

Every process runs the same program on its own devices. After :func:`initialize`, ``jax.devices()`` lists the
devices of every process, and :func:`evojax_rl.evolve.make_generation`'s mesh shards the population over all
of them: each process steps its share of the episodes, the fitness is gathered through the runtime's
collectives (NCCL on GPUs, gloo over TCP on CPUs) and every process applies the same solver update to its
replicated copy of the state. Nothing else changes: the keys derive from the seed and the generation, so the
metrics equal those of one process with the same total device count, up to float reassociation.

Who does what in a run (:func:`evojax_rl.runner.train`, ``evojax-rl train --distributed``):

- only process 0 (:func:`is_main`) writes the run directory: config.json, metrics, TensorBoard, checkpoints,
  and prints progress;
- on ``--resume`` every process reads the same checkpoint, so the run directory must be on a file system
  that every process sees (a cluster's shared home or scratch);
- a SIGINT/SIGTERM on any process stops all of them after the running chunk's checkpoint: after every chunk
  the processes agree (:func:`first_signal`, one small collective) on whether any of them was signalled;
- a process that dies ends the others: a collective with a dead peer fails (the runner then raises
  :class:`ProcessLost`, naming the last checkpoint), and the runtime's heartbeat ends any process still
  waiting, within ``heartbeat_timeout_s`` (JAX's default: 100 s).

What must be equal across processes: the code version, the config (flags, ``--config`` file) and the
``--cpu-devices`` count; the processes check nothing of it themselves (a mismatch shows as a hang or a
collective error), so launch them from one script.

Launch variables, read by :func:`initialize` (the first complete set found):

- ``JAX_COORDINATOR_ADDRESS`` (``host:port`` that process 0 listens on), ``JAX_NUM_PROCESSES``,
  ``JAX_PROCESS_ID``: any launcher;
- a SLURM job step (``srun``: ``SLURM_JOB_ID``, ``SLURM_NTASKS``, ``SLURM_PROCID``, ...) or Open MPI's
  ``mpirun`` (``OMPI_COMM_WORLD_SIZE``, ...): JAX's own cluster detection fills in whatever is unset;
- ``EVOJAX_RL_HEARTBEAT_TIMEOUT_S``: seconds without a heartbeat after which the runtime declares a process
  dead (default: JAX's, 100).
"""

from __future__ import annotations

import os
from typing import Any, Mapping, NamedTuple

import jax
import numpy as np

__all__ = ["Launch", "ProcessLost", "launch_from_environment", "initialize", "is_initialized", "is_main",
           "process_count", "first_signal", "is_peer_failure", "replicated"]

ADDRESS, COUNT, PROCESS_ID = "JAX_COORDINATOR_ADDRESS", "JAX_NUM_PROCESSES", "JAX_PROCESS_ID"
HEARTBEAT = "EVOJAX_RL_HEARTBEAT_TIMEOUT_S"
# Variables whose presence means a launcher JAX detects by itself (jax._src.clusters): SLURM and Open MPI.
CLUSTERS = {"SLURM_JOB_ID": "slurm", "OMPI_COMM_WORLD_SIZE": "open mpi"}


class Launch(NamedTuple):
    """Where a process stands in its run, as the environment (or the arguments) gave it. ``None`` fields are
    left to JAX's cluster detection (``source`` names the cluster)."""

    coordinator_address: str | None
    num_processes: int | None
    process_id: int | None
    source: str                 # "environment", "arguments", "slurm" or "open mpi"


class ProcessLost(RuntimeError):
    """Another process of a multi-process run died or stopped answering; ``generation`` is what the last
    checkpoint holds (None: no checkpoint was written)."""

    def __init__(self, message: str, generation: int | None = None):
        super().__init__(message)
        self.generation = generation


def _integer(environ: Mapping[str, str], name: str, minimum: int) -> int:
    text = environ[name]
    try:
        value = int(text)
    except ValueError:
        raise ValueError(f"{name} must be an int >= {minimum}, got {text!r}") from None
    if value < minimum:
        raise ValueError(f"{name} must be an int >= {minimum}, got {value}")
    return value


def launch_from_environment(environ: Mapping[str, str] | None = None) -> Launch:
    """The launch this process's environment describes (see the module docstring); ValueError naming the
    missing or malformed variables otherwise."""
    environ = os.environ if environ is None else environ
    ours = [name for name in (ADDRESS, COUNT, PROCESS_ID) if environ.get(name)]
    cluster = next((source for name, source in CLUSTERS.items() if environ.get(name)), None)
    if len(ours) == 3 or (ours and cluster is None):
        missing = [name for name in (ADDRESS, COUNT, PROCESS_ID) if name not in ours]
        if missing:
            raise ValueError(f"a multi-process run needs {', '.join((ADDRESS, COUNT, PROCESS_ID))}; "
                             f"{', '.join(ours)} {'is' if len(ours) == 1 else 'are'} set, {', '.join(missing)} "
                             f"{'is' if len(missing) == 1 else 'are'} not")
        address = environ[ADDRESS]
        host, _, port = address.rpartition(":")
        if not host or not port.isdigit():
            raise ValueError(f"{ADDRESS} must be host:port (process 0's address and a free port, e.g. "
                             f"10.0.0.1:29500), got {address!r}")
        count = _integer(environ, COUNT, 1)
        index = _integer(environ, PROCESS_ID, 0)
        if index >= count:
            raise ValueError(f"{PROCESS_ID} must be in [0, {COUNT}) = [0, {count}), got {index}")
        return Launch(address, count, index, "environment")
    if cluster is not None:
        return Launch(environ.get(ADDRESS) or None, None, None, cluster)
    raise ValueError(f"a multi-process run needs {ADDRESS} (host:port of process 0), {COUNT} and {PROCESS_ID} in "
                     "every process's environment, or a SLURM (srun) or Open MPI (mpirun) launch; none is set")


def _heartbeat(environ: Mapping[str, str]) -> int | None:
    return _integer(environ, HEARTBEAT, 1) if environ.get(HEARTBEAT) else None


def initialize(coordinator_address: str | None = None, num_processes: int | None = None,
               process_id: int | None = None, *, heartbeat_timeout_s: int | None = None,
               initialization_timeout_s: int = 300) -> Launch:
    """Joins this process to its run: ``jax.distributed.initialize`` with the launch from the arguments or,
    where they are left out, :func:`launch_from_environment`; CPU collectives through gloo.

    Call it in every process, after :func:`evojax_rl.cpu.split` (if used) and before any JAX computation.

    Args:
      coordinator_address: ``host:port`` of process 0. Default: ``JAX_COORDINATOR_ADDRESS`` or the cluster's.
      num_processes: processes in the run. Default ``JAX_NUM_PROCESSES`` or the cluster's.
      process_id: this process's index in ``[0, num_processes)``. Default ``JAX_PROCESS_ID`` or the cluster's.
      heartbeat_timeout_s: seconds without a heartbeat before a process counts as dead. Default
        ``EVOJAX_RL_HEARTBEAT_TIMEOUT_S`` or JAX's (100).
      initialization_timeout_s: how long to wait for every process to join (default 300).

    Returns the :class:`Launch` used. Raises ValueError for a missing or malformed launch, RuntimeError when
    JAX already runs in this process or the runtime is initialised already.
    """
    given = (coordinator_address, num_processes, process_id)
    if all(value is not None for value in given):
        if isinstance(num_processes, bool) or not isinstance(num_processes, int) or num_processes < 1:
            raise ValueError(f"num_processes must be an int >= 1, got {num_processes!r}")
        if isinstance(process_id, bool) or not isinstance(process_id, int) or not 0 <= process_id < num_processes:
            raise ValueError(f"process_id must be an int in [0, {num_processes}), got {process_id!r}")
        launch = Launch(coordinator_address, num_processes, process_id, "arguments")
    elif any(value is not None for value in given):
        raise ValueError("give coordinator_address, num_processes and process_id together, or none of them (then "
                         f"{ADDRESS}, {COUNT} and {PROCESS_ID} or the cluster's variables say)")
    else:
        launch = launch_from_environment()
    if is_initialized():
        raise RuntimeError("evojax_rl.distributed.initialize: the distributed runtime is initialised already in "
                           "this process (call it once)")
    if _backends_started():
        raise RuntimeError("evojax_rl.distributed.initialize must run before the first JAX computation of the "
                           "process (call it right after the imports and evojax_rl.cpu.split)")
    heartbeat = heartbeat_timeout_s if heartbeat_timeout_s is not None else _heartbeat(os.environ)
    # gloo is JAX's default on CPU today; set it so that a changed default cannot leave a CPU run without
    # cross-process collectives.
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    # JAX's preemption service takes SIGTERM over in C++ (its notifier replaces the Python handler that
    # runner.StopRequest installed), after which a SIGTERM no longer reaches the runner's agreement after each
    # chunk; the runner already does what the service is for, for SIGINT as well.
    jax.config.update("jax_enable_preemption_service", False)
    options = {"initialization_timeout": initialization_timeout_s}
    if heartbeat is not None:
        options["heartbeat_timeout_seconds"] = heartbeat
    jax.distributed.initialize(launch.coordinator_address, launch.num_processes, launch.process_id, **options)
    return launch


def _backends_started() -> bool:
    from jax._src import xla_bridge

    return bool(getattr(xla_bridge, "_backends", None))


def is_initialized() -> bool:
    """Whether this process joined a multi-process run (:func:`initialize`)."""
    from jax._src import distributed

    return distributed.global_state.client is not None


def process_count() -> int:
    """Processes in the run (1 without :func:`initialize`)."""
    return jax.process_count()


def is_main() -> bool:
    """Whether this is process 0, the one that writes the run directory and prints progress."""
    return jax.process_index() == 0


def first_signal(signal_number: int | None) -> tuple[int, int] | None:
    """Agrees across processes on a stop: every process passes the signal it noted (None for none) and all get
    the same answer, ``(process index, signal number)`` of the lowest-numbered process that was signalled, or
    None. One process: no collective. A collective: every process must call it at the same point."""
    if process_count() == 1:
        return None if signal_number is None else (0, int(signal_number))
    from jax.experimental import multihost_utils

    gathered = np.asarray(multihost_utils.process_allgather(np.int32(signal_number or 0)))
    signalled = np.flatnonzero(gathered.ravel())
    return None if signalled.size == 0 else (int(signalled[0]), int(gathered.ravel()[signalled[0]]))


# What the runtime's errors say when a peer is gone: gloo's closed connection, the coordination service's missed
# heartbeats, an RPC to a dead process. (A collective's failure comes as ValueError or JaxRuntimeError.)
PEER_FAILURES = ("gloo", "connection closed by peer", "connection reset by peer", "heartbeat", "coordination service",
                 "unavailable:", "deadline_exceeded", "nccl")


def is_peer_failure(error: BaseException) -> bool:
    """Whether ``error`` (raised by a computation of a multi-process run) says that another process is gone."""
    if not isinstance(error, (ValueError, RuntimeError)) or process_count() == 1:
        return False
    text = str(error).lower()
    return any(marker in text for marker in PEER_FAILURES)


def replicated(tree: Any, sharding: jax.sharding.Sharding) -> Any:
    """``tree`` (host or single-device arrays, the same values in every process, e.g. a loaded checkpoint)
    placed on ``sharding`` (a replicated sharding over the run's devices): ``jax.device_put`` in one process;
    across processes each one fills its own devices, since none can write another's."""
    if process_count() == 1:
        return jax.device_put(tree, sharding)

    def place(leaf):
        values = np.asarray(leaf)
        return jax.make_array_from_callback(values.shape, sharding, lambda index: values[index])

    return jax.tree_util.tree_map(place, tree)
