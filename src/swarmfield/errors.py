"""Errors that the CLI turns into one line and exit code 2."""

from __future__ import annotations

__all__ = ["SwarmfieldError", "ScenarioError"]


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
        self.field = field
        self.problem = problem
        super().__init__(f"{field}: {problem}")
