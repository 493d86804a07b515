"""``python -m evojax_rl`` runs the same command line as ``evojax-rl``."""

import sys

from evojax_rl.cli import main

sys.exit(main())
