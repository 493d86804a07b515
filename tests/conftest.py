"""One persistent XLA compilation cache for the whole test run.

Many tests compile the same programs: the same small brax task and policy built by several test modules, and
every `evojax-rl` or experiment script started as a subprocess compiling its generation afresh. JAX's
persistent cache is keyed by the program itself, not by the Python function that traced it, so a program
compiled once in the run is read back by every later process and test that builds it again. The directory
is made once by the process that starts pytest and reaches the xdist workers and the subprocesses through
the environment; it is removed at the end. A cache dir set from outside (JAX_COMPILATION_CACHE_DIR) is used
as it is and kept.

The test programs are small (a few candidates, short episodes), so XLA's compile time is most of the suite's
time and their run time almost none: the LLVM backend is asked for its cheap optimisation level, which compiles
about a quarter faster. The flags reach the xdist workers and subprocesses through XLA_FLAGS, after any flags
set from outside. Results are the same programs' (a lower level changes no operation's semantics); the
benchmarks in experiments/ run at XLA's default level.
"""

from __future__ import annotations

import os
import shutil
import sys
import tempfile

FAST_COMPILE_FLAGS = ("--xla_backend_optimization_level=0 --xla_llvm_disable_expensive_passes=true "
                      "--xla_cpu_use_fusion_emitters=false")

_VARIABLES = {
    # Every program: with the cheap flags below many compile in 0.5-0.9 s, still more than reading them back
    # (the runner and gymnasium modules took ~10 % less with this at 0 than at 1 s).
    "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0",
    "JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES": "0",
}


def pytest_configure(config):
    if "JAX_COMPILATION_CACHE_DIR" in os.environ:     # set from outside, or by the process that started this worker
        return
    config._evojax_rl_cache = tempfile.mkdtemp(prefix="evojax_rl_jax_cache_")
    os.environ["JAX_COMPILATION_CACHE_DIR"] = config._evojax_rl_cache
    for name, value in _VARIABLES.items():
        os.environ.setdefault(name, value)
    os.environ["XLA_FLAGS"] = " ".join(filter(None, [os.environ.get("XLA_FLAGS"), FAST_COMPILE_FLAGS]))
    if "jax" in sys.modules:      # imported before this hook (a plugin): its config read the environment already
        import jax

        jax.config.update("jax_compilation_cache_dir", config._evojax_rl_cache)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
        jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)


def pytest_unconfigure(config):
    path = getattr(config, "_evojax_rl_cache", None)
    if path is not None:
        shutil.rmtree(path, ignore_errors=True)
