"""``python -m swarmfield``: the same as the ``swarmfield`` command."""

import sys

from .cli import main

sys.exit(main())
