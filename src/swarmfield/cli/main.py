"""The command's entry point: :func:`main` runs the app and turns every bad input into one line and exit code 2."""

from __future__ import annotations

import atexit
import os
import signal
import sys
import threading
import warnings

from swarmfield.cli.app import _Stopped, app
from swarmfield.errors import SwarmfieldError, SwarmfieldWarning, one_line
from swarmfield.extras import missing_extra
from swarmfield.runtime import clear_stop, request_stop

#: The signals that stop a command the way Ctrl-C does.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


def main(argv: list[str] | None = None) -> int:
    """Entry point: run the app, turn every bad input into one line and exit code 2."""
    args = sys.argv[1:] if argv is None else argv
    # the command line writes figures to files only: no display backend (a library must not choose one)
    os.environ.setdefault("MPLBACKEND", "Agg")
    shown = warnings.showwarning
    warnings.showwarning = _show_warning
    # SIGINT, SIGTERM and SIGHUP (the terminal or the ssh connection closed) ask the run to stop at its
    # next step (runtime.request_stop): it closes its stream, keeps what it wrote, and this prints one
    # line and exits 130, 143 or 129
    previous = {sig: signal.signal(sig, request_stop) for sig in STOP_SIGNALS} if _main_thread() else {}
    try:
        result = app(args=args, standalone_mode=False, prog_name="swarmfield")
    except _Stopped as stop:  # SIGINT, or SIGTERM (see main), carried past typer
        exc = stop.interrupt
        print(f"swarmfield: {_interrupted(exc)}", file=sys.stderr)
        return 128 + getattr(exc, "signum", signal.SIGINT)
    except SwarmfieldError as exc:
        print(f"swarmfield: error: {exc}", file=sys.stderr)
        return exc.exit_code  # 2, bad input; 1, a run that failed (agents' FleetError)
    except ModuleNotFoundError as exc:  # an optional extra's package, wherever a command imports it
        names = {c.name or c.callback.__name__.replace("_", "-") for c in app.registered_commands}
        missing = missing_extra(exc, next((a for a in args if a in names), None))
        if missing is None:
            raise
        print(f"swarmfield: error: {missing}", file=sys.stderr)
        return 2
    except Exception as exc:  # noqa: BLE001 - usage errors of the CLI layer
        # typer's usage errors (missing argument, unknown option, bad value)
        # come from its bundled click, whose classes are not importable the
        # same way in every typer version; they all carry these two.
        if hasattr(exc, "format_message") and hasattr(exc, "exit_code"):
            print(f"swarmfield: error: {exc.format_message()}".replace("\n", " "), file=sys.stderr)
            return 2
        raise
    except KeyboardInterrupt as exc:  # a second Ctrl-C, outside any run
        print(f"swarmfield: {_interrupted(exc)}", file=sys.stderr)
        return 130
    finally:
        warnings.showwarning = shown
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        clear_stop()
        _no_colour_reset_at_exit()
    return result if isinstance(result, int) else 0


def _no_colour_reset_at_exit() -> None:
    """Drop colorama's exit hook where a dependency registered it (optuna's colorlog calls
    ``colorama.init``): at a terminal it writes a colour reset after everything else, so that
    ``--json`` output would not be JSON alone."""
    initialise = sys.modules.get("colorama.initialise")
    if initialise is not None and hasattr(initialise, "reset_all"):
        atexit.unregister(initialise.reset_all)


def _show_warning(message, category, filename, lineno, file=None, line=None):
    """swarmfield's own warnings as one line, ``swarmfield: warning: ...``; others as Python shows them."""
    if issubclass(category, SwarmfieldWarning):
        print(f"swarmfield: warning: {one_line(str(message), 400)}", file=sys.stderr)
    else:
        sys.stderr.write(warnings.formatwarning(message, category, filename, lineno, line))


def _main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


def _interrupted(exc: KeyboardInterrupt) -> str:
    """The one line for an interrupted command: where it got to and what was kept."""
    name = signal.Signals(getattr(exc, "signum", signal.SIGINT)).name
    t = getattr(exc, "t_reached", None)
    kept = getattr(exc, "kept", None)
    line = f"interrupted by {name}" + ("" if t is None else f" at simulated t = {t:.6g} s")
    resume = getattr(exc, "resume", None)
    if resume:  # a study: what is kept and the command that goes on
        return f"{line}; {resume}"
    if kept:
        return f"{line}; the samples written are kept in {kept} (metrics.json: complete false); run again with --force to redo it"
    return f"{line}; nothing was written"
