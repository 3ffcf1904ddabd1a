"""One row of a study's table: the run's identity, every registered metric's columns, its cost."""

from __future__ import annotations

from swarmfield.metrics.summary import study_columns

__all__ = ["Row"]


class Row:
    """One run of a study (compare, degrade). Distances in m, times in s, effort in m/s.

    The columns between the identity and the cost are those of every registered metric
    (:func:`~swarmfield.metrics.summary.study_columns`): a new metric adds its columns here.
    """

    def __init__(self, **values):
        self.__dict__.update(values)

    @classmethod
    def of_run(cls, identity: dict, summary, wall_s: float, overrides: str) -> Row:
        """The row of one run: ``identity`` (scenario, law, ...), the summary's columns, the cost."""
        return cls(**identity, **study_columns(summary), wall_s=wall_s, overrides=overrides)

    def to_dict(self) -> dict:
        return dict(self.__dict__)

    def __repr__(self) -> str:
        return f"Row({self.__dict__!r})"
