"""Errors that the CLI turns into one line and exit code 2."""

from __future__ import annotations

__all__ = ["SwarmfieldError", "ScenarioError", "DivergenceError", "one_line"]


class SwarmfieldError(Exception):
    """Base class of swarmfield's own, user-facing errors."""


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
