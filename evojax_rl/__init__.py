"""evojax_rl: neuroevolution in JAX — pure-function solvers over pytrees, compiled generations on physics.

Subpackages and modules:
  - :mod:`evojax_rl.solvers`: OpenAI-ES, PEPG, CMA-ES, sep-CMA-ES, simple GA, ARS, (1+1)-ES, SNES.
  - :mod:`evojax_rl.shaping`: fitness shaping transforms (centered ranks, z-score, ...), composable.
  - :mod:`evojax_rl.functions`: benchmark objectives (sphere, rastrigin, ...), shifted and rotated.
  - :mod:`evojax_rl.tasks`, :mod:`evojax_rl.policies`: environments and networks as pure functions.
  - :func:`evojax_rl.evolve`: the compiled ask -> rollouts -> tell generation, seeds and devices.
  - :mod:`evojax_rl.cpu`: split the host CPU into one JAX device per core (call before any JAX work).
  - :func:`evojax_rl.load`: a trained policy from a run directory, ready to act.
"""

from evojax_rl import _starting

# Ctrl-C during these imports (seconds: JAX): the command line starting answers with one line and exit code
# 130 (evojax_rl._starting says how it knows, and why not through KeyboardInterrupt); an importing script is
# left as it is.
with _starting.guard():
    from evojax_rl import cpu, functions, policies, shaping, solvers, tasks
    from evojax_rl.evolve import Result, evolve, make_generation
    from evojax_rl.solvers import Solver
    from evojax_rl.trained import Trained, load

__version__ = "0.1.0"

__all__ = ["cpu", "functions", "policies", "shaping", "solvers", "tasks", "evolve", "make_generation", "Result",
           "Solver", "Trained", "load", "__version__"]
