"""``python -m swarmfield``: the same as the ``swarmfield`` command."""

import sys

from swarmfield.cli import main

sys.exit(main())
