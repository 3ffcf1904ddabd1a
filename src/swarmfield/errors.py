"""Errors that the CLI turns into one line and an exit code: 2 (bad input) unless the class says otherwise."""

from __future__ import annotations

__all__ = ["SwarmfieldError", "ScenarioError", "DivergenceError", "Interrupted", "SwarmfieldWarning", "one_line"]


class SwarmfieldError(Exception):
    """Base class of swarmfield's own, user-facing errors."""

    #: the command line's exit code for it: 2, bad input (a subclass for a run that failed says 1)
    exit_code = 2


class ScenarioError(SwarmfieldError, ValueError):
    """Bad input, with the field that is wrong and what is wrong with it.

    Parameters
    ----------
    field : str
        Dotted path of the offending key (``swarm.formation.ring.count``),
        or the name of a command-line option.
    problem : str
        What is wrong, in a few words.
    """

    def __init__(self, field: str, problem: str):
        self.field = one_line(field, 120)
        self.problem = one_line(problem, 400)
        super().__init__(f"{self.field}: {self.problem}")


def one_line(text: str, limit: int) -> str:
    """``text`` as one printable line of at most ``limit`` characters (a key may hold a newline)."""
    text = str(text).replace("\n", "\\n").replace("\r", "\\r").replace("\t", " ")
    if not text.isprintable():
        text = "".join(ch if ch.isprintable() else repr(ch)[1:-1] for ch in text)
    return text if len(text) <= limit else text[: limit - 3] + "..."


class DivergenceError(SwarmfieldError):
    """A run that cannot go on: a command that is not finite and cannot be bounded.

    The message names the agent, the time and the cause; the CLI prints it as one line, exit 2.
    """


class Interrupted(KeyboardInterrupt):
    """A run stopped by SIGINT or SIGTERM, with how far it got.

    A :class:`KeyboardInterrupt`, so that code that cleans up on Ctrl-C does so on SIGTERM too
    (the CLI turns SIGTERM into this). The CLI exits 128 + ``signum`` (130, 143).

    Attributes
    ----------
    signum : the signal's number (2 for SIGINT).
    t_reached : the time of the last sample the run completed, s (None before the first).
    kept : where what was finished is kept, or None.
    """

    def __init__(self, signum: int = 2, t_reached: float | None = None, kept: str | None = None):
        super().__init__(signum)
        self.signum, self.t_reached, self.kept = signum, t_reached, kept


class SwarmfieldWarning(UserWarning):
    """Something legal but probably unintended; the CLI prints it as one line on stderr."""
