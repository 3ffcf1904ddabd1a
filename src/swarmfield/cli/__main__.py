"""``python -m swarmfield.cli``: :func:`swarmfield.cli.main.main`."""

import sys

from swarmfield.cli import main

sys.exit(main(exiting=True))
