"""swarmfield: decentralized control of UAV swarms by artificial potential functions.

The method of Chapter 2 of a 2007 PhD thesis (Univ. of Pisa), implemented
array-first: see the README and ``docs/`` for the equations and the
readings taken where the thesis is ambiguous.
"""

from . import cells as _cells  # noqa: F401  (registers the "cell_list" search)
from .errors import ScenarioError, SwarmfieldError
from .result import SimulationResult, read_trajectory
from .scenario import Scenario, load_scenario
from .simulator import simulate, simulate_batch

__version__ = "0.1.0"

__all__ = [
    "Scenario",
    "ScenarioError",
    "SimulationResult",
    "SwarmfieldError",
    "load_scenario",
    "read_trajectory",
    "simulate",
    "simulate_batch",
    "__version__",
]
