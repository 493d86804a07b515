"""``python -m evojax_rl`` runs the same command line as ``evojax-rl``."""

import sys

from evojax_rl import _starting

with _starting.guard(command_line=True):     # Ctrl-C while the command line's own modules import
    from evojax_rl.cli import main

sys.exit(main())
