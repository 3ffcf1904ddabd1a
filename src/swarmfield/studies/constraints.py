"""Constraints of ``tune``: ``METRIC OP VALUE``, as optuna's constraint values (feasible when <= 0).

``VALUE`` is a number, ``true``/``false``, or a scenario key (``swarm.security_distance``; the
short names ``security_distance`` and ``obstacle_clearance`` mean the swarm's own). A per-agent key
compares with its largest value for ``>=``/``>`` and its smallest for ``<=``/``<``: the constraint
holds for every agent. A metric with no value (``convergence_time`` of a swarm that never
converged) fails its constraint.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

from swarmfield.errors import ScenarioError
from swarmfield.metrics.summary import scalar_types
from swarmfield.scenario.keys import check_scenario_key
from swarmfield.scenario.overrides import value_at

__all__ = ["Constraint", "parse_constraint"]

_FORM = re.compile(r"^\s*([A-Za-z_]\w*)\s*(>=|<=|==|!=|>|<)\s*(\S.*?)\s*$")
_SHORT = {"security_distance": "swarm.security_distance", "obstacle_clearance": "swarm.obstacle_clearance"}


@dataclass(frozen=True)
class Constraint:
    """A parsed constraint: ``metric op value`` with ``value`` a number, a bool or a scenario key."""

    text: str
    metric: str
    op: str
    value: float | bool | None
    key: str | None

    def bound(self, scenario) -> float | bool:
        """The right-hand side for ``scenario`` (its key's value when the constraint names one)."""
        if self.key is None:
            return self.value
        node = value_at(scenario, self.key)
        if isinstance(node, list):
            return max(node) if self.op in (">=", ">") else min(node)
        return node

    def violation(self, values: dict, scenario) -> float:
        """The constraint's value for one run: <= 0 when it holds (optuna's convention)."""
        a = values.get(self.metric)
        if a is None:
            return 1.0
        b = self.bound(scenario)
        if isinstance(b, bool) or isinstance(a, bool):
            equal = bool(a) == bool(b)
            return (0.0 if equal else 1.0) if self.op == "==" else (1.0 if equal else 0.0)
        a, b = float(a), float(b)
        if self.op == ">=":
            return b - a
        if self.op == ">":
            return math.nextafter(b, math.inf) - a
        if self.op == "<=":
            return a - b
        if self.op == "<":
            return a - math.nextafter(b, -math.inf)
        if self.op == "==":
            return abs(a - b)
        return 1.0 if a == b else 0.0


def parse_constraint(text: str, label: str) -> Constraint:
    """Parse ``METRIC OP VALUE`` (see the module doc); :class:`ScenarioError` naming ``label`` if wrong."""
    if not str(text).isprintable():  # a newline or control character would break the files that quote it
        raise ScenarioError(label, f"a constraint is one line of printable text, got {text!r}")
    match = _FORM.match(str(text))
    if not match:
        raise ScenarioError(label, f"expected METRIC OP VALUE (OP one of >= <= > < == !=), got {text!r}")
    metric, op, rhs = match.groups()
    types = scalar_types()
    if metric not in types:
        raise ScenarioError(label, f"unknown metric {metric!r} (scalar metrics: {', '.join(types)})")
    if rhs.lower() in ("true", "false"):
        if op not in ("==", "!="):
            raise ScenarioError(label, f"{op} does not compare with a boolean; use == or !=")
        return Constraint(text, metric, op, rhs.lower() == "true", None)
    try:
        value = float(rhs)
    except ValueError:
        key = _SHORT.get(rhs, rhs)
        check_scenario_key(key, label)
        return Constraint(text, metric, op, None, key)
    if not math.isfinite(value):
        raise ScenarioError(label, f"the bound must be finite, got {rhs}")
    if types[metric] == "bool":
        raise ScenarioError(label, f"{metric} is a boolean; compare it with == true or == false")
    return Constraint(text, metric, op, value, None)
