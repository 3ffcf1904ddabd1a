"""``python -m swarmfield`` and the ``swarmfield`` command: :func:`swarmfield.cli.main`.

Importing the command line loads numpy, typer and the package (a second or more on a busy
machine), before :func:`~swarmfield.cli.main` has set its signal handlers: a Ctrl-C then would end
in a traceback. It is one line and exit 130 instead, as a Ctrl-C anywhere else is.
"""

import sys


def run() -> int:
    """The command's entry point: :func:`swarmfield.cli.main`, with a Ctrl-C during its import handled."""
    try:
        from swarmfield.cli import main
    except KeyboardInterrupt:
        print("swarmfield: interrupted by SIGINT while starting; nothing was written", file=sys.stderr)
        return 130
    return main(exiting=True)


if __name__ == "__main__":
    sys.exit(run())
