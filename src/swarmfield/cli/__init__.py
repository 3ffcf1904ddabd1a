"""The ``swarmfield`` command. It parses arguments and calls the library; no logic lives here.

Each command imports what it needs when it runs (the imports marked ``# lazy``), so that
``swarmfield --help`` and a bad option answer at once. Any bad input ends with one line on
stderr, ``swarmfield: error: FIELD: PROBLEM``, and exit code 2.

One module per command group (run, reproduction, compare, bench, mavlink, agents, files, studies,
scenarios), each only parsing and calling the library; :mod:`swarmfield.cli.app` holds what they
share and :mod:`swarmfield.cli.main` the entry point.
"""

# each module registers its commands on the app when imported: this order is the order of --help
# isort: off
from swarmfield.cli import run  # noqa: F401
from swarmfield.cli import reproduction  # noqa: F401
from swarmfield.cli import compare  # noqa: F401
from swarmfield.cli import bench  # noqa: F401
from swarmfield.cli import mavlink  # noqa: F401
from swarmfield.cli import agents  # noqa: F401
from swarmfield.cli import files  # noqa: F401
from swarmfield.cli import studies  # noqa: F401
from swarmfield.cli import scenarios  # noqa: F401

# isort: on
from swarmfield.cli.main import main

__all__ = ["main"]
