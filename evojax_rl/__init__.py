"""evojax_rl: neuroevolution in JAX — pure-function solvers over pytrees, compiled generations.

Subpackages and modules:
  - :mod:`evojax_rl.solvers`: OpenAI-ES, PEPG, CMA-ES, sep-CMA-ES, simple GA, ARS, (1+1)-ES, SNES.
  - :mod:`evojax_rl.shaping`: fitness shaping transforms (centered ranks, z-score, ...), composable.
  - :mod:`evojax_rl.functions`: benchmark objectives (sphere, rastrigin, ...), shifted and rotated.
"""

from evojax_rl import functions, shaping, solvers
from evojax_rl.solvers import Solver

__version__ = "0.1.0"

__all__ = ["functions", "shaping", "solvers", "Solver", "__version__"]
